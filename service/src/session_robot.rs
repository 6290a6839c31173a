//! The session's robot side: grasps, plans and execution on the planner service, the
//! controlling supervisor's heartbeats, the part tracked while it moves, and, on the
//! simulated busy box, the simulated contact (which mechanism the closing fingers hold).
//!
//! Everything here goes through `surrogate.v1.PlannerService` as any other client would;
//! the world model hears of each result as an [`Update`].

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use nalgebra::{Isometry3, Matrix3, Point3 as NPoint3, Vector3 as NVector3};
use surrogate_proto::convert::{decode_transform, encode_points};
use surrogate_proto::v1::planner_service_client::PlannerServiceClient;
use surrogate_proto::v1::{self as pb, ExecutionState, TrackSegmentRequest};
use surrogate_session::{
    Affordance, EstimateSummary, GraspSummary, JointType, PlanSummary, Progress, Update, WorldState,
};
use tokio_stream::StreamExt as _;
use tonic::transport::{Channel, Endpoint};

use crate::affordance;
use crate::error::ServiceError;
use crate::frames::Payload;
use crate::frames::wire;
use crate::session_api::{SessionApi, status_to_error};
use surrogate_compute::Kernels as _;

/// Base frame name on the wire (our PR2's planning base).
const BASE_FRAME_ID: &str = "base_link";
/// The scene cloud takes every 4th pixel each way (19,200 points at 640x480): the
/// planner's distance field has 2 cm cells, so more points buy nothing.
const SCENE_STRIDE: usize = 4;
/// The grasp region: points this close to the affordance's grasp point, on the segment
/// or standing out of its plane towards the camera by this much (handles, knobs).
const GRASP_REGION_RADIUS_M: f64 = 0.06;
const PROTRUSION_MIN_M: f64 = 0.005;
const PROTRUSION_MAX_M: f64 = 0.06;
const MIN_REGION_POINTS: usize = 30;
/// A handle: its long axis at least this many times its width (principal spreads).
const HANDLE_ASPECT: f64 = 2.0;
/// Grasp candidates asked of the planner, and how many the robot tries to reach.
const MAX_GRASPS: u32 = 60;
const MAX_GRASP_TRIES: usize = 16;
/// RRT-Connect extensions of one grasp's approach plan.
const APPROACH_RRT_ITERATIONS: u32 = 4000;
/// The robot's pick stops after this many candidates in a row that reach no more than
/// [`GRASP_GAIN`] beyond the best so far, once the best reaches [`NEARLY_ALL_OF_THE_GOAL`].
const GRASP_TRIES_WITHOUT_GAIN: usize = 5;
const GRASP_GAIN: f64 = 0.02;
const NEARLY_ALL_OF_THE_GOAL: f64 = 0.95;
/// A candidate's rank: quality minus this per metre from the affordance's grasp point
/// (the supervisor's grasp point steers the robot's pick).
const GRASP_DISTANCE_PENALTY_PER_M: f64 = 4.0;
/// Planning budgets and speeds: the approach at half speed, the motion with the part slower.
const PLANNING_TIME_S: f64 = 4.0;
const APPROACH_VELOCITY_SCALE: f64 = 1.0;
const MOTION_VELOCITY_SCALE: f64 = 0.5;
/// The motion with the part moves the tool at most this fast on average: about 3 mm a frame
/// at 15 Hz, which the tracker follows (it loses a part moving 20 mm a frame).
const MAX_MOTION_TOOL_SPEED_M_PER_S: f64 = 0.05;
/// How long the part is still tracked after the motion, while the hand holds it there.
const TRACK_AFTER_MOTION: std::time::Duration = std::time::Duration::from_millis(400);

/// After the motion the gripper opens and backs off this far along its approach axis.
const RETREAT_M: f64 = 0.10;
/// Progress reaches the world model (and its journal) at most this often.
const PROGRESS_PERIOD_S: f64 = 0.25;
/// A simulated grasp holds the mechanism whose moving part is this close to the tool centre.
const CONTACT_RADIUS_M: f64 = 0.03;
const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// A stored plan on the planner, and what the session needs of it.
#[derive(Debug, Clone)]
struct Planned {
    plan_id: u64,
    duration_s: f64,
    waypoints: u32,
    end_positions: Vec<f64>,
    /// The joint path, subsampled to at most [`MAX_PATH_POINTS`] (for the views).
    path: Vec<Vec<f64>>,
}

/// Joint waypoints per stage shown to the views.
const MAX_PATH_POINTS: usize = 100;

#[derive(Debug, Default)]
struct LinkState {
    /// The last PlanGrasps answer, in the planner's order (its indices).
    grasps: Vec<pb::GraspCandidate>,
    /// What the fingers of those grasps may touch, base frame.
    region: Vec<NPoint3<f64>>,
    /// The approach to a grasp: (grasp index, plan).
    approach: Option<(usize, Planned)>,
    /// The previewed affordance motion and the retreat after it.
    motion: Option<Planned>,
    retreat: Option<Planned>,
    /// The task's execution, so a new one never overlaps it.
    execution: Option<tokio::task::JoinHandle<()>>,
    /// The mechanism a teleoperated grasp holds, while it holds.
    teleop_held: Option<String>,
}

/// The connection to the planner service; cheap to clone.
#[derive(Debug, Clone)]
pub struct RobotLink {
    client: PlannerServiceClient<Channel>,
    state: Arc<Mutex<LinkState>>,
}

impl RobotLink {
    /// Connects on first use, so the planner may start after the service.
    pub fn connect_lazy(url: &str) -> Result<Self, ServiceError> {
        let endpoint = Endpoint::from_shared(url.to_string())
            .map_err(|e| ServiceError::invalid("planner", format!("{url}: {e}")))?
            .connect_timeout(Duration::from_secs(5))
            .tcp_nodelay(true);
        let client = PlannerServiceClient::new(endpoint.connect_lazy())
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES);
        Ok(Self { client, state: Arc::default() })
    }

    fn client(&self) -> PlannerServiceClient<Channel> {
        self.client.clone()
    }

    fn lock(&self) -> MutexGuard<'_, LinkState> {
        // Fields are replaced whole: a panic elsewhere leaves nothing half-written.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The planner's robot (with its URDF) and its joint-state stream, for drawing the arm.
    pub async fn watch(
        &self,
        max_rate_hz: f64,
    ) -> Result<(pb::GetRobotResponse, tonic::Streaming<pb::StreamJointStatesResponse>), ServiceError> {
        let mut client = self.client();
        let robot = client.get_robot(pb::GetRobotRequest {}).await.map_err(status_to_error)?.into_inner();
        let states = client
            .stream_joint_states(pb::StreamJointStatesRequest { max_rate_hz })
            .await
            .map_err(status_to_error)?
            .into_inner();
        Ok((robot, states))
    }

    /// Forwards one heartbeat; answers the planner's timeout.
    pub async fn heartbeat(&self) -> Result<u32, ServiceError> {
        let r = self.client().heartbeat(pb::HeartbeatRequest {}).await.map_err(status_to_error)?;
        Ok(r.into_inner().timeout_ms)
    }

    pub async fn pause(&self) -> Result<(), ServiceError> {
        self.client().pause(pb::PauseRequest {}).await.map_err(status_to_error)?;
        Ok(())
    }

    pub async fn resume(&self) -> Result<(), ServiceError> {
        self.client().resume(pb::ResumeRequest {}).await.map_err(status_to_error)?;
        Ok(())
    }

    /// Cancels whatever the planner still runs (after a restart this process cannot know)
    /// and waits until the arm has stopped.
    pub async fn stop_all(&self) -> Result<(), ServiceError> {
        for _ in 0..100 {
            match self.client().cancel(pb::CancelRequest {}).await {
                Ok(r) => {
                    let state = ExecutionState::try_from(r.into_inner().state).unwrap_or(ExecutionState::Unspecified);
                    if !matches!(state, ExecutionState::Canceling | ExecutionState::Executing) {
                        return Ok(());
                    }
                }
                // Nothing to cancel: nothing moves.
                Err(s) if s.code() == tonic::Code::FailedPrecondition => return Ok(()),
                Err(s) => return Err(status_to_error(s)),
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        Err(ServiceError::Task("the arm did not stop within 5 s of a cancel".into()))
    }

    /// One joint step (teleoperation); answers when the move has ended.
    pub async fn jog(
        &self,
        joint: u32,
        delta: f64,
        mechanism: Option<pb::HeldMechanism>,
    ) -> Result<pb::JogResponse, ServiceError> {
        let req = pb::JogRequest { joint_index: joint, delta, velocity_scale: 0.0, mechanism };
        Ok(self.client().jog(req).await.map_err(status_to_error)?.into_inner())
    }

    /// Stops the arm if it moves; nothing to cancel is no error.
    pub async fn cancel(&self) -> Result<(), ServiceError> {
        match self.client().cancel(pb::CancelRequest {}).await {
            Ok(_) => Ok(()),
            Err(s) if s.code() == tonic::Code::FailedPrecondition => Ok(()),
            Err(s) => Err(status_to_error(s)),
        }
    }

    fn forget_plans(&self) {
        let mut st = self.lock();
        st.approach = None;
        st.motion = None;
        st.retreat = None;
    }
}

fn pbv(v: NVector3<f64>) -> pb::Vector3 {
    wire::vector3(v.into())
}

/// A pose from the planner (well formed by construction; absent or invalid: identity).
fn isometry(t: Option<&pb::Transform>) -> Isometry3<f64> {
    t.and_then(|t| decode_transform(t, "pose").ok()).unwrap_or_else(Isometry3::identity)
}

/// The tool path's length over the trajectory's duration; 0 without either.
fn mean_tool_speed_m_per_s(r: &pb::PreviewResponse) -> f64 {
    let duration_s = r.trajectory.as_ref().map_or(0.0, |t| t.duration_s);
    let points: Vec<NVector3<f64>> = r.tool_path.iter().map(|t| isometry(Some(t)).translation.vector).collect();
    let length_m: f64 = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    if duration_s > 0.0 { length_m / duration_s } else { 0.0 }
}

fn planned(plan_id: u64, t: Option<&pb::PlannedTrajectory>) -> Planned {
    let (duration_s, waypoints, end) = t.map_or((0.0, 0, Vec::new()), |t| {
        (t.duration_s, t.points.len() as u32, t.points.last().map(|p| p.positions.clone()).unwrap_or_default())
    });
    let points = t.map_or(&[][..], |t| &t.points[..]);
    let step = points.len().div_ceil(MAX_PATH_POINTS).max(1);
    let mut path: Vec<Vec<f64>> = points.iter().step_by(step).map(|p| p.positions.clone()).collect();
    if points.len() > 1 && !(points.len() - 1).is_multiple_of(step) {
        path.push(end.clone());
    }
    Planned { plan_id, duration_s, waypoints, end_positions: end, path }
}

/// A segment's plane, from one principal-axes decomposition of its points.
struct SegmentPlane {
    centroid: NVector3<f64>,
    /// Unit, the smallest principal direction, pointing at the eye.
    normal: NVector3<f64>,
    /// Whether the points lie about that plane ([`FACE_FLATNESS_MAX`]).
    face: bool,
}

/// The plane of a point set seen from `eye`; None with fewer than three points.
fn segment_plane(points: &[NPoint3<f64>], eye: &NPoint3<f64>) -> Option<SegmentPlane> {
    if points.len() < 3 {
        return None;
    }
    let (c, eig) = spread(points);
    let i = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(i).into_owned();
    let n = if n.dot(&(eye.coords - c)) < 0.0 { -n } else { n };
    let v = sorted_variances(&eig);
    (n.norm() > 0.5).then(|| SegmentPlane {
        centroid: c,
        normal: n.normalize(),
        face: v[0] <= FACE_FLATNESS_MAX * v[1],
    })
}

/// What the hand closes on (grasp candidates come from `points`, whose plane has `normal`)
/// and what its fingers may touch doing so.
struct GraspRegion {
    points: Vec<NPoint3<f64>>,
    normal: NVector3<f64>,
    touchable: Vec<NPoint3<f64>>,
}

/// A simulated mechanism as held now: its true joint, value and limits.
fn held_now(m: &surrogate_sim::Mechanism) -> pb::HeldMechanism {
    let (origin, axis) = m.axis_in_base();
    pb::HeldMechanism {
        name: m.name.clone(),
        initial_value: m.joint.value,
        lower: m.joint.lower,
        upper: m.joint.upper,
        joint_axis_origin: Some(pbv(origin.coords)),
        joint_axis_direction: Some(pbv(axis.into_inner())),
        joint_revolute: m.joint.kind == surrogate_sim::JointKind::Revolute,
    }
}

/// The centroid of a point set and the eigen decomposition of its scatter matrix.
fn spread(points: &[NPoint3<f64>]) -> (NVector3<f64>, nalgebra::SymmetricEigen<f64, nalgebra::U3>) {
    let c = points.iter().fold(NVector3::zeros(), |a, p| a + p.coords) / points.len().max(1) as f64;
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p.coords - c;
        a + d * d.transpose()
    });
    (c, cov.symmetric_eigen())
}

/// A segment is a face, that a handle can stand out of, when its spread along its normal is
/// at most this share of its spread along its second axis (variances). The busy box's faces
/// measure 0.0008-0.08; the tiles the manual supervisor paints over a valve's rim 0.53-0.68:
/// two directions fit those about equally well, and the least one turned by 150 degrees from
/// one frame to the next (1 run in 12), leaving no grasp that turned the wheel.
const FACE_FLATNESS_MAX: f64 = 0.25;

/// The variances along the principal axes, least first.
fn sorted_variances(eig: &nalgebra::SymmetricEigen<f64, nalgebra::U3>) -> [f64; 3] {
    let mut v = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
    v.sort_by(f64::total_cmp);
    v
}

/// For a segment that is no face, the surface the hand meets at a revolute part's grasp point:
/// the rim's outside, away from the axis (the direction the least spread gave in the runs
/// that worked). None when the point is on the axis or the joint is not revolute.
fn radial_normal(a: &Affordance) -> Option<NVector3<f64>> {
    if a.joint != JointType::Revolute {
        return None;
    }
    let axis = NVector3::from(a.axis_direction).try_normalize(1e-9)?;
    let out = NVector3::from(a.grasp_point_m) - NVector3::from(a.axis_point_m);
    (out - axis * out.dot(&axis)).try_normalize(0.01)
}

/// A point set much longer than it is wide (a bar, not a knob).
fn elongated(points: &[NPoint3<f64>]) -> bool {
    let v = sorted_variances(&spread(points).1);
    v[1] > 0.0 && (v[2] / v[1]).sqrt() >= HANDLE_ASPECT
}

/// The motion the affordance asks for, signed so the part first moves along the force.
fn motion_of(a: &Affordance) -> pb::preview_request::Motion {
    let axis = NVector3::from(a.axis_direction);
    let force = NVector3::from(a.force_direction);
    match a.joint {
        JointType::Revolute => {
            let lever = NVector3::from(a.grasp_point_m) - NVector3::from(a.axis_point_m);
            // A positive angle about the axis, turned so the grasp point starts along the force.
            let axis = if axis.cross(&lever).dot(&force) < 0.0 { -axis } else { axis };
            pb::preview_request::Motion::Revolute(pb::RevoluteMotion {
                axis_origin: Some(pbv(NVector3::from(a.axis_point_m))),
                axis_direction: Some(pbv(axis)),
                angle_rad: a.goal.abs(),
            })
        }
        JointType::Prismatic => {
            let dir = if axis.dot(&force) < 0.0 { -axis } else { axis };
            pb::preview_request::Motion::Prismatic(pb::PrismaticMotion {
                axis_direction: Some(pbv(dir)),
                distance_m: a.goal.abs(),
            })
        }
    }
}

impl SessionApi {
    fn robot(&self) -> Result<&RobotLink, ServiceError> {
        self.robot.as_ref().ok_or_else(|| {
            ServiceError::FailedPrecondition("no planner service is connected (serve --planner URL)".into())
        })
    }

    /// The accepted segment's points and the camera's position, in the base frame.
    fn segment_in_base(&self, state: &WorldState) -> Result<(Vec<NPoint3<f64>>, NPoint3<f64>), ServiceError> {
        let id = state
            .selection_id
            .ok_or_else(|| ServiceError::FailedPrecondition("no selection: the segment is gone".into()))?;
        let s = self.perception.sessions().get(id)?;
        let s = affordance::lock(&s);
        let base_from_camera = s.frame.base_from_camera.ok_or_else(|| {
            ServiceError::FailedPrecondition(format!(
                "frame {} has no base_from_camera: the planner needs the segment in the robot's base frame",
                s.frame.id
            ))
        })?;
        let indices = affordance::segment_indices(&s, state.suggestions.is_empty(), id)?;
        let points = points_in_base(&base_from_camera, &s.cloud.points, &indices);
        Ok((points, NPoint3::from(base_from_camera.translation.vector)))
    }

    /// What the fingers should close on: the frozen frame's points within
    /// [`GRASP_REGION_RADIUS_M`] of the affordance's grasp point that are on the segment or
    /// stand out of its plane towards the camera (a drawer's handle, a knob); with too few,
    /// the whole segment. Also the segment plane's normal (towards the camera); for a segment
    /// that is no face, grasped on a revolute part, the direction from the axis to the point.
    fn grasp_region_in_base(&self, state: &WorldState) -> Result<GraspRegion, ServiceError> {
        let (segment, eye) = self.segment_in_base(state)?;
        let SegmentPlane { centroid, normal, face } = segment_plane(&segment, &eye)
            .ok_or_else(|| ServiceError::FailedPrecondition("the segment has too few points for grasps".into()))?;
        let Some(grasp) = state.affordance.map(|a| NPoint3::from(a.grasp_point_m)) else {
            return Ok(GraspRegion { touchable: segment.clone(), points: segment, normal });
        };
        let normal = match state.affordance.as_ref().filter(|_| !face) {
            Some(a) => radial_normal(a).unwrap_or(normal),
            None => normal,
        };
        let id = state.selection_id.unwrap_or_default();
        let s = self.perception.sessions().get(id)?;
        let s = affordance::lock(&s);
        let Some(base_from_camera) = s.frame.base_from_camera else {
            return Ok(GraspRegion { touchable: segment.clone(), points: segment, normal });
        };
        let on_segment: std::collections::HashSet<u32> =
            affordance::segment_indices(&s, state.suggestions.is_empty(), id)?.into_iter().collect();
        let camera_from_base = base_from_camera.inverse();
        let g_cam = camera_from_base * grasp;
        let r2 = GRASP_REGION_RADIUS_M * GRASP_REGION_RADIUS_M;
        let (mut region, mut protruding, mut ball) = (Vec::new(), Vec::new(), Vec::new());
        for (i, p) in s.cloud.points.iter().enumerate() {
            let p = NPoint3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            if !p.coords.iter().all(|c| c.is_finite()) || (p - g_cam).norm_squared() > r2 {
                continue;
            }
            let p = base_from_camera * p;
            ball.push(p);
            let height = (p.coords - centroid).dot(&normal);
            if (PROTRUSION_MIN_M..PROTRUSION_MAX_M).contains(&height) {
                protruding.push(p);
            } else if on_segment.contains(&(i as u32)) {
                region.push(p);
            }
        }
        // A bar standing out of the face at the grasp point (a handle) is what the hand
        // takes; else the face around the point; else the whole segment.
        // The fingers may touch the segment and whatever is within reach of the grasp point
        // (a box's sides as the fingers straddle its top); the other links may not.
        let mut touchable = segment.clone();
        touchable.extend(ball);
        let points = if face && protruding.len() >= MIN_REGION_POINTS && elongated(&protruding) {
            protruding
        } else {
            region.extend(protruding);
            if region.len() < MIN_REGION_POINTS { segment } else { region }
        };
        Ok(GraspRegion { points, normal, touchable })
    }

    /// The latest frame as the planner's collision scene, base frame.
    async fn scene_in_base(&self, segment: &[NPoint3<f64>]) -> Result<pb::CollisionScene, ServiceError> {
        let frame = self
            .perception
            .frames()?
            .latest()
            .ok_or_else(|| ServiceError::FailedPrecondition("no frame yet for the collision scene".into()))?;
        let base_from_camera = frame
            .base_from_camera
            .ok_or_else(|| ServiceError::FailedPrecondition(format!("frame {} has no base_from_camera", frame.id)))?;
        let Payload::Rgbd { intrinsics, depth, .. } = &frame.payload else {
            return Err(ServiceError::FailedPrecondition("the collision scene needs a depth frame".into()));
        };
        let (intrinsics, depth) = (*intrinsics, depth.clone());
        let cloud = self
            .perception
            .blocking(move |engine| Ok(engine.unproject(&depth, &intrinsics)?))
            .await
            .map_err(status_to_error)?;
        let width = cloud.width as usize;
        let points: Vec<[f32; 3]> = cloud
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| (i % width).is_multiple_of(SCENE_STRIDE) && (i / width).is_multiple_of(SCENE_STRIDE))
            .filter_map(|(_, p)| point_in_base(&base_from_camera, p))
            .map(|q| wire_point(&q))
            .collect();
        let seg: Vec<[f32; 3]> = segment.iter().map(wire_point).collect();
        Ok(pb::CollisionScene {
            cloud: Some(encode_points(points.len() as u32, 1, &points, BASE_FRAME_ID, Some(frame.timestamp))),
            // Nothing the fingers may touch (a stow): everything is an obstacle.
            segment: (!seg.is_empty())
                .then(|| encode_points(seg.len() as u32, 1, &seg, BASE_FRAME_ID, Some(frame.timestamp))),
            table: None,
        })
    }

    /// Grasp candidates for the accepted segment.
    pub(crate) async fn plan_grasps(&self) -> Result<(), ServiceError> {
        let robot = self.robot()?.clone();
        let state = self.session.snapshot();
        let GraspRegion { points: segment, normal, touchable } = self.grasp_region_in_base(&state)?;
        let seg: Vec<[f32; 3]> = segment.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
        // Reach is checked against the scene the approaches will be planned in.
        let scene = self.scene_in_base(&touchable).await?;
        let req = pb::PlanGraspsRequest {
            segment: Some(encode_points(seg.len() as u32, 1, &seg, BASE_FRAME_ID, None)),
            plane_normal: Some(pbv(normal)),
            support: None,
            max_grasps: MAX_GRASPS,
            check_reach: true,
            scene: Some(scene),
        };
        let grasps = robot.client().plan_grasps(req).await.map_err(status_to_error)?.into_inner().grasps;
        let centroid = segment.iter().fold(NVector3::zeros(), |a, p| a + p.coords) / segment.len().max(1) as f64;
        tracing::info!(
            points = segment.len(),
            centroid = ?centroid.as_slice(),
            normal = ?normal.as_slice(),
            grasps = grasps.len(),
            reachable = grasps.iter().filter(|g| g.reachable).count(),
            "grasp candidates"
        );
        for g in &grasps {
            let tool = isometry(g.base_from_tool.as_ref());
            tracing::debug!(
                index = g.index,
                quality = g.quality,
                reachable = g.reachable,
                why = %g.unreachable_reason,
                family = %g.family,
                at = ?tool.translation.vector.as_slice(),
                approach = ?(tool.rotation * NVector3::x()).as_slice(),
                "grasp"
            );
        }
        let summary = grasps
            .iter()
            .map(|g| {
                let tool = isometry(g.base_from_tool.as_ref());
                let x = tool.rotation * NVector3::x();
                GraspSummary {
                    quality: g.quality,
                    reason: g.reason.clone(),
                    position_m: tool.translation.vector.into(),
                    approach: x.into(),
                    reachable: g.reachable,
                    unreachable_reason: g.unreachable_reason.clone(),
                }
            })
            .collect();
        {
            let mut st = robot.lock();
            st.grasps = grasps;
            st.region = touchable;
            st.approach = None;
            st.motion = None;
        }
        self.session.update(&Update::Grasps(summary))?;
        Ok(())
    }

    /// Plans the approach to grasp `index` from where the arm is.
    async fn plan_approach(&self, index: usize) -> Result<Planned, ServiceError> {
        let robot = self.robot()?.clone();
        // What the fingers may touch is kept apart from the obstacles.
        let segment = robot.lock().region.clone();
        let scene = self.scene_in_base(&segment).await?;
        let req = pb::PlanRequest {
            start_positions: Vec::new(),
            goal: Some(pb::plan_request::Goal::Grasp(pb::GraspGoal { index: index as u32, auto: false })),
            scene: Some(scene),
            seed: 1 + index as u64,
            planning_time_s: PLANNING_TIME_S,
            velocity_scale: APPROACH_VELOCITY_SCALE,
            // A feasible approach connects in a few hundred extensions; a candidate whose
            // pre-grasp is boxed in would spend the whole default search (about 4 s) failing.
            max_iterations: APPROACH_RRT_ITERATIONS,
        };
        let r = robot.client().plan(req).await.map_err(status_to_error)?.into_inner();
        Ok(planned(r.plan_id, r.trajectory.as_ref()))
    }

    /// The robot's pick: the best-ranked candidate it can reach.
    pub(crate) async fn pick_grasp(&self) -> Result<(), ServiceError> {
        let robot = self.robot()?.clone();
        let state = self.session.snapshot();
        let target = state.affordance.map(|a| NVector3::from(a.grasp_point_m));
        let mut order: Vec<(usize, f64)> = robot
            .lock()
            .grasps
            .iter()
            .enumerate()
            // Out of the arm's reach: not worth planning for.
            .filter(|(_, g)| g.reachable)
            .map(|(i, g)| {
                let at = isometry(g.base_from_tool.as_ref()).translation.vector;
                let d = target.map_or(0.0, |t| (at - t).norm());
                (i, g.quality - GRASP_DISTANCE_PENALTY_PER_M * d)
            })
            .collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        let Some(affordance) = state.affordance else {
            return Err(ServiceError::FailedPrecondition("no affordance".into()));
        };
        // Picking again (a new goal): the grasp in hand is tried first, its approach as planned.
        let mut held = robot.lock().approach.clone();
        if let Some((i, _)) = &held
            && let Some(k) = order.iter().position(|(j, _)| j == i)
        {
            let first = order.remove(k);
            order.insert(0, first);
        }
        // A grasp is only as good as the motion it allows: the first whose approach plans
        // and whose motion reaches the whole goal wins; failing that, the one that gets furthest.
        let mut last = None;
        let mut best: Option<(usize, Planned, f64)> = None;
        let mut without_gain = 0;
        for &(i, _) in order.iter().take(MAX_GRASP_TRIES) {
            // Past the best few, candidates rarely beat a plan that reaches nearly all of the
            // goal: when several in a row have not, the robot takes it (each try plans an
            // approach, up to half a second). Short of that it goes on looking: a lever's
            // candidates reached 38-53% of 45 degrees, in no order of their quality.
            if best.as_ref().is_some_and(|b| b.2 >= NEARLY_ALL_OF_THE_GOAL) && without_gain >= GRASP_TRIES_WITHOUT_GAIN
            {
                break;
            }
            let t0 = std::time::Instant::now();
            let cached = held.take_if(|(j, _)| *j == i).map(|(_, p)| p);
            let approach = match cached {
                Some(p) => p,
                None => match self.plan_approach(i).await {
                    Ok(p) => p,
                    Err(e) => {
                        tracing::debug!(grasp = i, error = %e, elapsed_s = t0.elapsed().as_secs_f64(), "grasp approach failed");
                        last = Some(e);
                        continue;
                    }
                },
            };
            let fraction = match self.motion_preview(&robot, i, &approach, &affordance).await {
                Ok(r) => r.reachable_fraction,
                Err(e) => {
                    last = Some(e);
                    continue;
                }
            };
            tracing::debug!(grasp = i, fraction, goal = affordance.goal, "grasp tried");
            if best.as_ref().is_none_or(|b| fraction > b.2 + GRASP_GAIN) {
                best = Some((i, approach, fraction));
                without_gain = 0;
            } else {
                without_gain += 1;
            }
            if fraction >= 1.0 {
                break;
            }
        }
        let Some((i, approach, _)) = best else {
            return Err(ServiceError::FailedPrecondition(if order.is_empty() {
                // Nothing was planned: the reach check's own reason is all there is to say.
                let guard = robot.lock();
                let why = guard.grasps.iter().map(|g| g.unreachable_reason.as_str()).find(|r| !r.is_empty());
                match guard.grasps.len() {
                    0 => "the grasp planner found no grasp on the segment".to_string(),
                    n => format!(
                        "none of the {n} grasp candidates is within the arm's reach{}",
                        why.map(|w| format!(" (the best: {w})")).unwrap_or_default()
                    ),
                }
            } else {
                format!(
                    "none of the {} best grasps is reachable{}",
                    order.len().min(MAX_GRASP_TRIES),
                    last.map(|e| format!(": {e}")).unwrap_or_default()
                )
            }));
        };
        robot.lock().approach = Some((i, approach));
        self.session.update(&Update::GraspPicked(i))?;
        Ok(())
    }

    /// The affordance motion from the end of `approach` (grasp `index`), as the planner
    /// previews it (stored there for Execute).
    async fn motion_preview(
        &self,
        robot: &RobotLink,
        index: usize,
        approach: &Planned,
        affordance: &Affordance,
    ) -> Result<pb::PreviewResponse, ServiceError> {
        let grasp = robot.lock().grasps.get(index).cloned().ok_or_else(|| {
            ServiceError::FailedPrecondition(format!("grasp {index} is no longer on the planner: plan grasps again"))
        })?;
        let tool = isometry(grasp.base_from_tool.as_ref());
        let grasp_point = tool.translation.vector;
        let held = self.simulated_contact(&NPoint3::from(grasp_point));
        let mut req = pb::PreviewRequest {
            grasp_positions: approach.end_positions.clone(),
            plan_id: approach.plan_id,
            grasp_point: Some(pbv(grasp_point)),
            force_direction: Some(pbv(NVector3::from(affordance.force_direction))),
            motion: Some(motion_of(affordance)),
            velocity_scale: MOTION_VELOCITY_SCALE,
            mechanism: held,
        };
        let mut r = robot.client().preview(req.clone()).await.map_err(status_to_error)?.into_inner();
        // Slow enough for the tracker to follow the part (the joint from the motion is the
        // robot's check on the axis): the joint-space scale gave a lift of 8 cm in 0.5 s,
        // 20 mm a frame at its peak at 15 Hz, and the track was lost or had 4 poses.
        for _ in 0..2 {
            let speed = mean_tool_speed_m_per_s(&r);
            if !speed.is_finite() || speed <= 1.1 * MAX_MOTION_TOOL_SPEED_M_PER_S {
                break;
            }
            req.velocity_scale = (req.velocity_scale * MAX_MOTION_TOOL_SPEED_M_PER_S / speed).max(0.02);
            r = robot.client().preview(req.clone()).await.map_err(status_to_error)?.into_inner();
        }
        Ok(r)
    }

    /// The approach (planned now unless it is for this grasp already), the affordance motion
    /// from the grasp, and the retreat after it; the world model gets the summary.
    pub(crate) async fn preview(&self) -> Result<(), ServiceError> {
        let robot = self.robot()?.clone();
        let state = self.session.snapshot();
        let index = state.chosen_grasp.ok_or_else(|| ServiceError::FailedPrecondition("no grasp chosen".into()))?;
        let affordance = state.affordance.ok_or_else(|| ServiceError::FailedPrecondition("no affordance".into()))?;
        let cached = robot.lock().approach.clone().filter(|(i, _)| *i == index).map(|(_, p)| p);
        let approach = match cached {
            Some(p) => p,
            None => {
                let p = self.plan_approach(index).await?;
                robot.lock().approach = Some((index, p.clone()));
                p
            }
        };
        let r = self.motion_preview(&robot, index, &approach, &affordance).await?;
        let tool = robot.lock().grasps.get(index).map(|g| isometry(g.base_from_tool.as_ref())).unwrap_or_default();
        let motion = planned(r.plan_id, r.trajectory.as_ref());
        let tool_path: Vec<[f64; 3]> =
            r.tool_path.iter().map(|t| isometry(Some(t)).translation.vector.into()).collect();
        // Back off along the approach axis from where the motion ends (no part held).
        let end_tool = r.tool_path.last().map(|t| isometry(Some(t))).unwrap_or(tool);
        let back = -(end_tool.rotation * NVector3::x());
        let retreat_req = pb::PreviewRequest {
            grasp_positions: motion.end_positions.clone(),
            plan_id: 0,
            grasp_point: Some(pbv(end_tool.translation.vector)),
            force_direction: Some(pbv(back)),
            motion: Some(pb::preview_request::Motion::Prismatic(pb::PrismaticMotion {
                axis_direction: Some(pbv(back)),
                distance_m: RETREAT_M,
            })),
            velocity_scale: APPROACH_VELOCITY_SCALE,
            mechanism: None,
        };
        let retreat = match robot.client().preview(retreat_req).await {
            Ok(r) if r.get_ref().reachable_fraction > 0.0 => {
                let r = r.into_inner();
                Some(planned(r.plan_id, r.trajectory.as_ref()))
            }
            // The gripper stays where the motion ended; the next plan starts from there.
            _ => None,
        };
        {
            let mut st = robot.lock();
            st.motion = Some(motion.clone());
            st.retreat = retreat;
        }
        let mut reason = String::new();
        if r.reachable_fraction < 1.0 {
            reason = format!(" (stops early: {})", r.stop_reason);
        }
        tracing::info!(grasp = index, reachable = r.reachable_fraction, achieved = r.achieved, "previewed{reason}");
        self.session.update(&Update::Planned(PlanSummary {
            waypoints: approach.waypoints + motion.waypoints,
            duration_s: approach.duration_s + motion.duration_s,
            reachable_fraction: r.reachable_fraction,
            tool_path_m: tool_path,
            grasp_waypoint: approach.path.len() as u32,
            joint_path: approach.path.iter().chain(&motion.path).cloned().collect(),
        }))?;
        Ok(())
    }

    /// A teleoperated joint step; holding, the simulated part under the gripper follows.
    pub(crate) async fn jog(&self, joint: u32, delta: f64, holding_at: Option<[f64; 3]>) -> Result<(), ServiceError> {
        let robot = self.robot()?.clone();
        let held = self.teleop_contact(holding_at);
        let r = robot.jog(joint, delta, held).await?;
        let state = ExecutionState::try_from(r.state).unwrap_or(ExecutionState::Unspecified);
        if state != ExecutionState::Succeeded {
            return Err(ServiceError::Task(format!("jog ended {state:?}: {}", r.message)));
        }
        Ok(())
    }

    /// On the simulated busy box, the mechanism the fingers would hold at `tool_centre`,
    /// with its true joint: the simulator's stand-in for contact physics. A real robot
    /// (or a replayed scene) has none: the part moves by itself when pushed.
    fn simulated_contact(&self, tool_centre: &NPoint3<f64>) -> Option<pb::HeldMechanism> {
        let sim = self.sim.as_ref()?;
        let (scene, _, _) = sim.snapshot();
        let m = scene
            .mechanisms
            .iter()
            .map(|m| (m, m.moving_parts_distance_m(tool_centre)))
            .filter(|(_, d)| *d <= CONTACT_RADIUS_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        Some(held_now(m))
    }

    /// The mechanism a teleoperated grasp holds: found at the first held step, kept while
    /// the operator keeps holding (the part moves away from where he first closed the hand).
    fn teleop_contact(&self, holding_at: Option<[f64; 3]>) -> Option<pb::HeldMechanism> {
        let robot = self.robot.as_ref()?;
        let Some(p) = holding_at else {
            robot.lock().teleop_held = None;
            return None;
        };
        let name = robot.lock().teleop_held.clone();
        let held = match name {
            Some(name) => {
                let (scene, _, _) = self.sim.as_ref()?.snapshot();
                scene.mechanism(&name).map(held_now)
            }
            None => self.simulated_contact(&NPoint3::from(p)),
        };
        robot.lock().teleop_held = held.as_ref().map(|h| h.name.clone());
        held
    }

    /// The arm to its rest configuration (the planner's home): whatever the planner still
    /// holds stops, then a collision-free plan from the live cloud, followed to its end. A
    /// heartbeat stop ends the stow (cancelled, not held for a Resume). Answers how it went.
    pub(crate) async fn stow(&self) -> Result<String, ServiceError> {
        let robot = self.robot()?.clone();
        robot.stop_all().await?;
        robot.forget_plans();
        let home = robot.client().get_robot(pb::GetRobotRequest {}).await.map_err(status_to_error)?.into_inner();
        let scene = self.scene_in_base(&[]).await?;
        let req = pb::PlanRequest {
            start_positions: Vec::new(),
            goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: home.home_positions })),
            scene: Some(scene),
            seed: 1,
            planning_time_s: PLANNING_TIME_S,
            velocity_scale: APPROACH_VELOCITY_SCALE,
            max_iterations: 0,
        };
        let r = robot.client().plan(req).await.map_err(status_to_error)?.into_inner();
        let plan = planned(r.plan_id, r.trajectory.as_ref());
        let mut stream = robot
            .client()
            .execute(pb::ExecuteRequest { plan_id: plan.plan_id })
            .await
            .map_err(status_to_error)?
            .into_inner();
        loop {
            let msg = match stream.next().await {
                Some(Ok(m)) => m,
                Some(Err(s)) => return Err(ServiceError::Task(format!("execution stream failed: {}", s.message()))),
                None => return Err(ServiceError::Task("execution stream ended early".into())),
            };
            match ExecutionState::try_from(msg.state).unwrap_or(ExecutionState::Unspecified) {
                ExecutionState::Succeeded => return Ok(format!("{:.1} s to the rest configuration", plan.duration_s)),
                ExecutionState::Canceled => return Err(ServiceError::Task("cancelled".into())),
                ExecutionState::Aborted => return Err(ServiceError::Task(format!("aborted: {}", msg.message))),
                ExecutionState::StoppingHeartbeat | ExecutionState::StoppedHeartbeat => {
                    robot.cancel().await?;
                    return Err(ServiceError::Task(format!("stopped: {}", msg.message)));
                }
                _ => {}
            }
        }
    }

    /// Starts the previewed plan: approach, the motion with the part, retreat. Returns at
    /// once; progress, stops and the end reach the world model as updates.
    pub(crate) async fn execute(&self) -> Result<(), ServiceError> {
        let robot = self.robot()?.clone();
        let (approach, motion, retreat) = {
            let st = robot.lock();
            let approach = st.approach.clone().map(|(_, p)| p);
            (approach, st.motion.clone(), st.retreat.clone())
        };
        let (Some(approach), Some(motion)) = (approach, motion) else {
            return Err(ServiceError::FailedPrecondition("no previewed plan on the planner: preview again".into()));
        };
        // Whatever the planner still holds of an earlier one would refuse the new plan.
        stop_previous_execution(&robot).await?;
        let this = self.clone();
        let handle = tokio::spawn(async move {
            let (success, reason) = this.run_execution(&approach, &motion, retreat.as_ref()).await;
            robot.forget_plans();
            if let Err(e) = this.session.update(&Update::Finished { success, reason }) {
                // Cancelled meanwhile: the world model has already ended the task.
                tracing::debug!("end of execution not recorded: {e}");
            }
        });
        self.robot()?.lock().execution = Some(handle);
        Ok(())
    }

    /// Runs the stages in order; the answer is (success, why).
    async fn run_execution(&self, approach: &Planned, motion: &Planned, retreat: Option<&Planned>) -> (bool, String) {
        let total_s = approach.duration_s + motion.duration_s;
        let mut done_s = 0.0;
        if let Err(why) = self.run_stage("approach", approach, done_s, total_s).await {
            return (false, why);
        }
        done_s += approach.duration_s;
        // Watch the part move: the joint from the motion is the robot's own check on the axis.
        let tracking = self.track_while_moving();
        let moved = self.run_stage("motion", motion, done_s, total_s).await;
        if moved.is_ok() && tracking.is_some() {
            // The hand still holds the part at its end pose: a few more frames of it there (a
            // 0.5 s lift at 15 Hz is only 7 frames, and the track had 3-7 poses without these).
            tokio::time::sleep(TRACK_AFTER_MOTION).await;
        }
        let estimate = match tracking {
            Some(t) => {
                t.stop.notify_one();
                t.handle.await.ok().flatten()
            }
            None => None,
        };
        if let Some(e) = estimate {
            let e = if moved.is_ok() { held_through_the_motion(e) } else { e };
            let _ = self.session.update(&Update::Estimate(e));
        }
        if let Err(why) = moved {
            return (false, why);
        }
        if let Some(r) = retreat
            && let Err(why) = self.run_stage("retreat", r, total_s, total_s + r.duration_s).await
        {
            tracing::warn!("retreat after the motion: {why}");
        }
        (true, format!("approach {:.1} s and motion {:.1} s done", approach.duration_s, motion.duration_s))
    }

    /// Ends what the planner still runs for the task (a new task replaces a paused one):
    /// the motion is cancelled and its stage stops following it.
    pub(crate) async fn end_execution(&self) -> Result<(), ServiceError> {
        let robot = self.robot()?.clone();
        if stop_previous_execution(&robot).await? {
            robot.forget_plans();
        }
        Ok(())
    }

    /// One trajectory on the planner, followed to its end.
    async fn run_stage(&self, name: &str, plan: &Planned, before_s: f64, total_s: f64) -> Result<(), String> {
        let Ok(robot) = self.robot() else { return Err("no planner".into()) };
        let mut stream = match robot.client().execute(pb::ExecuteRequest { plan_id: plan.plan_id }).await {
            Ok(s) => s.into_inner(),
            Err(s) => return Err(format!("{name}: the planner refused to execute: {}", s.message())),
        };
        let mut last_progress_s = f64::NEG_INFINITY;
        let mut halted = false;
        loop {
            let msg = match stream.next().await {
                Some(Ok(m)) => m,
                Some(Err(s)) => return Err(format!("{name}: execution stream failed: {}", s.message())),
                None => return Err(format!("{name}: execution stream ended early")),
            };
            let state = ExecutionState::try_from(msg.state).unwrap_or(ExecutionState::Unspecified);
            match state {
                ExecutionState::Executing => {
                    halted = false;
                    let t = before_s + msg.trajectory_time_s;
                    if t - last_progress_s >= PROGRESS_PERIOD_S {
                        last_progress_s = t;
                        let fraction = if total_s > 0.0 { (t / total_s).clamp(0.0, 1.0) } else { 1.0 };
                        let _ = self.session.update(&Update::Progress(Progress { fraction, time_s: t }));
                    }
                }
                ExecutionState::StoppingHeartbeat | ExecutionState::StoppedHeartbeat if !halted => {
                    halted = true;
                    let _ = self.session.update(&Update::Halted(format!("{name}: {}", msg.message)));
                }
                ExecutionState::Succeeded => return Ok(()),
                ExecutionState::Canceled => return Err(format!("{name}: cancelled")),
                ExecutionState::Aborted => return Err(format!("{name}: aborted: {}", msg.message)),
                _ => {}
            }
        }
    }

    /// Tracks the accepted segment in live frames until told to stop; the last joint
    /// estimate comes back.
    fn track_while_moving(&self) -> Option<Tracking> {
        let state = self.session.snapshot();
        let selection_id = state.selection_id?;
        let a = state.affordance?;
        let req = TrackSegmentRequest {
            selection_id,
            use_selection: state.suggestions.is_empty(),
            supervisor_axis_direction: Some(pbv(NVector3::from(a.axis_direction))),
            supervisor_axis_point: (a.joint == JointType::Revolute).then(|| pbv(NVector3::from(a.axis_point_m))),
            ..Default::default()
        };
        let stop = Arc::new(tokio::sync::Notify::new());
        let api = self.perception.clone();
        let stop_rx = Arc::clone(&stop);
        let handle = tokio::spawn(async move {
            let mut stream = affordance::track_segment(&api, req).await.ok()?;
            let mut last: Option<pb::JointEstimate> = None;
            loop {
                tokio::select! {
                    m = stream.next() => match m {
                        Some(Ok(u)) => {
                            if u.joint.is_some() { last = u.joint; }
                        }
                        _ => break,
                    },
                    () = stop_rx.notified() => break,
                }
            }
            if let Some(e) = &last {
                tracing::debug!(
                    class = e.class,
                    confidence = e.confidence,
                    samples = e.samples,
                    travel = e.travel,
                    reason = %e.reason,
                    "joint from motion at the end of the motion"
                );
            }
            last.map(|e| estimate_summary(&e))
        });
        Some(Tracking { stop, handle })
    }
}

/// Stops the execution this service started last, if there is one: its stages stop following
/// it, and whatever the planner still holds of it (paused, stopped by the watchdog) is
/// cancelled. Answers whether there was one.
async fn stop_previous_execution(robot: &RobotLink) -> Result<bool, ServiceError> {
    let old = robot.lock().execution.take();
    let Some(old) = old else { return Ok(false) };
    old.abort();
    robot.stop_all().await?;
    Ok(true)
}

struct Tracking {
    stop: Arc<tokio::sync::Notify>,
    handle: tokio::task::JoinHandle<Option<EstimateSummary>>,
}

/// The gripper held the part through the whole motion: a part that did not move is then no
/// finding about its joint. Either the grasp slipped, or the tracker cannot see the motion (a
/// wheel's rim turning about its own axis looks the same at every angle), so "rigid" becomes
/// "unknown", saying why.
fn held_through_the_motion(e: EstimateSummary) -> EstimateSummary {
    if e.class != "rigid" {
        return e;
    }
    EstimateSummary {
        class: "unknown".into(),
        axis_direction: None,
        confidence: 0.0,
        axis_difference_rad: None,
        reason:
            "the tracked part did not move while the gripper moved it: the grasp slipped, or the part looks the same \
                 all along its motion (a rim turning about its own axis)"
                .into(),
    }
}

fn estimate_summary(e: &pb::JointEstimate) -> EstimateSummary {
    let class = match pb::JointClass::try_from(e.class) {
        Ok(pb::JointClass::Rigid) => "rigid",
        Ok(pb::JointClass::Prismatic) => "prismatic",
        Ok(pb::JointClass::Revolute) => "revolute",
        _ => "unknown",
    };
    let known = class == "prismatic" || class == "revolute";
    EstimateSummary {
        class: class.to_string(),
        axis_direction: e.axis_direction.as_ref().filter(|_| known).map(|v| [v.x, v.y, v.z]),
        confidence: e.confidence,
        axis_difference_rad: known.then_some(e.supervisor_axis_error_rad),
        reason: String::new(),
    }
}

/// A camera-frame cloud point in the base frame; None where the pixel has no depth.
pub(crate) fn point_in_base(base_from_camera: &Isometry3<f64>, p: &[f32; 3]) -> Option<NPoint3<f64>> {
    p.iter()
        .all(|c| c.is_finite())
        .then(|| base_from_camera * NPoint3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
}

/// The points of a frame's cloud at `indices` that have depth, in the base frame.
pub(crate) fn points_in_base(
    base_from_camera: &Isometry3<f64>,
    cloud: &[[f32; 3]],
    indices: &[u32],
) -> Vec<NPoint3<f64>> {
    indices.iter().filter_map(|&i| point_in_base(base_from_camera, &cloud[i as usize])).collect()
}

/// A point as the wire's float32 clouds carry it.
pub(crate) fn wire_point(p: &NPoint3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_held_through_the_motion_that_did_not_move_is_no_rigid_joint() {
        let rigid = EstimateSummary {
            class: "rigid".into(),
            axis_direction: None,
            confidence: 0.97,
            axis_difference_rad: None,
            reason: String::new(),
        };
        let e = held_through_the_motion(rigid);
        assert_eq!((e.class.as_str(), e.confidence), ("unknown", 0.0));
        assert!(e.reason.contains("did not move while the gripper moved it"), "{}", e.reason);
        // What the motion showed otherwise stands.
        let revolute = EstimateSummary {
            class: "revolute".into(),
            axis_direction: Some([0.0, 0.0, 1.0]),
            confidence: 0.99,
            axis_difference_rad: Some(0.01),
            reason: String::new(),
        };
        assert_eq!(held_through_the_motion(revolute.clone()), revolute);
    }

    /// The camera side (-x) of a wheel's rim: a torus of major radius `major_m` and tube
    /// `tube_m` about the axis x, on a regular grid of angles.
    fn wheel_front(major_m: f64, tube_m: f64) -> Vec<NPoint3<f64>> {
        let mut out = Vec::new();
        for i in 0..360 {
            let a = std::f64::consts::TAU * f64::from(i) / 360.0;
            for j in 0..=12 {
                let b = std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * f64::from(j) / 12.0;
                let radial = NVector3::new(0.0, a.cos(), a.sin());
                let normal = radial * b.cos() + NVector3::new(-1.0, 0.0, 0.0) * b.sin().abs();
                out.push(NPoint3::from(radial * major_m + normal * tube_m));
            }
        }
        out
    }

    fn face(points: &[NPoint3<f64>]) -> bool {
        segment_plane(points, &NPoint3::new(-1.0, 0.0, 1.5)).expect("enough points").face
    }

    #[test]
    fn a_face_is_flat_and_the_manual_selection_on_a_valve_rim_is_not() {
        // A drawer's front, 25 x 37 cm, with 2 mm of depth ripple.
        let front: Vec<NPoint3<f64>> = (0..50)
            .flat_map(|i| (0..74).map(move |j| (i, j)))
            .map(|(i, j)| {
                NPoint3::new(0.002 * f64::from((i * 7 + j * 3) % 5) / 4.0, 0.005 * f64::from(i), 0.005 * f64::from(j))
            })
            .collect();
        assert!(face(&front));
        // The whole wheel, as the approve level's segment has it.
        assert!(face(&wheel_front(0.12, 0.01)));
        // The tiles the manual supervisor painted over the valve's rim, recorded from a run.
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/valve_manual_segment.txt"))
            .unwrap_or_else(|e| panic!("valve_manual_segment.txt: {e}"));
        let rim: Vec<NPoint3<f64>> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                NPoint3::new(v[0], v[1], v[2])
            })
            .collect();
        assert_eq!(rim.len(), 1393);
        assert!(!face(&rim));
    }

    #[test]
    fn the_normal_of_a_rim_is_away_from_the_axis() {
        let valve = Affordance {
            joint: JointType::Revolute,
            axis_point_m: [0.77, 0.17, 1.12],
            axis_direction: [1.0, 0.0, 0.0],
            grasp_point_m: [0.765, 0.052, 1.119],
            force_direction: [0.0, 0.0, 1.0],
            goal: 1.0,
        };
        let n = radial_normal(&valve).expect("a grasp point off the axis has an outside");
        assert!((n - NVector3::new(0.0, -1.0, 0.0)).norm() < 0.01, "{n:?}");
        // On the axis there is no outside; a drawer has none either.
        assert!(radial_normal(&Affordance { grasp_point_m: [0.7, 0.17, 1.12], ..valve }).is_none());
        assert!(radial_normal(&Affordance { joint: JointType::Prismatic, ..valve }).is_none());
    }
}
