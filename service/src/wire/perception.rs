//! PerceptionService's selection calls on the wire: requests decoded into the domain types of
//! [`crate::perception`] (bad fields named as the request names them), outcomes encoded.

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3 as NVector3};
use surrogate_perception::articulation::JointClass as AClass;
use surrogate_perception::fitting::CircleMethod as FMethod;
use surrogate_perception::segmentation::{PixelRect, SelectOp as SegOp, SuggestParams, Suggestion};
use surrogate_perception::tracking::TrackState as TState;
use surrogate_proto::convert;
use surrogate_proto::v1::{
    self as pb, CircleMethod, FitJointModelResponse, JointClass, JointEstimate, JointHypothesis, JointKind,
    SegmentSuggestion, SelectOp, SelectResponse, StepSuggestionResponse, SuggestSegmentsResponse, TrackState,
    TrackUpdate,
};

use crate::error::ServiceError;
use crate::perception::joints::{FitOutcome, FittedHypothesis, axis_of};
use crate::perception::segments::{SelectOutcome, SelectView, StepOutcome, SuggestOutcome};
use crate::perception::tracking::{SupervisorAxis, TrackEvent, TrackRequest, TrackedJoint};

/// A selection operation from the wire; None for UNSPECIFIED and unknown values.
pub fn select_op(op: i32) -> Option<SegOp> {
    match SelectOp::try_from(op) {
        Ok(SelectOp::Add) => Some(SegOp::Add),
        Ok(SelectOp::Intersect) => Some(SegOp::Intersect),
        Ok(SelectOp::Remove) => Some(SegOp::Remove),
        Ok(SelectOp::Clear) => Some(SegOp::Clear),
        Ok(SelectOp::Unspecified) | Err(_) => None,
    }
}

pub fn decode_select_op(op: i32) -> Result<SegOp, ServiceError> {
    select_op(op).ok_or_else(|| ServiceError::invalid("op", "must be ADD, INTERSECT, REMOVE or CLEAR"))
}

/// The rectangle at `field`; CLEAR needs none (it stands for the whole image).
pub fn decode_rect(rect: Option<&pb::PixelRect>, op: SegOp, field: &str) -> Result<PixelRect, ServiceError> {
    match (rect, op) {
        (Some(r), _) => Ok(PixelRect { u_min: r.u_min, v_min: r.v_min, u_max: r.u_max, v_max: r.v_max }),
        (None, SegOp::Clear) => Ok(PixelRect { u_min: 0.0, v_min: 0.0, u_max: 1.0, v_max: 1.0 }),
        (None, _) => Err(ServiceError::missing(field)),
    }
}

pub fn decode_select_view(v: &pb::ViewCamera) -> Result<SelectView, ServiceError> {
    Ok(SelectView {
        intrinsics: v
            .camera_info
            .as_ref()
            .map(|info| convert::decode_intrinsics(info, "view.camera_info"))
            .transpose()?,
        view_from_camera: match &v.view_from_camera {
            Some(t) => convert::decode_transform(t, "view.view_from_camera")?,
            None => Isometry3::identity(),
        },
    })
}

pub fn encode_select(o: &SelectOutcome) -> SelectResponse {
    SelectResponse {
        selection_id: o.selection_id,
        frame_id: o.frame_id,
        selected_points: o.selected_points,
        diameter_m: o.diameter_m,
    }
}

/// The request's overrides of the default parameters (0: the default).
pub fn decode_suggest_params(req: &pb::SuggestSegmentsRequest) -> SuggestParams {
    let mut params = SuggestParams { seed: req.seed, ..SuggestParams::default() };
    if req.distance_threshold_m != 0.0 {
        params.distance_threshold_m = req.distance_threshold_m;
    }
    if req.hypotheses != 0 {
        params.hypotheses = req.hypotheses;
    }
    params
}

pub fn encode_suggestion(s: &Suggestion) -> SegmentSuggestion {
    SegmentSuggestion {
        rank: s.rank as u32,
        indices: s.indices.clone(),
        plane_normal_in_camera: Some(s.plane.normal.into()),
        plane_d_m: s.plane.d,
        score: s.score,
        centroid_in_camera: Some(s.centroid_m.into()),
        diameter_m: s.diameter_m,
    }
}

pub fn encode_suggestions(o: &SuggestOutcome) -> SuggestSegmentsResponse {
    SuggestSegmentsResponse {
        selection_id: o.selection_id,
        frame_id: o.frame_id,
        suggestions: o.suggestions.iter().map(encode_suggestion).collect(),
        current: 0,
        backend: o.backend.clone(),
        elapsed_ms: o.elapsed_ms,
    }
}

pub fn encode_step(o: &StepOutcome) -> StepSuggestionResponse {
    StepSuggestionResponse {
        suggestion: Some(encode_suggestion(&o.suggestion)),
        current: o.current as u32,
        count: o.count as u32,
    }
}

pub fn decode_circle_method(method: i32) -> Result<FMethod, ServiceError> {
    match CircleMethod::try_from(method) {
        Ok(CircleMethod::Unspecified | CircleMethod::Hyper) => Ok(FMethod::HyperLm),
        Ok(CircleMethod::Taubin) => Ok(FMethod::TaubinLm),
        Ok(CircleMethod::ModifiedLeastSquares) => Ok(FMethod::ModifiedLeastSquares),
        Err(_) => Err(ServiceError::invalid("circle_method", format!("unknown value {method}"))),
    }
}

pub fn encode_hypothesis(h: &FittedHypothesis) -> JointHypothesis {
    let c = &h.in_camera;
    let (point, dir) = axis_of(c);
    let kind = if point.is_some() { JointKind::Revolute } else { JointKind::Prismatic };
    let base = h.in_base.as_ref().map(|b| (axis_of(b), b));
    JointHypothesis {
        kind: kind as i32,
        axis_point_in_camera: point.as_ref().map(Into::into),
        axis_direction_in_camera: Some(dir.into()),
        grasp_point_in_camera: Some(c.grasp_point_m.into()),
        force_direction_in_camera: Some(c.force_direction.into()),
        axis_point_in_base: base.and_then(|((p, _), _)| p).as_ref().map(Into::into),
        axis_direction_in_base: base.map(|((_, d), _)| d.into()),
        grasp_point_in_base: base.map(|(_, b)| b.grasp_point_m.into()),
        force_direction_in_base: base.map(|(_, b)| b.force_direction.into()),
        axis_direction_std_rad: c.standard_error.direction_rad,
        position_std_m: c.standard_error.position_m,
        radius_m: c.evidence.radius_m.unwrap_or(0.0),
        score: c.score,
        evidence: c.description.clone(),
    }
}

pub fn encode_fit(o: &FitOutcome) -> FitJointModelResponse {
    FitJointModelResponse {
        selection_id: o.selection_id,
        frame_id: o.frame_id,
        hypotheses: o.hypotheses.iter().map(encode_hypothesis).collect(),
        no_model_reason: o.no_model_reason.clone().unwrap_or_default(),
        edge_points: o.edge_points,
        chains: o.chains,
        backend: o.backend.clone(),
        elapsed_ms: o.elapsed_ms,
    }
}

pub fn decode_track_request(req: &pb::TrackSegmentRequest) -> Result<TrackRequest, ServiceError> {
    let supervisor_axis = match req.supervisor_axis_direction {
        None => None,
        Some(d) => Some(SupervisorAxis::new(
            NVector3::new(d.x, d.y, d.z),
            req.supervisor_axis_point.map(|p| NPoint3::new(p.x, p.y, p.z)),
        )?),
    };
    Ok(TrackRequest {
        selection_id: req.selection_id,
        use_selection: req.use_selection,
        supervisor_axis,
        max_frames: req.max_frames,
    })
}

pub fn joint_class(c: AClass) -> JointClass {
    match c {
        AClass::Rigid => JointClass::Rigid,
        AClass::Prismatic => JointClass::Prismatic,
        AClass::Revolute => JointClass::Revolute,
        AClass::Unknown => JointClass::Unknown,
    }
}

pub fn encode_tracked_joint(j: &TrackedJoint) -> JointEstimate {
    JointEstimate {
        class: joint_class(j.class) as i32,
        axis_direction: j.axis_direction_in_base.as_ref().map(Into::into),
        axis_point: j.axis_point_in_base.as_ref().map(Into::into),
        travel: j.travel,
        confidence: j.confidence,
        samples: j.samples,
        reason: j.reason.clone(),
        supervisor_axis_error_rad: j.supervisor_axis_error_rad,
        supervisor_axis_distance_m: j.supervisor_axis_distance_m,
    }
}

pub fn encode_track_event(e: &TrackEvent) -> TrackUpdate {
    let u = &e.update;
    let state = match u.state {
        TState::Tracking => TrackState::Tracking,
        TState::Degraded => TrackState::Degraded,
        TState::Lost => TrackState::Lost,
    };
    TrackUpdate {
        frame_id: e.frame_id,
        camera_from_segment: Some(convert::encode_transform(&u.camera_from_segment)),
        base_from_segment: u.base_from_segment.as_ref().map(convert::encode_transform),
        fitness: u.fitness,
        inlier_ratio: u.inlier_ratio,
        inlier_rmse_m: u.inlier_rmse_m,
        state: state as i32,
        reason: u.reason.clone().unwrap_or_default(),
        joint: Some(encode_tracked_joint(&e.joint)),
        frames_skipped: e.frames_skipped,
        backend: e.backend.clone(),
    }
}
