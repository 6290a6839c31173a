//! TrackSegment in domain types: the segment followed by ICP in every new frame after the call,
//! with the joint re-estimated from the poses so far.

use std::pin::Pin;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3 as NPoint3, Unit, Vector3 as NVector3};
use surrogate_compute::CloudPoint;
use surrogate_compute::Kernels as _;
use surrogate_perception::articulation::{self, ArticulationParams, JointClass, PoseSample};
use surrogate_perception::tracking::{TrackState, TrackUpdate, Tracker, TrackerParams};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;

use super::PerceptionApi;
use super::selections::{lock, segment_indices};
use crate::error::ServiceError;
use crate::frames::Payload;

/// The joint is re-estimated on every tracked frame from at most twice this many poses.
const MAX_JOINT_SAMPLES: usize = 128;

/// The supervisor's axis to compare the joint from the motion with: a direction and, for a
/// revolute joint, a point (base frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorAxis {
    pub direction: Unit<NVector3<f64>>,
    pub point: Option<NPoint3<f64>>,
}

impl SupervisorAxis {
    /// Checks the wire's raw values (finite, a non-zero direction), naming the field at fault.
    pub fn new(direction: NVector3<f64>, point: Option<NPoint3<f64>>) -> Result<Self, ServiceError> {
        if !(direction.iter().all(|c| c.is_finite()) && direction.norm() > 1e-9) {
            return Err(ServiceError::invalid("supervisor_axis_direction", "must be finite and non-zero"));
        }
        if point.is_some_and(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(ServiceError::invalid("supervisor_axis_point", "must be finite"));
        }
        Ok(Self { direction: Unit::new_normalize(direction), point })
    }
}

/// What to track and how long.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackRequest {
    pub selection_id: u64,
    /// Track the selection itself rather than its current suggestion.
    pub use_selection: bool,
    pub supervisor_axis: Option<SupervisorAxis>,
    /// Stop after this many updates (0: until the part is lost or the caller goes away).
    pub max_frames: u32,
}

/// The joint estimated from the poses so far.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedJoint {
    pub class: JointClass,
    pub axis_direction_in_base: Option<NVector3<f64>>,
    pub axis_point_in_base: Option<NVector3<f64>>,
    pub travel: f64,
    pub confidence: f64,
    pub samples: u32,
    pub reason: String,
    /// Against the supervisor's axis, when one was given (0 otherwise).
    pub supervisor_axis_error_rad: f64,
    pub supervisor_axis_distance_m: f64,
}

/// One tracked frame: the tracker's update and the joint estimated so far.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackEvent {
    pub frame_id: u64,
    pub update: TrackUpdate,
    pub joint: TrackedJoint,
    /// Frames that went by unseen since the last event (the tracker was busy).
    pub frames_skipped: u64,
    pub backend: String,
}

pub type TrackEvents = Pin<Box<dyn Stream<Item = Result<TrackEvent, ServiceError>> + Send>>;

fn tracked_joint(e: &articulation::JointEstimate, supervisor: Option<SupervisorAxis>) -> TrackedJoint {
    let cmp = supervisor.and_then(|s| articulation::compare_axis(e, &s.direction, s.point.as_ref()));
    TrackedJoint {
        class: e.class,
        axis_direction_in_base: e.axis_direction_in_base.map(|d| d.into_inner()),
        axis_point_in_base: e.axis_point_in_base.map(|p| p.coords),
        travel: e.travel,
        confidence: e.confidence,
        samples: e.samples_used as u32,
        reason: e.reason.clone(),
        supervisor_axis_error_rad: cmp.map_or(0.0, |c| c.direction_error_rad),
        supervisor_axis_distance_m: cmp.and_then(|c| c.point_distance_m).unwrap_or(0.0),
    }
}

impl PerceptionApi {
    /// Tracks the segment in every frame that arrives after this call.
    pub async fn track_segment(&self, req: TrackRequest) -> Result<TrackEvents, ServiceError> {
        let session = self.sessions().get(req.selection_id)?;
        let store = Arc::clone(self.frames()?);
        let supervisor = req.supervisor_axis;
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
        let (tracker, model) = self
            .blocking(move |engine| {
                let tracker = Tracker::from_organized(&engine, &cloud, &indices, TrackerParams::default())?;
                let model: Vec<CloudPoint> = indices.iter().map(|&i| cloud.points[i as usize]).collect();
                Ok((tracker, model))
            })
            .await?;
        // The joint is estimated from the pose of a frame at the segment's centroid: the
        // tracked pose's own origin is the first camera's, about a metre from the part, where
        // rotation noise becomes position noise the estimator's model does not expect.
        let segment_from_centroid = {
            let sum =
                model.iter().fold(NVector3::zeros(), |a, p| a + NVector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let c = sum / model.len() as f64;
            Isometry3::translation(c.x, c.y, c.z)
        };
        let max_frames = req.max_frames;
        let (tx, rx) = mpsc::channel(2);
        let api = self.clone();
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
                // The estimate too runs off the async workers: over a long track it is CPU work
                // of its own every frame.
                let result = api
                    .blocking(move |engine| {
                        let cloud = engine.unproject(&depth, &intrinsics)?;
                        // Normals only around the predicted footprint: whole-frame normals
                        // cost several times the ICP itself.
                        let u = t.update_with_roi_normals(&engine, &cloud, &intrinsics, base.as_ref())?;
                        if u.state == TrackState::Tracking && poses.last().is_none_or(|last| time_s > last.time_s) {
                            let base_from_segment = u.base_from_segment.unwrap_or(u.camera_from_segment);
                            poses
                                .push(PoseSample { time_s, base_from_part: base_from_segment * segment_from_centroid });
                            articulation::bound_samples(&mut poses, MAX_JOINT_SAMPLES);
                        }
                        let estimate = articulation::estimate_joint(&poses, &ArticulationParams::default());
                        Ok((t, poses, u, estimate, engine.active_kind().to_string()))
                    })
                    .await;
                let (t, poses, u, estimate, backend) = match result {
                    Ok(r) => r,
                    Err(e) => {
                        let _ = tx.send(Err(e)).await;
                        return;
                    }
                };
                tracker = Some(t);
                samples = poses;
                let joint = match estimate {
                    Ok(e) => tracked_joint(&e, supervisor),
                    // Too few poses so far, and the like: say so, class unknown.
                    Err(e) => TrackedJoint {
                        class: JointClass::Unknown,
                        axis_direction_in_base: None,
                        axis_point_in_base: None,
                        travel: 0.0,
                        confidence: 0.0,
                        samples: samples.len() as u32,
                        reason: e.to_string(),
                        supervisor_axis_error_rad: 0.0,
                        supervisor_axis_distance_m: 0.0,
                    },
                };
                let lost = u.state == TrackState::Lost;
                let event = TrackEvent { frame_id: frame.id, update: u, joint, frames_skipped: skipped, backend };
                if tx.send(Ok(event)).await.is_err() {
                    return;
                }
                skipped = 0;
                sent += 1;
                if lost || (max_frames > 0 && sent >= max_frames) {
                    return;
                }
            }
        });
        Ok(Box::pin(ReceiverStream::new(rx)))
    }
}
