//! `surrogate.v1.SimulatorService`: the simulated busy box's scene, joints
//! and animations. Without the simulated source every call answers
//! FAILED_PRECONDITION.

use std::sync::Arc;

use surrogate_proto::convert;
use surrogate_proto::v1::joint_trajectory::Kind;
use surrogate_proto::v1::simulator_service_server::SimulatorService;
use surrogate_proto::v1::{
    self as pb, AnimateRequest, AnimateResponse, GetSceneRequest, GetSceneResponse, SetJointsRequest, SetJointsResponse,
};
use surrogate_sim::{JointTrajectory, Scene, SimError};
use tonic::{Request, Response, Status};

use crate::error::ServiceError;
use crate::sources::sim::{IndexedSimError, SimHandle};
use crate::wire::frames as wire;

/// The service implementation; cheap to clone.
#[derive(Debug, Clone)]
pub struct SimulatorApi {
    sim: Option<Arc<SimHandle>>,
    source: String,
}

impl SimulatorApi {
    /// `sim` is None when another source feeds the service (`source` names it).
    pub fn new(sim: Option<Arc<SimHandle>>, source: impl Into<String>) -> Self {
        Self { sim, source: source.into() }
    }

    fn sim(&self) -> Result<&Arc<SimHandle>, ServiceError> {
        self.sim.as_ref().ok_or_else(|| {
            ServiceError::FailedPrecondition(format!(
                "the frame source is {:?}, not the simulator: start the service with --source sim",
                self.source
            ))
        })
    }
}

fn mechanisms(scene: &Scene, sim: &SimHandle) -> Vec<pb::MechanismState> {
    scene.truth(0, 0.0, &sim.camera().base_from_camera).mechanisms.iter().map(wire::encode_mechanism).collect()
}

/// A simulator error on list entry `index` of request field `list`.
fn indexed(list: &str, e: IndexedSimError) -> ServiceError {
    let field = match &e.error {
        SimError::UnknownMechanism(_) => format!("{list}[{}].name", e.index),
        SimError::InvalidParameter { field, .. } if field == "name" => format!("{list}[{}].name", e.index),
        SimError::JointOutOfRange { .. } => format!("{list}[{}].value", e.index),
        SimError::InvalidParameter { field, .. } if field.ends_with("value") => format!("{list}[{}].value", e.index),
        SimError::TrajectoryOutOfRange { .. } => format!("{list}[{}].trajectory", e.index),
        _ => format!("{list}[{}]", e.index),
    };
    ServiceError::invalid(field, e.error.to_string())
}

fn trajectory(msg: &pb::JointTrajectory, name: &str) -> Result<JointTrajectory, ServiceError> {
    let finite = |v: f64, field: &str| {
        if v.is_finite() { Ok(v) } else { Err(ServiceError::invalid(format!("{name}.{field}"), "must be finite")) }
    };
    let positive = |v: f64, field: &str| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(ServiceError::invalid(format!("{name}.{field}"), format!("{v} must be finite and > 0")))
        }
    };
    match &msg.kind {
        None => Err(ServiceError::missing(&format!("{name}.kind"))),
        Some(Kind::Hold(v)) => Ok(JointTrajectory::Hold { value: finite(*v, "hold")? }),
        Some(Kind::Linear(l)) => Ok(JointTrajectory::Linear {
            from: finite(l.from, "linear.from")?,
            to: finite(l.to, "linear.to")?,
            start_s: if l.start_s.is_finite() && l.start_s >= 0.0 {
                l.start_s
            } else {
                return Err(ServiceError::invalid(format!("{name}.linear.start_s"), "must be finite and >= 0"));
            },
            duration_s: positive(l.duration_s, "linear.duration_s")?,
        }),
        Some(Kind::Waypoints(w)) => {
            if w.times_s.is_empty() || w.times_s.len() != w.values.len() {
                return Err(ServiceError::invalid(
                    format!("{name}.waypoints.values"),
                    format!(
                        "{} times and {} values: need the same number, at least one",
                        w.times_s.len(),
                        w.values.len()
                    ),
                ));
            }
            for (i, pair) in w.times_s.windows(2).enumerate() {
                if pair[1].partial_cmp(&pair[0]) != Some(std::cmp::Ordering::Greater) {
                    return Err(ServiceError::invalid(
                        format!("{name}.waypoints.times_s[{}]", i + 1),
                        "times must be strictly increasing",
                    ));
                }
            }
            let mut points = Vec::with_capacity(w.values.len());
            for (i, (&t, &v)) in w.times_s.iter().zip(&w.values).enumerate() {
                points.push((
                    finite(t, &format!("waypoints.times_s[{i}]"))?,
                    finite(v, &format!("waypoints.values[{i}]"))?,
                ));
            }
            Ok(JointTrajectory::Waypoints { points })
        }
        Some(Kind::Sine(s)) => Ok(JointTrajectory::Sine {
            center: finite(s.center, "sine.center")?,
            amplitude: finite(s.amplitude, "sine.amplitude")?,
            period_s: positive(s.period_s, "sine.period_s")?,
        }),
    }
}

#[tonic::async_trait]
impl SimulatorService for SimulatorApi {
    async fn get_scene(&self, _req: Request<GetSceneRequest>) -> Result<Response<GetSceneResponse>, Status> {
        let sim = self.sim()?;
        let (scene, next_frame_index, time_s) = sim.snapshot();
        let intrinsics = sim.camera().intrinsics;
        Ok(Response::new(GetSceneResponse {
            mechanisms: mechanisms(&scene, sim),
            labels: sim
                .labels()
                .iter()
                .map(|l| pb::LabelInfo {
                    id: l.id as u32,
                    mechanism: l.mechanism.clone().unwrap_or_default(),
                    part: l.part.clone(),
                    moving: l.moving,
                    planar_graspable: l.planar_graspable,
                })
                .collect(),
            camera_info: Some(convert::encode_intrinsics(&intrinsics, wire::CAMERA_FRAME_ID)),
            base_from_camera: Some(convert::encode_transform(&sim.camera().base_from_camera)),
            seed: sim.seed(),
            rate_hz: sim.rate_hz(),
            time_s,
            next_frame_index,
        }))
    }

    async fn set_joints(&self, req: Request<SetJointsRequest>) -> Result<Response<SetJointsResponse>, Status> {
        let sim = self.sim()?;
        let req = req.into_inner();
        if req.joints.is_empty() {
            return Err(ServiceError::invalid("joints", "at least one joint is required").into());
        }
        let joints: Vec<(String, f64)> = req.joints.into_iter().map(|j| (j.name, j.value)).collect();
        let scene = sim.set_joints(&joints).map_err(|e| indexed("joints", e))?;
        Ok(Response::new(SetJointsResponse { mechanisms: mechanisms(&scene, sim) }))
    }

    async fn animate(&self, req: Request<AnimateRequest>) -> Result<Response<AnimateResponse>, Status> {
        let sim = self.sim()?;
        let req = req.into_inner();
        if req.joints.is_empty() {
            return Err(ServiceError::invalid("joints", "at least one joint is required").into());
        }
        let mut entries = Vec::with_capacity(req.joints.len());
        for (i, j) in req.joints.iter().enumerate() {
            let name = format!("joints[{i}].trajectory");
            let t = j.trajectory.as_ref().ok_or_else(|| ServiceError::missing(&name))?;
            entries.push((j.name.clone(), trajectory(t, &name)?));
        }
        let start_time_s = sim.animate(entries).map_err(|e| indexed("joints", e))?;
        Ok(Response::new(AnimateResponse { start_time_s }))
    }
}
