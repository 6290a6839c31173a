//! Surrogate's shared vocabulary: the plain data that the compute engine, the simulator,
//! perception and the world model all mean the same by. Units are in the names or the docs;
//! checks live with the crates that need them (each with its own error type and limits).

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics of a rectified camera, pixels (ROS `CameraInfo.k`). The optical frame
/// has +x right, +y down, +z forward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// The Kinect v1 RGB camera as ROS's default calibration has it (640x480, f = 525 px),
    /// which the virtual Kinect uses too.
    pub const KINECT_640X480: Intrinsics =
        Intrinsics { width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 };

    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// A rectangle in an image, in pixels (`u` right, `v` down), pixel centres at integer
/// coordinates (ROS convention, so pixel (u, v) spans [u - 0.5, u + 0.5]). Bounds are inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelRect {
    pub u_min: f64,
    pub v_min: f64,
    pub u_max: f64,
    pub v_max: f64,
}

/// How a rectangle changes a selection (a drag selects, shift adds, further rectangles
/// intersect or remove).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectOp {
    /// Selected or inside the rectangle.
    Add,
    /// Selected and inside the rectangle.
    Intersect,
    /// Selected and not inside the rectangle.
    Remove,
    /// Nothing selected (the rectangle and view are still checked, so a malformed request
    /// fails the same way whatever the operation).
    Clear,
}

/// Where an execution of a planned trajectory (or a joint step) stands on the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecutionState {
    /// Nothing runs.
    Idle,
    Executing,
    /// Decelerating towards a pause.
    Pausing,
    Paused,
    /// Decelerating because the supervisor's heartbeat went stale; then `StoppedHeartbeat`.
    StoppingHeartbeat,
    StoppedHeartbeat,
    /// Decelerating towards a cancel.
    Canceling,
    Succeeded,
    Canceled,
    Aborted,
}

impl ExecutionState {
    /// The execution is over (or none ever started).
    pub fn is_final(self) -> bool {
        matches!(self, Self::Idle | Self::Succeeded | Self::Canceled | Self::Aborted)
    }
}

/// How a mechanism's moving part moves: about an axis or along it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    Revolute,
    Prismatic,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json(v: impl Serialize) -> String {
        serde_json::to_string(&v).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn the_names_on_disk_are_those_journals_and_recordings_hold() {
        assert_eq!(json(JointKind::Revolute), "\"revolute\"");
        assert_eq!(json(JointKind::Prismatic), "\"prismatic\"");
        assert_eq!(json(SelectOp::Intersect), "\"intersect\"");
        assert_eq!(
            json(Intrinsics::KINECT_640X480),
            r#"{"width":640,"height":480,"fx":525.0,"fy":525.0,"cx":319.5,"cy":239.5}"#
        );
        assert_eq!(
            json(PixelRect { u_min: 1.0, v_min: 2.0, u_max: 3.0, v_max: 4.0 }),
            r#"{"u_min":1.0,"v_min":2.0,"u_max":3.0,"v_max":4.0}"#
        );
    }
}
