//! Collision checking of a chain's links, approximated by spheres, against the scene and the
//! robot itself, with a clearance margin.
//!
//! The scene is three things, each treated on its own terms:
//! - the perceived cloud (in the chain's base frame) as a Euclidean distance field over a
//!   voxel grid: O(1) per sphere, conservative (the lookup subtracts the voxel's geometric
//!   error, so a reported clearance is never larger than the true one);
//! - the grasped segment as a second, finer distance field that the gripper's fingers may
//!   touch (its contact is the point of a grasp) and every other link must clear;
//! - the table as a bounded half-space (a plane below which, within the table's footprint,
//!   nothing may go), so a noisy table top never reads as an obstacle cloud.
//!
//! Self-collision is tested between sphere sets of link pairs that are not allowed to touch:
//! links joined through fixed joints are one body; bodies at most two movable joints apart and
//! pairs that already touch at the home configuration are allowed (as MoveIt's setup assistant
//! disables adjacent and default-colliding pairs).

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{Isometry3, Point3, Vector3};

use crate::robot::{Chain, RobotModel, Shape};

/// A sphere in some frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub center: Point3<f64>,
    pub radius_m: f64,
}

/// Spheres enclosing a primitive, in the link frame.
pub fn spheres_for(shape: &Shape, link_from_shape: &Isometry3<f64>) -> Vec<Sphere> {
    let mut out = Vec::new();
    match *shape {
        Shape::Sphere { radius_m } => {
            out.push(Sphere { center: link_from_shape * Point3::origin(), radius_m });
        }
        Shape::Cylinder { radius_m, half_length_m } => {
            // Spheres along the axis, spaced by the radius: each covers a disc slab.
            let n = ((2.0 * half_length_m) / radius_m.max(1e-6)).ceil().max(1.0) as usize;
            let step = 2.0 * half_length_m / n as f64;
            let r = (radius_m * radius_m + (step * 0.5).powi(2)).sqrt();
            for i in 0..n {
                let z = -half_length_m + step * (i as f64 + 0.5);
                out.push(Sphere { center: link_from_shape * Point3::new(0.0, 0.0, z), radius_m: r });
            }
        }
        Shape::Box { half_extents_m: h } => {
            // Sub-boxes about as long as the box's smallest side; one sphere per sub-box.
            let cell = (2.0 * h.min()).max(1e-3);
            let n = h.map(|v| ((2.0 * v) / cell).ceil().clamp(1.0, 16.0) as usize);
            let sub = Vector3::new(2.0 * h.x / n.x as f64, 2.0 * h.y / n.y as f64, 2.0 * h.z / n.z as f64);
            let r = sub.norm() * 0.5;
            for i in 0..n.x {
                for j in 0..n.y {
                    for k in 0..n.z {
                        let c = Point3::new(
                            -h.x + sub.x * (i as f64 + 0.5),
                            -h.y + sub.y * (j as f64 + 0.5),
                            -h.z + sub.z * (k as f64 + 0.5),
                        );
                        out.push(Sphere { center: link_from_shape * c, radius_m: r });
                    }
                }
            }
        }
    }
    out
}

/// Euclidean distance field of a point set over a voxel grid.
#[derive(Debug, Clone)]
pub struct DistanceField {
    origin: Point3<f64>,
    leaf_m: f64,
    dims: [usize; 3],
    /// Distance from each voxel centre to the nearest occupied voxel centre, metres. Shared:
    /// a world is cloned for every check that edits it (a jog holding the part) and kept with
    /// every plan made in it, and the grid (megabytes) never changes once built.
    dist_m: std::sync::Arc<[f32]>,
    occupied: usize,
}

const FAR: f32 = 1e20;

/// 1-D squared distance transform (Felzenszwalb & Huttenlocher 2012) of `f` into `d`.
fn edt_1d(f: &[f32], d: &mut [f32], v: &mut [usize], z: &mut [f32]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = -FAR;
    z[1] = FAR;
    for q in 1..n {
        if f[q] >= FAR {
            continue;
        }
        loop {
            let p = v[k];
            if f[p] >= FAR {
                // The envelope so far is only "far" seeds: replace it.
                v[k] = q;
                z[k] = -FAR;
                z[k + 1] = FAR;
                break;
            }
            let s = ((f[q] + (q * q) as f32) - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k] {
                if k == 0 {
                    v[0] = q;
                    z[0] = -FAR;
                    z[1] = FAR;
                    break;
                }
                k -= 1;
                continue;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = FAR;
            break;
        }
    }
    if f[v[0]] >= FAR && k == 0 {
        d.iter_mut().for_each(|x| *x = FAR);
        return;
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f32 - p as f32;
        *dq = dx * dx + f[p];
    }
}

impl DistanceField {
    /// The field of `points` over the box `[lo, hi]` (points outside are dropped) at `leaf_m`.
    /// Queries outside the box read as free space, so the box must contain every obstacle the
    /// robot can reach.
    pub fn new(points: &[Point3<f64>], lo: Point3<f64>, hi: Point3<f64>, leaf_m: f64) -> Self {
        let leaf_m = leaf_m.max(1e-3);
        let ext = hi - lo;
        let dims = [
            ((ext.x / leaf_m).ceil().max(1.0)) as usize,
            ((ext.y / leaf_m).ceil().max(1.0)) as usize,
            ((ext.z / leaf_m).ceil().max(1.0)) as usize,
        ];
        let n = dims[0] * dims[1] * dims[2];
        let mut grid = vec![FAR; n];
        let mut occupied = 0;
        for p in points {
            let c = (p - lo) / leaf_m;
            if !(c.x >= 0.0 && c.y >= 0.0 && c.z >= 0.0) {
                continue;
            }
            let (i, j, k) = (c.x as usize, c.y as usize, c.z as usize);
            if i < dims[0] && j < dims[1] && k < dims[2] {
                let idx = (k * dims[1] + j) * dims[0] + i;
                if grid[idx] != 0.0 {
                    grid[idx] = 0.0;
                    occupied += 1;
                }
            }
        }
        let maxd = dims[0].max(dims[1]).max(dims[2]);
        let (mut f, mut d) = (vec![0f32; maxd], vec![0f32; maxd]);
        let (mut v, mut z) = (vec![0usize; maxd], vec![0f32; maxd + 1]);
        // Separable: x rows, then y, then z.
        for axis in 0..3 {
            let len = dims[axis];
            let stride = match axis {
                0 => 1,
                1 => dims[0],
                _ => dims[0] * dims[1],
            };
            let lines = n / len;
            for line in 0..lines {
                let base = match axis {
                    0 => line * dims[0],
                    1 => (line / dims[0]) * dims[0] * dims[1] + line % dims[0],
                    _ => line,
                };
                for t in 0..len {
                    f[t] = grid[base + t * stride];
                }
                edt_1d(&f[..len], &mut d[..len], &mut v[..len], &mut z[..len + 1]);
                for t in 0..len {
                    grid[base + t * stride] = d[t];
                }
            }
        }
        let dist_m = grid.into_iter().map(|s| if s >= FAR { FAR } else { s.sqrt() * leaf_m as f32 }).collect();
        DistanceField { origin: lo, leaf_m, dims, dist_m, occupied }
    }

    /// A lower bound on the distance from `p` to the nearest point of the set, metres
    /// (f64::INFINITY outside the grid or for an empty set).
    pub fn distance_lower_bound(&self, p: &Point3<f64>) -> f64 {
        let c = (p - self.origin) / self.leaf_m;
        if !(c.x >= 0.0 && c.y >= 0.0 && c.z >= 0.0) {
            return f64::INFINITY;
        }
        let (i, j, k) = (c.x as usize, c.y as usize, c.z as usize);
        if i >= self.dims[0] || j >= self.dims[1] || k >= self.dims[2] {
            return f64::INFINITY;
        }
        let d = self.dist_m[(k * self.dims[1] + j) * self.dims[0] + i];
        if d >= FAR {
            return f64::INFINITY;
        }
        let centre = self.origin + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.leaf_m;
        // Query to voxel centre (exact) plus the obstacle point's offset from its voxel centre.
        f64::from(d) - (p - centre).norm() - self.leaf_m * 0.5 * 3f64.sqrt()
    }

    /// True if `p` lies inside the grid (outside, the field knows nothing).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let c = (p - self.origin) / self.leaf_m;
        c.x >= 0.0
            && c.y >= 0.0
            && c.z >= 0.0
            && (c.x as usize) < self.dims[0]
            && (c.y as usize) < self.dims[1]
            && (c.z as usize) < self.dims[2]
    }

    pub fn occupied_voxels(&self) -> usize {
        self.occupied
    }

    pub fn leaf_m(&self) -> f64 {
        self.leaf_m
    }
}

/// The table (or any support surface) as a plane `normal . p + d = 0`, with `normal` pointing
/// up into free space. It applies only above the table's footprint `[xy_min, xy_max]`
/// (base frame, padded by each sphere's radius), so the arm may still reach beside the table.
#[derive(Debug, Clone, PartialEq)]
pub struct TablePlane {
    pub normal: Vector3<f64>,
    pub d: f64,
    pub xy_min: [f64; 2],
    pub xy_max: [f64; 2],
    /// How far below the plane the table is solid, metres (its thickness).
    pub thickness_m: f64,
}

impl TablePlane {
    /// Signed height of `p` above the plane.
    pub fn height(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.d
    }

    fn collides(&self, s: &Sphere, margin: f64) -> bool {
        let r = s.radius_m + margin;
        let c = s.center;
        if c.x < self.xy_min[0] - r || c.x > self.xy_max[0] + r || c.y < self.xy_min[1] - r || c.y > self.xy_max[1] + r
        {
            return false;
        }
        let h = self.height(&c);
        h < r && h > -(self.thickness_m + r)
    }
}

/// What the robot must not hit.
#[derive(Debug, Clone, Default)]
pub struct CollisionWorld {
    /// The scene cloud without the table and without the grasped segment.
    pub scene: Option<DistanceField>,
    /// The same scene around the segment at a finer leaf: the fingers reach in beside the part,
    /// where the coarse field's conservatism would block them.
    pub scene_near_segment: Option<DistanceField>,
    /// The grasped segment (the gripper's fingers may touch it).
    pub segment: Option<DistanceField>,
    pub table: Option<TablePlane>,
}

/// What a configuration hit.
#[derive(Debug, Clone, PartialEq)]
pub enum Contact {
    Scene { link: String },
    Segment { link: String },
    Table { link: String },
    SelfCollision { a: String, b: String },
}

impl std::fmt::Display for Contact {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Contact::Scene { link } => write!(f, "{link} hits the scene"),
            Contact::Segment { link } => write!(f, "{link} hits the grasped segment"),
            Contact::Table { link } => write!(f, "{link} hits the table"),
            Contact::SelfCollision { a, b } => write!(f, "{a} hits {b}"),
        }
    }
}

/// Options of a [`CollisionChecker`].
#[derive(Debug, Clone)]
pub struct CollisionOptions {
    /// Clearance every moving link keeps from the scene, the table and the segment, metres
    /// (the contact links keep none from the scene: they reach in beside the part).
    pub margin_m: f64,
    /// Clearance between robot links, metres.
    pub self_margin_m: f64,
    /// Links allowed to touch the grasped segment (the fingers).
    pub contact_links: Vec<String>,
    /// Largest joint step between two checks along a motion, rad or m.
    pub motion_resolution: f64,
}

impl Default for CollisionOptions {
    fn default() -> Self {
        CollisionOptions { margin_m: 0.01, self_margin_m: 0.0, contact_links: Vec::new(), motion_resolution: 0.02 }
    }
}

#[derive(Debug, Clone)]
struct LinkSpheres {
    link: usize,
    spheres: Vec<Sphere>,
    contact_allowed: bool,
}

/// Checks configurations of one chain of one robot.
#[derive(Debug)]
pub struct CollisionChecker {
    model: RobotModel,
    chain: Chain,
    /// Every model joint's value when the chain's variables are not set.
    joint_defaults: Vec<f64>,
    /// Model joints whose child moves with the chain, in tree order.
    moving_joints: Vec<usize>,
    /// `base_from_link` for every link at the defaults.
    static_poses: Vec<Isometry3<f64>>,
    base_from_root: Isometry3<f64>,
    moving: Vec<LinkSpheres>,
    fixed: Vec<LinkSpheres>,
    /// Pairs to test: (moving index, fixed index) and (moving, moving).
    pairs_fixed: Vec<(usize, usize)>,
    pairs_moving: Vec<(usize, usize)>,
    pub world: CollisionWorld,
    pub options: CollisionOptions,
    checks: AtomicU64,
}

impl Clone for CollisionChecker {
    fn clone(&self) -> Self {
        CollisionChecker {
            model: self.model.clone(),
            chain: self.chain.clone(),
            joint_defaults: self.joint_defaults.clone(),
            moving_joints: self.moving_joints.clone(),
            static_poses: self.static_poses.clone(),
            base_from_root: self.base_from_root,
            moving: self.moving.clone(),
            fixed: self.fixed.clone(),
            pairs_fixed: self.pairs_fixed.clone(),
            pairs_moving: self.pairs_moving.clone(),
            world: self.world.clone(),
            options: self.options.clone(),
            checks: AtomicU64::new(self.checks.load(Ordering::Relaxed)),
        }
    }
}

fn spheres_collide(a: &[Sphere], pa: &Isometry3<f64>, b: &[Sphere], pb: &Isometry3<f64>, margin: f64) -> bool {
    for sa in a {
        let ca = pa * sa.center;
        for sb in b {
            let r = sa.radius_m + sb.radius_m + margin;
            if (ca - pb * sb.center).norm_squared() < r * r {
                return true;
            }
        }
    }
    false
}

impl CollisionChecker {
    /// `joint_defaults` holds one value per model joint (the chain's own entries are ignored);
    /// `home` is a chain configuration at which touching pairs are taken as allowed.
    pub fn new(
        model: &RobotModel,
        chain: &Chain,
        joint_defaults: &[f64],
        home: &[f64],
        options: CollisionOptions,
    ) -> Self {
        let mut defaults = joint_defaults.to_vec();
        defaults.resize(model.joints.len(), 0.0);
        let chain_vars: Vec<usize> = chain.joints.iter().map(|j| j.model_joint).collect();
        // A link moves if a chain variable (or a mimic of one) is above it.
        let drives = |ji: usize| {
            chain_vars.contains(&ji) || model.joints[ji].mimic.is_some_and(|(src, _, _)| chain_vars.contains(&src))
        };
        let mut link_moves = vec![false; model.links.len()];
        let mut moving_joints = Vec::new();
        // Tree order: repeat until stable is simplest and models are small.
        let mut order: Vec<usize> = Vec::new();
        {
            let mut seen = vec![false; model.joints.len()];
            while order.len() < model.joints.len() {
                for (ji, j) in model.joints.iter().enumerate() {
                    if seen[ji] {
                        continue;
                    }
                    let parent_done = match model.links[j.parent_link].parent_joint {
                        None => true,
                        Some(pj) => seen[pj],
                    };
                    if parent_done {
                        seen[ji] = true;
                        order.push(ji);
                    }
                }
            }
        }
        for &ji in &order {
            let j = &model.joints[ji];
            if link_moves[j.parent_link] || drives(ji) {
                link_moves[j.child_link] = true;
                moving_joints.push(ji);
            }
        }
        let base = model.link_index(&chain.base_link).unwrap_or(model.root_link);
        let root_poses = model.link_poses(&defaults);
        let base_from_root = root_poses[base].inverse();
        let static_poses: Vec<Isometry3<f64>> = root_poses.iter().map(|p| base_from_root * p).collect();
        let mut moving = Vec::new();
        let mut fixed = Vec::new();
        for (li, l) in model.links.iter().enumerate() {
            let spheres: Vec<Sphere> =
                l.collision.iter().flat_map(|c| spheres_for(&c.shape, &c.link_from_shape)).collect();
            if spheres.is_empty() {
                continue;
            }
            let contact_allowed = options.contact_links.iter().any(|n| n == &l.name);
            let ls = LinkSpheres { link: li, spheres, contact_allowed };
            if link_moves[li] { moving.push(ls) } else { fixed.push(ls) }
        }
        // Bodies: links joined by fixed joints share a body id.
        let mut body: Vec<usize> = (0..model.links.len()).collect();
        for &ji in &order {
            let j = &model.joints[ji];
            if !j.kind.is_movable() {
                body[j.child_link] = body[j.parent_link];
            }
        }
        // Movable-joint distance between bodies, through the tree (BFS on a small graph).
        let nb = model.links.len();
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for j in &model.joints {
            if j.kind.is_movable() {
                let (a, b) = (body[j.parent_link], body[j.child_link]);
                adj[a].push(b);
                adj[b].push(a);
            }
        }
        let near = |a: usize, b: usize| -> bool {
            let (a, b) = (body[a], body[b]);
            if a == b {
                return true;
            }
            // Within two movable joints.
            adj[a].iter().any(|&x| x == b || adj[x].contains(&b))
        };
        let mut checker = CollisionChecker {
            model: model.clone(),
            chain: chain.clone(),
            joint_defaults: defaults,
            moving_joints,
            static_poses,
            base_from_root,
            moving,
            fixed,
            pairs_fixed: Vec::new(),
            pairs_moving: Vec::new(),
            world: CollisionWorld::default(),
            options,
            checks: AtomicU64::new(0),
        };
        let mut pairs_fixed = Vec::new();
        let mut pairs_moving = Vec::new();
        let poses = checker.link_poses(home);
        let m = checker.self_margin();
        for (i, a) in checker.moving.iter().enumerate() {
            for (k, b) in checker.fixed.iter().enumerate() {
                if !near(a.link, b.link) && !spheres_collide(&a.spheres, &poses[a.link], &b.spheres, &poses[b.link], m)
                {
                    pairs_fixed.push((i, k));
                }
            }
            for (k, b) in checker.moving.iter().enumerate().skip(i + 1) {
                if !near(a.link, b.link) && !spheres_collide(&a.spheres, &poses[a.link], &b.spheres, &poses[b.link], m)
                {
                    pairs_moving.push((i, k));
                }
            }
        }
        checker.pairs_fixed = pairs_fixed;
        checker.pairs_moving = pairs_moving;
        checker
    }

    fn self_margin(&self) -> f64 {
        self.options.self_margin_m
    }

    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Model joint values with the chain at `q`.
    pub fn model_values(&self, q: &[f64]) -> Vec<f64> {
        self.chain.model_values(&self.joint_defaults, q)
    }

    /// `base_from_link` of every link with the chain at `q` (static links from the cache).
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut values = self.model_values(q);
        self.model.resolve_mimics(&mut values);
        let mut poses = self.static_poses.clone();
        for &ji in &self.moving_joints {
            let j = &self.model.joints[ji];
            poses[j.child_link] = poses[j.parent_link] * j.parent_from_joint * j.motion(values[ji]);
        }
        poses
    }

    /// Number of configuration checks so far (each motion check counts its samples).
    pub fn checks(&self) -> u64 {
        self.checks.load(Ordering::Relaxed)
    }

    pub fn reset_checks(&self) {
        self.checks.store(0, Ordering::Relaxed);
    }

    /// Pairs of links tested for self-collision.
    pub fn self_pairs(&self) -> usize {
        self.pairs_fixed.len() + self.pairs_moving.len()
    }

    /// Moving-link spheres in the base frame at `q` (for previews and tests).
    pub fn moving_spheres(&self, q: &[f64]) -> Vec<(String, Sphere)> {
        let poses = self.link_poses(q);
        let mut out = Vec::new();
        for ls in &self.moving {
            for s in &ls.spheres {
                let center = poses[ls.link] * s.center;
                out.push((self.model.links[ls.link].name.clone(), Sphere { center, radius_m: s.radius_m }));
            }
        }
        out
    }

    /// The first contact at `q`, or None when `q` is valid. Limits are the caller's business.
    pub fn contact(&self, q: &[f64]) -> Option<Contact> {
        self.checks.fetch_add(1, Ordering::Relaxed);
        let poses = self.link_poses(q);
        let margin = self.options.margin_m;
        for ls in &self.moving {
            let pose = &poses[ls.link];
            for s in &ls.spheres {
                let c = pose * s.center;
                let world_s = Sphere { center: c, radius_m: s.radius_m };
                if let Some(t) = &self.world.table
                    && t.collides(&world_s, margin)
                {
                    return Some(Contact::Table { link: self.model.links[ls.link].name.clone() });
                }
                // Fingers keep no margin from the scene and use the fine field near the part:
                // they must reach in beside it.
                let (scene, scene_margin) = match &self.world.scene_near_segment {
                    Some(near) if ls.contact_allowed && near.contains(&c) => (Some(near), 0.0),
                    _ => (self.world.scene.as_ref(), if ls.contact_allowed { 0.0 } else { margin }),
                };
                if let Some(df) = scene
                    && df.distance_lower_bound(&c) < s.radius_m + scene_margin
                {
                    return Some(Contact::Scene { link: self.model.links[ls.link].name.clone() });
                }
                if !ls.contact_allowed
                    && let Some(df) = &self.world.segment
                    && df.distance_lower_bound(&c) < s.radius_m + margin
                {
                    return Some(Contact::Segment { link: self.model.links[ls.link].name.clone() });
                }
            }
        }
        let m = self.self_margin();
        for &(i, k) in &self.pairs_fixed {
            let (a, b) = (&self.moving[i], &self.fixed[k]);
            if spheres_collide(&a.spheres, &poses[a.link], &b.spheres, &poses[b.link], m) {
                return Some(self.self_contact(a.link, b.link));
            }
        }
        for &(i, k) in &self.pairs_moving {
            let (a, b) = (&self.moving[i], &self.moving[k]);
            if spheres_collide(&a.spheres, &poses[a.link], &b.spheres, &poses[b.link], m) {
                return Some(self.self_contact(a.link, b.link));
            }
        }
        None
    }

    fn self_contact(&self, a: usize, b: usize) -> Contact {
        Contact::SelfCollision { a: self.model.links[a].name.clone(), b: self.model.links[b].name.clone() }
    }

    /// Inside the limits and free of contact.
    pub fn is_valid(&self, q: &[f64]) -> bool {
        self.chain.within_limits(q) && self.contact(q).is_none()
    }

    /// Every sample along the straight joint-space segment from `a` to `b` (excluding `a`,
    /// including `b`) is valid, at [`CollisionOptions::motion_resolution`].
    pub fn motion_valid(&self, a: &[f64], b: &[f64]) -> bool {
        let max_d = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        let n = (max_d / self.options.motion_resolution).ceil().max(1.0) as usize;
        let mut q = vec![0.0; a.len()];
        // Coarse-to-fine order (each index once, at the stride of its largest power-of-two
        // divisor): a collision in the middle of a segment is found sooner.
        let mut sample = |i: usize| {
            let t = i as f64 / n as f64;
            for k in 0..a.len() {
                q[k] = a[k] + (b[k] - a[k]) * t;
            }
            self.is_valid(&q)
        };
        if !sample(n) {
            return false;
        }
        let mut stride = n.next_power_of_two();
        while stride >= 1 {
            let mut i = stride;
            while i < n {
                if (i / stride) % 2 == 1 && !sample(i) {
                    return false;
                }
                i += stride;
            }
            stride /= 2;
        }
        true
    }

    /// `base_from_root` (the chain base's pose relative to the model root, inverted).
    pub fn base_from_root(&self) -> Isometry3<f64> {
        self.base_from_root
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    use super::*;

    /// Every point of a primitive lies in one of its spheres (the approximation is conservative).
    #[test]
    fn spheres_cover_their_primitives() {
        let mut rng = Pcg64Mcg::seed_from_u64(4);
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, -0.5, 0.8));
        let shapes = [
            Shape::Box { half_extents_m: Vector3::new(0.13, 0.06, 0.02) },
            Shape::Box { half_extents_m: Vector3::new(0.33, 0.33, 0.135) },
            Shape::Cylinder { radius_m: 0.1, half_length_m: 0.21 },
            Shape::Sphere { radius_m: 0.05 },
        ];
        for shape in &shapes {
            let spheres = spheres_for(shape, &pose);
            for _ in 0..5000 {
                let local = match *shape {
                    Shape::Box { half_extents_m: h } => Point3::new(
                        rng.random_range(-h.x..=h.x),
                        rng.random_range(-h.y..=h.y),
                        rng.random_range(-h.z..=h.z),
                    ),
                    Shape::Cylinder { radius_m, half_length_m } => {
                        let (a, r) = (
                            rng.random_range(0.0..std::f64::consts::TAU),
                            radius_m * rng.random_range(0.0f64..=1.0).sqrt(),
                        );
                        Point3::new(r * a.cos(), r * a.sin(), rng.random_range(-half_length_m..=half_length_m))
                    }
                    Shape::Sphere { radius_m } => {
                        let v = Vector3::new(
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                        );
                        Point3::from(v.normalize() * radius_m * rng.random_range(0.0..=1.0))
                    }
                };
                let p = pose * local;
                assert!(
                    spheres.iter().any(|s| (s.center - p).norm() <= s.radius_m + 1e-12),
                    "{shape:?}: {local} uncovered"
                );
            }
        }
    }
}
