//! What the driver asks of the on-robot planner, in domain types: the [`Planner`] trait, with
//! the gRPC client (`GrpcPlanner`) as one implementation and a scripted
//! fake for the driver's unit tests as another. Poses and points are in the robot's base frame.

use std::pin::Pin;

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3 as NVector3};
use surrogate_proto::v1 as pb;
use tokio_stream::Stream;

use crate::error::ServiceError;

/// The planner's collision scene: the latest frame's points (obstacles) and what the fingers
/// may touch, both base frame, stamped with the frame's time.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionScene {
    pub obstacles_in_base: Vec<[f32; 3]>,
    /// Empty: everything is an obstacle (a stow).
    pub touchable_in_base: Vec<[f32; 3]>,
    pub stamp: prost_types::Timestamp,
}

/// Grasps on a segment (base frame), its plane's normal towards the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspRequest {
    pub segment_in_base: Vec<[f32; 3]>,
    pub plane_normal_in_base: NVector3<f64>,
    pub max_grasps: u32,
    /// Screen each candidate for the arm's reach in `scene`.
    pub check_reach: bool,
    pub scene: CollisionScene,
}

/// One grasp candidate, in the planner's order (its index).
#[derive(Debug, Clone, PartialEq)]
pub struct GraspCandidate {
    pub index: u32,
    pub base_from_tool: Isometry3<f64>,
    pub quality: f64,
    /// How the planner scored it, in its words.
    pub reason: String,
    pub family: String,
    pub reachable: bool,
    pub unreachable_reason: String,
}

/// Where a plan goes.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanGoal {
    /// The pre-grasp and grasp of candidate `index` of the last grasp answer.
    Grasp { index: u32 },
    /// A joint configuration.
    Joints(Vec<f64>),
}

/// A collision-free plan from where the arm is.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    pub goal: PlanGoal,
    pub scene: CollisionScene,
    pub seed: u64,
    pub planning_time_s: f64,
    pub velocity_scale: f64,
    /// RRT-Connect extensions at most (0: the planner's default).
    pub max_iterations: u32,
}

/// A plan stored on the planner for Execute, and what the driver needs of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    pub plan_id: u64,
    pub duration_s: f64,
    pub waypoints: u32,
    pub end_positions: Vec<f64>,
    /// The joint path, subsampled to at most [`MAX_PATH_POINTS`] (for the views).
    pub path: Vec<Vec<f64>>,
}

/// Joint waypoints per stage shown to the views.
pub const MAX_PATH_POINTS: usize = 100;

impl Planned {
    /// A plan of `points` (joint positions at even steps) lasting `duration_s`.
    pub fn new(plan_id: u64, duration_s: f64, points: &[Vec<f64>]) -> Self {
        let end = points.last().cloned().unwrap_or_default();
        let step = points.len().div_ceil(MAX_PATH_POINTS).max(1);
        let mut path: Vec<Vec<f64>> = points.iter().step_by(step).cloned().collect();
        if points.len() > 1 && !(points.len() - 1).is_multiple_of(step) {
            path.push(end.clone());
        }
        Self { plan_id, duration_s, waypoints: points.len() as u32, end_positions: end, path }
    }
}

/// The affordance's motion from the grasp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AffordanceMotion {
    /// A turn by `angle_rad` (positive about `axis_direction`).
    Revolute { axis_origin: NPoint3<f64>, axis_direction: NVector3<f64>, angle_rad: f64 },
    /// A line of `distance_m` along `axis_direction`.
    Prismatic { axis_direction: NVector3<f64>, distance_m: f64 },
}

/// A simulated mechanism the gripper holds, with its true joint (the simulated contact).
#[derive(Debug, Clone, PartialEq)]
pub struct HeldMechanism {
    pub name: String,
    pub initial_value: f64,
    pub lower: f64,
    pub upper: f64,
    pub joint_axis_origin: NPoint3<f64>,
    pub joint_axis_direction: NVector3<f64>,
    pub joint_revolute: bool,
}

/// The affordance motion from a grasp, as the planner is to preview it.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionRequest {
    /// The arm's configuration at the grasp (the approach's end).
    pub grasp_positions: Vec<f64>,
    /// The approach plan it follows (0: none).
    pub after_plan_id: u64,
    pub grasp_point: NPoint3<f64>,
    pub force_direction: NVector3<f64>,
    pub motion: AffordanceMotion,
    pub velocity_scale: f64,
    pub mechanism: Option<HeldMechanism>,
}

/// One teleoperated joint step: joint `joint` of the arm's chain by `delta` (radians or metres
/// by the joint's kind), carrying the held mechanism along.
#[derive(Debug, Clone, PartialEq)]
pub struct JogRequest {
    pub joint: u32,
    pub delta: f64,
    pub mechanism: Option<HeldMechanism>,
}

/// A previewed motion, stored on the planner for Execute.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionPreview {
    pub plan: Planned,
    /// Share of the goal the arm can follow, in [0, 1].
    pub reachable_fraction: f64,
    pub achieved: f64,
    pub stop_reason: String,
    pub tool_path: Vec<Isometry3<f64>>,
}

impl MotionPreview {
    /// The tool path's length over the trajectory's duration; 0 without either.
    pub fn mean_tool_speed_m_per_s(&self) -> f64 {
        let length_m: f64 =
            self.tool_path.windows(2).map(|w| (w[1].translation.vector - w[0].translation.vector).norm()).sum();
        if self.plan.duration_s > 0.0 { length_m / self.plan.duration_s } else { 0.0 }
    }
}

pub use surrogate_types::ExecutionState;

/// One report of an execution.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutionEvent {
    pub state: ExecutionState,
    pub trajectory_time_s: f64,
    pub message: String,
}

pub type ExecutionEvents = Pin<Box<dyn Stream<Item = Result<ExecutionEvent, ServiceError>> + Send>>;

/// The robot's description and joint states for the supervisors' views. Relayed to them as
/// the planner sends them, so these stay the planner's wire messages.
pub struct RobotWatch {
    pub robot: pb::GetRobotResponse,
    pub joint_states: Pin<Box<dyn Stream<Item = Result<pb::StreamJointStatesResponse, ServiceError>> + Send>>,
}

impl std::fmt::Debug for RobotWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotWatch").field("robot", &self.robot.robot_name).finish_non_exhaustive()
    }
}

/// The on-robot planner as the driver uses it.
#[tonic::async_trait]
pub trait Planner: std::fmt::Debug + Send + Sync + 'static {
    /// The arm's rest configuration.
    async fn home_positions(&self) -> Result<Vec<f64>, ServiceError>;
    async fn plan_grasps(&self, req: GraspRequest) -> Result<Vec<GraspCandidate>, ServiceError>;
    async fn plan(&self, req: PlanRequest) -> Result<Planned, ServiceError>;
    async fn preview(&self, req: MotionRequest) -> Result<MotionPreview, ServiceError>;
    /// Runs a stored plan; its reports until it ends.
    async fn execute(&self, plan_id: u64) -> Result<ExecutionEvents, ServiceError>;
    /// One teleoperated joint step, answered when it has ended.
    async fn jog(&self, req: JogRequest) -> Result<ExecutionEvent, ServiceError>;
    async fn pause(&self) -> Result<(), ServiceError>;
    async fn resume(&self) -> Result<(), ServiceError>;
    /// Cancels what runs; None when nothing did.
    async fn cancel(&self) -> Result<Option<ExecutionState>, ServiceError>;
    /// Forwards the controlling supervisor's heartbeat; answers the planner's timeout.
    async fn heartbeat(&self) -> Result<u32, ServiceError>;
    async fn watch(&self, max_rate_hz: f64) -> Result<RobotWatch, ServiceError>;
}
