//! The planner service's messages: the driver's requests in domain types
//! ([`crate::session::planner`]) encoded, the planner's answers decoded.

use surrogate_proto::convert::encode_points;
use surrogate_proto::geometry::isometry_or_identity;
use surrogate_proto::v1 as pb;

use crate::session::planner::{
    AffordanceMotion, CollisionScene, ExecutionEvent, ExecutionState, GraspCandidate, GraspRequest, HeldMechanism,
    MotionPreview, MotionRequest, PlanGoal, PlanRequest, Planned,
};

/// Base frame name on the wire (our PR2's planning base).
pub const BASE_FRAME_ID: &str = "base_link";

fn cloud(points: &[[f32; 3]], stamp: Option<prost_types::Timestamp>) -> pb::PointCloud2 {
    encode_points(points.len() as u32, 1, points, BASE_FRAME_ID, stamp)
}

pub fn encode_scene(s: &CollisionScene) -> pb::CollisionScene {
    pb::CollisionScene {
        cloud: Some(cloud(&s.obstacles_in_base, Some(s.stamp))),
        segment: (!s.touchable_in_base.is_empty()).then(|| cloud(&s.touchable_in_base, Some(s.stamp))),
        table: None,
    }
}

pub fn encode_grasp_request(r: &GraspRequest) -> pb::PlanGraspsRequest {
    pb::PlanGraspsRequest {
        segment: Some(cloud(&r.segment_in_base, None)),
        plane_normal: Some(r.plane_normal_in_base.into()),
        support: None,
        max_grasps: r.max_grasps,
        check_reach: r.check_reach,
        scene: Some(encode_scene(&r.scene)),
    }
}

pub fn decode_grasp(g: &pb::GraspCandidate) -> GraspCandidate {
    GraspCandidate {
        index: g.index,
        base_from_tool: isometry_or_identity(g.base_from_tool.as_ref()),
        quality: g.quality,
        reason: g.reason.clone(),
        family: g.family.clone(),
        reachable: g.reachable,
        unreachable_reason: g.unreachable_reason.clone(),
    }
}

pub fn encode_plan_request(r: &PlanRequest) -> pb::PlanRequest {
    pb::PlanRequest {
        start_positions: Vec::new(),
        goal: Some(match &r.goal {
            PlanGoal::Grasp { index } => pb::plan_request::Goal::Grasp(pb::GraspGoal { index: *index, auto: false }),
            PlanGoal::Joints(q) => pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: q.clone() }),
        }),
        scene: Some(encode_scene(&r.scene)),
        seed: r.seed,
        planning_time_s: r.planning_time_s,
        velocity_scale: r.velocity_scale,
        max_iterations: r.max_iterations,
    }
}

/// A stored plan from its trajectory (absent: an empty plan).
pub fn decode_planned(plan_id: u64, t: Option<&pb::PlannedTrajectory>) -> Planned {
    let points: Vec<Vec<f64>> = t.map_or_else(Vec::new, |t| t.points.iter().map(|p| p.positions.clone()).collect());
    Planned::new(plan_id, t.map_or(0.0, |t| t.duration_s), &points)
}

pub fn encode_held(m: &HeldMechanism) -> pb::HeldMechanism {
    pb::HeldMechanism {
        name: m.name.clone(),
        initial_value: m.initial_value,
        lower: m.lower,
        upper: m.upper,
        joint_axis_origin: Some(m.joint_axis_origin.into()),
        joint_axis_direction: Some(m.joint_axis_direction.into()),
        joint_revolute: m.joint_revolute,
    }
}

pub fn encode_motion_request(r: &MotionRequest) -> pb::PreviewRequest {
    pb::PreviewRequest {
        grasp_positions: r.grasp_positions.clone(),
        plan_id: r.after_plan_id,
        grasp_point: Some(r.grasp_point.into()),
        force_direction: Some(r.force_direction.into()),
        motion: Some(match r.motion {
            AffordanceMotion::Revolute { axis_origin, axis_direction, angle_rad } => {
                pb::preview_request::Motion::Revolute(pb::RevoluteMotion {
                    axis_origin: Some(axis_origin.into()),
                    axis_direction: Some(axis_direction.into()),
                    angle_rad,
                })
            }
            AffordanceMotion::Prismatic { axis_direction, distance_m } => {
                pb::preview_request::Motion::Prismatic(pb::PrismaticMotion {
                    axis_direction: Some(axis_direction.into()),
                    distance_m,
                })
            }
        }),
        velocity_scale: r.velocity_scale,
        mechanism: r.mechanism.as_ref().map(encode_held),
    }
}

pub fn decode_preview(r: &pb::PreviewResponse) -> MotionPreview {
    MotionPreview {
        plan: decode_planned(r.plan_id, r.trajectory.as_ref()),
        reachable_fraction: r.reachable_fraction,
        achieved: r.achieved,
        stop_reason: r.stop_reason.clone(),
        tool_path: r.tool_path.iter().map(|t| isometry_or_identity(Some(t))).collect(),
    }
}

/// An execution state from the wire. A planner that names none (UNSPECIFIED, or a value this
/// service does not know) runs nothing it can report on: Idle.
pub fn decode_execution_state(state: i32) -> ExecutionState {
    match pb::ExecutionState::try_from(state).unwrap_or(pb::ExecutionState::Unspecified) {
        pb::ExecutionState::Unspecified | pb::ExecutionState::Idle => ExecutionState::Idle,
        pb::ExecutionState::Executing => ExecutionState::Executing,
        pb::ExecutionState::Pausing => ExecutionState::Pausing,
        pb::ExecutionState::Paused => ExecutionState::Paused,
        pb::ExecutionState::StoppingHeartbeat => ExecutionState::StoppingHeartbeat,
        pb::ExecutionState::StoppedHeartbeat => ExecutionState::StoppedHeartbeat,
        pb::ExecutionState::Canceling => ExecutionState::Canceling,
        pb::ExecutionState::Succeeded => ExecutionState::Succeeded,
        pb::ExecutionState::Canceled => ExecutionState::Canceled,
        pb::ExecutionState::Aborted => ExecutionState::Aborted,
    }
}

pub fn decode_execution(r: &pb::ExecuteResponse) -> ExecutionEvent {
    ExecutionEvent {
        state: decode_execution_state(r.state),
        trajectory_time_s: r.trajectory_time_s,
        message: r.message.clone(),
    }
}

/// A jog's end as an execution report (its whole duration).
pub fn decode_jog(r: &pb::JogResponse) -> ExecutionEvent {
    ExecutionEvent {
        state: decode_execution_state(r.state),
        trajectory_time_s: r.duration_s,
        message: r.message.clone(),
    }
}
