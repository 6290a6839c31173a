//! SessionService on the wire: commands decoded into the world model's [`Command`]s (bad
//! fields named), the world state encoded for every watcher.

use surrogate_proto::geometry::isometry_from_xyzw;
use surrogate_proto::v1::{self as pb, command_request::Action};
use surrogate_session::{
    Affordance, AutonomyLevel, Command, CommandKind, JointKind, Phase, PixelRect, SelectOp, ViewCamera, WorldState,
};

use crate::error::ServiceError;

fn select_op(op: SelectOp) -> pb::SelectOp {
    match op {
        SelectOp::Add => pb::SelectOp::Add,
        SelectOp::Intersect => pb::SelectOp::Intersect,
        SelectOp::Remove => pb::SelectOp::Remove,
        SelectOp::Clear => pb::SelectOp::Clear,
    }
}

fn encode_rect(r: &PixelRect) -> pb::PixelRect {
    pb::PixelRect { u_min: r.u_min, v_min: r.v_min, u_max: r.u_max, v_max: r.v_max }
}

/// A GUI's view camera from the wire, checked as perception checks it, so the world model
/// only journals views perception takes.
pub fn decode_view(v: &pb::ViewCamera) -> Result<ViewCamera, ServiceError> {
    let info = v.camera_info.as_ref().ok_or_else(|| ServiceError::missing("select.view.camera_info"))?;
    let k = surrogate_proto::convert::decode_intrinsics(info, "select.view.camera_info")?;
    let t = v.view_from_camera.as_ref().ok_or_else(|| ServiceError::missing("select.view.view_from_camera"))?;
    let iso = surrogate_proto::convert::decode_transform(t, "select.view.view_from_camera")?;
    let q = iso.rotation.coords;
    Ok(ViewCamera {
        intrinsics: k,
        view_from_camera_translation_m: iso.translation.vector.into(),
        view_from_camera_rotation_xyzw: [q.x, q.y, q.z, q.w],
    })
}

pub fn encode_view(v: &ViewCamera) -> pb::ViewCamera {
    let iso = isometry_from_xyzw(v.view_from_camera_translation_m, v.view_from_camera_rotation_xyzw);
    pb::ViewCamera {
        camera_info: Some(pb::CameraInfo {
            width: v.intrinsics.width,
            height: v.intrinsics.height,
            k: vec![v.intrinsics.fx, 0.0, v.intrinsics.cx, 0.0, v.intrinsics.fy, v.intrinsics.cy, 0.0, 0.0, 1.0],
            ..Default::default()
        }),
        view_from_camera: Some(surrogate_proto::convert::encode_transform(&iso)),
    }
}

pub fn decode_action(action: Option<Action>) -> Result<Command, ServiceError> {
    let vec = |field: &str, v: Option<pb::Vector3>| -> Result<[f64; 3], ServiceError> {
        let v = v.ok_or_else(|| ServiceError::missing(field))?;
        Ok([v.x, v.y, v.z])
    };
    Ok(match action.ok_or_else(|| ServiceError::missing("action"))? {
        Action::TakeControl(_) => Command::TakeControl,
        Action::ReleaseControl(_) => Command::ReleaseControl,
        Action::SetAutonomy(level) => Command::SetAutonomy(match pb::AutonomyLevel::try_from(level) {
            Ok(pb::AutonomyLevel::Manual) => AutonomyLevel::Manual,
            Ok(pb::AutonomyLevel::Suggest) => AutonomyLevel::Suggest,
            Ok(pb::AutonomyLevel::Approve) => AutonomyLevel::Approve,
            Ok(pb::AutonomyLevel::Supervised) => AutonomyLevel::Supervised,
            _ => return Err(ServiceError::invalid("set_autonomy", format!("{level} is not an autonomy level"))),
        }),
        Action::Select(step) => {
            let op = super::perception::select_op(step.op).ok_or_else(|| {
                ServiceError::invalid("select.op", format!("{} is not a selection operation", step.op))
            })?;
            let r = super::perception::decode_rect(step.rect.as_ref(), op, "select.rect")?;
            let view = step.view.as_ref().map(decode_view).transpose()?;
            Command::Select { op, rect: r, view }
        }
        Action::NextSuggestion(_) => Command::NextSuggestion,
        Action::PreviousSuggestion(_) => Command::PreviousSuggestion,
        Action::AcceptSegment(_) => Command::AcceptSegment,
        Action::Fit(_) => Command::Fit,
        Action::ChooseHypothesis(i) => Command::ChooseHypothesis(i as usize),
        Action::SetAffordance(a) => {
            let joint = match a.joint() {
                pb::JointKind::Revolute => JointKind::Revolute,
                pb::JointKind::Prismatic => JointKind::Prismatic,
                pb::JointKind::Unspecified => return Err(ServiceError::invalid("set_affordance.joint", "not set")),
            };
            Command::SetAffordance(Affordance {
                joint,
                axis_point_m: vec("set_affordance.axis_point_in_base", a.axis_point_in_base)?,
                axis_direction: vec("set_affordance.axis_direction_in_base", a.axis_direction_in_base)?,
                grasp_point_m: vec("set_affordance.grasp_point_in_base", a.grasp_point_in_base)?,
                force_direction: vec("set_affordance.force_direction_in_base", a.force_direction_in_base)?,
                goal: a.goal,
            })
        }
        Action::AdjustAxis(a) => Command::AdjustAxis {
            axis_point_m: vec("adjust_axis.axis_point_in_base", a.axis_point_in_base)?,
            axis_direction: vec("adjust_axis.axis_direction_in_base", a.axis_direction_in_base)?,
        },
        Action::AdjustGrasp(a) => Command::AdjustGrasp {
            grasp_point_m: vec("adjust_grasp.grasp_point_in_base", a.grasp_point_in_base)?,
            force_direction: vec("adjust_grasp.force_direction_in_base", a.force_direction_in_base)?,
        },
        Action::SetGoal(g) => Command::SetGoal(g),
        Action::PlanGrasps(_) => Command::PlanGrasps,
        Action::ChooseGrasp(c) => Command::ChooseGrasp(c.index.map(|i| i as usize)),
        Action::Preview(_) => Command::Preview,
        Action::Execute(_) => Command::Execute,
        Action::Pause(_) => Command::Pause,
        Action::Resume(_) => Command::Resume,
        Action::Cancel(_) => Command::Cancel,
        Action::ConfirmResume(_) => Command::ConfirmResume,
        Action::NewTask(_) => Command::NewTask,
        Action::JogJoint(j) => Command::Jog {
            joint: j.joint_index,
            delta: j.delta,
            holding_at_m: j.holding_at_in_base.map(|v| [v.x, v.y, v.z]),
        },
        Action::StowArm(_) => Command::StowArm,
    })
}

pub fn phase(p: Phase) -> pb::TaskPhase {
    match p {
        Phase::Idle => pb::TaskPhase::Idle,
        Phase::Selecting => pb::TaskPhase::Selecting,
        Phase::Suggested => pb::TaskPhase::Suggested,
        Phase::SegmentAccepted => pb::TaskPhase::SegmentAccepted,
        Phase::AffordanceSet => pb::TaskPhase::AffordanceSet,
        Phase::GraspsReady => pb::TaskPhase::GraspsReady,
        Phase::GraspChosen => pb::TaskPhase::GraspChosen,
        Phase::Previewed => pb::TaskPhase::Previewed,
        Phase::Executing => pb::TaskPhase::Executing,
        Phase::Paused => pb::TaskPhase::Paused,
        Phase::Succeeded => pb::TaskPhase::Succeeded,
        Phase::Failed => pb::TaskPhase::Failed,
        Phase::Cancelled => pb::TaskPhase::Cancelled,
        Phase::Interrupted => pb::TaskPhase::Interrupted,
    }
}

fn autonomy(a: AutonomyLevel) -> pb::AutonomyLevel {
    match a {
        AutonomyLevel::Manual => pb::AutonomyLevel::Manual,
        AutonomyLevel::Suggest => pb::AutonomyLevel::Suggest,
        AutonomyLevel::Approve => pb::AutonomyLevel::Approve,
        AutonomyLevel::Supervised => pb::AutonomyLevel::Supervised,
    }
}

fn encode_affordance(a: &Affordance) -> pb::Affordance {
    pb::Affordance {
        joint: match a.joint {
            JointKind::Revolute => pb::JointKind::Revolute,
            JointKind::Prismatic => pb::JointKind::Prismatic,
        } as i32,
        axis_point_in_base: Some(a.axis_point_m.into()),
        axis_direction_in_base: Some(a.axis_direction.into()),
        grasp_point_in_base: Some(a.grasp_point_m.into()),
        force_direction_in_base: Some(a.force_direction.into()),
        goal: a.goal,
    }
}

/// The world state on the wire.
pub fn encode_state(s: &WorldState) -> pb::WorldState {
    pb::WorldState {
        version: s.version,
        phase: phase(s.phase) as i32,
        autonomy: autonomy(s.autonomy) as i32,
        controller: s.controller.clone().unwrap_or_default(),
        frame_id: s.frame_id,
        selection_id: s.selection_id,
        selection: s
            .selection_ops
            .iter()
            .map(|step| pb::SelectionStep {
                op: select_op(step.op) as i32,
                rect: Some(encode_rect(&step.rect)),
                view: step.view.as_ref().map(encode_view),
            })
            .collect(),
        selected_points: s.selected_points,
        suggestions: s
            .suggestions
            .iter()
            .map(|g| pb::SuggestionSummary {
                points: g.points,
                score: g.score,
                centroid: Some(g.centroid_m.into()),
                normal: Some(g.normal.into()),
            })
            .collect(),
        current_suggestion: s.current_suggestion.map(|i| i as u32),
        segment_points: s.segment_points,
        hypotheses: s
            .hypotheses
            .iter()
            .map(|h| pb::HypothesisSummary {
                affordance: Some(encode_affordance(&h.affordance)),
                score: h.score,
                description: h.description.clone(),
                axis_direction_std_rad: h.axis_direction_std_rad,
                position_std_m: h.position_std_m,
                radius_m: h.radius_m,
            })
            .collect(),
        no_model_reason: s.no_model_reason.clone().unwrap_or_default(),
        chosen_hypothesis: s.chosen_hypothesis.map(|i| i as u32),
        affordance_proposed: s.affordance_proposed.as_ref().map(encode_affordance),
        affordance: s.affordance.as_ref().map(encode_affordance),
        grasps: s
            .grasps
            .iter()
            .map(|g| pb::GraspSummary {
                quality: g.quality,
                reason: g.reason.clone(),
                position_in_base: Some(g.position_m.into()),
                approach_in_base: Some(g.approach.into()),
                reachable: g.reachable,
                unreachable_reason: g.unreachable_reason.clone(),
            })
            .collect(),
        chosen_grasp: s.chosen_grasp.map(|i| i as u32),
        plan: s.plan.as_ref().map(|p| pb::PlanSummary {
            waypoints: p.waypoints,
            duration_s: p.duration_s,
            reachable_fraction: p.reachable_fraction,
            tool_path_in_base: p.tool_path_m.iter().map(|&q| q.into()).collect(),
            joint_path: p.joint_path.iter().map(|q| pb::JointWaypoint { positions: q.clone() }).collect(),
            grasp_waypoint: p.grasp_waypoint,
        }),
        progress: s.progress.map(|p| pb::ExecutionProgress { fraction: p.fraction, time_s: p.time_s }),
        estimate: s.estimate.as_ref().map(|e| pb::EstimateSummary {
            class_name: e.class.clone(),
            axis_direction_in_base: e.axis_direction.map(Into::into),
            confidence: e.confidence,
            axis_difference_rad: e.axis_difference_rad,
        }),
        events: s
            .events
            .iter()
            .map(|e| pb::EventRecord { version: e.version, time_ms: e.time_ms, text: e.text.clone() })
            .collect(),
        stowing: s.stowing,
        allowed_commands: s.allowed_commands.iter().map(|&k| command_kind(k) as i32).collect(),
        adjustable: s.adjustable,
        frame_frozen: s.frame_frozen,
    }
}

pub fn command_kind(k: CommandKind) -> pb::CommandKind {
    match k {
        CommandKind::TakeControl => pb::CommandKind::TakeControl,
        CommandKind::ReleaseControl => pb::CommandKind::ReleaseControl,
        CommandKind::SetAutonomy => pb::CommandKind::SetAutonomy,
        CommandKind::Select => pb::CommandKind::Select,
        CommandKind::NextSuggestion => pb::CommandKind::NextSuggestion,
        CommandKind::PreviousSuggestion => pb::CommandKind::PreviousSuggestion,
        CommandKind::AcceptSegment => pb::CommandKind::AcceptSegment,
        CommandKind::Fit => pb::CommandKind::Fit,
        CommandKind::ChooseHypothesis => pb::CommandKind::ChooseHypothesis,
        CommandKind::SetAffordance => pb::CommandKind::SetAffordance,
        CommandKind::AdjustAxis => pb::CommandKind::AdjustAxis,
        CommandKind::AdjustGrasp => pb::CommandKind::AdjustGrasp,
        CommandKind::SetGoal => pb::CommandKind::SetGoal,
        CommandKind::PlanGrasps => pb::CommandKind::PlanGrasps,
        CommandKind::ChooseGrasp => pb::CommandKind::ChooseGrasp,
        CommandKind::Preview => pb::CommandKind::Preview,
        CommandKind::Execute => pb::CommandKind::Execute,
        CommandKind::Pause => pb::CommandKind::Pause,
        CommandKind::Resume => pb::CommandKind::Resume,
        CommandKind::Cancel => pb::CommandKind::Cancel,
        CommandKind::ConfirmResume => pb::CommandKind::ConfirmResume,
        CommandKind::NewTask => pb::CommandKind::NewTask,
        CommandKind::JogJoint => pb::CommandKind::JogJoint,
        CommandKind::StowArm => pb::CommandKind::StowArm,
    }
}
