//! The busy box scene: static surroundings and articulated mechanisms with ground truth.

mod build;
mod params;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

pub use params::{
    BoxFlapParams, BusyBoxParams, DrawerParams, FaucetParams, JointParams, LeverParams, PR2_BASE_HALF_SIDE_M,
    PR2_BASE_HEIGHT_M, Placement, PlatformParams, Rgb, SodaBoxParams, SteeringWheelParams, TableParams, ValveParams,
};

use crate::error::SimError;
use crate::geometry::{Placed, Shape};
use crate::truth::{FrameTruth, MechanismTruth, Pose};

/// What a mechanism is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MechanismKind {
    Lever,
    ValveWheel,
    SteeringWheel,
    BoxFlap,
    Drawer,
    SodaBox,
    Faucet,
}

/// How a mechanism's moving part moves.
pub use surrogate_types::JointKind;

/// A single-DoF joint; axis and origin are in the mechanism frame.
#[derive(Debug, Clone)]
pub struct Joint {
    pub kind: JointKind,
    /// A point on the axis (revolute); for prismatic joints only the direction matters.
    pub origin_in_mechanism: Point3<f64>,
    pub axis_in_mechanism: Unit<Vector3<f64>>,
    /// Limits and value: radians (revolute) or metres (prismatic).
    pub lower: f64,
    pub upper: f64,
    pub value: f64,
}

impl Joint {
    /// The moving part's pose in the mechanism frame at joint value `q` (identity at q = 0).
    pub fn mechanism_from_moving_at(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Revolute => {
                let o = self.origin_in_mechanism.coords;
                Translation3::from(o)
                    * UnitQuaternion::from_axis_angle(&self.axis_in_mechanism, q)
                    * Translation3::from(-o)
            }
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(self.axis_in_mechanism.into_inner() * q),
                UnitQuaternion::identity(),
            ),
        }
    }
}

/// One rigid primitive of the scene.
#[derive(Debug, Clone)]
pub(crate) struct Part {
    pub shape: Shape,
    /// Pose in the owner's frame (base for static parts, mechanism frame at q = 0 otherwise).
    pub owner_from_part: Isometry3<f64>,
    pub moving: bool,
    pub label: u16,
    /// Linear colour in [0, 1].
    pub color: [f32; 3],
}

/// An articulated mechanism: fixed parts, moving parts and the joint between them.
#[derive(Debug, Clone)]
pub struct Mechanism {
    pub name: String,
    pub kind: MechanismKind,
    pub base_from_mechanism: Isometry3<f64>,
    pub joint: Joint,
    pub(crate) parts: Vec<Part>,
}

impl Mechanism {
    /// A point on the joint axis and its unit direction, in `base_link`.
    pub fn axis_in_base(&self) -> (Point3<f64>, Unit<Vector3<f64>>) {
        let origin = self.base_from_mechanism * self.joint.origin_in_mechanism;
        let axis = Unit::new_unchecked(self.base_from_mechanism.rotation * self.joint.axis_in_mechanism.into_inner());
        (origin, axis)
    }

    /// Pose of the moving part's frame (the mechanism frame at q = 0) in `base_link` now.
    pub fn base_from_moving(&self) -> Isometry3<f64> {
        self.base_from_mechanism * self.joint.mechanism_from_moving_at(self.joint.value)
    }

    /// Label ids of the parts that move with the joint.
    pub fn moving_labels(&self) -> Vec<u16> {
        let mut ids: Vec<u16> = self.parts.iter().filter(|p| p.moving).map(|p| p.label).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// Label ids of all the mechanism's parts.
    pub fn labels(&self) -> Vec<u16> {
        let mut ids: Vec<u16> = self.parts.iter().map(|p| p.label).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// Axis-aligned bounds in `base_link` of all parts at joint value `q`.
    pub fn bounds_in_base_at(&self, q: f64) -> (Point3<f64>, Point3<f64>) {
        let base_from_moving = self.base_from_mechanism * self.joint.mechanism_from_moving_at(q);
        let mut lo = Point3::from(Vector3::repeat(f64::INFINITY));
        let mut hi = Point3::from(Vector3::repeat(f64::NEG_INFINITY));
        for part in &self.parts {
            let owner = if part.moving { base_from_moving } else { self.base_from_mechanism };
            let placed = Placed::new(part.shape, &(owner * part.owner_from_part), part.label, part.color);
            if let Some((a, b)) = placed.aabb() {
                lo = lo.inf(&a);
                hi = hi.sup(&b);
            }
        }
        (lo, hi)
    }

    /// Distance from a point in `base_link` to the nearest moving part now (to its
    /// axis-aligned bounds; 0 inside). What a simulated grasp at that point would hold.
    pub fn moving_parts_distance_m(&self, point_in_base: &Point3<f64>) -> f64 {
        let base_from_moving = self.base_from_moving();
        self.parts
            .iter()
            .filter(|p| p.moving)
            .filter_map(|part| {
                let placed =
                    Placed::new(part.shape, &(base_from_moving * part.owner_from_part), part.label, part.color);
                let (lo, hi) = placed.aabb()?;
                let outside = (lo - point_in_base).sup(&(point_in_base - hi)).sup(&Vector3::zeros());
                Some(outside.norm())
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Bounds swept over the whole joint range (sampled), in `base_link`.
    pub fn swept_bounds_in_base(&self) -> (Point3<f64>, Point3<f64>) {
        const SAMPLES: usize = 17;
        let mut lo = Point3::from(Vector3::repeat(f64::INFINITY));
        let mut hi = Point3::from(Vector3::repeat(f64::NEG_INFINITY));
        for i in 0..SAMPLES {
            let q = self.joint.lower + (self.joint.upper - self.joint.lower) * i as f64 / (SAMPLES - 1) as f64;
            let (a, b) = self.bounds_in_base_at(q);
            lo = lo.inf(&a);
            hi = hi.sup(&b);
        }
        (lo, hi)
    }

    fn truth(&self) -> MechanismTruth {
        let (origin, axis) = self.axis_in_base();
        MechanismTruth {
            name: self.name.clone(),
            kind: self.kind,
            joint_kind: self.joint.kind,
            joint_value: self.joint.value,
            lower: self.joint.lower,
            upper: self.joint.upper,
            base_from_moving: Pose::from(&self.base_from_moving()),
            axis_origin_in_base: [origin.x, origin.y, origin.z],
            axis_direction_in_base: [axis.x, axis.y, axis.z],
        }
    }
}

/// What a label id in [`crate::RenderedFrame::labels`] means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelInfo {
    pub id: u16,
    /// Owning mechanism; `None` for the surroundings (floor, wall, table, platform).
    pub mechanism: Option<String>,
    pub part: String,
    /// The part moves with its mechanism's joint.
    pub moving: bool,
    /// The part is the natural planar target to grasp (flap, lever handle, drawer front, ...).
    pub planar_graspable: bool,
}

/// A ray's first hit, from [`Scene::cast_ray`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Ray parameter: distance in units of the direction's length.
    pub t: f64,
    pub label: u16,
    pub point_in_base: Point3<f64>,
    /// Unit outward normal of the surface hit.
    pub normal_in_base: Vector3<f64>,
}

/// A busy box on a table in front of a PR2, in `base_link` (x forward, y left, z up).
#[derive(Debug, Clone)]
pub struct Scene {
    pub mechanisms: Vec<Mechanism>,
    pub(crate) statics: Vec<Part>,
    pub(crate) labels: Vec<LabelInfo>,
    params: BusyBoxParams,
}

impl Scene {
    /// Builds and validates a busy box: every size positive, joint values within limits,
    /// mechanisms not touching one another anywhere along their joint ranges.
    pub fn busy_box(params: &BusyBoxParams) -> Result<Scene, SimError> {
        build::busy_box(params)
    }

    /// The busy box of [`BusyBoxParams::default`], laid out for [`crate::VirtualKinect::default_pr2`].
    pub fn default_busy_box() -> Scene {
        // The default parameters are valid by construction (a unit test checks it).
        build::busy_box(&BusyBoxParams::default()).unwrap_or_else(|e| panic!("default busy box invalid: {e}"))
    }

    /// A random valid layout, [`BusyBoxParams::random`].
    pub fn random_busy_box(seed: u64) -> Scene {
        build::busy_box(&BusyBoxParams::random(seed)).unwrap_or_else(|e| panic!("random busy box invalid: {e}"))
    }

    /// The parameters the scene was built from (joint values as at construction).
    pub fn params(&self) -> &BusyBoxParams {
        &self.params
    }

    /// The label table: `labels()[i].id == i`, id 0 = nothing.
    pub fn labels(&self) -> Vec<LabelInfo> {
        self.labels.clone()
    }

    /// The label id of a part, e.g. `label_id(None, "table_top")` or `label_id(Some("drawer"), "front")`.
    pub fn label_id(&self, mechanism: Option<&str>, part: &str) -> Option<u16> {
        self.labels.iter().find(|l| l.mechanism.as_deref() == mechanism && l.part == part).map(|l| l.id)
    }

    pub fn mechanism(&self, name: &str) -> Option<&Mechanism> {
        self.mechanisms.iter().find(|m| m.name == name)
    }

    /// Sets a joint; rejects unknown names, non-finite values and values outside the limits
    /// (never clips).
    pub fn set_joint(&mut self, name: &str, value: f64) -> Result<(), SimError> {
        let m = self
            .mechanisms
            .iter_mut()
            .find(|m| m.name == name)
            .ok_or_else(|| SimError::UnknownMechanism(name.to_string()))?;
        if !value.is_finite() {
            return Err(SimError::invalid(format!("{name}.joint.value"), format!("{value} is not finite")));
        }
        let j = &mut m.joint;
        if value < j.lower || value > j.upper {
            return Err(SimError::JointOutOfRange { name: name.to_string(), value, lower: j.lower, upper: j.upper });
        }
        j.value = value;
        Ok(())
    }

    pub fn joint_value(&self, name: &str) -> Option<f64> {
        self.mechanism(name).map(|m| m.joint.value)
    }

    /// Ground truth of every mechanism now, stamped with the frame and camera pose.
    pub fn truth(&self, frame_index: u64, time_s: f64, base_from_camera: &Isometry3<f64>) -> FrameTruth {
        FrameTruth {
            frame_index,
            time_s,
            base_from_camera: Pose::from(base_from_camera),
            mechanisms: self.mechanisms.iter().map(Mechanism::truth).collect(),
        }
    }

    /// Every primitive placed in frame F, given `f_from_base`.
    pub(crate) fn placed_in(&self, f_from_base: &Isometry3<f64>) -> Vec<Placed> {
        let mut out = Vec::with_capacity(self.statics.len() + self.mechanisms.len() * 8);
        for p in &self.statics {
            out.push(Placed::new(p.shape, &(f_from_base * p.owner_from_part), p.label, p.color));
        }
        for m in &self.mechanisms {
            let f_from_mechanism = f_from_base * m.base_from_mechanism;
            let f_from_moving = f_from_base * m.base_from_moving();
            for p in &m.parts {
                let owner = if p.moving { &f_from_moving } else { &f_from_mechanism };
                out.push(Placed::new(p.shape, &(owner * p.owner_from_part), p.label, p.color));
            }
        }
        out
    }

    /// First surface along `origin + t * direction` (t > 0), brute force over every primitive.
    /// Independent of the renderer's culling: the reference for labels and depth.
    pub fn cast_ray(&self, origin_in_base: &Point3<f64>, direction_in_base: &Vector3<f64>) -> Option<RayHit> {
        let prims = self.placed_in(&Isometry3::identity());
        let o = origin_in_base.coords;
        let mut best: Option<(f64, usize)> = None;
        for (i, p) in prims.iter().enumerate() {
            let t_max = best.map_or(f64::INFINITY, |b| b.0);
            if let Some(t) = p.intersect(&o, direction_in_base, 0.0, t_max) {
                best = Some((t, i));
            }
        }
        best.map(|(t, i)| {
            let point = o + direction_in_base * t;
            RayHit {
                t,
                label: prims[i].label,
                point_in_base: Point3::from(point),
                normal_in_base: prims[i].normal(&point),
            }
        })
    }
}
