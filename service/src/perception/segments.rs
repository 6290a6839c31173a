//! Select, SuggestSegments and StepSuggestion in domain types: a selection is started on a
//! frozen frame or changed by a rectangle drawn in some view, and its segments are suggested
//! and browsed.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Isometry3;
use surrogate_compute::Intrinsics;
use surrogate_compute::Kernels as _;
use surrogate_compute::normals::NormalParams;
use surrogate_perception::segmentation::{
    self as seg, PixelRect, SelectOp, Selection, SuggestParams, Suggestion, SuggestionCursor, ViewCamera,
};

use super::PerceptionApi;
use super::selections::{SelectionSession, lock};
use crate::error::ServiceError;
use crate::frames::Payload;

/// The view a rectangle was drawn in: its camera (None: the sensor's own) and its pose
/// relative to the frame's camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectView {
    pub intrinsics: Option<Intrinsics>,
    pub view_from_camera: Isometry3<f64>,
}

/// What a Select made of the selection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectOutcome {
    pub selection_id: u64,
    pub frame_id: u64,
    pub selected_points: u64,
    /// The selected points' largest extent (0 when nothing is selected).
    pub diameter_m: f64,
}

/// The suggestions for a selection, best first.
#[derive(Debug, Clone)]
pub struct SuggestOutcome {
    pub selection_id: u64,
    pub frame_id: u64,
    pub suggestions: Vec<Suggestion>,
    pub backend: String,
    pub elapsed_ms: f64,
}

/// The suggestion a step moved to.
#[derive(Debug, Clone)]
pub struct StepOutcome {
    pub suggestion: Suggestion,
    pub current: usize,
    pub count: usize,
}

impl PerceptionApi {
    /// Starts a selection on frame `frame_id` (0: the latest) when `selection_id` is 0, else
    /// changes selection `selection_id`, by `rect` drawn in `view` (None: the sensor's view).
    pub async fn select(
        &self,
        selection_id: u64,
        frame_id: u64,
        op: SelectOp,
        rect: PixelRect,
        view: Option<SelectView>,
    ) -> Result<SelectOutcome, ServiceError> {
        seg::check_rect(&rect)?;
        let (id, session) = if selection_id == 0 {
            let store = self.frames()?;
            let frame = store.frame_for_request(frame_id)?;
            let Payload::Rgbd { intrinsics, depth, .. } = &frame.payload else {
                return Err(ServiceError::FailedPrecondition(format!(
                    "frame {} is a point cloud without a camera model; selections need depth frames",
                    frame.id
                )));
            };
            let (intrinsics, depth) = (*intrinsics, depth.clone());
            let cloud = self.blocking(move |engine| Ok(engine.unproject(&depth, &intrinsics)?)).await?;
            let session = SelectionSession {
                frame: Arc::clone(&frame),
                intrinsics,
                selection: Selection::for_cloud(&cloud),
                cloud: Arc::new(cloud),
                suggestions: None,
            };
            self.sessions().insert(session)
        } else {
            (selection_id, self.sessions().get(selection_id)?)
        };
        let view = {
            let s = lock(&session);
            match view {
                None => ViewCamera::sensor(s.intrinsics),
                Some(v) => {
                    ViewCamera { intrinsics: v.intrinsics.unwrap_or(s.intrinsics), view_from_cloud: v.view_from_camera }
                }
            }
        };
        let s2 = Arc::clone(&session);
        let (frame_id, selected, diameter_m) = self
            .blocking(move |_engine| {
                let mut s = lock(&s2);
                let cloud = Arc::clone(&s.cloud);
                s.selection.apply(op, &rect, &view, &cloud)?;
                // Suggestions belong to the old selection.
                s.suggestions = None;
                let diameter = if s.selection.is_empty() { 0.0 } else { s.selection.diameter_m(&cloud)? };
                Ok((s.frame.id, s.selection.len() as u64, diameter))
            })
            .await?;
        Ok(SelectOutcome { selection_id: id, frame_id, selected_points: selected, diameter_m })
    }

    /// Segment suggestions on a selection (normals computed for the selection's pixels only).
    pub async fn suggest_segments(
        &self,
        selection_id: u64,
        params: SuggestParams,
    ) -> Result<SuggestOutcome, ServiceError> {
        let session = self.sessions().get(selection_id)?;
        params.validate()?;
        let started = Instant::now();
        let id = selection_id;
        self.blocking(move |engine| {
            let mut s = lock(&session);
            if s.selection.is_empty() {
                return Err(ServiceError::invalid(
                    "selection_id",
                    format!("selection {id} is empty: add a rectangle first"),
                ));
            }
            // Normals of the selected pixels only: at 640x480 the full frame's cost several
            // times the suggestions.
            let normals = seg::normals_for_selection(&engine, &s.cloud, &s.selection, &NormalParams::default())?;
            let frame = Arc::clone(&s.frame);
            let rgb = match &frame.payload {
                Payload::Rgbd { rgb, .. } => rgb.as_deref(),
                Payload::Cloud { .. } => None,
            };
            let suggestions = seg::suggest_segments(&engine, &s.cloud, &normals, rgb, &s.selection, &params)?;
            s.suggestions = Some(SuggestionCursor::new(suggestions.clone()));
            Ok(SuggestOutcome {
                selection_id: id,
                frame_id: s.frame.id,
                suggestions,
                backend: engine.active_kind().to_string(),
                elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
            })
        })
        .await
    }

    /// The next (`step` +1) or previous (-1) suggestion, wrapping around.
    pub fn step_suggestion(&self, selection_id: u64, step: i32) -> Result<StepOutcome, ServiceError> {
        let session = self.sessions().get(selection_id)?;
        let mut s = lock(&session);
        let Some(cursor) = s.suggestions.as_mut() else {
            return Err(ServiceError::FailedPrecondition(format!(
                "selection {selection_id} has no suggestions yet: call SuggestSegments first"
            )));
        };
        let suggestion = match step {
            1 => cursor.next().cloned(),
            -1 => cursor.previous().cloned(),
            other => {
                return Err(ServiceError::invalid("step", format!("{other} must be +1 (next) or -1 (previous)")));
            }
        };
        let Some(suggestion) = suggestion else {
            return Err(ServiceError::FailedPrecondition(format!(
                "selection {selection_id} has no suggestions (SuggestSegments found none)"
            )));
        };
        Ok(StepOutcome { suggestion, current: cursor.index(), count: cursor.len() })
    }
}
