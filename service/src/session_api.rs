//! `surrogate.v1.SessionService`: the world model over gRPC, and the loop that carries the
//! supervisor's commands out on the perception side.
//!
//! A command is first applied to the world model (which refuses it when out of order or
//! from a client without control); what it asks of perception (select, suggest, step, fit)
//! then runs in this process and comes back as an update, and the steps the autonomy level
//! grants the robot follow. The command's answer waits for all of that, so a scripted
//! supervisor sees the results of each command when it returns; watchers see every step.
//! Commands are carried out one at a time, in the order they came, except those that stop or
//! hold the arm, hand over control or change the autonomy level: they act at once. A command
//! taken is carried out to the end even when its caller stops waiting.
//!
//! Grasps, plans and execution go to the planner service ([`crate::session_robot`]);
//! without one connected the world model records a fault for them and stays where it is.

use std::pin::Pin;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3 as NVector3};
use surrogate_proto::v1::session_service_server::SessionService;
use surrogate_proto::v1::{
    self as pb, CommandRequest, CommandResponse, FitJointModelRequest, JointKind, SelectRequest, StepSuggestionRequest,
    SuggestSegmentsRequest, WatchRequest, WorldEvent, command_request::Action, world_event,
};
use surrogate_session::{
    Affordance, AutoStep, AutonomyLevel, Command, CommandKind, HypothesisSummary, JointType, Phase, PixelRect, RectOp,
    Session, SessionError, SuggestionSummary, Update, ViewCamera, WatchEvent, WorldState,
};
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::affordance;
use crate::error::ServiceError;
use crate::frames::wire;
use crate::perception::PerceptionApi;
use crate::session_robot::{RobotLink, points_in_base, wire_point};
use crate::sources::sim::SimHandle;

/// Default goal of a fitted affordance: a quarter turn's half (revolute), or 10 cm.
const DEFAULT_REVOLUTE_GOAL_RAD: f64 = std::f64::consts::FRAC_PI_4;
const DEFAULT_PRISMATIC_GOAL_M: f64 = 0.10;
/// The robot's own steps in a row after one command, at most (a safety net against a loop).
const MAX_AUTO_STEPS: usize = 16;

/// The session service: the world model and the perception it drives.
#[derive(Debug, Clone)]
pub struct SessionApi {
    pub(crate) session: Session,
    pub(crate) perception: PerceptionApi,
    /// Turns true at shutdown: ends the watch streams, which never end by themselves.
    stop: tokio::sync::watch::Receiver<bool>,
    /// The planner service: grasps, plans, execution.
    pub(crate) robot: Option<RobotLink>,
    /// The simulated busy box when it is the frame source (its simulated contact).
    pub(crate) sim: Option<Arc<SimHandle>>,
    /// The robot's own step that failed last, with what it was tried on: it is not tried
    /// again (and not reported again) until the task or the arm's pose changes, so that a
    /// supervisor taking or releasing control does not wait for the same failure each time.
    stalled: Arc<std::sync::Mutex<Option<(AutoStep, WorldState)>>>,
    /// Held while a command's work and the robot's steps after it run (see [`waits_for_work`]).
    /// Each step reads the world model, works (a fit, grasps, a plan: seconds) and writes what
    /// it found; two commands' steps interleaved would each act on what the other is replacing
    /// (a GUI's rectangle still under way when the level went to approve: both ran the robot's
    /// steps, and a pick arrived after the preview). Fair: commands queue in arrival order.
    work: Arc<tokio::sync::Mutex<()>>,
}

/// How a robot step ended, for [`SessionApi::drive`].
enum StepOutcome {
    /// Taken: the next may follow.
    Done,
    /// Nothing more for the robot to do by itself (the supervisor decides).
    Stop,
    /// It cannot be taken as things are (it said why in the world model).
    Stalled,
}

/// Whether a command waits for the work under way (another command's, the robot's steps)
/// before it is applied. What stops or holds the arm, who has control and the autonomy level
/// act at once: a supervisor taking autonomy back stops the robot's steps at their next.
fn waits_for_work(command: &Command) -> bool {
    !matches!(
        command,
        Command::Pause
            | Command::Resume
            | Command::Cancel
            | Command::TakeControl
            | Command::ReleaseControl
            | Command::SetAutonomy(_)
    )
}

/// What a robot step depends on: the world model less what changes with every command.
fn step_inputs(state: &WorldState) -> WorldState {
    WorldState { version: 0, controller: None, events: Default::default(), ..state.clone() }
}

impl SessionApi {
    pub fn new(session: Session, perception: PerceptionApi, stop: tokio::sync::watch::Receiver<bool>) -> Self {
        Self { session, perception, stop, robot: None, sim: None, stalled: Arc::default(), work: Arc::default() }
    }

    /// Grasps, plans and motion through this planner.
    pub fn with_robot(mut self, robot: RobotLink) -> Self {
        self.robot = Some(robot);
        self
    }

    /// The simulated busy box behind the frames, for its simulated contact.
    pub fn with_sim(mut self, sim: Option<Arc<SimHandle>>) -> Self {
        self.sim = sim;
        self
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Applies the robot-side work a command asks for, then the steps its autonomy grants.
    /// `work` is the turn a queued command waited for (see [`waits_for_work`]).
    async fn carry_out(
        &self,
        command: &Command,
        mut work: Option<tokio::sync::OwnedMutexGuard<()>>,
    ) -> Result<(), ServiceError> {
        if matches!(command, Command::StowArm | Command::Jog { .. }) {
            // The arm moves: what was out of its reach may not be any more.
            *self.stalled() = None;
        }
        match command {
            Command::Select { op, rect, view } => self.select(*op, *rect, view.as_ref()).await?,
            Command::NextSuggestion | Command::PreviousSuggestion => {
                let step = if matches!(command, Command::NextSuggestion) { 1 } else { -1 };
                let state = self.session.snapshot();
                if let Some(id) = state.selection_id {
                    affordance::step_suggestion(&self.perception, StepSuggestionRequest { selection_id: id, step })?;
                }
            }
            Command::Fit => self.fit().await?,
            Command::PlanGrasps | Command::Preview | Command::Execute | Command::Resume if self.robot.is_none() => {
                self.no_planner(command)?;
            }
            Command::PlanGrasps => self.plan_grasps().await?,
            Command::Preview => self.preview().await?,
            Command::Execute => self.execute().await?,
            Command::Jog { .. } if self.robot.is_none() => self.no_planner(command)?,
            Command::Jog { joint, delta, holding_at_m } => self.jog(*joint, *delta, *holding_at_m).await?,
            // The command answers when the arm is home (or the stow ended otherwise); the
            // world model says how it went.
            Command::StowArm => {
                // The robot's steps wait for the stow's end by themselves: others' work need
                // not wait for the arm to get home (the steps after it take a turn again).
                work = None;
                let (success, reason) = match self.stow().await {
                    Ok(reason) => (true, reason),
                    Err(e) => (false, e.to_string()),
                };
                self.session.update(&Update::Stowed { success, reason })?;
            }
            Command::Pause => {
                if let Some(r) = &self.robot {
                    r.pause().await?;
                }
            }
            Command::Resume => {
                if let Some(r) = &self.robot
                    && let Err(e) = r.resume().await
                {
                    // The arm did not move (e.g. no fresh heartbeat): the world model must
                    // not say it executes.
                    self.session.update(&Update::Halted(format!("resume refused: {e}")))?;
                    return Err(e);
                }
            }
            // A task paused mid-motion (by the supervisor or the heartbeat watchdog) holds
            // the planner until cancelled; the new task must be able to move the arm.
            Command::NewTask if self.robot.is_some() => self.end_execution().await?,
            // A stow is stopped the same way: its command then reports the end.
            Command::Cancel => {
                if let Some(r) = &self.robot {
                    r.cancel().await?;
                }
            }
            Command::ConfirmResume => {
                // Whatever the previous process left moving stops before anything is planned.
                if let Some(r) = &self.robot {
                    r.stop_all().await?;
                }
                self.rebind_after_restart().await?;
            }
            _ => {}
        }
        if matches!(command, Command::Pause | Command::Resume | Command::Cancel) {
            // Paused, executing again or cancelled: the robot has no step of its own to take
            // (and steps under way see the new phase at their next).
            return Ok(());
        }
        let _work = match work {
            Some(w) => w,
            None => self.work.clone().lock_owned().await,
        };
        self.drive().await
    }

    /// The robot's own steps at the current autonomy level, until none is due.
    async fn drive(&self) -> Result<(), ServiceError> {
        for _ in 0..MAX_AUTO_STEPS {
            let Some(step) = self.session.next_automatic_step() else { return Ok(()) };
            if self.stalled().as_ref().is_some_and(|(s, i)| *s == step && *i == step_inputs(&self.session.snapshot())) {
                return Ok(());
            }
            let done = self.take_step(step).await;
            // What the failure was tried on includes what it wrote (its event, a fault).
            let stall = || *self.stalled() = Some((step, step_inputs(&self.session.snapshot())));
            match done {
                Ok(StepOutcome::Done) => *self.stalled() = None,
                Ok(StepOutcome::Stop) => return Ok(()),
                Ok(StepOutcome::Stalled) => {
                    stall();
                    return Ok(());
                }
                Err(e) => {
                    stall();
                    return Err(e);
                }
            }
        }
        Ok(())
    }

    fn stalled(&self) -> std::sync::MutexGuard<'_, Option<(AutoStep, WorldState)>> {
        // Only ever holds plain data: a panic elsewhere leaves nothing half-written.
        self.stalled.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    async fn take_step(&self, step: AutoStep) -> Result<StepOutcome, ServiceError> {
        match step {
            AutoStep::AcceptSegment => {
                self.session.auto_step(step)?;
            }
            AutoStep::Fit => {
                let before = self.session.snapshot().version;
                self.fit().await?;
                // No model: the robot cannot go on by itself; the supervisor decides.
                if self.session.snapshot().phase == Phase::SegmentAccepted || self.session.snapshot().version == before
                {
                    return Ok(StepOutcome::Stop);
                }
            }
            AutoStep::PlanGrasps | AutoStep::PickGrasp | AutoStep::Preview | AutoStep::Execute
                if self.robot.is_none() =>
            {
                self.no_planner(&step)?;
                return Ok(StepOutcome::Stalled);
            }
            AutoStep::PlanGrasps => self.plan_grasps().await?,
            AutoStep::PickGrasp => self.pick_grasp().await?,
            AutoStep::Preview => self.preview().await?,
            AutoStep::Execute => {
                self.session.auto_step(step)?;
                self.execute().await?;
            }
        }
        Ok(StepOutcome::Done)
    }

    /// Records that a command or step needs the planner, which this service does not call yet.
    fn no_planner(&self, what: &dyn std::fmt::Debug) -> Result<(), ServiceError> {
        self.session.update(&Update::Fault(format!("{what:?} needs the planner service, which is not connected")))?;
        Ok(())
    }

    async fn select(&self, op: RectOp, rect: PixelRect, view: Option<&ViewCamera>) -> Result<(), ServiceError> {
        let state = self.session.snapshot();
        let (selection_id, frame_id) = (state.selection_id.unwrap_or(0), state.frame_id.unwrap_or(0));
        let op = select_op(op);
        if op == pb::SelectOp::Clear && selection_id == 0 {
            return Ok(());
        }
        let req = SelectRequest {
            selection_id,
            frame_id,
            op: op as i32,
            rect: Some(encode_rect(&rect)),
            view: view.map(encode_view),
        };
        let resp = affordance::select(&self.perception, req).await.map_err(status_to_error)?;
        self.session.update(&Update::Selection {
            frame_id: resp.frame_id,
            selection_id: resp.selection_id,
            points: resp.selected_points.min(u64::from(u32::MAX)) as u32,
        })?;
        // Above manual, the robot proposes segments.
        if state.autonomy != AutonomyLevel::Manual && resp.selected_points > 0 {
            let req = SuggestSegmentsRequest { selection_id: resp.selection_id, ..Default::default() };
            let sugg = affordance::suggest_segments(&self.perception, req).await.map_err(status_to_error)?;
            let base = self.base_from_camera(resp.selection_id);
            let list = sugg
                .suggestions
                .iter()
                .map(|s| SuggestionSummary {
                    points: s.indices.len() as u32,
                    score: s.score,
                    centroid_m: point_in_base(&base, s.centroid_in_camera.as_ref()),
                    normal: direction_in_base(&base, s.plane_normal_in_camera.as_ref()),
                })
                .collect();
            self.session.update(&Update::Suggestions(list))?;
        }
        Ok(())
    }

    /// After a restart the selection (and its frame) are gone: make it again, rectangle by
    /// rectangle, on the latest frame, and step to the suggestion the task had.
    async fn rebind_after_restart(&self) -> Result<(), ServiceError> {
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
            let req = SelectRequest {
                selection_id,
                frame_id,
                op: select_op(step.op) as i32,
                rect: Some(encode_rect(&step.rect)),
                view: step.view.as_ref().map(encode_view),
            };
            let resp = affordance::select(&self.perception, req).await.map_err(status_to_error)?;
            (selection_id, frame_id) = (resp.selection_id, resp.frame_id);
        }
        if !state.suggestions.is_empty() {
            let req = SuggestSegmentsRequest { selection_id, ..Default::default() };
            affordance::suggest_segments(&self.perception, req).await.map_err(status_to_error)?;
            for _ in 0..state.current_suggestion.unwrap_or(0) {
                affordance::step_suggestion(&self.perception, StepSuggestionRequest { selection_id, step: 1 })?;
            }
        }
        self.session.update(&Update::Rebound { frame_id, selection_id })?;
        Ok(())
    }

    async fn fit(&self) -> Result<(), ServiceError> {
        let state = self.session.snapshot();
        let Some(selection_id) = state.selection_id else {
            return Err(ServiceError::FailedPrecondition("no selection to fit".into()));
        };
        let req = FitJointModelRequest {
            selection_id,
            // Manual selections are the segment themselves.
            use_selection: state.suggestions.is_empty(),
            ..Default::default()
        };
        let resp = affordance::fit_joint_model(&self.perception, req).await.map_err(status_to_error)?;
        let hypotheses = resp.hypotheses.iter().filter_map(hypothesis_in_base).collect();
        let no_model = (!resp.no_model_reason.is_empty()).then(|| resp.no_model_reason.clone());
        self.session.update(&Update::Fitted { hypotheses, no_model_reason: no_model })?;
        Ok(())
    }

    fn base_from_camera(&self, selection_id: u64) -> Option<Isometry3<f64>> {
        let s = self.perception.sessions().get(selection_id).ok()?;
        let s = affordance::lock(&s);
        s.frame.base_from_camera
    }
}

fn select_op(op: RectOp) -> pb::SelectOp {
    match op {
        RectOp::Add => pb::SelectOp::Add,
        RectOp::Intersect => pb::SelectOp::Intersect,
        RectOp::Remove => pb::SelectOp::Remove,
        RectOp::Clear => pb::SelectOp::Clear,
    }
}

pub(crate) fn v3(v: Option<&pb::Vector3>) -> NVector3<f64> {
    v.map_or_else(NVector3::zeros, |v| NVector3::new(v.x, v.y, v.z))
}

fn point_in_base(base: &Option<Isometry3<f64>>, p: Option<&pb::Vector3>) -> [f64; 3] {
    let p = NPoint3::from(v3(p));
    let q = base.map_or(p, |b| b * p);
    [q.x, q.y, q.z]
}

fn direction_in_base(base: &Option<Isometry3<f64>>, d: Option<&pb::Vector3>) -> [f64; 3] {
    let d = v3(d);
    let e = base.map_or(d, |b| b * d);
    [e.x, e.y, e.z]
}

/// A fitted hypothesis as an affordance in the base frame (absent frames: skipped).
fn hypothesis_in_base(h: &pb::JointHypothesis) -> Option<HypothesisSummary> {
    let arr = |v: &Option<pb::Vector3>| v.as_ref().map(|v| [v.x, v.y, v.z]);
    let (joint, goal) = match h.kind() {
        JointKind::Revolute => (JointType::Revolute, DEFAULT_REVOLUTE_GOAL_RAD),
        JointKind::Prismatic => (JointType::Prismatic, DEFAULT_PRISMATIC_GOAL_M),
        JointKind::Unspecified => return None,
    };
    let grasp = arr(&h.grasp_point_in_base)?;
    let affordance = Affordance {
        joint,
        axis_point_m: arr(&h.axis_point_in_base).unwrap_or(grasp),
        axis_direction: arr(&h.axis_direction_in_base)?,
        grasp_point_m: grasp,
        force_direction: arr(&h.force_direction_in_base)?,
        goal,
    };
    Some(HypothesisSummary {
        affordance,
        score: h.score,
        description: h.evidence.clone(),
        axis_direction_std_rad: h.axis_direction_std_rad,
        position_std_m: h.position_std_m,
        radius_m: h.radius_m,
    })
}

fn encode_rect(r: &PixelRect) -> pb::PixelRect {
    pb::PixelRect { u_min: r.u_min, v_min: r.v_min, u_max: r.u_max, v_max: r.v_max }
}

/// A GUI's view camera from the wire, checked as perception checks it, so the world model
/// only journals views perception takes.
fn decode_view(v: &pb::ViewCamera) -> Result<ViewCamera, ServiceError> {
    let info = v.camera_info.as_ref().ok_or_else(|| ServiceError::missing("select.view.camera_info"))?;
    let k = surrogate_proto::convert::decode_intrinsics(info, "select.view.camera_info")?;
    let t = v.view_from_camera.as_ref().ok_or_else(|| ServiceError::missing("select.view.view_from_camera"))?;
    let iso = surrogate_proto::convert::decode_transform(t, "select.view.view_from_camera")?;
    let q = iso.rotation.coords;
    Ok(ViewCamera {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        view_from_camera_translation_m: iso.translation.vector.into(),
        view_from_camera_rotation_xyzw: [q.x, q.y, q.z, q.w],
    })
}

fn encode_view(v: &ViewCamera) -> pb::ViewCamera {
    let [x, y, z, w] = v.view_from_camera_rotation_xyzw;
    let iso = Isometry3::from_parts(
        NVector3::from(v.view_from_camera_translation_m).into(),
        nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z)),
    );
    pb::ViewCamera {
        camera_info: Some(pb::CameraInfo {
            width: v.width,
            height: v.height,
            k: vec![v.fx, 0.0, v.cx, 0.0, v.fy, v.cy, 0.0, 0.0, 1.0],
            ..Default::default()
        }),
        view_from_camera: Some(surrogate_proto::convert::encode_transform(&iso)),
    }
}

pub(crate) fn status_to_error(s: Status) -> ServiceError {
    match s.code() {
        tonic::Code::InvalidArgument => ServiceError::invalid("request", s.message()),
        tonic::Code::NotFound => ServiceError::NotFound(s.message().to_string()),
        tonic::Code::FailedPrecondition => ServiceError::FailedPrecondition(s.message().to_string()),
        tonic::Code::DeadlineExceeded => ServiceError::DeadlineExceeded(s.message().to_string()),
        tonic::Code::Unavailable => ServiceError::Unavailable(format!("the planner: {}", s.message())),
        _ => ServiceError::Task(s.message().to_string()),
    }
}

/// The wire action as a world-model command; bad fields are named.
fn decode_action(action: Option<Action>) -> Result<Command, ServiceError> {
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
            let op = match pb::SelectOp::try_from(step.op) {
                Ok(pb::SelectOp::Add) => RectOp::Add,
                Ok(pb::SelectOp::Intersect) => RectOp::Intersect,
                Ok(pb::SelectOp::Remove) => RectOp::Remove,
                Ok(pb::SelectOp::Clear) => RectOp::Clear,
                _ => {
                    return Err(ServiceError::invalid(
                        "select.op",
                        format!("{} is not a selection operation", step.op),
                    ));
                }
            };
            let r = match (op, step.rect) {
                (_, Some(r)) => PixelRect { u_min: r.u_min, v_min: r.v_min, u_max: r.u_max, v_max: r.v_max },
                (RectOp::Clear, None) => PixelRect { u_min: 0.0, v_min: 0.0, u_max: 1.0, v_max: 1.0 },
                (_, None) => return Err(ServiceError::missing("select.rect")),
            };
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
                JointKind::Revolute => JointType::Revolute,
                JointKind::Prismatic => JointType::Prismatic,
                JointKind::Unspecified => return Err(ServiceError::invalid("set_affordance.joint", "not set")),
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

fn phase(p: Phase) -> pb::TaskPhase {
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
            JointType::Revolute => JointKind::Revolute,
            JointType::Prismatic => JointKind::Prismatic,
        } as i32,
        axis_point_in_base: Some(wire::vector3(a.axis_point_m)),
        axis_direction_in_base: Some(wire::vector3(a.axis_direction)),
        grasp_point_in_base: Some(wire::vector3(a.grasp_point_m)),
        force_direction_in_base: Some(wire::vector3(a.force_direction)),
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
                centroid: Some(wire::vector3(g.centroid_m)),
                normal: Some(wire::vector3(g.normal)),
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
                position_in_base: Some(wire::vector3(g.position_m)),
                approach_in_base: Some(wire::vector3(g.approach)),
                reachable: g.reachable,
                unreachable_reason: g.unreachable_reason.clone(),
            })
            .collect(),
        chosen_grasp: s.chosen_grasp.map(|i| i as u32),
        plan: s.plan.as_ref().map(|p| pb::PlanSummary {
            waypoints: p.waypoints,
            duration_s: p.duration_s,
            reachable_fraction: p.reachable_fraction,
            tool_path_in_base: p.tool_path_m.iter().map(|&q| wire::vector3(q)).collect(),
            joint_path: p.joint_path.iter().map(|q| pb::JointWaypoint { positions: q.clone() }).collect(),
            grasp_waypoint: p.grasp_waypoint,
        }),
        progress: s.progress.map(|p| pb::ExecutionProgress { fraction: p.fraction, time_s: p.time_s }),
        estimate: s.estimate.as_ref().map(|e| pb::EstimateSummary {
            class_name: e.class.clone(),
            axis_direction_in_base: e.axis_direction.map(wire::vector3),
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

fn command_kind(k: CommandKind) -> pb::CommandKind {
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

pub type WatchStream = Pin<Box<dyn Stream<Item = Result<WorldEvent, Status>> + Send>>;
pub type WatchRobotStream = Pin<Box<dyn Stream<Item = Result<pb::RobotUpdate, Status>> + Send>>;

/// WatchRobot's rate when the caller leaves it at 0, and the most it may ask for.
const DEFAULT_ROBOT_RATE_HZ: f64 = 20.0;
const MAX_ROBOT_RATE_HZ: f64 = 100.0;

impl SessionApi {
    /// The selection's and the segment's points in the base frame, for a GUI to highlight.
    fn selection_points(&self) -> Result<pb::GetSelectionResponse, ServiceError> {
        let state = self.session.snapshot();
        let id = state
            .selection_id
            .ok_or_else(|| ServiceError::NotFound(format!("no selection (the task is {:?})", state.phase)))?;
        let s = self.perception.sessions().get(id)?;
        let s = affordance::lock(&s);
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
            affordance::segment_indices(&s, false, id).map(|i| to_base(&i)).unwrap_or_default()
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

#[tonic::async_trait]
impl SessionService for SessionApi {
    type WatchStream = WatchStream;
    type WatchRobotStream = WatchRobotStream;

    async fn watch_robot(&self, req: Request<pb::WatchRobotRequest>) -> Result<Response<WatchRobotStream>, Status> {
        let rate = req.into_inner().max_rate_hz;
        if !(rate.is_finite() && (0.0..=MAX_ROBOT_RATE_HZ).contains(&rate)) {
            return Err(
                ServiceError::invalid("max_rate_hz", format!("{rate} is not in [0, {MAX_ROBOT_RATE_HZ}]")).into()
            );
        }
        let rate = if rate == 0.0 { DEFAULT_ROBOT_RATE_HZ } else { rate };
        let robot = self.robot.as_ref().ok_or_else(|| {
            ServiceError::Unavailable("no planner is connected (surrogate serve --planner URL)".into())
        })?;
        let (info, mut states) = robot.watch(rate).await?;
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut stop = self.stop.clone();
        tokio::spawn(async move {
            let first = pb::RobotUpdate { kind: Some(pb::robot_update::Kind::Robot(info)) };
            if tx.send(Ok(first)).await.is_err() {
                return;
            }
            loop {
                let next = tokio::select! {
                    n = states.message() => n,
                    _ = stop.wait_for(|&s| s) => return,
                };
                let msg = match next {
                    Ok(Some(js)) => Ok(pb::RobotUpdate { kind: Some(pb::robot_update::Kind::JointStates(js)) }),
                    Ok(None) => return,
                    Err(e) => Err(Status::unavailable(format!("the planner's joint states: {}", e.message()))),
                };
                let failed = msg.is_err();
                if tx.send(msg).await.is_err() || failed {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn get_selection(
        &self,
        _req: Request<pb::GetSelectionRequest>,
    ) -> Result<Response<pb::GetSelectionResponse>, Status> {
        Ok(Response::new(self.selection_points()?))
    }

    async fn watch(&self, _req: Request<WatchRequest>) -> Result<Response<WatchStream>, Status> {
        let mut watcher = self.session.watch();
        // A small channel per watcher: the watcher itself skips to a snapshot when it falls
        // behind, so this only decouples the network from the world model.
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut stop = self.stop.clone();
        tokio::spawn(async move {
            loop {
                let event = tokio::select! {
                    e = watcher.next() => e,
                    _ = stop.wait_for(|&s| s) => None,
                };
                let Some(event) = event else { return };
                let msg = match event {
                    WatchEvent::Snapshot { state, missed } => {
                        WorldEvent { kind: Some(world_event::Kind::Snapshot(encode_state(&state))), missed }
                    }
                    WatchEvent::Change(c) => WorldEvent {
                        kind: Some(world_event::Kind::Change(pb::WorldChange {
                            version: c.version,
                            time_ms: c.time_ms,
                            event: c.event.clone(),
                            state: Some(encode_state(&c.state)),
                        })),
                        missed: 0,
                    },
                };
                if tx.send(Ok(msg)).await.is_err() {
                    // The client went away.
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn command(&self, req: Request<CommandRequest>) -> Result<Response<CommandResponse>, Status> {
        let req = req.into_inner();
        let command = decode_action(req.action)?;
        // A queued command is judged against the world its work will act on. One from a client
        // without control is refused at once: nothing under way can give it control.
        let holds_control = self.session.snapshot().controller.as_deref() == Some(req.client_id.as_str());
        let work =
            if waits_for_work(&command) && holds_control { Some(self.work.clone().lock_owned().await) } else { None };
        let applied = self.session.command(&req.client_id, &req.command_id, &command).map_err(ServiceError::from)?;
        let duplicate = applied.is_none();
        if !duplicate {
            // The command stands (it is in the world model and the journal): its work runs to
            // the end even when the caller stops waiting (a deadline, a closed tab), and what
            // the robot could not do is said where every watcher sees it.
            let this = self.clone();
            let carried = tokio::spawn(async move {
                if let Err(e) = this.carry_out(&command, work).await {
                    tracing::warn!(error = %e, ?command, "carrying out a session command failed");
                    this.session.update(&Update::Fault(e.to_string()))?;
                }
                Ok::<(), ServiceError>(())
            });
            carried.await.map_err(|e| Status::internal(format!("carrying out the command failed: {e}")))??;
        }
        let state = self.session.snapshot();
        Ok(Response::new(CommandResponse { version: state.version, duplicate, phase: phase(state.phase) as i32 }))
    }

    async fn heartbeat(
        &self,
        req: Request<pb::SessionHeartbeatRequest>,
    ) -> Result<Response<pb::SessionHeartbeatResponse>, Status> {
        let client = req.into_inner().client_id;
        if client.is_empty() {
            return Err(ServiceError::missing("client_id").into());
        }
        let holder = self.session.snapshot().controller.clone();
        if holder.as_deref() != Some(client.as_str()) {
            let holder = holder.as_deref().unwrap_or("nobody");
            return Err(ServiceError::PermissionDenied(format!(
                "{client} does not hold control ({holder} does): only the controlling client's heartbeat keeps the arm moving"
            ))
            .into());
        }
        let Some(robot) = &self.robot else {
            return Ok(Response::new(pb::SessionHeartbeatResponse { heartbeat_timeout_ms: 0, forwarded: false }));
        };
        let timeout_ms = robot.heartbeat().await?;
        Ok(Response::new(pb::SessionHeartbeatResponse { heartbeat_timeout_ms: timeout_ms, forwarded: true }))
    }
}

impl From<SessionError> for ServiceError {
    fn from(e: SessionError) -> Self {
        match e {
            SessionError::InvalidArgument { field, reason } => ServiceError::InvalidArgument { field, reason },
            SessionError::FailedPrecondition { reason, .. } => ServiceError::FailedPrecondition(reason),
            SessionError::PermissionDenied(m) => ServiceError::PermissionDenied(m),
            SessionError::Journal(m) => ServiceError::Task(format!("journal: {m}")),
        }
    }
}
