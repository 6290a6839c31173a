//! Serialisable ground truth that travels with every rendered frame.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::scene::{JointKind, MechanismKind};

/// A rigid transform as plain numbers: translation in metres, unit quaternion (x, y, z, w).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for Pose {
    fn from(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.coords; // nalgebra stores (i, j, k, w)
        Pose { translation: [t.x, t.y, t.z], rotation_xyzw: [q.x, q.y, q.z, q.w] }
    }
}

impl Pose {
    /// Back to an isometry; the quaternion is renormalised.
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.rotation_xyzw;
        let [tx, ty, tz] = self.translation;
        Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// One mechanism's state; poses and axes in `base_link`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MechanismTruth {
    pub name: String,
    pub kind: MechanismKind,
    pub joint_kind: JointKind,
    /// Radians (revolute) or metres (prismatic).
    pub joint_value: f64,
    pub lower: f64,
    pub upper: f64,
    /// The moving part's frame (the mechanism frame at joint value 0).
    pub base_from_moving: Pose,
    /// A point on the joint axis.
    pub axis_origin_in_base: [f64; 3],
    /// Unit axis direction; positive joint values turn right-handed about it or move along it.
    pub axis_direction_in_base: [f64; 3],
}

/// Everything true about one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTruth {
    pub frame_index: u64,
    pub time_s: f64,
    /// Camera = Kinect RGB optical frame.
    pub base_from_camera: Pose,
    pub mechanisms: Vec<MechanismTruth>,
}
