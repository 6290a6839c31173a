//! FitJointModel in domain types: Canny edges near the segment, lifted into 3D, chained and
//! fitted into ranked joint hypotheses, each also in the robot's base frame when the frame has
//! a `base_from_camera`.

use std::time::Instant;

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3 as NVector3};
use surrogate_imgproc::{CannyParams, canny_rgb8};
use surrogate_perception::fitting::{
    self, CircleMethod, EdgeLiftParams, FitError, JointHypothesis, JointKind, LinkParams, ModelFitParams, NoModelReason,
};

use super::PerceptionApi;
use super::selections::{lock, segment_indices};
use crate::error::ServiceError;
use crate::frames::Payload;

/// One fitted hypothesis: as fitted (camera frame) and in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedHypothesis {
    pub in_camera: JointHypothesis,
    /// The same hypothesis in the robot's base frame; None when the frame has no
    /// `base_from_camera`.
    pub in_base: Option<JointHypothesis>,
}

/// The axis point (revolute) and direction of a hypothesis, in its frame.
pub fn axis_of(h: &JointHypothesis) -> (Option<NVector3<f64>>, NVector3<f64>) {
    match &h.kind {
        JointKind::Revolute { axis_point_m, axis_direction } => (Some(*axis_point_m), *axis_direction),
        JointKind::Prismatic { direction } => (None, *direction),
    }
}

/// A hypothesis's points and directions moved by `to_from_from`.
fn transformed(h: &JointHypothesis, to_from_from: &Isometry3<f64>) -> JointHypothesis {
    let point = |p: &NVector3<f64>| (to_from_from * NPoint3::from(*p)).coords;
    let kind = match &h.kind {
        JointKind::Revolute { axis_point_m, axis_direction } => {
            JointKind::Revolute { axis_point_m: point(axis_point_m), axis_direction: to_from_from * axis_direction }
        }
        JointKind::Prismatic { direction } => JointKind::Prismatic { direction: to_from_from * direction },
    };
    JointHypothesis {
        kind,
        grasp_point_m: point(&h.grasp_point_m),
        force_direction: to_from_from * h.force_direction,
        ..h.clone()
    }
}

/// What FitJointModel found on a segment.
#[derive(Debug, Clone)]
pub struct FitOutcome {
    pub selection_id: u64,
    pub frame_id: u64,
    /// Best first.
    pub hypotheses: Vec<FittedHypothesis>,
    /// Why there is no model, in the supervisor's terms; None when there are hypotheses.
    pub no_model_reason: Option<String>,
    pub edge_points: u64,
    pub chains: u32,
    pub backend: String,
    pub elapsed_ms: f64,
}

impl PerceptionApi {
    /// Fits joint models to the selection's current suggestion, or to the selection itself
    /// with `use_selection`.
    pub async fn fit_joint_model(
        &self,
        selection_id: u64,
        use_selection: bool,
        circle_method: CircleMethod,
    ) -> Result<FitOutcome, ServiceError> {
        let session = self.sessions().get(selection_id)?;
        let id = selection_id;
        let started = Instant::now();
        self.blocking(move |engine| {
            let s = lock(&session);
            let indices = segment_indices(&s, use_selection, id)?;
            let Payload::Rgbd { depth, rgb, .. } = &s.frame.payload else {
                return Err(ServiceError::FailedPrecondition("the selection's frame has no depth image".into()));
            };
            let Some(rgb) = rgb else {
                return Err(ServiceError::FailedPrecondition(format!(
                    "frame {} has no colour image: joint models are fitted from colour edges",
                    s.frame.id
                )));
            };
            let mask = canny_rgb8(rgb, depth.width, depth.height, &CannyParams::default())
                .map_err(|e| ServiceError::Internal(e.to_string()))?;
            // The thesis's diameter filter compares with the object's size: the segment's,
            // not the rough rectangle's (which reaches the floor).
            let diameter_m = match (use_selection, s.suggestions.as_ref().and_then(|c| c.current())) {
                (false, Some(sugg)) => sugg.diameter_m,
                _ => s.selection.diameter_m(&s.cloud)?,
            };
            let input = fitting::SegmentEdgesInput {
                cloud: &s.cloud,
                depth,
                intrinsics: &s.intrinsics,
                edges: &mask,
                segment: &indices,
                diameter_m: Some(diameter_m),
                // The robot's base is level: its z is up.
                up_in_camera: s.frame.base_from_camera.map(|b| b.rotation.inverse() * NVector3::z()),
            };
            let params = ModelFitParams { circle_method, ..ModelFitParams::default() };
            let fit =
                fitting::fit_segment(&engine, &input, &EdgeLiftParams::default(), &LinkParams::default(), &params)
                    .map_err(|e| match e {
                        FitError::TooFewPoints { name: "segment", .. } => {
                            ServiceError::invalid("selection_id", "the segment has fewer than 3 points with depth")
                        }
                        FitError::Compute { source, .. } => ServiceError::Compute(source),
                        e => ServiceError::invalid(e.parameter(), e.to_string()),
                    })?;
            let incidence_deg = fit.incidence_rad.to_degrees();
            let result = fit.result;
            let base = s.frame.base_from_camera;
            let hypotheses = result
                .hypotheses
                .iter()
                .map(|h| FittedHypothesis { in_camera: h.clone(), in_base: base.map(|b| transformed(h, &b)) })
                .collect();
            let no_model_reason = result.no_model.map(|r| {
                // The first rejections say why, chain by chain.
                let why: Vec<String> = result
                    .rejections
                    .iter()
                    .take(6)
                    .map(|rj| format!("chain {}: {:?}", rj.chain_index, rj.reasons))
                    .collect();
                if r == NoModelReason::SeenEdgeOn {
                    format!(
                        "{r:?}: the segment's plane is seen {incidence_deg:.0} deg from face-on (the limit is {:.0}); view it more face-on",
                        params.max_incidence_rad.to_degrees()
                    )
                } else if why.is_empty() {
                    format!("{r:?}")
                } else {
                    format!("{r:?}; {}", why.join("; "))
                }
            });
            Ok(FitOutcome {
                selection_id: id,
                frame_id: s.frame.id,
                hypotheses,
                no_model_reason,
                edge_points: fit.edge_pixels as u64,
                chains: fit.chains as u32,
                backend: engine.active_kind().to_string(),
                elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
            })
        })
        .await
    }
}
