//! The driver's perception steps: the supervisor's rectangles become a selection and its
//! suggested segments, a fit becomes the hypotheses the supervisor chooses from, a restart
//! rebuilds the selection, and GetSelection shows it. All in domain types, straight on
//! [`PerceptionApi`]; the world model hears of each result as an [`Update`].

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3 as NVector3};
use surrogate_perception::fitting::CircleMethod;
use surrogate_perception::segmentation::SuggestParams;
use surrogate_proto::geometry::isometry_from_xyzw;
use surrogate_proto::v1 as pb;
use surrogate_session::{
    Affordance, AutonomyLevel, HypothesisSummary, JointKind, PixelRect, SelectOp, Session, SuggestionSummary, Update,
    ViewCamera,
};

use crate::error::ServiceError;
use crate::perception::PerceptionApi;
use crate::perception::grasp_region::points_in_base;
use crate::perception::joints::{FittedHypothesis, axis_of};
use crate::perception::segments::SelectView;
use crate::perception::selections::{lock, segment_indices};
use crate::wire::frames::wire_point;

/// Default goal of a fitted affordance: a quarter turn's half (revolute), or 10 cm.
const DEFAULT_REVOLUTE_GOAL_RAD: f64 = std::f64::consts::FRAC_PI_4;
const DEFAULT_PRISMATIC_GOAL_M: f64 = 0.10;

/// The view a GUI drew its rectangle in, as perception takes it.
fn select_view(v: &ViewCamera) -> SelectView {
    SelectView {
        intrinsics: Some(v.intrinsics),
        view_from_camera: isometry_from_xyzw(v.view_from_camera_translation_m, v.view_from_camera_rotation_xyzw),
    }
}

fn point_in_base(base: &Option<Isometry3<f64>>, p: [f64; 3]) -> [f64; 3] {
    let p = NPoint3::from(p);
    let q = base.map_or(p, |b| b * p);
    [q.x, q.y, q.z]
}

fn direction_in_base(base: &Option<Isometry3<f64>>, d: [f64; 3]) -> [f64; 3] {
    let d = NVector3::from(d);
    let e = base.map_or(d, |b| b * d);
    [e.x, e.y, e.z]
}

/// A fitted hypothesis as an affordance in the base frame (without a base frame: skipped).
fn hypothesis_in_base(h: &FittedHypothesis) -> Option<HypothesisSummary> {
    let b = h.in_base.as_ref()?;
    let (joint, goal) = match b.kind {
        surrogate_perception::fitting::JointKind::Revolute { .. } => (JointKind::Revolute, DEFAULT_REVOLUTE_GOAL_RAD),
        surrogate_perception::fitting::JointKind::Prismatic { .. } => (JointKind::Prismatic, DEFAULT_PRISMATIC_GOAL_M),
    };
    let (axis_point, axis_direction) = axis_of(b);
    let grasp: [f64; 3] = b.grasp_point_m.into();
    let affordance = Affordance {
        joint,
        axis_point_m: axis_point.map_or(grasp, Into::into),
        axis_direction: axis_direction.into(),
        grasp_point_m: grasp,
        force_direction: b.force_direction.into(),
        goal,
    };
    let c = &h.in_camera;
    Some(HypothesisSummary {
        affordance,
        score: c.score,
        description: c.description.clone(),
        axis_direction_std_rad: c.standard_error.direction_rad,
        position_std_m: c.standard_error.position_m,
        radius_m: c.evidence.radius_m.unwrap_or(0.0),
    })
}

/// The perception side of a task: the world model it reports to and the perception it asks.
#[derive(Debug, Clone)]
pub(crate) struct Perceive {
    pub(crate) session: Session,
    pub(crate) perception: PerceptionApi,
}

impl Perceive {
    pub(crate) async fn select(
        &self,
        op: SelectOp,
        rect: PixelRect,
        view: Option<&ViewCamera>,
    ) -> Result<(), ServiceError> {
        let state = self.session.snapshot();
        let (selection_id, frame_id) = (state.selection_id.unwrap_or(0), state.frame_id.unwrap_or(0));
        if op == SelectOp::Clear && selection_id == 0 {
            return Ok(());
        }
        let selected = self.perception.select(selection_id, frame_id, op, rect, view.map(select_view)).await?;
        self.session.update(&Update::Selection {
            frame_id: selected.frame_id,
            selection_id: selected.selection_id,
            points: selected.selected_points.min(u64::from(u32::MAX)) as u32,
        })?;
        // Above manual, the robot proposes segments.
        if state.autonomy != AutonomyLevel::Manual && selected.selected_points > 0 {
            let sugg = self.perception.suggest_segments(selected.selection_id, SuggestParams::default()).await?;
            let base = self.base_from_camera(selected.selection_id);
            let list = sugg
                .suggestions
                .iter()
                .map(|s| SuggestionSummary {
                    points: s.indices.len() as u32,
                    score: s.score,
                    centroid_m: point_in_base(&base, s.centroid_m),
                    normal: direction_in_base(&base, s.plane.normal),
                })
                .collect();
            self.session.update(&Update::Suggestions(list))?;
        }
        Ok(())
    }

    /// After a restart the selection (and its frame) are gone: make it again, rectangle by
    /// rectangle, on the latest frame, and step to the suggestion the task had.
    pub(crate) async fn rebind_after_restart(&self) -> Result<(), ServiceError> {
        let state = self.session.snapshot();
        if state.selection_id.is_some_and(|id| self.perception.sessions().get(id).is_ok())
            || state.selection_ops.is_empty()
        {
            return Ok(());
        }
        // A service just started may not have its first frame yet.
        let store = self.perception.frames()?;
        for _ in 0..100 {
            if store.latest().is_some() {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        let (mut selection_id, mut frame_id) = (0, 0);
        for step in &state.selection_ops {
            let selected = self
                .perception
                .select(selection_id, frame_id, step.op, step.rect, step.view.as_ref().map(select_view))
                .await?;
            (selection_id, frame_id) = (selected.selection_id, selected.frame_id);
        }
        if !state.suggestions.is_empty() {
            self.perception.suggest_segments(selection_id, SuggestParams::default()).await?;
            for _ in 0..state.current_suggestion.unwrap_or(0) {
                self.perception.step_suggestion(selection_id, 1)?;
            }
        }
        self.session.update(&Update::Rebound { frame_id, selection_id })?;
        Ok(())
    }

    pub(crate) async fn fit(&self) -> Result<(), ServiceError> {
        let state = self.session.snapshot();
        let Some(selection_id) = state.selection_id else {
            return Err(ServiceError::FailedPrecondition("no selection to fit".into()));
        };
        // Manual selections are the segment themselves.
        let fitted =
            self.perception.fit_joint_model(selection_id, state.suggestions.is_empty(), CircleMethod::HyperLm).await?;
        let hypotheses = fitted.hypotheses.iter().filter_map(hypothesis_in_base).collect();
        self.session.update(&Update::Fitted { hypotheses, no_model_reason: fitted.no_model_reason })?;
        Ok(())
    }

    fn base_from_camera(&self, selection_id: u64) -> Option<Isometry3<f64>> {
        let s = self.perception.sessions().get(selection_id).ok()?;
        let s = lock(&s);
        s.frame.base_from_camera
    }

    /// The selection's and the segment's points in the base frame, for a GUI to highlight.
    pub(crate) fn selection_points(&self) -> Result<pb::GetSelectionResponse, ServiceError> {
        let state = self.session.snapshot();
        let id = state
            .selection_id
            .ok_or_else(|| ServiceError::NotFound(format!("no selection (the task is {:?})", state.phase)))?;
        let s = self.perception.sessions().get(id)?;
        let s = lock(&s);
        let base_from_camera = s
            .frame
            .base_from_camera
            .ok_or_else(|| ServiceError::FailedPrecondition(format!("frame {} has no base_from_camera", s.frame.id)))?;
        let to_base = |indices: &[u32]| -> Vec<[f32; 3]> {
            points_in_base(&base_from_camera, &s.cloud.points, indices).iter().map(wire_point).collect()
        };
        let selected = to_base(&s.selection.indices());
        // The segment: the current suggestion, or at the manual level the selection itself
        // once accepted.
        let segment = if !state.suggestions.is_empty() {
            segment_indices(&s, false, id).map(|i| to_base(&i)).unwrap_or_default()
        } else if state.segment_points.is_some() {
            selected.clone()
        } else {
            Vec::new()
        };
        let cloud = |p: &[[f32; 3]]| surrogate_proto::convert::encode_points(p.len() as u32, 1, p, "base_link", None);
        Ok(pb::GetSelectionResponse {
            version: state.version,
            selection_id: id,
            frame_id: s.frame.id,
            selected_in_base: Some(cloud(&selected)),
            segment_in_base: Some(cloud(&segment)),
        })
    }
}
