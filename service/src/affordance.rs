//! The supervisor's selections and what is computed on them: segment
//! suggestions, joint hypotheses and tracks (PerceptionService's Select,
//! SuggestSegments, StepSuggestion, FitJointModel, TrackSegment).
//!
//! A selection freezes one frame of the frame store (kept alive by its
//! `Arc` even after it leaves the ring) together with its organised cloud
//! and, once needed, its normals. The service keeps the most recent
//! [`MAX_SELECTIONS`]; older ones are evicted and answer NOT_FOUND.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};

use surrogate_compute::{Cloud, Intrinsics, Point3};
use surrogate_perception::segmentation::{Selection, SuggestionCursor};

use crate::error::ServiceError;
use crate::frames::{Frame, wire};

/// Selections kept at once: a few supervisors each with a handful of
/// selections; each holds a frame (~2.7 MB) and its cloud (3.7 MB).
pub const MAX_SELECTIONS: usize = 32;

/// One selection and what was computed on it.
#[derive(Debug)]
pub struct SelectionSession {
    pub frame: Arc<Frame>,
    pub intrinsics: Intrinsics,
    pub cloud: Arc<Cloud>,
    pub selection: Selection,
    pub suggestions: Option<SuggestionCursor>,
}

#[derive(Debug, Default)]
struct Inner {
    next_id: u64,
    map: HashMap<u64, Arc<Mutex<SelectionSession>>>,
    /// Ids from least to most recently created.
    order: VecDeque<u64>,
}

/// All selections; share as `Arc<Sessions>`.
#[derive(Debug, Default)]
pub struct Sessions {
    inner: Mutex<Inner>,
}

/// Lock a session; a poisoned lock only means a panic in another call, and
/// the session's fields are replaced whole, never left half-written.
pub fn lock(session: &Mutex<SelectionSession>) -> MutexGuard<'_, SelectionSession> {
    session.lock().unwrap_or_else(|e| e.into_inner())
}

impl Sessions {
    fn inner(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Keep a new session; returns its id (from 1), evicting the oldest.
    pub fn insert(&self, session: SelectionSession) -> (u64, Arc<Mutex<SelectionSession>>) {
        let mut inner = self.inner();
        inner.next_id += 1;
        let id = inner.next_id;
        let session = Arc::new(Mutex::new(session));
        inner.map.insert(id, Arc::clone(&session));
        inner.order.push_back(id);
        while inner.order.len() > MAX_SELECTIONS {
            if let Some(old) = inner.order.pop_front() {
                inner.map.remove(&old);
            }
        }
        (id, session)
    }

    /// A frame a live selection holds frozen, though it may have left the ring (so every
    /// supervisor view can show the cloud the selection is on).
    pub fn frozen_frame(&self, frame_id: u64) -> Option<Arc<Frame>> {
        let sessions: Vec<_> = self.inner().map.values().cloned().collect();
        sessions.iter().map(|s| Arc::clone(&lock(s).frame)).find(|f| f.id == frame_id)
    }

    pub fn get(&self, id: u64) -> Result<Arc<Mutex<SelectionSession>>, ServiceError> {
        if id == 0 {
            return Err(ServiceError::invalid("selection_id", "is required (Select returns one)"));
        }
        self.inner().map.get(&id).cloned().ok_or_else(|| {
            ServiceError::NotFound(format!(
                "selection_id: selection {id} does not exist or was evicted (the service keeps the last {MAX_SELECTIONS})"
            ))
        })
    }
}

use std::time::Instant;

use surrogate_compute::Kernels as _;
use surrogate_compute::normals::NormalParams;
use surrogate_perception::segmentation::{
    self as seg, PixelRect, SegmentationError, SelectOp as SegOp, SuggestParams, Suggestion, ViewCamera,
};
use surrogate_proto::convert;
use surrogate_proto::v1::{
    SegmentSuggestion, SelectOp, SelectRequest, SelectResponse, StepSuggestionRequest, StepSuggestionResponse,
    SuggestSegmentsRequest, SuggestSegmentsResponse, Vector3,
};
use tonic::Status;

use crate::frames::Payload;
use crate::perception::PerceptionApi;

/// A segmentation error as a service error (the field keeps its name).
fn seg_error(e: SegmentationError) -> ServiceError {
    match e {
        SegmentationError::InvalidInput { field, reason } => ServiceError::invalid(field, reason),
        SegmentationError::Compute(c) => ServiceError::Compute(c),
        other => ServiceError::Task(other.to_string()),
    }
}

pub(crate) fn encode_suggestion(s: &Suggestion) -> SegmentSuggestion {
    SegmentSuggestion {
        rank: s.rank as u32,
        indices: s.indices.clone(),
        plane_normal_in_camera: Some(wire::vector3(s.plane.normal)),
        plane_d_m: s.plane.d,
        score: s.score,
        centroid_in_camera: Some(wire::vector3(s.centroid_m)),
        diameter_m: s.diameter_m,
    }
}

/// Select: start a selection on a frozen frame, or change one.
pub async fn select(api: &PerceptionApi, req: SelectRequest) -> Result<SelectResponse, Status> {
    let op = match SelectOp::try_from(req.op) {
        Ok(SelectOp::Add) => SegOp::Add,
        Ok(SelectOp::Intersect) => SegOp::Intersect,
        Ok(SelectOp::Remove) => SegOp::Remove,
        Ok(SelectOp::Clear) => SegOp::Clear,
        Ok(SelectOp::Unspecified) | Err(_) => {
            return Err(ServiceError::invalid("op", "must be ADD, INTERSECT, REMOVE or CLEAR").into());
        }
    };
    let rect = match (&req.rect, op) {
        (Some(r), _) => PixelRect { u_min: r.u_min, v_min: r.v_min, u_max: r.u_max, v_max: r.v_max },
        (None, SegOp::Clear) => PixelRect { u_min: 0.0, v_min: 0.0, u_max: 1.0, v_max: 1.0 },
        (None, _) => return Err(ServiceError::missing("rect").into()),
    };
    rect.validate().map_err(seg_error)?;
    let view_msg = req.view.clone();
    let (id, session) = if req.selection_id == 0 {
        let store = api.frames()?;
        let frame = store.frame_for_request(req.frame_id)?;
        let Payload::Rgbd { intrinsics, depth, .. } = &frame.payload else {
            return Err(ServiceError::FailedPrecondition(format!(
                "frame {} is a point cloud without a camera model; selections need depth frames",
                frame.id
            ))
            .into());
        };
        let (intrinsics, depth) = (*intrinsics, depth.clone());
        let cloud = api.blocking(move |engine| Ok(engine.unproject(&depth, &intrinsics)?)).await?;
        let session = SelectionSession {
            frame: Arc::clone(&frame),
            intrinsics,
            selection: Selection::for_cloud(&cloud),
            cloud: Arc::new(cloud),
            suggestions: None,
        };
        api.sessions().insert(session)
    } else {
        (req.selection_id, api.sessions().get(req.selection_id)?)
    };
    let view = {
        let s = lock(&session);
        match &view_msg {
            None => ViewCamera::sensor(s.intrinsics),
            Some(v) => ViewCamera {
                intrinsics: match &v.camera_info {
                    Some(info) => convert::decode_intrinsics(info, "view.camera_info").map_err(ServiceError::from)?,
                    None => s.intrinsics,
                },
                view_from_cloud: match &v.view_from_camera {
                    Some(t) => convert::decode_transform(t, "view.view_from_camera").map_err(ServiceError::from)?,
                    None => Isometry3::identity(),
                },
            },
        }
    };
    let s2 = Arc::clone(&session);
    let (frame_id, selected, diameter_m) = api
        .blocking(move |_engine| {
            let mut s = lock(&s2);
            let cloud = Arc::clone(&s.cloud);
            s.selection.apply(op, &rect, &view, &cloud).map_err(seg_error)?;
            // Suggestions belong to the old selection.
            s.suggestions = None;
            let diameter =
                if s.selection.is_empty() { 0.0 } else { s.selection.diameter_m(&cloud).map_err(seg_error)? };
            Ok((s.frame.id, s.selection.len() as u64, diameter))
        })
        .await?;
    Ok(SelectResponse { selection_id: id, frame_id, selected_points: selected, diameter_m })
}

/// SuggestSegments on a selection (normals computed once per selection).
pub async fn suggest_segments(
    api: &PerceptionApi,
    req: SuggestSegmentsRequest,
) -> Result<SuggestSegmentsResponse, Status> {
    let session = api.sessions().get(req.selection_id)?;
    let mut params = SuggestParams { seed: req.seed, ..SuggestParams::default() };
    if req.distance_threshold_m != 0.0 {
        params.distance_threshold_m = req.distance_threshold_m;
    }
    if req.hypotheses != 0 {
        params.hypotheses = req.hypotheses;
    }
    params.validate().map_err(seg_error)?;
    let started = Instant::now();
    let id = req.selection_id;
    api.blocking(move |engine| {
        let mut s = lock(&session);
        if s.selection.is_empty() {
            return Err(ServiceError::invalid(
                "selection_id",
                format!("selection {id} is empty: add a rectangle first"),
            ));
        }
        // Normals of the selected pixels only: at 640x480 the full frame's cost several times
        // the suggestions.
        let normals =
            seg::normals_for_selection(&engine, &s.cloud, &s.selection, &NormalParams::default()).map_err(seg_error)?;
        let frame = Arc::clone(&s.frame);
        let rgb = match &frame.payload {
            Payload::Rgbd { rgb, .. } => rgb.as_deref(),
            Payload::Cloud { .. } => None,
        };
        let suggestions =
            seg::suggest_segments(&engine, &s.cloud, &normals, rgb, &s.selection, &params).map_err(seg_error)?;
        let encoded = suggestions.iter().map(encode_suggestion).collect();
        s.suggestions = Some(SuggestionCursor::new(suggestions));
        Ok(SuggestSegmentsResponse {
            selection_id: id,
            frame_id: s.frame.id,
            suggestions: encoded,
            current: 0,
            backend: engine.active_kind().to_string(),
            elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
        })
    })
    .await
}

/// StepSuggestion: next or previous suggestion (wrapping around).
pub fn step_suggestion(
    api: &PerceptionApi,
    req: StepSuggestionRequest,
) -> Result<StepSuggestionResponse, ServiceError> {
    let session = api.sessions().get(req.selection_id)?;
    let mut s = lock(&session);
    let Some(cursor) = s.suggestions.as_mut() else {
        return Err(ServiceError::FailedPrecondition(format!(
            "selection {} has no suggestions yet: call SuggestSegments first",
            req.selection_id
        )));
    };
    let suggestion = match req.step {
        1 => cursor.next().cloned(),
        -1 => cursor.previous().cloned(),
        other => return Err(ServiceError::invalid("step", format!("{other} must be +1 (next) or -1 (previous)"))),
    };
    let Some(suggestion) = suggestion else {
        return Err(ServiceError::FailedPrecondition(format!(
            "selection {} has no suggestions (SuggestSegments found none)",
            req.selection_id
        )));
    };
    Ok(StepSuggestionResponse {
        suggestion: Some(encode_suggestion(&suggestion)),
        current: cursor.index() as u32,
        count: cursor.len() as u32,
    })
}

use std::pin::Pin;

use nalgebra::{Isometry3, Point3 as NPoint3, Unit, Vector3 as NVector3};
use surrogate_imgproc::{CannyParams, canny_rgb8};
use surrogate_perception::articulation::{self, ArticulationParams, JointClass as AClass, PoseSample};
use surrogate_perception::fitting::{
    self, CircleMethod as FMethod, EdgeLiftParams, FitError, JointKind as FKind, LinkParams, ModelFitParams,
    NoModelReason,
};
use surrogate_perception::tracking::{TrackState as TState, Tracker, TrackerParams};
use surrogate_proto::v1::{
    CircleMethod, FitJointModelRequest, FitJointModelResponse, JointClass, JointEstimate, JointHypothesis, JointKind,
    TrackSegmentRequest, TrackState, TrackUpdate,
};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;

fn nv(v: &NVector3<f64>) -> Vector3 {
    wire::vector3([v.x, v.y, v.z])
}

/// The segment's pixel indices: the current suggestion's, or the selection's.
pub(crate) fn segment_indices(s: &SelectionSession, use_selection: bool, id: u64) -> Result<Vec<u32>, ServiceError> {
    if use_selection {
        if s.selection.is_empty() {
            return Err(ServiceError::invalid("selection_id", format!("selection {id} is empty")));
        }
        return Ok(s.selection.indices());
    }
    match s.suggestions.as_ref().and_then(|c| c.current()) {
        Some(sugg) => Ok(sugg.indices.clone()),
        None => Err(ServiceError::FailedPrecondition(format!(
            "selection {id} has no current suggestion: call SuggestSegments (or set use_selection)"
        ))),
    }
}

/// FitJointModel: Canny edges near the segment, lifted into 3D, chained and fitted.
pub async fn fit_joint_model(api: &PerceptionApi, req: FitJointModelRequest) -> Result<FitJointModelResponse, Status> {
    let session = api.sessions().get(req.selection_id)?;
    let method = match CircleMethod::try_from(req.circle_method) {
        Ok(CircleMethod::Unspecified | CircleMethod::Hyper) => FMethod::HyperLm,
        Ok(CircleMethod::Taubin) => FMethod::TaubinLm,
        Ok(CircleMethod::ModifiedLeastSquares) => FMethod::ModifiedLeastSquares,
        Err(_) => {
            return Err(ServiceError::invalid("circle_method", format!("unknown value {}", req.circle_method)).into());
        }
    };
    let id = req.selection_id;
    let started = Instant::now();
    api.blocking(move |engine| {
        let s = lock(&session);
        let indices = segment_indices(&s, req.use_selection, id)?;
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
            .map_err(|e| ServiceError::Task(e.to_string()))?;
        // The thesis's diameter filter compares with the object's size: the
        // segment's, not the rough rectangle's (which reaches the floor).
        let diameter_m = match (req.use_selection, s.suggestions.as_ref().and_then(|c| c.current())) {
            (false, Some(sugg)) => sugg.diameter_m,
            _ => s.selection.diameter_m(&s.cloud).map_err(seg_error)?,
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
        let params = ModelFitParams { circle_method: method, ..ModelFitParams::default() };
        let fit = fitting::fit_segment(&engine, &input, &EdgeLiftParams::default(), &LinkParams::default(), &params)
            .map_err(|e| match e {
                FitError::TooFewPoints { name: "segment", .. } => {
                    ServiceError::invalid("selection_id", "the segment has fewer than 3 points with depth")
                }
                e => ServiceError::invalid(e.parameter(), e.to_string()),
            })?;
        let incidence_deg = fit.incidence_rad.to_degrees();
        let result = fit.result;
        let base = s.frame.base_from_camera;
        let in_base_p = |p: &NVector3<f64>| base.map(|b| nv(&(b * NPoint3::from(*p)).coords));
        let in_base_v = |v: &NVector3<f64>| base.map(|b| nv(&(b * *v)));
        let hypotheses = result
            .hypotheses
            .iter()
            .map(|h| {
                let (kind, point, dir) = match &h.kind {
                    FKind::Revolute { axis_point_m, axis_direction } => {
                        (JointKind::Revolute, Some(*axis_point_m), *axis_direction)
                    }
                    FKind::Prismatic { direction } => (JointKind::Prismatic, None, *direction),
                };
                JointHypothesis {
                    kind: kind as i32,
                    axis_point_in_camera: point.as_ref().map(nv),
                    axis_direction_in_camera: Some(nv(&dir)),
                    grasp_point_in_camera: Some(nv(&h.grasp_point_m)),
                    force_direction_in_camera: Some(nv(&h.force_direction)),
                    axis_point_in_base: point.as_ref().and_then(in_base_p),
                    axis_direction_in_base: in_base_v(&dir),
                    grasp_point_in_base: in_base_p(&h.grasp_point_m),
                    force_direction_in_base: in_base_v(&h.force_direction),
                    axis_direction_std_rad: h.standard_error.direction_rad,
                    position_std_m: h.standard_error.position_m,
                    radius_m: h.evidence.radius_m.unwrap_or(0.0),
                    score: h.score,
                    evidence: h.description.clone(),
                }
            })
            .collect();
        Ok(FitJointModelResponse {
            selection_id: id,
            frame_id: s.frame.id,
            hypotheses,
            no_model_reason: result
                .no_model
                .map(|r| {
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
                })
                .unwrap_or_default(),
            edge_points: fit.edge_pixels as u64,
            chains: fit.chains as u32,
            backend: engine.active_kind().to_string(),
            elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
        })
    })
    .await
}

/// The joint is re-estimated on every tracked frame from at most twice this many poses.
const MAX_JOINT_SAMPLES: usize = 128;

pub type TrackStream = Pin<Box<dyn Stream<Item = Result<TrackUpdate, Status>> + Send>>;

/// The supervisor's axis: direction and, for a revolute joint, a point.
type SupervisorAxis = (Unit<NVector3<f64>>, Option<NPoint3<f64>>);

fn encode_estimate(e: &articulation::JointEstimate, supervisor: Option<SupervisorAxis>) -> JointEstimate {
    let class = match e.class {
        AClass::Rigid => JointClass::Rigid,
        AClass::Prismatic => JointClass::Prismatic,
        AClass::Revolute => JointClass::Revolute,
        AClass::Unknown => JointClass::Unknown,
    };
    let cmp = supervisor.and_then(|(d, p)| articulation::compare_axis(e, &d, p.as_ref()));
    JointEstimate {
        class: class as i32,
        axis_direction: e.axis_direction_in_base.map(|d| nv(&d)),
        axis_point: e.axis_point_in_base.map(|p| nv(&p.coords)),
        travel: e.travel,
        confidence: e.confidence,
        samples: e.samples_used as u32,
        reason: e.reason.clone(),
        supervisor_axis_error_rad: cmp.map_or(0.0, |c| c.direction_error_rad),
        supervisor_axis_distance_m: cmp.and_then(|c| c.point_distance_m).unwrap_or(0.0),
    }
}

/// TrackSegment: ICP on every new frame after the request, with the joint
/// estimated from the poses so far.
pub async fn track_segment(api: &PerceptionApi, req: TrackSegmentRequest) -> Result<TrackStream, Status> {
    let session = api.sessions().get(req.selection_id)?;
    let store = Arc::clone(api.frames()?);
    let supervisor = match req.supervisor_axis_direction {
        None => None,
        Some(d) => {
            let v = NVector3::new(d.x, d.y, d.z);
            if !(v.iter().all(|c| c.is_finite()) && v.norm() > 1e-9) {
                return Err(ServiceError::invalid("supervisor_axis_direction", "must be finite and non-zero").into());
            }
            let p = req.supervisor_axis_point.map(|p| NPoint3::new(p.x, p.y, p.z));
            if p.is_some_and(|p| !p.coords.iter().all(|c| c.is_finite())) {
                return Err(ServiceError::invalid("supervisor_axis_point", "must be finite").into());
            }
            Some((Unit::new_normalize(v), p))
        }
    };
    let (cloud, indices, first_base) = {
        let s = lock(&session);
        let indices: Vec<u32> = segment_indices(&s, req.use_selection, req.selection_id)?
            .into_iter()
            .filter(|&i| s.cloud.points[i as usize].iter().all(|c| c.is_finite()))
            .collect();
        (Arc::clone(&s.cloud), indices, s.frame.base_from_camera)
    };
    // From the organised frame, so that the model's flat surfaces are smoothed as the live
    // frames' are (the normals for that run on the engine).
    let (tracker, model) = api
        .blocking(move |engine| {
            let tracker = Tracker::from_organized(&engine, &cloud, &indices, TrackerParams::default())
                .map_err(|e| ServiceError::invalid(e.field().unwrap_or("selection_id"), e.to_string()))?;
            let model: Vec<Point3> = indices.iter().map(|&i| cloud.points[i as usize]).collect();
            Ok((tracker, model))
        })
        .await?;
    // The joint is estimated from the pose of a frame at the segment's centroid. The tracked
    // pose's own origin is the first camera's, about a metre from the part, where each 0.5 deg
    // of rotation error moves it 9 mm: position noise that the estimator's 2 mm per-axis model
    // does not expect (the lever's axis came out 10 mm from the supervisor's, 4 mm now).
    let segment_from_centroid = {
        let sum = model.iter().fold(NVector3::zeros(), |a, p| a + NVector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let c = sum / model.len() as f64;
        Isometry3::translation(c.x, c.y, c.z)
    };
    let max_frames = req.max_frames;
    let (tx, rx) = mpsc::channel(2);
    let api = api.clone();
    tokio::spawn(async move {
        // Moved into each blocking step and back: no copy of the model per frame.
        let mut tracker = Some(tracker);
        let (_, mut frames) = store.subscribe();
        let mut samples: Vec<PoseSample> = Vec::new();
        let mut skipped = 0u64;
        let mut sent = 0u32;
        loop {
            let frame = tokio::select! {
                r = frames.recv() => match r {
                    Ok(f) => f,
                    Err(broadcast::error::RecvError::Lagged(n)) => { skipped += n; continue; }
                    Err(broadcast::error::RecvError::Closed) => return,
                },
                () = tx.closed() => return,
            };
            let Payload::Rgbd { intrinsics, depth, .. } = &frame.payload else { continue };
            let (intrinsics, depth, base) = (*intrinsics, depth.clone(), frame.base_from_camera.or(first_base));
            let Some(mut t) = tracker.take() else { return };
            let time_s = frame.timestamp.seconds as f64 + frame.timestamp.nanos as f64 * 1e-9;
            let mut poses = std::mem::take(&mut samples);
            // The estimate too runs off the async workers: over a track of a hundred poses
            // it takes several milliseconds a frame.
            let result = api
                .blocking(move |engine| {
                    let cloud = engine.unproject(&depth, &intrinsics)?;
                    // Normals only around the predicted footprint: whole-frame
                    // normals cost several times the ICP itself.
                    let u = t
                        .update_with_roi_normals(&engine, &cloud, &intrinsics, base.as_ref())
                        .map_err(|e| ServiceError::invalid(e.field().unwrap_or("frame"), e.to_string()))?;
                    if u.state == TState::Tracking && poses.last().is_none_or(|last| time_s > last.time_s) {
                        let base_from_segment = u.base_from_segment.unwrap_or(u.camera_from_segment);
                        poses.push(PoseSample { time_s, base_from_part: base_from_segment * segment_from_centroid });
                        // Bounded work per frame over any track length: past the cap every
                        // other sample goes, so the poses keep spanning the whole motion (the
                        // travelled angle is what separates the joint types) at half the density.
                        if poses.len() >= 2 * MAX_JOINT_SAMPLES {
                            let last = poses.len() - 1;
                            poses = poses
                                .iter()
                                .enumerate()
                                .filter(|(i, _)| i % 2 == 0 || *i == last)
                                .map(|(_, s)| *s)
                                .collect();
                        }
                    }
                    let estimate = articulation::estimate_joint(&poses, &ArticulationParams::default());
                    Ok((t, poses, u, estimate, engine.active_kind().to_string()))
                })
                .await;
            let (t, poses, u, estimate, backend) = match result {
                Ok(r) => r,
                Err(status) => {
                    let _ = tx.send(Err(status)).await;
                    return;
                }
            };
            tracker = Some(t);
            samples = poses;
            let joint = Some(match estimate {
                Ok(e) => encode_estimate(&e, supervisor),
                // Too few poses so far, and the like: say so, class unknown.
                Err(e) => JointEstimate {
                    class: JointClass::Unknown as i32,
                    samples: samples.len() as u32,
                    reason: e.to_string(),
                    ..JointEstimate::default()
                },
            });
            let state = match u.state {
                TState::Tracking => TrackState::Tracking,
                TState::Degraded => TrackState::Degraded,
                TState::Lost => TrackState::Lost,
            };
            let msg = TrackUpdate {
                frame_id: frame.id,
                camera_from_segment: Some(convert::encode_transform(&u.camera_from_segment)),
                base_from_segment: u.base_from_segment.as_ref().map(convert::encode_transform),
                fitness: u.fitness,
                inlier_ratio: u.inlier_ratio,
                inlier_rmse_m: u.inlier_rmse_m,
                state: state as i32,
                reason: u.reason.clone().unwrap_or_default(),
                joint,
                frames_skipped: skipped,
                backend,
            };
            if tx.send(Ok(msg)).await.is_err() {
                return;
            }
            skipped = 0;
            sent += 1;
            if u.state == TState::Lost || (max_frames > 0 && sent >= max_frames) {
                return;
            }
        }
    });
    Ok(Box::pin(ReceiverStream::new(rx)))
}
