//! Deterministic benchmark inputs: a synthetic Kinect-like 640x480 depth frame
//! of a table scene, the real organised `table_scene_mug_stereo_textured.pcd`,
//! and an ICP case with a known ground-truth motion. Everything derives from
//! one seed so both sides of a comparison (and every run) see the same data.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Matrix3, Point3 as NPoint3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng, seq::SliceRandom};
use rand_pcg::Pcg64;
use surrogate_compute::cpu::CpuBackend;
use surrogate_compute::normals::normals_knn;
use surrogate_compute::{Cloud, CloudPoint, DepthImage, Intrinsics, Kernels};

/// The seed used when none is given.
pub const DEFAULT_SEED: u64 = 20240607;

/// Source and target size of the ICP case.
pub const ICP_POINTS: usize = 10_000;
/// Neighbours for the (untimed) target normals.
pub const ICP_NORMALS_K: usize = 20;
/// Ground-truth motion of the ICP case.
pub const ICP_ROTATION_DEG: f64 = 2.0;
pub const ICP_TRANSLATION_M: f64 = 0.01;
/// Isotropic noise added to the moved target, on top of the sensor noise both
/// samples already carry.
pub const ICP_TARGET_NOISE_M: f64 = 0.0005;

/// Sensor noise: sigma_z = K * z^2 (about 1.4 mm at 1 m, Kinect-like).
pub const DEPTH_NOISE_K: f64 = 1.4e-3;
/// Fraction of pixels dropped at random (speckle, IR interference).
pub const DROPOUT: f64 = 0.01;
/// Depth jumps larger than this between neighbours invalidate the far pixel
/// (the IR shadow band a structured-light sensor leaves at silhouettes).
pub const SHADOW_JUMP_M: f64 = 0.05;
pub const SHADOW_BAND_PX: usize = 3;
/// Beyond this range a Kinect reports nothing.
pub const MAX_RANGE_M: f64 = 3.5;

/// The file name of the real organised cloud.
pub const TABLE_SCENE_PCD: &str = "table_scene_mug_stereo_textured.pcd";

/// A real cloud loaded from disk (finite points only).
#[derive(Debug, Clone)]
pub struct RealCloud {
    pub path: PathBuf,
    pub width: u32,
    pub height: u32,
    pub points: Vec<CloudPoint>,
}

/// Point-to-plane ICP case: `target = gt * source-surface + noise`.
#[derive(Debug, Clone)]
pub struct IcpCase {
    pub source: Vec<CloudPoint>,
    pub target: Vec<CloudPoint>,
    /// Computed once by `normals_knn` (not timed, shared with Open3D).
    pub target_normals: Vec<CloudPoint>,
    /// The transform ICP should find: maps source into the target frame.
    pub ground_truth: Isometry3<f64>,
    pub rotation_axis: [f64; 3],
    pub rotation_centre: [f64; 3],
    pub translation: [f64; 3],
    /// Radius of the crop around the box corner the segment was cut from.
    pub crop_radius_m: f64,
}

/// All inputs of one benchmark run.
#[derive(Debug, Clone)]
pub struct Inputs {
    pub seed: u64,
    pub intrinsics: Intrinsics,
    pub depth: DepthImage,
    /// The depth frame unprojected by the CPU backend (organised, NaN holes).
    pub organized: Cloud,
    /// Finite points of `organized` (~300k): the voxel and RANSAC input.
    pub synthetic_points: Vec<CloudPoint>,
    pub table_scene: Option<RealCloud>,
    /// Why `table_scene` is missing, if it is.
    pub table_scene_missing: Option<String>,
    pub icp: IcpCase,
}

impl Inputs {
    /// Generate everything from `seed`; `pcd` overrides where the real cloud
    /// is looked for.
    pub fn generate(seed: u64, pcd: Option<&Path>) -> Result<Self> {
        let k = Intrinsics::KINECT_640X480;
        let scene = Scene::default();
        let depth = scene.render(&k, seed);
        let organized = CpuBackend::new().unproject(&depth, &k).context("unprojecting the synthetic frame")?;
        let synthetic_points = organized.finite_points();
        let icp = icp_case(&scene, &organized, seed)?;
        let (table_scene, table_scene_missing) = match load_table_scene(pcd) {
            Ok(c) => (Some(c), None),
            Err(e) => (None, Some(format!("{e:#}"))),
        };
        Ok(Self { seed, intrinsics: k, depth, organized, synthetic_points, table_scene, table_scene_missing, icp })
    }
}

/// Where the real cloud lives: `tests/data/clouds` of the workspace, else the
/// shared data folder.
pub fn table_scene_candidates() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    vec![
        PathBuf::from("tests/data/clouds").join(TABLE_SCENE_PCD),
        root.join("tests/data/clouds").join(TABLE_SCENE_PCD),
        PathBuf::from("/work/shared/data/clouds").join(TABLE_SCENE_PCD),
    ]
}

pub fn load_table_scene(explicit: Option<&Path>) -> Result<RealCloud> {
    let path = match explicit {
        Some(p) => p.to_path_buf(),
        None => table_scene_candidates()
            .into_iter()
            .find(|p| p.is_file())
            .with_context(|| format!("{TABLE_SCENE_PCD} not found in {:?}", table_scene_candidates()))?,
    };
    let pcd = surrogate_formats::read_pcd(&path).with_context(|| format!("reading {}", path.display()))?;
    let xyz = pcd.xyz().with_context(|| format!("xyz of {}", path.display()))?;
    let points: Vec<CloudPoint> = xyz.into_iter().filter(|p| p.iter().all(|c| c.is_finite())).collect();
    Ok(RealCloud { path, width: pcd.width(), height: pcd.height(), points })
}

/// An upright box standing on the table, rotated about the vertical.
#[derive(Debug, Clone, Copy)]
struct Cuboid {
    centre: Vector3<f64>,
    half: Vector3<f64>,
    yaw: f64,
}

/// An upright cylinder standing on the table.
#[derive(Debug, Clone, Copy)]
struct Cylinder {
    x: f64,
    y: f64,
    radius: f64,
    height: f64,
}

/// World frame: table top at z = 0, z up, the camera looks along +y and down.
#[derive(Debug, Clone)]
pub struct Scene {
    cam_pos: Vector3<f64>,
    /// Columns: the camera's x (right), y (down), z (forward) in the world.
    world_from_cam: Matrix3<f64>,
    /// Table top extent in x and y; the floor is below it.
    table_x: f64,
    table_y: (f64, f64),
    floor_z: f64,
    wall_y: f64,
    boxes: Vec<Cuboid>,
    cylinder: Cylinder,
}

impl Default for Scene {
    /// A robot head 0.7 m above a table, pitched 45 degrees down: the table
    /// centre is ~1 m away, the far rows reach ~2.5 m (floor and wall).
    fn default() -> Self {
        let pitch = 45f64.to_radians();
        let (s, c) = pitch.sin_cos();
        let x = Vector3::new(1.0, 0.0, 0.0);
        let z = Vector3::new(0.0, c, -s);
        let y = z.cross(&x);
        Self {
            cam_pos: Vector3::new(0.0, 0.0, 0.7),
            world_from_cam: Matrix3::from_columns(&[x, y, z]),
            table_x: 0.75,
            table_y: (0.3, 1.35),
            floor_z: -0.72,
            wall_y: 1.9,
            boxes: vec![
                // Left of the camera and turned towards it, so its top, front
                // (-y) and right (+x) faces are all in view: the ICP corner.
                Cuboid {
                    centre: Vector3::new(-0.33, 0.8, 0.125),
                    half: Vector3::new(0.13, 0.12, 0.125),
                    yaw: -25f64.to_radians(),
                },
                Cuboid {
                    centre: Vector3::new(0.2, 0.95, 0.075),
                    half: Vector3::new(0.06, 0.06, 0.075),
                    yaw: -35f64.to_radians(),
                },
                Cuboid {
                    centre: Vector3::new(0.04, 0.58, 0.04),
                    half: Vector3::new(0.05, 0.04, 0.04),
                    yaw: 5f64.to_radians(),
                },
            ],
            cylinder: Cylinder { x: 0.36, y: 0.66, radius: 0.05, height: 0.22 },
        }
    }
}

/// Smallest positive ray parameter of two candidates.
fn nearer(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

fn rot_z(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

impl Cuboid {
    /// Slab test in the box frame.
    fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let r = rot_z(-self.yaw);
        let o = r * (o - self.centre);
        let d = r * d;
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            if d[a].abs() < 1e-12 {
                if o[a].abs() > self.half[a] {
                    return None;
                }
                continue;
            }
            let (mut lo, mut hi) = ((-self.half[a] - o[a]) / d[a], (self.half[a] - o[a]) / d[a]);
            if lo > hi {
                std::mem::swap(&mut lo, &mut hi);
            }
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
        (t1 >= t0 && t0 > 0.0).then_some(t0)
    }
}

impl Cylinder {
    fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let (ox, oy) = (o.x - self.x, o.y - self.y);
        let a = d.x * d.x + d.y * d.y;
        let b = 2.0 * (ox * d.x + oy * d.y);
        let c = ox * ox + oy * oy - self.radius * self.radius;
        let disc = b * b - 4.0 * a * c;
        let mut best = None;
        if a > 1e-12 && disc >= 0.0 {
            let t = (-b - disc.sqrt()) / (2.0 * a);
            let z = o.z + t * d.z;
            if t > 0.0 && (0.0..=self.height).contains(&z) {
                best = Some(t);
            }
        }
        if d.z.abs() > 1e-12 {
            let t = (self.height - o.z) / d.z;
            let (px, py) = (o.x + t * d.x - self.x, o.y + t * d.y - self.y);
            if t > 0.0 && px * px + py * py <= self.radius * self.radius {
                best = nearer(best, Some(t));
            }
        }
        best
    }
}

impl Scene {
    /// Ray parameter of the first surface hit along `d` from the camera.
    fn cast(&self, d: &Vector3<f64>) -> Option<f64> {
        let o = &self.cam_pos;
        let mut best = None;
        if d.z < 0.0 {
            let t = -o.z / d.z;
            let p = o + d * t;
            if p.x.abs() <= self.table_x && (self.table_y.0..=self.table_y.1).contains(&p.y) {
                best = Some(t);
            } else {
                best = Some((self.floor_z - o.z) / d.z);
            }
        }
        if d.y > 0.0 {
            best = nearer(best, Some((self.wall_y - o.y) / d.y));
        }
        for b in &self.boxes {
            best = nearer(best, b.hit(o, d));
        }
        nearer(best, self.cylinder.hit(o, d))
    }

    /// Render the depth frame: exact ray-cast depth, then shadow bands at
    /// silhouettes, random dropouts and range-dependent Gaussian noise.
    pub fn render(&self, k: &Intrinsics, seed: u64) -> DepthImage {
        let (w, h) = (k.width as usize, k.height as usize);
        // The camera ray through a pixel has z = 1 in the camera frame, so the
        // ray parameter of the hit is the depth along the optical axis.
        let mut clean = vec![f64::NAN; w * h];
        for v in 0..h {
            for u in 0..w {
                let dc = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let dw = self.world_from_cam * dc;
                if let Some(t) = self.cast(&dw)
                    && t <= MAX_RANGE_M
                {
                    clean[v * w + u] = t;
                }
            }
        }
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut depth = vec![f32::NAN; w * h];
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let z = clean[i];
                // Always draw, so one pixel's fate never shifts another's noise.
                let drop = rng.random::<f64>() < DROPOUT;
                let n = gaussian(&mut rng);
                if !z.is_finite() || drop {
                    continue;
                }
                // The band is a few pixels wide on the side of the projector
                // offset (left) and one pixel above.
                let left = (1..=SHADOW_BAND_PX).filter(|&s| u >= s).map(|s| clean[i - s]);
                let up = (v > 0).then(|| clean[i - w]);
                if left.chain(up).any(|q| q.is_finite() && z - q > SHADOW_JUMP_M) {
                    continue;
                }
                depth[i] = (z + n * DEPTH_NOISE_K * z * z) as f32;
            }
        }
        DepthImage { width: k.width, height: k.height, depth_m: depth }
    }

    /// The camera-frame position of the big box's top-front-right corner,
    /// where its three visible faces meet (a well-constrained ICP segment).
    fn icp_corner_cam(&self) -> Vector3<f64> {
        let b = &self.boxes[0];
        let corner = b.centre + rot_z(b.yaw) * Vector3::new(b.half.x, -b.half.y, b.half.z);
        self.world_from_cam.transpose() * (corner - self.cam_pos)
    }
}

/// Standard normal by Box-Muller (keeps the dependency list short).
fn gaussian(rng: &mut Pcg64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A 3-face box-corner segment of the frame, split into a source and a
/// disjoint target sample; the target is moved by the ground truth and gets
/// extra noise.
fn icp_case(scene: &Scene, organized: &Cloud, seed: u64) -> Result<IcpCase> {
    let corner = scene.icp_corner_cam();
    let finite: Vec<CloudPoint> = organized.finite_points();
    let mut radius = 0.10;
    let crop = loop {
        let crop: Vec<CloudPoint> = finite
            .iter()
            .copied()
            .filter(|p| {
                let d = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - corner;
                d.norm() <= radius
            })
            .collect();
        if crop.len() >= 2 * ICP_POINTS || radius > 0.5 {
            break crop;
        }
        radius += 0.01;
    };
    anyhow::ensure!(
        crop.len() >= 2 * ICP_POINTS,
        "only {} points around the box corner; need {}",
        crop.len(),
        2 * ICP_POINTS
    );
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x1C9_5E6);
    let mut order: Vec<usize> = (0..crop.len()).collect();
    order.shuffle(&mut rng);
    // A random half each, but kept in scan (pixel) order as a segment cut
    // from a frame would be: query order matters to k-d tree cache behaviour.
    let mut source_idx = order[..ICP_POINTS].to_vec();
    let mut target_idx = order[ICP_POINTS..2 * ICP_POINTS].to_vec();
    source_idx.sort_unstable();
    target_idx.sort_unstable();
    let source: Vec<CloudPoint> = source_idx.iter().map(|&i| crop[i]).collect();

    let mut centre = Vector3::zeros();
    for p in &source {
        centre += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    }
    centre /= source.len() as f64;
    let axis = Unit::new_normalize(Vector3::new(0.3, 0.8, 0.5));
    let dir = Vector3::new(0.6, -0.3, 0.74).normalize();
    let translation = dir * ICP_TRANSLATION_M;
    let rot = Rotation3::from_axis_angle(&axis, ICP_ROTATION_DEG.to_radians());
    // x -> R (x - c) + c + t: rotate about the segment centre, then shift.
    let t = centre + translation - rot * centre;
    let gt = Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rot));

    let target: Vec<CloudPoint> = target_idx
        .iter()
        .map(|&i| {
            let p = crop[i];
            let m = gt * NPoint3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let n = [gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)];
            [
                (m.x + n[0] * ICP_TARGET_NOISE_M) as f32,
                (m.y + n[1] * ICP_TARGET_NOISE_M) as f32,
                (m.z + n[2] * ICP_TARGET_NOISE_M) as f32,
            ]
        })
        .collect();
    let view = gt.translation.vector;
    let target_normals =
        normals_knn(&target, ICP_NORMALS_K, [view.x as f32, view.y as f32, view.z as f32]).context("target normals")?;
    Ok(IcpCase {
        source,
        target,
        target_normals,
        ground_truth: gt,
        rotation_axis: [axis.x, axis.y, axis.z],
        rotation_centre: [centre.x, centre.y, centre.z],
        translation: [translation.x, translation.y, translation.z],
        crop_radius_m: radius,
    })
}

/// Rotation error (degrees) and translation error (metres) of an estimate.
pub fn pose_error(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let d = estimate.rotation * truth.rotation.inverse();
    let rot_deg = d.angle().to_degrees();
    let trans = (estimate.translation.vector - truth.translation.vector).norm();
    (rot_deg, trans)
}
