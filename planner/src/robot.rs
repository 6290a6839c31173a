//! Robot models from any URDF (urdf-rs): the kinematic tree with limits and collision
//! primitives, and [`Chain`], the planning chain between a base link and a tip link, with
//! forward kinematics and the geometric Jacobian.
//!
//! URDF convention: `parent_from_child = T(xyz) * R(rpy) * motion(q)`, with
//! `R(rpy) = Rz(yaw) * Ry(pitch) * Rx(roll)` and `motion` a rotation about the joint axis
//! (revolute, continuous) or a translation along it (prismatic).

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix6xX, Point3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::Rng;

use crate::error::{PlannerError, Result};

/// Our own PR2 model (`urdf/pr2.urdf`), built into the crate so the binary runs anywhere.
pub const PR2_URDF: &str = include_str!("../../urdf/pr2.urdf");

/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// No motion (also used for URDF floating, planar and spherical joints, which the planner
    /// holds at their zero pose).
    Fixed,
    Revolute,
    /// Revolute without position limits.
    Continuous,
    Prismatic,
}

impl JointKind {
    pub fn is_movable(self) -> bool {
        self != JointKind::Fixed
    }
    pub fn name(self) -> &'static str {
        match self {
            JointKind::Fixed => "fixed",
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// A collision primitive in its link's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Sphere {
        radius_m: f64,
    },
    /// Axis-aligned box in the shape frame.
    Box {
        half_extents_m: Vector3<f64>,
    },
    /// Cylinder along the shape frame's z axis.
    Cylinder {
        radius_m: f64,
        half_length_m: f64,
    },
}

/// One collision primitive of a link.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionShape {
    pub link_from_shape: Isometry3<f64>,
    pub shape: Shape,
}

/// A link of the tree.
#[derive(Debug, Clone)]
pub struct Link {
    pub name: String,
    /// Index of the joint whose child this link is (None for the root).
    pub parent_joint: Option<usize>,
    /// Primitive collision shapes (meshes are skipped: the planner has no mesh loader).
    pub collision: Vec<CollisionShape>,
    /// Number of mesh collision elements that were skipped.
    pub skipped_meshes: usize,
}

/// A joint of the tree, with its limits.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent_link: usize,
    pub child_link: usize,
    pub parent_from_joint: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    /// Position limits (radians or metres); infinite for continuous joints.
    pub lower: f64,
    pub upper: f64,
    /// Safety-controller soft limits, if the URDF has them.
    pub soft_lower: Option<f64>,
    pub soft_upper: Option<f64>,
    /// Velocity limit (rad/s or m/s); infinite when the URDF gives 0 or nothing.
    pub velocity: f64,
    pub effort: f64,
    /// (joint, multiplier, offset): value = multiplier * value(joint) + offset.
    pub mimic: Option<(usize, f64, f64)>,
}

impl Joint {
    /// `joint_from_child` for value `q`.
    pub fn motion(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => Isometry3::identity(),
            JointKind::Revolute | JointKind::Continuous => {
                Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&self.axis, q))
            }
            JointKind::Prismatic => {
                Isometry3::from_parts(Translation3::from(self.axis.into_inner() * q), UnitQuaternion::identity())
            }
        }
    }
}

/// A robot: links and joints as a tree, from a URDF.
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub name: String,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
    pub root_link: usize,
    /// Joint indices in an order where every joint comes after the joint above it.
    topo_joints: Vec<usize>,
    link_index: HashMap<String, usize>,
    joint_index: HashMap<String, usize>,
    /// The URDF text it was read from (empty when built from a parsed URDF), for clients
    /// that draw the robot.
    pub urdf_xml: String,
}

fn pose_to_isometry(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, pi, ya))
}

fn positive_or_inf(v: f64) -> f64 {
    if v > 0.0 && v.is_finite() { v } else { f64::INFINITY }
}

impl RobotModel {
    /// Parses a URDF document.
    pub fn from_urdf_str(xml: &str) -> Result<Self> {
        let robot = urdf_rs::read_from_string(xml).map_err(|e| PlannerError::Model(e.to_string()))?;
        Ok(Self { urdf_xml: xml.to_string(), ..Self::from_urdf(&robot)? })
    }

    /// Reads and parses a URDF file.
    pub fn from_urdf_file(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let xml = std::fs::read_to_string(path)
            .map_err(|e| PlannerError::Model(format!("cannot read {}: {e}", path.display())))?;
        Self::from_urdf_str(&xml)
    }

    /// Our PR2 model ([`PR2_URDF`]).
    pub fn pr2() -> Self {
        // The built-in file is tested to parse; a failure here is a build defect.
        Self::from_urdf_str(PR2_URDF).unwrap_or_else(|e| panic!("built-in PR2 URDF invalid: {e}"))
    }

    /// Builds the tree from a parsed URDF: every joint's links must exist, every link has at
    /// most one parent, and there is exactly one root.
    pub fn from_urdf(robot: &urdf_rs::Robot) -> Result<Self> {
        let mut link_index = HashMap::new();
        let mut links = Vec::with_capacity(robot.links.len());
        for l in &robot.links {
            if link_index.insert(l.name.clone(), links.len()).is_some() {
                return Err(PlannerError::Model(format!("duplicate link {:?}", l.name)));
            }
            let mut collision = Vec::new();
            let mut skipped_meshes = 0;
            for c in &l.collision {
                let link_from_shape = pose_to_isometry(&c.origin);
                let shape = match &c.geometry {
                    urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius_m: *radius },
                    urdf_rs::Geometry::Box { size } => {
                        Shape::Box { half_extents_m: Vector3::new(size.0[0], size.0[1], size.0[2]) * 0.5 }
                    }
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        Shape::Cylinder { radius_m: *radius, half_length_m: length * 0.5 }
                    }
                    urdf_rs::Geometry::Capsule { radius, length } => {
                        // A capsule is enclosed by the cylinder of its full length.
                        Shape::Cylinder { radius_m: *radius, half_length_m: length * 0.5 + radius }
                    }
                    urdf_rs::Geometry::Mesh { .. } => {
                        skipped_meshes += 1;
                        continue;
                    }
                };
                collision.push(CollisionShape { link_from_shape, shape });
            }
            links.push(Link { name: l.name.clone(), parent_joint: None, collision, skipped_meshes });
        }
        let mut joint_index = HashMap::new();
        let mut joints = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let parent_link = *link_index.get(&j.parent.link).ok_or_else(|| {
                PlannerError::Model(format!("joint {:?}: unknown parent link {:?}", j.name, j.parent.link))
            })?;
            let child_link = *link_index.get(&j.child.link).ok_or_else(|| {
                PlannerError::Model(format!("joint {:?}: unknown child link {:?}", j.name, j.child.link))
            })?;
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => JointKind::Fixed,
            };
            let axis_v = Vector3::from(j.axis.xyz.0);
            let axis = Unit::try_new(axis_v, 1e-9).unwrap_or_else(Vector3::x_axis);
            let (lower, upper) = match kind {
                JointKind::Revolute | JointKind::Prismatic => (j.limit.lower, j.limit.upper),
                _ => (f64::NEG_INFINITY, f64::INFINITY),
            };
            if lower > upper {
                return Err(PlannerError::Model(format!("joint {:?}: lower limit {lower} > upper {upper}", j.name)));
            }
            let (soft_lower, soft_upper) = match &j.safety_controller {
                Some(s) if kind != JointKind::Continuous => (Some(s.soft_lower_limit), Some(s.soft_upper_limit)),
                _ => (None, None),
            };
            if links[child_link].parent_joint.is_some() {
                return Err(PlannerError::Model(format!("link {:?} has two parents", j.child.link)));
            }
            links[child_link].parent_joint = Some(joints.len());
            joint_index.insert(j.name.clone(), joints.len());
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent_link,
                child_link,
                parent_from_joint: pose_to_isometry(&j.origin),
                axis,
                lower,
                upper,
                soft_lower,
                soft_upper,
                velocity: positive_or_inf(j.limit.velocity),
                effort: j.limit.effort,
                mimic: None,
            });
        }
        for j in &robot.joints {
            if let Some(m) = &j.mimic {
                let src = *joint_index
                    .get(&m.joint)
                    .ok_or_else(|| PlannerError::Model(format!("joint {:?} mimics unknown {:?}", j.name, m.joint)))?;
                let me = joint_index[&j.name];
                joints[me].mimic = Some((src, m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0)));
            }
        }
        let roots: Vec<usize> = (0..links.len()).filter(|&i| links[i].parent_joint.is_none()).collect();
        let [root_link] = roots[..] else {
            let names: Vec<&str> = roots.iter().map(|&i| links[i].name.as_str()).collect();
            return Err(PlannerError::Model(format!("expected one root link, found {names:?}")));
        };
        // Breadth-first from the root; a cycle leaves joints unvisited.
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
        for (ji, j) in joints.iter().enumerate() {
            children[j.parent_link].push(ji);
        }
        let mut topo_joints = Vec::with_capacity(joints.len());
        let mut queue = std::collections::VecDeque::from([root_link]);
        while let Some(l) = queue.pop_front() {
            for &ji in &children[l] {
                topo_joints.push(ji);
                queue.push_back(joints[ji].child_link);
            }
        }
        if topo_joints.len() != joints.len() {
            return Err(PlannerError::Model("the joints do not form a tree".into()));
        }
        Ok(RobotModel {
            name: robot.name.clone(),
            links,
            joints,
            root_link,
            topo_joints,
            link_index,
            joint_index,
            urdf_xml: String::new(),
        })
    }

    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.link_index.get(name).copied()
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_index.get(name).copied()
    }

    /// Value of every joint (by index) from the independent values, resolving mimics.
    pub fn resolve_mimics(&self, values: &mut [f64]) {
        for ji in &self.topo_joints {
            if let Some((src, m, o)) = self.joints[*ji].mimic {
                values[*ji] = m * values[src] + o;
            }
        }
    }

    /// `root_from_link` for every link, given one value per joint (fixed joints ignore theirs;
    /// mimic joints follow their source).
    pub fn link_poses(&self, joint_values: &[f64]) -> Vec<Isometry3<f64>> {
        let mut values = joint_values.to_vec();
        values.resize(self.joints.len(), 0.0);
        self.resolve_mimics(&mut values);
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for &ji in &self.topo_joints {
            let j = &self.joints[ji];
            poses[j.child_link] = poses[j.parent_link] * j.parent_from_joint * j.motion(values[ji]);
        }
        poses
    }

    /// Joints from the root down to `link` (root first).
    fn joints_above(&self, link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut l = link;
        while let Some(ji) = self.links[l].parent_joint {
            out.push(ji);
            l = self.joints[ji].parent_link;
        }
        out.reverse();
        out
    }

    /// True if `ancestor` is `link` or above it.
    pub fn is_ancestor(&self, ancestor: usize, link: usize) -> bool {
        let mut l = link;
        loop {
            if l == ancestor {
                return true;
            }
            match self.links[l].parent_joint {
                Some(ji) => l = self.joints[ji].parent_link,
                None => return false,
            }
        }
    }

    /// Number of movable joints.
    pub fn movable_joint_count(&self) -> usize {
        self.joints.iter().filter(|j| j.kind.is_movable()).count()
    }
}

/// Options for building a [`Chain`].
#[derive(Debug, Clone, Default)]
pub struct ChainOptions {
    /// Joints held at a value: they become fixed (e.g. the PR2 torso while the arm plans).
    pub locked: Vec<(String, f64)>,
    /// Use the safety-controller soft limits where the URDF gives them.
    pub soft_limits: bool,
}

/// One variable of a chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    pub name: String,
    pub kind: JointKind,
    /// Position limits; infinite for continuous joints.
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s or m/s.
    pub velocity: f64,
    /// Index in the model.
    pub model_joint: usize,
}

impl ChainJoint {
    /// Range random samples and restarts draw from: the limits, or [-pi, pi] when continuous.
    pub fn sample_range(&self) -> (f64, f64) {
        if self.lower.is_finite() && self.upper.is_finite() {
            (self.lower, self.upper)
        } else {
            (-std::f64::consts::PI, std::f64::consts::PI)
        }
    }
}

#[derive(Debug, Clone)]
struct Segment {
    /// Fixed transform from the previous segment's moving frame to this joint's frame.
    before: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    prismatic: bool,
    /// Chain variable driving it, with multiplier and offset (mimic joints).
    var: usize,
    mult: f64,
    offset: f64,
}

/// A serial chain from `base_link` down to `tip_link`.
#[derive(Debug, Clone)]
pub struct Chain {
    pub base_link: String,
    pub tip_link: String,
    pub joints: Vec<ChainJoint>,
    segments: Vec<Segment>,
    /// From the last moving frame to the tip.
    last_from_tip: Isometry3<f64>,
    /// Model joint indices of every joint between base and tip, in order.
    pub model_joints_on_chain: Vec<usize>,
}

/// The end of a chain at a configuration: pose and the joint frames for the Jacobian.
#[derive(Debug, Clone)]
pub struct ChainFk {
    pub base_from_tip: Isometry3<f64>,
    /// Per segment: joint origin and axis in the base frame.
    origins: Vec<Point3<f64>>,
    axes: Vec<Vector3<f64>>,
}

impl Chain {
    /// The chain from `base_link` to `tip_link`; `base_link` must be above `tip_link`.
    pub fn new(model: &RobotModel, base_link: &str, tip_link: &str, options: &ChainOptions) -> Result<Self> {
        let base = model
            .link_index(base_link)
            .ok_or_else(|| PlannerError::invalid("chain.base_link", format!("no link named {base_link:?}")))?;
        let tip = model
            .link_index(tip_link)
            .ok_or_else(|| PlannerError::invalid("chain.tip_link", format!("no link named {tip_link:?}")))?;
        if !model.is_ancestor(base, tip) {
            return Err(PlannerError::invalid(
                "chain.tip_link",
                format!("{tip_link:?} is not below {base_link:?} in the tree"),
            ));
        }
        let above_base = model.joints_above(base).len();
        let path: Vec<usize> = model.joints_above(tip)[above_base..].to_vec();
        let mut locked: HashMap<usize, f64> = HashMap::new();
        for (i, (name, v)) in options.locked.iter().enumerate() {
            let ji = model.joint_index(name).ok_or_else(|| {
                PlannerError::invalid(format!("chain.locked[{i}]"), format!("no joint named {name:?}"))
            })?;
            if !v.is_finite() {
                return Err(PlannerError::invalid(format!("chain.locked[{i}]"), format!("{v} is not finite")));
            }
            locked.insert(ji, *v);
        }
        // Independent variables first (non-mimic movable joints not locked), so a mimic can find
        // its source wherever it sits on the chain.
        let mut var_of: HashMap<usize, usize> = HashMap::new();
        let mut joints = Vec::new();
        for &ji in &path {
            let j = &model.joints[ji];
            if j.kind.is_movable() && j.mimic.is_none() && !locked.contains_key(&ji) {
                var_of.insert(ji, joints.len());
                let (mut lower, mut upper) = (j.lower, j.upper);
                if options.soft_limits {
                    if let Some(s) = j.soft_lower {
                        lower = lower.max(s);
                    }
                    if let Some(s) = j.soft_upper {
                        upper = upper.min(s);
                    }
                }
                joints.push(ChainJoint {
                    name: j.name.clone(),
                    kind: j.kind,
                    lower,
                    upper,
                    velocity: j.velocity,
                    model_joint: ji,
                });
            }
        }
        let mut segments = Vec::new();
        let mut pending = Isometry3::identity();
        for &ji in &path {
            let j = &model.joints[ji];
            pending *= j.parent_from_joint;
            if !j.kind.is_movable() {
                continue;
            }
            let driver = match j.mimic {
                None => var_of.get(&ji).map(|&v| (v, 1.0, 0.0)),
                Some((src, m, o)) => var_of.get(&src).map(|&v| (v, m, o)),
            };
            match driver {
                Some((var, mult, offset)) => {
                    segments.push(Segment {
                        before: pending,
                        axis: j.axis,
                        prismatic: j.kind == JointKind::Prismatic,
                        var,
                        mult,
                        offset,
                    });
                    pending = Isometry3::identity();
                }
                None => {
                    // Locked, or a mimic of a joint off the chain (held at its source's locked
                    // value, or 0).
                    let v = match j.mimic {
                        None => locked.get(&ji).copied().unwrap_or(0.0),
                        Some((src, m, o)) => m * locked.get(&src).copied().unwrap_or(0.0) + o,
                    };
                    pending *= j.motion(v);
                }
            }
        }
        Ok(Chain {
            base_link: base_link.to_string(),
            tip_link: tip_link.to_string(),
            joints,
            segments,
            last_from_tip: pending,
            model_joints_on_chain: path,
        })
    }

    /// Number of variables.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// `base_from_tip` at `q`.
    pub fn fk(&self, q: &[f64]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for s in &self.segments {
            t *= s.before;
            let v = s.mult * q[s.var] + s.offset;
            if s.prismatic {
                t *= Translation3::from(s.axis.into_inner() * v);
            } else {
                t *= UnitQuaternion::from_axis_angle(&s.axis, v);
            }
        }
        t * self.last_from_tip
    }

    /// Pose and joint frames, for [`Chain::jacobian`].
    pub fn fk_full(&self, q: &[f64]) -> ChainFk {
        let mut t = Isometry3::identity();
        let mut origins = Vec::with_capacity(self.segments.len());
        let mut axes = Vec::with_capacity(self.segments.len());
        for s in &self.segments {
            t *= s.before;
            origins.push(Point3::from(t.translation.vector));
            axes.push(t.rotation * s.axis.into_inner());
            let v = s.mult * q[s.var] + s.offset;
            if s.prismatic {
                t *= Translation3::from(s.axis.into_inner() * v);
            } else {
                t *= UnitQuaternion::from_axis_angle(&s.axis, v);
            }
        }
        ChainFk { base_from_tip: t * self.last_from_tip, origins, axes }
    }

    /// Geometric Jacobian at the tip in the base frame: rows 0-2 linear velocity of the tip
    /// origin, rows 3-5 angular velocity, one column per variable.
    pub fn jacobian(&self, fk: &ChainFk) -> Matrix6xX<f64> {
        let mut j = Matrix6xX::zeros(self.dof());
        self.jacobian_into(fk, &mut j);
        j
    }

    /// [`Chain::jacobian`] into a preallocated matrix (6 x dof).
    pub fn jacobian_into(&self, fk: &ChainFk, out: &mut Matrix6xX<f64>) {
        out.fill(0.0);
        let tip = fk.base_from_tip.translation.vector;
        for (i, s) in self.segments.iter().enumerate() {
            let a = fk.axes[i];
            let col: Vector6<f64> = if s.prismatic {
                Vector6::new(a.x, a.y, a.z, 0.0, 0.0, 0.0)
            } else {
                let lin = a.cross(&(tip - fk.origins[i].coords));
                Vector6::new(lin.x, lin.y, lin.z, a.x, a.y, a.z)
            };
            let mut c = out.column_mut(s.var);
            c += col * s.mult;
        }
    }

    /// True if every value is finite and inside its limits.
    pub fn within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.dof()
            && q.iter().zip(&self.joints).all(|(v, j)| v.is_finite() && *v >= j.lower && *v <= j.upper)
    }

    /// Validates a configuration supplied from outside: length, finiteness, limits. Never clips.
    pub fn check_config(&self, field: &str, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(PlannerError::invalid(
                field,
                format!("has {} values, the chain has {} joints", q.len(), self.dof()),
            ));
        }
        for (i, (v, j)) in q.iter().zip(&self.joints).enumerate() {
            if !v.is_finite() {
                return Err(PlannerError::invalid(format!("{field}[{i}]"), format!("{v} is not finite ({})", j.name)));
            }
            if *v < j.lower || *v > j.upper {
                return Err(PlannerError::invalid(
                    format!("{field}[{i}]"),
                    format!("{v} outside the limits [{}, {}] of {}", j.lower, j.upper, j.name),
                ));
            }
        }
        Ok(())
    }

    /// Clamps into the limits (for IK iterates only; never applied to supplied goals).
    pub fn clamp(&self, q: &mut [f64]) {
        for (v, j) in q.iter_mut().zip(&self.joints) {
            *v = v.clamp(j.lower, j.upper);
        }
    }

    /// A uniform random configuration ([`ChainJoint::sample_range`]).
    pub fn random_config(&self, rng: &mut impl Rng) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| {
                let (lo, hi) = j.sample_range();
                rng.random_range(lo..=hi)
            })
            .collect()
    }

    /// Index of the variable named `name`.
    pub fn var_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Full model joint vector with this chain's variables set from `q` over `base_values`.
    pub fn model_values(&self, base_values: &[f64], q: &[f64]) -> Vec<f64> {
        let mut v = base_values.to_vec();
        for (j, x) in self.joints.iter().zip(q) {
            v[j.model_joint] = *x;
        }
        v
    }
}

/// Pose error `target - current` as (position, rotation vector), base frame.
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}
