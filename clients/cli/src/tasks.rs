//! `surrogate-cli tasks`: a scripted supervisor runs the busy-box tasks through the
//! session service, as a person at the GUI would, and reports each one.
//!
//! What the script knows is what the supervisor knows: the task (which part, which way,
//! how far), the image (it draws a rough rectangle around the part, here from the
//! simulator's label image) and, at the manual level, where he would place the axis by
//! hand (here the simulator's axis with a hand's imprecision). It never tells the robot
//! the truth at the approve level: it only checks what the robot proposes against the
//! task, as a supervisor looking at the 3D view would, and corrects it with commands
//! that are counted. Success is judged on the simulator's true joint value.

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::frame_service_client::FrameServiceClient;
use surrogate_proto::v1::session_service_client::SessionServiceClient;
use surrogate_proto::v1::simulator_service_client::SimulatorServiceClient;
use surrogate_proto::v1::{
    self as pb, AutonomyLevel, CommandRequest, FrameContent, FrameView, GetFrameRequest, GetSceneRequest, JointKind,
    SessionHeartbeatRequest, TaskPhase, WatchRequest, world_event,
};
use tokio::sync::watch;
use tokio_stream::StreamExt as _;
use tonic::transport::Channel;

/// Heartbeat period: well inside the robot's 250 ms watchdog, with room for a busy machine.
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(50);
/// The rough rectangle: the part's image box grown by this factor (the 1.5x).
const ROUGH_RECT_SCALE: f64 = 1.5;
/// The supervisor approves a plan that reaches at least this share of the goal.
const PLAN_SHARE: f64 = 0.95;
/// Grasps the manual supervisor previews before he gives up.
const MANUAL_MAX_GRASP_TRIES: usize = 30;
/// A task succeeds when the part travels at least this share of the goal.
const SUCCESS_SHARE: f64 = 0.9;
/// Manual tiles: the supervisor paints the part with squares this big (pixels), each at
/// least this share on the part.
const TILE_PX: u32 = 8;
const TILE_ON_PART: f64 = 0.7;
/// The face he paints: the part's surface within this of his grasp point, and the band
/// around its plane that belongs to it.
const FACE_RADIUS_M: f64 = 0.03;
const FACE_BAND_M: f64 = 0.01;
/// Teleoperation: the operator's intermediate targets are this far apart (largest joint
/// change), free and holding the part; each command moves one joint at most
/// `TELEOP_MAX_STEP_RAD`, and smaller changes than `TELEOP_MIN_STEP_RAD` wait.
const TELEOP_FREE_TARGET_RAD: f64 = 0.2;
const TELEOP_HOLDING_TARGET_RAD: f64 = 0.08;
const TELEOP_MAX_STEP_RAD: f64 = 0.2;
const TELEOP_MIN_STEP_RAD: f64 = 0.005;
/// Where the hand closes on the part and at the path's end he settles every joint this
/// close to its goal. Within `TELEOP_MIN_STEP_RAD` of each, the hand sat up to about 5 mm
/// off the planned grasp and end, and the lever's push varied from 88% to 101% of its goal
/// from run to run; a watching operator lines the hand up and pushes until the part is there.
const TELEOP_FINAL_SETTLE_RAD: f64 = 0.001;
/// Largest joint step of the fine staircase a cornered operator takes along the planned path.
const TELEOP_FINE_RAD: f64 = 0.02;
/// The waypoints before the grasp that count as near the part.
const TELEOP_NEAR_WAYPOINTS: usize = 30;

/// Which joint a teleoperation staircase moves first in each round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum JointOrder {
    ShoulderFirst,
    WristFirst,
}

/// How a teleoperation staircase steps: at most `max_step`, halved while nothing can move
/// down to `min_step`, the joints in `order`; a joint within `settle` of its target has
/// arrived.
#[derive(Debug, Clone, Copy)]
struct Stairs {
    max_step: f64,
    min_step: f64,
    order: JointOrder,
    settle: f64,
}

/// How long a task's execution may take (wall clock) before the script gives up.
const EXECUTION_DEADLINE: Duration = Duration::from_secs(120);

/// One busy-box task.
#[derive(Debug, Clone, Copy)]
pub struct Task {
    pub key: &'static str,
    pub title: &'static str,
    pub mechanism: &'static str,
    /// Signed change of the mechanism's joint value (radians or metres) the task asks for.
    pub goal: f64,
    /// Where on the part the supervisor wants the hand (base frame, the tasks layout at its
    /// start values): the part's visible point nearest this is his click. `None`: wherever
    /// the robot proposes.
    pub grasp_hint_m: Option<[f64; 3]>,
    /// Whether, at the approve level, he drags the robot's grasp point to his hint; else he
    /// keeps the robot's (the valve: the robot's point on the rim's top reaches grasps
    /// reliably where his, lower on the right, often reaches none).
    pub approve_moves_grasp: bool,
}

/// The thesis's three tasks, then the valve and the drawer.
pub const TASKS: [Task; 5] = [
    // The flap by its right edge, half way to the hinge; the valve's rim on the right,
    // where the right hand meets it (at the approve level he keeps the robot's point on the
    // rim's top); the drawer by its handle; the soda box from above.
    Task {
        key: "flap",
        title: "open the box flap",
        mechanism: "box_flap",
        goal: 0.5,
        grasp_hint_m: Some([0.535, -0.539, 0.912]),
        approve_moves_grasp: true,
    },
    Task {
        key: "lever",
        title: "push the lever",
        mechanism: "lever",
        goal: -0.4,
        grasp_hint_m: None,
        approve_moves_grasp: false,
    },
    Task {
        key: "soda",
        title: "lift the soda box",
        mechanism: "soda_box",
        goal: 0.08,
        grasp_hint_m: Some([0.548, -0.2, 0.849]),
        approve_moves_grasp: true,
    },
    Task {
        key: "valve",
        title: "turn the valve wheel",
        mechanism: "valve",
        goal: 1.0,
        grasp_hint_m: Some([0.765, 0.052, 1.119]),
        approve_moves_grasp: false,
    },
    Task {
        key: "drawer",
        title: "pull the drawer",
        mechanism: "drawer",
        goal: 0.08,
        grasp_hint_m: Some([0.714, -0.2, 0.952]),
        approve_moves_grasp: true,
    },
];

/// How the supervisor works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The robot prepares everything; the supervisor checks, corrects and approves.
    Approve,
    /// The supervisor sets segment, axis and grasp himself.
    Manual,
    /// Joint-by-joint teleoperation, the baseline (no perception, no planning at run time).
    Teleop,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Approve => "approve",
            Mode::Manual => "manual",
            Mode::Teleop => "teleop",
        }
    }
}

/// What one task run gave.
#[derive(Debug, Clone, Default)]
pub struct TaskReport {
    pub task: String,
    pub mode: String,
    pub success: bool,
    pub reason: String,
    /// Supervisor commands from the first selection to Execute, inclusive.
    pub commands: u32,
    /// Wall time from the first selection to the end of the motion, seconds.
    pub wall_s: f64,
    /// Simulated robot time of the executed trajectories, seconds.
    pub motion_s: f64,
    pub start_value: f64,
    pub end_value: f64,
    pub goal_value: f64,
    /// The fitted (or hand-set) axis against the truth, degrees; and the axis point's
    /// distance from the true axis (revolute), metres.
    pub axis_error_deg: Option<f64>,
    pub axis_offset_m: Option<f64>,
    /// The joint from the observed motion: class, and its axis against the truth (degrees).
    pub estimate_class: Option<String>,
    pub estimate_axis_error_deg: Option<f64>,
    pub grasp_quality: Option<f64>,
    /// The fitted hypothesis the supervisor approved, as the robot described its evidence;
    /// `None` where he set the axis by hand.
    pub hypothesis: Option<String>,
    pub world_version: u64,
}

impl TaskReport {
    /// Records the part's true end value; whether it travelled the success share of the
    /// asked change, and how far it moved.
    fn judge(&mut self, task: &Task, end_value: f64) -> (bool, String) {
        self.end_value = end_value;
        let travelled = (end_value - self.start_value) * task.goal.signum();
        let asked = (self.goal_value - self.start_value).abs();
        (travelled >= SUCCESS_SHARE * asked, format!("the part moved {travelled:.3} of {asked:.3}"))
    }

    pub fn json(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("null".to_string(), |v| format!("{v:.4}"));
        format!(
            concat!(
                "{{\"task\":\"{}\",\"mode\":\"{}\",\"success\":{},\"commands\":{},\"wall_s\":{:.2},",
                "\"motion_s\":{:.2},\"start\":{:.4},\"end\":{:.4},\"goal\":{:.4},\"axis_error_deg\":{},",
                "\"axis_offset_m\":{},\"estimate\":{},\"estimate_axis_error_deg\":{},\"grasp_quality\":{},",
                "\"hypothesis\":{},\"version\":{},\"reason\":{:?}}}"
            ),
            self.task,
            self.mode,
            self.success,
            self.commands,
            self.wall_s,
            self.motion_s,
            self.start_value,
            self.end_value,
            self.goal_value,
            opt(self.axis_error_deg),
            opt(self.axis_offset_m),
            self.estimate_class.as_ref().map_or("null".to_string(), |c| format!("{c:?}")),
            opt(self.estimate_axis_error_deg),
            opt(self.grasp_quality),
            self.hypothesis.as_ref().map_or("null".to_string(), |h| format!("{h:?}")),
            self.world_version,
            self.reason,
        )
    }
}

/// A task the supervisor has set going.
#[derive(Debug)]
pub struct Pending {
    pub task: Task,
    pub report: TaskReport,
    started: Instant,
    /// False when preparation failed (the report says why).
    pub executing: bool,
    truth: Truth,
}

/// The session, frames and simulator of one service, and the supervisor's identity.
#[derive(Debug)]
pub struct Supervisor {
    session: SessionServiceClient<Channel>,
    frames: FrameServiceClient<Channel>,
    sim: SimulatorServiceClient<Channel>,
    client_id: String,
    /// This supervisor instance's part of its command ids.
    instance: u128,
    next_command: u64,
    /// Commands counted for the report (from the first selection on).
    counted: u32,
    latest: watch::Receiver<Option<pb::WorldState>>,
    heartbeat: Option<tokio::task::JoinHandle<()>>,
    /// Why the robot refused the last joint step (teleoperation), for a report that gets stuck.
    last_refusal: String,
}

fn v3(v: Option<&pb::Vector3>) -> Vector3<f64> {
    v.map_or_else(Vector3::zeros, |v| Vector3::new(v.x, v.y, v.z))
}

fn pbv(v: &Vector3<f64>) -> pb::Vector3 {
    pb::Vector3 { x: v.x, y: v.y, z: v.z }
}

/// A pose from the service (absent or invalid: identity).
fn isometry(t: Option<&pb::Transform>) -> Isometry3<f64> {
    t.and_then(|t| surrogate_proto::convert::decode_transform(t, "pose").ok()).unwrap_or_else(Isometry3::identity)
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    // Axes are lines: the sign of the direction does not matter.
    let c = (a.dot(b) / (a.norm() * b.norm()).max(1e-12)).abs().min(1.0);
    c.acos().to_degrees()
}

/// The image the supervisor looks at: labels, depth, camera.
struct View {
    width: u32,
    height: u32,
    labels: Vec<u16>,
    depth_m: Vec<f32>,
    k: [f64; 4],
    base_from_camera: Isometry3<f64>,
}

impl View {
    fn point_in_base(&self, u: u32, v: u32) -> Option<Point3<f64>> {
        let z = f64::from(*self.depth_m.get((v * self.width + u) as usize)?);
        if !(z.is_finite() && z > 0.0) {
            return None;
        }
        let [fx, fy, cx, cy] = self.k;
        let p = Point3::new((f64::from(u) - cx) * z / fx, (f64::from(v) - cy) * z / fy, z);
        Some(self.base_from_camera * p)
    }

    fn pixel_of(&self, p_in_base: &Point3<f64>) -> Option<(u32, u32)> {
        let p = self.base_from_camera.inverse() * p_in_base;
        if p.z <= 0.0 {
            return None;
        }
        let [fx, fy, cx, cy] = self.k;
        let (u, v) = (fx * p.x / p.z + cx, fy * p.y / p.z + cy);
        (u >= 0.0 && v >= 0.0 && u < f64::from(self.width) && v < f64::from(self.height))
            .then(|| (u.round() as u32, v.round() as u32))
    }

    fn label(&self, u: u32, v: u32) -> u16 {
        self.labels.get((v * self.width + u) as usize).copied().unwrap_or(0)
    }
}

fn decode_mono16(img: &pb::Image) -> Vec<u16> {
    img.data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect()
}

fn decode_depth(img: &pb::Image) -> Vec<f32> {
    match img.encoding.as_str() {
        "16UC1" => img.data.chunks_exact(2).map(|b| f32::from(u16::from_le_bytes([b[0], b[1]])) * 1e-3).collect(),
        _ => img.data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
    }
}

/// The true mechanism and its part labels, from GetScene.
#[derive(Debug)]
struct Truth {
    state: pb::MechanismState,
    /// The part the supervisor aims at (the planar graspable one), and all moving parts.
    target_labels: Vec<u16>,
    moving_labels: Vec<u16>,
}

impl Supervisor {
    pub async fn connect(channel: Channel, client_id: &str) -> anyhow::Result<Self> {
        let max = crate::MAX_MESSAGE_BYTES;
        let mut session = SessionServiceClient::new(channel.clone());
        let frames = FrameServiceClient::new(channel.clone()).max_decoding_message_size(max);
        let sim = SimulatorServiceClient::new(channel);
        let (tx, rx) = watch::channel(None);
        let mut stream = session.watch(WatchRequest {}).await.context("SessionService/Watch")?.into_inner();
        tokio::spawn(async move {
            while let Some(Ok(ev)) = stream.next().await {
                let state = match ev.kind {
                    Some(world_event::Kind::Snapshot(s)) => Some(s),
                    Some(world_event::Kind::Change(c)) => c.state,
                    None => None,
                };
                if state.is_some() && tx.send(state).is_err() {
                    return;
                }
            }
        });
        Ok(Self {
            session,
            frames,
            sim,
            client_id: client_id.to_string(),
            instance: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos()),
            next_command: 0,
            counted: 0,
            latest: rx,
            heartbeat: None,
            last_refusal: String::new(),
        })
    }

    /// Sends one command (counted or not); an answer's error is returned as is.
    async fn command(&mut self, action: Action, counted: bool) -> anyhow::Result<pb::CommandResponse> {
        self.next_command += 1;
        let req = CommandRequest {
            client_id: self.client_id.clone(),
            // Unique across runs too: a journal remembers the ids of a service's past.
            command_id: format!("{}-{}-{}", self.client_id, self.instance, self.next_command),
            action: Some(action),
        };
        if counted {
            self.counted += 1;
        }
        let name = format!("{:?}", req.action.as_ref().map(std::mem::discriminant));
        let r = self.session.command(req).await.with_context(|| format!("command {name}"))?;
        Ok(r.into_inner())
    }

    /// The world state as of (at least) `version`.
    async fn state_at(&mut self, version: u64) -> anyhow::Result<pb::WorldState> {
        let r = tokio::time::timeout(
            Duration::from_secs(10),
            self.latest.wait_for(|s| s.as_ref().is_some_and(|s| s.version >= version)),
        )
        .await
        .context("the world model did not reach the command's version")?
        .context("watch ended")?;
        Ok(r.clone().unwrap_or_default())
    }

    async fn act(&mut self, action: Action, counted: bool) -> anyhow::Result<pb::WorldState> {
        let r = self.command(action, counted).await?;
        self.state_at(r.version).await
    }

    /// Takes control and keeps the heartbeat going until [`Supervisor::release`].
    pub async fn take_control(&mut self) -> anyhow::Result<()> {
        self.act(Action::TakeControl(pb::Empty {}), false).await?;
        self.start_heartbeat();
        Ok(())
    }

    /// Stops sending heartbeats (as a lost connection would); control stays.
    pub fn stop_heartbeat(&mut self) {
        if let Some(h) = self.heartbeat.take() {
            h.abort();
        }
    }

    /// Sends heartbeats again.
    pub fn start_heartbeat(&mut self) {
        self.stop_heartbeat();
        let mut session = self.session.clone();
        let client_id = self.client_id.clone();
        self.heartbeat = Some(tokio::spawn(async move {
            let mut tick = tokio::time::interval(HEARTBEAT_PERIOD);
            loop {
                tick.tick().await;
                let _ = session.heartbeat(SessionHeartbeatRequest { client_id: client_id.clone() }).await;
            }
        }));
    }

    /// One supervisor command outside the scripted flow (counted in the next report).
    pub async fn send(&mut self, action: Action) -> anyhow::Result<pb::WorldState> {
        self.act(action, true).await
    }

    /// The latest world state this supervisor has seen.
    pub fn world(&self) -> Option<pb::WorldState> {
        self.latest.borrow().clone()
    }

    /// Waits until the world state satisfies `f` (or `timeout` passes).
    pub async fn wait_until(
        &mut self,
        timeout: Duration,
        f: impl Fn(&pb::WorldState) -> bool,
    ) -> anyhow::Result<pb::WorldState> {
        let s = tokio::time::timeout(timeout, self.latest.wait_for(|s| s.as_ref().is_some_and(&f)))
            .await
            .context("the world model did not get there in time")?
            .context("watch ended")?;
        Ok(s.clone().unwrap_or_default())
    }

    pub async fn release(&mut self) -> anyhow::Result<()> {
        self.stop_heartbeat();
        self.act(Action::ReleaseControl(pb::Empty {}), false).await?;
        Ok(())
    }

    /// A mechanism's true state now (simulator).
    pub async fn joint_value(&mut self, mechanism: &str) -> anyhow::Result<f64> {
        Ok(self.truth(mechanism).await?.0.state.joint_value)
    }

    async fn truth(&mut self, mechanism: &str) -> anyhow::Result<(Truth, pb::GetSceneResponse)> {
        let scene = self.sim.get_scene(GetSceneRequest {}).await.context("SimulatorService/GetScene")?.into_inner();
        let state = scene
            .mechanisms
            .iter()
            .find(|m| m.name == mechanism)
            .cloned()
            .with_context(|| format!("the scene has no mechanism {mechanism:?}"))?;
        let of = |f: &dyn Fn(&pb::LabelInfo) -> bool| -> Vec<u16> {
            scene.labels.iter().filter(|l| l.mechanism == mechanism && f(l)).map(|l| l.id as u16).collect()
        };
        let target_labels = of(&|l| l.planar_graspable);
        let moving_labels = of(&|l| l.moving);
        Ok((Truth { state, target_labels, moving_labels }, scene))
    }

    async fn view(&mut self) -> anyhow::Result<View> {
        let view = FrameView { content: FrameContent::Images as i32, include_labels: true, ..FrameView::default() };
        // A service just started may not have rendered its first frame yet.
        let until = Instant::now() + Duration::from_secs(30);
        let f = loop {
            match self.frames.get_frame(GetFrameRequest { frame_id: 0, view: Some(view) }).await {
                Ok(r) => break r.into_inner().frame.context("GetFrame gave no frame")?,
                Err(s) if s.code() == tonic::Code::NotFound && Instant::now() < until => {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Err(s) => return Err(anyhow::Error::new(s).context("FrameService/GetFrame")),
            }
        };
        let labels = f.labels.as_ref().map(decode_mono16).context("the frame has no labels (not the simulator?)")?;
        let depth_m = f.depth.as_ref().map(decode_depth).context("the frame has no depth")?;
        let k = f.camera_info.as_ref().map(|c| c.k.clone()).unwrap_or_default();
        if k.len() < 9 {
            bail!("the frame has no intrinsics");
        }
        let (width, height) = f.depth.as_ref().map_or((0, 0), |d| (d.width, d.height));
        Ok(View {
            width,
            height,
            labels,
            depth_m,
            k: [k[0], k[4], k[2], k[5]],
            base_from_camera: isometry(f.base_from_camera.as_ref()),
        })
    }

    /// Runs one task from a fresh world model task to the end of the motion.
    pub async fn run(&mut self, task: &Task, mode: Mode) -> anyhow::Result<TaskReport> {
        let pending = self.begin(task, mode).await?;
        self.finish(pending).await
    }

    /// Everything up to and including Execute (or the reason it did not get there).
    pub async fn begin(&mut self, task: &Task, mode: Mode) -> anyhow::Result<Pending> {
        let mut report = TaskReport { task: task.key.into(), mode: mode.name().into(), ..TaskReport::default() };
        self.act(Action::NewTask(pb::Empty {}), false).await?;
        let level = match mode {
            Mode::Approve => AutonomyLevel::Approve,
            Mode::Manual | Mode::Teleop => AutonomyLevel::Manual,
        };
        self.act(Action::SetAutonomy(level as i32), false).await?;
        let (truth, _) = self.truth(task.mechanism).await?;
        report.start_value = truth.state.joint_value;
        report.goal_value = (truth.state.joint_value + task.goal).clamp(truth.state.lower, truth.state.upper);
        let view = self.view().await?;
        self.counted = 0;
        let started = Instant::now();
        let prepared = match mode {
            Mode::Approve => self.approve(task, &truth, &view, &mut report).await,
            Mode::Manual => self.manual(task, &truth, &view, &mut report).await,
            Mode::Teleop => match self.teleop(task, &truth, &view, &mut report).await {
                Ok(jogging_s) => {
                    // Each jog ends before the next: the motion is done; judge it now.
                    report.commands = self.counted;
                    report.wall_s = started.elapsed().as_secs_f64();
                    report.motion_s = jogging_s;
                    let (after, _) = self.truth(task.mechanism).await?;
                    let (reached, moved) = report.judge(task, after.state.joint_value);
                    report.success = reached;
                    report.reason = moved;
                    report.world_version = self.world().map_or(0, |s| s.version);
                    return Ok(Pending { task: *task, report, started, executing: false, truth });
                }
                Err(e) => Err(e),
            },
        };
        report.commands = self.counted;
        if let Err(e) = prepared {
            report.reason = format!("{e:#}");
            report.wall_s = started.elapsed().as_secs_f64();
            return Ok(Pending { task: *task, report, started, executing: false, truth });
        }
        Ok(Pending { task: *task, report, started, executing: true, truth })
    }

    /// Waits for the end of the motion and judges it on the simulator's truth.
    pub async fn finish(&mut self, pending: Pending) -> anyhow::Result<TaskReport> {
        let Pending { task, mut report, started, executing, truth } = pending;
        if !executing {
            return Ok(report);
        }
        let task = &task;
        let end = tokio::time::timeout(
            EXECUTION_DEADLINE,
            self.latest.wait_for(|s| {
                s.as_ref().is_some_and(|s| {
                    matches!(s.phase(), TaskPhase::Succeeded | TaskPhase::Failed | TaskPhase::Cancelled)
                })
            }),
        )
        .await
        .context("the execution did not end in time")?
        .context("watch ended")?
        .clone()
        .unwrap_or_default();
        report.wall_s = started.elapsed().as_secs_f64();
        report.world_version = end.version;
        report.motion_s = end.progress.as_ref().map_or(0.0, |p| p.time_s);
        report.reason = end.events.last().map(|e| e.text.clone()).unwrap_or_default();
        if let Some(e) = &end.estimate {
            report.estimate_class = Some(e.class_name.clone());
            let axis = v3(e.axis_direction_in_base.as_ref());
            if axis.norm() > 0.5 {
                report.estimate_axis_error_deg =
                    Some(angle_deg(&axis, &v3(truth.state.axis_direction_in_base.as_ref())));
            }
        }
        let (after, _) = self.truth(task.mechanism).await?;
        let (reached, moved) = report.judge(task, after.state.joint_value);
        report.success = end.phase() == TaskPhase::Succeeded && reached;
        if end.phase() == TaskPhase::Succeeded && !reached {
            report.reason = moved;
        }
        Ok(report)
    }

    /// The rough rectangle around the part's pixels, grown 1.5x.
    fn rough_rect(view: &View, labels: &[u16], scale: f64) -> anyhow::Result<pb::PixelRect> {
        let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0, 0);
        for v in 0..view.height {
            for u in 0..view.width {
                if labels.contains(&view.label(u, v)) {
                    (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
                }
            }
        }
        if u1 < u0 {
            bail!("the part is not in view");
        }
        let (cu, cv) = (f64::from(u0 + u1) / 2.0, f64::from(v0 + v1) / 2.0);
        let (hu, hv) = (f64::from(u1 - u0 + 1) * scale / 2.0, f64::from(v1 - v0 + 1) * scale / 2.0);
        let (w, h) = (f64::from(view.width), f64::from(view.height));
        Ok(pb::PixelRect {
            u_min: (cu - hu).max(0.0),
            v_min: (cv - hv).max(0.0),
            u_max: (cu + hu).min(w),
            v_max: (cv + hv).min(h),
        })
    }

    /// The direction the part's grasp point should first move for the task.
    fn intended_direction(task: &Task, truth: &Truth, at: &Point3<f64>) -> Vector3<f64> {
        let axis = v3(truth.state.axis_direction_in_base.as_ref()).normalize() * task.goal.signum();
        match truth.state.joint_kind() {
            JointKind::Revolute => {
                let o = v3(truth.state.axis_origin_in_base.as_ref());
                let r = at.coords - o;
                let t = axis.cross(&r);
                if t.norm() > 1e-9 { t.normalize() } else { axis }
            }
            _ => axis,
        }
    }

    /// The approve level: one rough rectangle; the robot proposes; the supervisor checks
    /// the segment, the joint type and the direction, corrects what is wrong, sets the
    /// goal and approves.
    async fn approve(
        &mut self,
        task: &Task,
        truth: &Truth,
        view: &View,
        report: &mut TaskReport,
    ) -> anyhow::Result<()> {
        self.prepare_approved(task, truth, view, report).await?;
        let s = self.act(Action::Execute(pb::Empty {}), true).await?;
        if !matches!(s.phase(), TaskPhase::Executing | TaskPhase::Succeeded) {
            bail!("execution did not start (phase {:?}): {}", s.phase(), last_event(&s));
        }
        Ok(())
    }

    /// The approve level up to the plan the supervisor would approve.
    async fn prepare_approved(
        &mut self,
        task: &Task,
        truth: &Truth,
        view: &View,
        report: &mut TaskReport,
    ) -> anyhow::Result<pb::WorldState> {
        let rect = Self::rough_rect(view, &truth.target_labels, ROUGH_RECT_SCALE)?;
        let mut s = self
            .act(Action::Select(pb::SelectionStep { op: pb::SelectOp::Add as i32, rect: Some(rect), view: None }), true)
            .await?;
        // Wrong segment on screen: step through the suggestions (back to where the robot
        // stopped, it redoes the rest by itself).
        let on_part = |s: &pb::WorldState, view: &View| -> bool {
            let Some(i) = s.current_suggestion else { return false };
            let Some(g) = s.suggestions.get(i as usize) else { return false };
            let c = Point3::from(v3(g.centroid.as_ref()));
            view.pixel_of(&c).is_some_and(|(u, v)| {
                (-3i32..=3).any(|du| {
                    (-3i32..=3).any(|dv| {
                        let (u, v) = ((u as i32 + du).max(0) as u32, (v as i32 + dv).max(0) as u32);
                        truth.moving_labels.contains(&view.label(u, v))
                    })
                })
            })
        };
        if s.suggestions.is_empty() {
            bail!("no segment suggestions: {}", last_event(&s));
        }
        let mut steps = 0;
        while !on_part(&s, view) {
            steps += 1;
            if steps >= s.suggestions.len() {
                bail!("none of the {} suggestions is on the part", s.suggestions.len());
            }
            s = self.act(Action::NextSuggestion(pb::Empty {}), true).await?;
        }
        // Joint type: the fitted model must be the task's kind, else another hypothesis; with
        // none, he sets the joint by hand (and the robot goes on from there).
        let want = truth.state.joint_kind();
        let kind_of = |a: &pb::Affordance| a.joint();
        let fitted = s.affordance.filter(|a| kind_of(a) == want);
        if fitted.is_none() {
            match s.hypotheses.iter().position(|h| h.affordance.as_ref().is_some_and(|a| kind_of(a) == want)) {
                Some(i) => s = self.act(Action::ChooseHypothesis(i as u32), true).await?,
                None => {
                    let (a, _) = Self::hand_affordance(task, truth, view, report)?;
                    report.reason = format!("no {want:?} model fitted ({}): axis set by hand", last_event(&s));
                    s = self.act(Action::SetAffordance(a), true).await?;
                }
            }
        }
        let a = s.affordance.context("no affordance")?;
        report.hypothesis =
            s.chosen_hypothesis.and_then(|i| s.hypotheses.get(i as usize)).map(|h| h.description.clone());
        let axis = v3(a.axis_direction_in_base.as_ref());
        report.axis_error_deg = Some(angle_deg(&axis, &v3(truth.state.axis_direction_in_base.as_ref())));
        if want == JointKind::Revolute {
            report.axis_offset_m = Some(distance_to_axis(
                &v3(a.axis_point_in_base.as_ref()),
                &v3(truth.state.axis_origin_in_base.as_ref()),
                &v3(truth.state.axis_direction_in_base.as_ref()),
            ));
        }
        // Grasp point and direction: he drags the grasp point where he wants the hand and
        // flips the force if it points the wrong way (one adjustment for both).
        let proposed = Point3::from(v3(a.grasp_point_in_base.as_ref()));
        let grasp = match task.grasp_hint_m.filter(|_| task.approve_moves_grasp) {
            Some(h) => nearest_part_point(view, &truth.target_labels, &Point3::from(h)).unwrap_or(proposed),
            None => proposed,
        };
        let force = v3(a.force_direction_in_base.as_ref());
        let intended = Self::intended_direction(task, truth, &grasp);
        let moved = (grasp - proposed).norm() > 0.01;
        let flip = force.dot(&intended) < 0.0;
        if moved || flip {
            // Dragging the point keeps the force's sense; at the new point, along the motion.
            let force = if moved { intended } else { -force };
            s = self
                .act(
                    Action::AdjustGrasp(pb::AdjustGrasp {
                        grasp_point_in_base: Some(pbv(&grasp.coords)),
                        force_direction_in_base: Some(pbv(&force)),
                    }),
                    true,
                )
                .await?;
        }
        let asked = (report.goal_value - report.start_value).abs();
        let current_goal = s.affordance.as_ref().map_or(0.0, |a| a.goal);
        if (current_goal - asked).abs() > 1e-9 {
            s = self.act(Action::SetGoal(asked), true).await?;
        }
        if s.phase() != TaskPhase::Previewed {
            bail!("no plan to approve (phase {:?}): {}", s.phase(), last_event(&s));
        }
        report.grasp_quality = s.chosen_grasp.and_then(|i| s.grasps.get(i as usize)).map(|g| g.quality);
        if s.plan.as_ref().is_some_and(|p| p.reachable_fraction < PLAN_SHARE) {
            bail!(
                "the plan reaches only {:.0}% of the goal",
                s.plan.as_ref().map_or(0.0, |p| p.reachable_fraction) * 100.0
            );
        }
        Ok(s)
    }

    /// The teleoperation baseline: the operator moves the arm one joint at a time along a
    /// collision-free path, closes the gripper on the part and works the mechanism the same
    /// way. The path stands for a skilled operator's knowledge of where the arm must go: it
    /// is the one the planner finds for the task as he knows it, the axis as the manual
    /// level's supervisor sets it, not the robot's fit (planned, not executed, and not
    /// counted). Returns the wall time spent jogging, seconds.
    async fn teleop(
        &mut self,
        task: &Task,
        truth: &Truth,
        view: &View,
        report: &mut TaskReport,
    ) -> anyhow::Result<f64> {
        self.act(Action::SetAutonomy(AutonomyLevel::Approve as i32), false).await?;
        self.prepare_approved(task, truth, view, report).await?;
        // A path about the fitted axis (8 mm off on the valve) would hold the operator to
        // the robot's error: the wheel turned 0.875 of its goal along one.
        let (affordance, _) = Self::hand_affordance(task, truth, view, report)?;
        let s = self.act(Action::SetAffordance(affordance), false).await?;
        let reach = s.plan.as_ref().map_or(0.0, |p| p.reachable_fraction);
        if s.phase() != TaskPhase::Previewed || reach < PLAN_SHARE {
            bail!(
                "no path for the operator's axis (phase {:?}, {:.0}% of the goal): {}",
                s.phase(),
                reach * 100.0,
                last_event(&s)
            );
        }
        let plan = s.plan.clone().context("no plan")?;
        let holding_at = s
            .chosen_grasp
            .and_then(|i| s.grasps.get(i as usize))
            .and_then(|g| g.position_in_base)
            .context("no grasp")?;
        self.act(Action::NewTask(pb::Empty {}), false).await?;
        self.act(Action::SetAutonomy(AutonomyLevel::Manual as i32), false).await?;
        // Nothing of the robot's perception is used from here on.
        (report.axis_error_deg, report.axis_offset_m, report.grasp_quality) = (None, None, None);
        self.counted = 0;
        let path: Vec<Vec<f64>> = plan.joint_path.iter().map(|w| w.positions.clone()).collect();
        let grasp_at = plan.grasp_waypoint as usize;
        let Some(mut q) = path.first().cloned() else { bail!("empty joint path") };
        let started = Instant::now();
        let mut previous = 0;
        for (k, target) in path.iter().enumerate().skip(1) {
            let holding = k >= grasp_at;
            // Intermediate targets: coarse while moving freely, finer near the part (the last
            // straight stretch in to the grasp) and with it, whose arc a joint-by-joint
            // staircase must follow.
            let near = k + TELEOP_NEAR_WAYPOINTS >= grasp_at;
            let threshold = if holding || near { TELEOP_HOLDING_TARGET_RAD } else { TELEOP_FREE_TARGET_RAD };
            let last = k + 1 == path.len() || k + 1 == grasp_at;
            let far = target.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if far < threshold && !last {
                continue;
            }
            let hold = holding.then_some(holding_at);
            let settle = |m: usize| {
                if m + 1 == path.len() || m + 1 == grasp_at { TELEOP_FINAL_SETTLE_RAD } else { TELEOP_MIN_STEP_RAD }
            };
            let mut steps = Vec::new();
            let stairs = Stairs {
                max_step: TELEOP_MAX_STEP_RAD,
                min_step: TELEOP_MIN_STEP_RAD,
                order: JointOrder::ShoulderFirst,
                settle: settle(k),
            };
            if !self.staircase(&mut q, target, stairs, hold, &mut steps).await? {
                // Cornered: he backs off the way he came and follows every waypoint since the
                // last target on a fine staircase, which keeps to the planned path.
                for &(j, step) in steps.iter().rev() {
                    if !self.jog_joint(j, -step, hold).await? {
                        bail!(
                            "stuck at waypoint {k} after {} commands: backing off collides (last: {})",
                            self.counted,
                            self.last_refusal
                        );
                    }
                    q[j] -= step;
                }
                for (m, waypoint) in path.iter().enumerate().take(k + 1).skip(previous + 1) {
                    let from = q.clone();
                    let span = waypoint.iter().zip(&from).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    let pieces = (span / TELEOP_FINE_RAD).ceil().max(1.0) as usize;
                    let hold = (m >= grasp_at).then_some(holding_at);
                    for piece in 1..=pieces {
                        let t = piece as f64 / pieces as f64;
                        let via: Vec<f64> = from.iter().zip(waypoint).map(|(a, b)| a + (b - a) * t).collect();
                        // Where even the fine staircase is cornered (the path grazes the scene
                        // or the arm itself), he creeps (steps a quarter of the smallest), then
                        // tries the wrist's joints first: another corner of the staircase.
                        let mut fine = Vec::new();
                        let mut through = false;
                        for (min_step, order) in [
                            (TELEOP_MIN_STEP_RAD, JointOrder::ShoulderFirst),
                            (TELEOP_MIN_STEP_RAD / 4.0, JointOrder::ShoulderFirst),
                            (TELEOP_MIN_STEP_RAD / 4.0, JointOrder::WristFirst),
                        ] {
                            if self
                                .staircase(
                                    &mut q,
                                    &via,
                                    Stairs {
                                        max_step: TELEOP_FINE_RAD,
                                        min_step,
                                        order,
                                        settle: if piece == pieces { settle(m) } else { TELEOP_MIN_STEP_RAD },
                                    },
                                    hold,
                                    &mut fine,
                                )
                                .await?
                            {
                                through = true;
                                break;
                            }
                        }
                        if !through {
                            bail!(
                                "stuck at waypoint {m} after {} commands: every joint step would collide (last: {})",
                                self.counted,
                                self.last_refusal
                            );
                        }
                    }
                }
            }
            previous = k;
        }
        Ok(started.elapsed().as_secs_f64())
    }

    /// One counted joint step; false when the robot refuses it (it would collide).
    async fn jog_joint(&mut self, joint: usize, delta: f64, holding_at: Option<pb::Vector3>) -> anyhow::Result<bool> {
        let jog = pb::JogJoint { joint_index: joint as u32, delta, holding_at_in_base: holding_at };
        let s = self.act(Action::JogJoint(jog), true).await?;
        let event = last_event(&s);
        if event.starts_with("fault") {
            self.last_refusal = event;
            return Ok(false);
        }
        Ok(true)
    }

    /// Joint by joint from `q` to `target`, steps of at most `max_step`; a step the robot
    /// refuses (it would collide) waits until the other joints have moved, and is halved if
    /// nothing else can move, down to `min_step`. Each step taken goes to `steps`; false when
    /// cornered.
    async fn staircase(
        &mut self,
        q: &mut [f64],
        target: &[f64],
        stairs: Stairs,
        holding_at: Option<pb::Vector3>,
        steps: &mut Vec<(usize, f64)>,
    ) -> anyhow::Result<bool> {
        let Stairs { mut max_step, min_step, order, settle } = stairs;
        loop {
            let mut pending: Vec<usize> = (0..q.len()).filter(|&j| (target[j] - q[j]).abs() >= settle).collect();
            if order == JointOrder::WristFirst {
                pending.reverse();
            }
            if pending.is_empty() {
                return Ok(true);
            }
            let mut moved = false;
            for j in pending {
                let step = (target[j] - q[j]).clamp(-max_step, max_step);
                if !self.jog_joint(j, step, holding_at).await? {
                    continue;
                }
                q[j] += step;
                steps.push((j, step));
                moved = true;
            }
            if !moved {
                max_step /= 2.0;
                if max_step < min_step {
                    return Ok(false);
                }
            }
        }
    }

    /// The manual level: the supervisor paints the part with small rectangles, sets the axis,
    /// grasp point and force by hand, picks a grasp and approves.
    async fn manual(&mut self, task: &Task, truth: &Truth, view: &View, report: &mut TaskReport) -> anyhow::Result<()> {
        // He paints the face where the hand goes (all of the part without a preference).
        let face = task
            .grasp_hint_m
            .and_then(|h| nearest_part_point(view, &truth.target_labels, &Point3::from(h)))
            .and_then(|p| local_face(view, &truth.target_labels, &p));
        let tiles = part_tiles(view, &truth.target_labels, face);
        if tiles.is_empty() {
            bail!("the part is not in view");
        }
        for r in &tiles {
            self.act(
                Action::Select(pb::SelectionStep { op: pb::SelectOp::Add as i32, rect: Some(*r), view: None }),
                true,
            )
            .await?;
        }
        let s = self.act(Action::AcceptSegment(pb::Empty {}), true).await?;
        if s.phase() != TaskPhase::SegmentAccepted {
            bail!("segment not accepted: {}", last_event(&s));
        }
        let (affordance, grasp) = Self::hand_affordance(task, truth, view, report)?;
        self.act(Action::SetAffordance(affordance), true).await?;
        let s = self.act(Action::PlanGrasps(pb::Empty {}), true).await?;
        if s.grasps.is_empty() {
            bail!("no grasp candidates: {}", last_event(&s));
        }
        // He picks the best-looking grasp near his grasp point; when the robot cannot
        // reach it, the next one, through every candidate shown as reachable (the flag
        // leaves out the free motion to the pre-grasp, and the motion itself).
        let mut order: Vec<(usize, f64)> = s
            .grasps
            .iter()
            .enumerate()
            // The view greys out what the arm cannot reach.
            .filter(|(_, g)| g.reachable)
            .map(|(i, g)| (i, g.quality - 4.0 * (v3(g.position_in_base.as_ref()) - grasp.coords).norm()))
            .collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut last_try = match s.grasps.iter().find(|g| !g.reachable) {
            Some(g) if order.is_empty() => format!("no reachable candidate; the best: {}", g.unreachable_reason),
            _ => String::from("no reachable candidate"),
        };
        for &(i, _) in order.iter().take(MANUAL_MAX_GRASP_TRIES) {
            self.act(Action::ChooseGrasp(pb::ChooseGrasp { index: Some(i as u32) }), true).await?;
            let s = self.act(Action::Preview(pb::Empty {}), true).await?;
            last_try = format!("grasp {i}: {}", last_event(&s));
            if s.phase() == TaskPhase::Previewed && s.plan.as_ref().is_some_and(|p| p.reachable_fraction >= PLAN_SHARE)
            {
                report.grasp_quality = Some(s.grasps[i].quality);
                let s = self.act(Action::Execute(pb::Empty {}), true).await?;
                if !matches!(s.phase(), TaskPhase::Executing | TaskPhase::Succeeded) {
                    bail!("execution did not start: {}", last_event(&s));
                }
                return Ok(());
            }
        }
        bail!("none of the grasps he tried gives a full plan (of {} reachable; last, {last_try})", order.len())
    }

    /// The affordance as the supervisor sets it by hand: he clicks the grasp point on the
    /// part (the middle of its pixels, on the depth) and places the axis with the 3D handles,
    /// which we model as the true axis off by a hand's 2 degrees and 5 mm.
    fn hand_affordance(
        task: &Task,
        truth: &Truth,
        view: &View,
        report: &mut TaskReport,
    ) -> anyhow::Result<(pb::Affordance, Point3<f64>)> {
        let grasp = match task.grasp_hint_m {
            Some(h) => nearest_part_point(view, &truth.target_labels, &Point3::from(h)),
            None => part_centre(view, &truth.target_labels),
        }
        .context("no depth on the part")?;
        let axis_true = v3(truth.state.axis_direction_in_base.as_ref()).normalize();
        let tilt = Unit::new_normalize(axis_true.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize());
        let axis = UnitQuaternion::from_axis_angle(&tilt, 2f64.to_radians()) * axis_true;
        let origin = v3(truth.state.axis_origin_in_base.as_ref()) + tilt.into_inner() * 0.005;
        let force = Self::intended_direction(task, truth, &grasp);
        let joint = truth.state.joint_kind();
        report.axis_error_deg = Some(angle_deg(&axis, &axis_true));
        if joint == JointKind::Revolute {
            report.axis_offset_m =
                Some(distance_to_axis(&origin, &v3(truth.state.axis_origin_in_base.as_ref()), &axis_true));
        }
        let asked = (report.goal_value - report.start_value).abs();
        let affordance = pb::Affordance {
            joint: joint as i32,
            axis_point_in_base: Some(pbv(&origin)),
            axis_direction_in_base: Some(pbv(&axis)),
            grasp_point_in_base: Some(pbv(&grasp.coords)),
            force_direction_in_base: Some(pbv(&force)),
            goal: asked,
        };
        Ok((affordance, grasp))
    }

    /// Moves the arm to its rest configuration (between runs, so each starts from the same
    /// pose), dropping a prepared plan first. Not counted: it belongs to no task. Answers
    /// the world model's word on how it went; a stow that failed is no error here.
    pub async fn stow_arm(&mut self) -> anyhow::Result<String> {
        let phase = self.world().map(|w| w.phase).unwrap_or_default();
        if [pb::TaskPhase::GraspChosen, pb::TaskPhase::Previewed].map(|p| p as i32).contains(&phase) {
            self.act(Action::NewTask(pb::Empty {}), false).await?;
        }
        let s = self.act(Action::StowArm(pb::Empty {}), false).await?;
        anyhow::ensure!(!s.stowing, "the stow command answered while the arm still stows");
        Ok(s.events.iter().rev().find(|e| e.text.contains("stow")).map(|e| e.text.clone()).unwrap_or_default())
    }

    /// Puts a mechanism back to a value (between runs).
    pub async fn reset(&mut self, mechanism: &str, value: f64) -> anyhow::Result<()> {
        // The planner's last update of a held mechanism may still be on its way and land after
        // the reset: check that it held, and set it again if not.
        for attempt in 0..5 {
            self.sim
                .set_joints(pb::SetJointsRequest { joints: vec![pb::JointTarget { name: mechanism.into(), value }] })
                .await
                .context("SimulatorService/SetJoints")?;
            tokio::time::sleep(Duration::from_millis(300)).await;
            let (truth, _) = self.truth(mechanism).await?;
            if (truth.state.joint_value - value).abs() <= 1e-9 {
                return Ok(());
            }
            eprintln!(
                "reset of {mechanism} to {value:.4} did not hold (now {:.4}; attempt {attempt}): setting it again",
                truth.state.joint_value
            );
        }
        bail!("the {mechanism} would not stay at {value:.4}")
    }
}

fn last_event(s: &pb::WorldState) -> String {
    s.events.last().map(|e| e.text.clone()).unwrap_or_default()
}

fn distance_to_axis(p: &Vector3<f64>, origin: &Vector3<f64>, dir: &Vector3<f64>) -> f64 {
    let d = dir.normalize();
    let r = p - origin;
    (r - d * r.dot(&d)).norm()
}

/// Squares on the part that the manual supervisor adds one by one.
/// With `face`, only the part's pixels on that plane (point, unit normal) count: he paints
/// the face he wants the hand on, not every side of the part.
fn part_tiles(view: &View, labels: &[u16], face: Option<(Point3<f64>, Vector3<f64>)>) -> Vec<pb::PixelRect> {
    let on_face = |u: u32, v: u32| match &face {
        None => true,
        Some((p0, n)) => view.point_in_base(u, v).is_some_and(|p| (p - p0).dot(n).abs() <= FACE_BAND_M),
    };
    let mut out = Vec::new();
    for tv in 0..view.height / TILE_PX {
        for tu in 0..view.width / TILE_PX {
            let mut on = 0;
            for v in tv * TILE_PX..(tv + 1) * TILE_PX {
                for u in tu * TILE_PX..(tu + 1) * TILE_PX {
                    on += u32::from(labels.contains(&view.label(u, v)) && on_face(u, v));
                }
            }
            if f64::from(on) >= TILE_ON_PART * f64::from(TILE_PX * TILE_PX) {
                out.push(pb::PixelRect {
                    u_min: f64::from(tu * TILE_PX),
                    v_min: f64::from(tv * TILE_PX),
                    u_max: f64::from((tu + 1) * TILE_PX),
                    v_max: f64::from((tv + 1) * TILE_PX),
                });
            }
        }
    }
    merge_rows(out)
}

/// The plane of the part's surface around `p` (its points within [`FACE_RADIUS_M`]).
fn local_face(view: &View, labels: &[u16], p: &Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)> {
    let mut pts = Vec::new();
    for v in 0..view.height {
        for u in 0..view.width {
            if labels.contains(&view.label(u, v))
                && let Some(q) = view.point_in_base(u, v)
                && (q - p).norm() <= FACE_RADIUS_M
            {
                pts.push(q.coords);
            }
        }
    }
    if pts.len() < 10 {
        return None;
    }
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let cov = pts.iter().fold(nalgebra::Matrix3::zeros(), |a, q| a + (q - c) * (q - c).transpose());
    let e = cov.symmetric_eigen();
    let n = e.eigenvectors.column(e.eigenvalues.imin()).into_owned();
    Some((Point3::from(c), n.normalize()))
}

/// Neighbouring tiles in a row become one rectangle: fewer strokes, same pixels.
fn merge_rows(tiles: Vec<pb::PixelRect>) -> Vec<pb::PixelRect> {
    let mut out: Vec<pb::PixelRect> = Vec::new();
    for t in tiles {
        match out.last_mut() {
            Some(l) if l.v_min == t.v_min && l.u_max == t.u_min => l.u_max = t.u_max,
            _ => out.push(t),
        }
    }
    out
}

/// The part's visible point nearest `p` (where the supervisor clicks).
fn nearest_part_point(view: &View, labels: &[u16], p: &Point3<f64>) -> Option<Point3<f64>> {
    let mut best: Option<(f64, Point3<f64>)> = None;
    for v in 0..view.height {
        for u in 0..view.width {
            if labels.contains(&view.label(u, v))
                && let Some(q) = view.point_in_base(u, v)
            {
                let d = (q - p).norm();
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, q));
                }
            }
        }
    }
    best.map(|b| b.1)
}

/// The 3D point at the middle of the part's pixels (the pixel nearest their mean).
fn part_centre(view: &View, labels: &[u16]) -> Option<Point3<f64>> {
    let mut pts = Vec::new();
    for v in 0..view.height {
        for u in 0..view.width {
            if labels.contains(&view.label(u, v))
                && let Some(p) = view.point_in_base(u, v)
            {
                pts.push(p);
            }
        }
    }
    if pts.is_empty() {
        return None;
    }
    let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64;
    pts.into_iter().min_by(|a, b| (a.coords - mean).norm().total_cmp(&(b.coords - mean).norm()))
}

/// Runs the tasks in both modes, resetting each mechanism and stowing the arm after each
/// run; prints one JSON line per run and a table.
pub async fn run_all(channel: Channel, tasks: &[Task], modes: &[Mode]) -> anyhow::Result<Vec<TaskReport>> {
    let mut sup = Supervisor::connect(channel, "scripted-supervisor").await?;
    sup.take_control().await?;
    let mut reports = Vec::new();
    for &mode in modes {
        for task in tasks {
            let (truth, _) = sup.truth(task.mechanism).await?;
            let start = truth.state.joint_value;
            eprintln!("{} ({} level)", task.title, mode.name());
            let r = sup.run(task, mode).await?;
            println!("{}", r.json());
            reports.push(r);
            sup.reset(task.mechanism, start).await?;
            let t0 = std::time::Instant::now();
            let stowed = sup.stow_arm().await?;
            eprintln!("  {stowed} ({:.1} s wall)", t0.elapsed().as_secs_f64());
        }
    }
    sup.release().await?;
    print_table(&reports);
    Ok(reports)
}

pub fn print_table(reports: &[TaskReport]) {
    println!(
        "{:<7} {:<8} {:<7} {:>8} {:>7} {:>8} {:>16} {:>9} {:>9} {:>14}",
        "task",
        "level",
        "result",
        "commands",
        "wall s",
        "motion s",
        "joint start->end",
        "axis err",
        "axis off",
        "from motion"
    );
    for r in reports {
        let deg = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1} deg"));
        let est = match (&r.estimate_class, r.estimate_axis_error_deg) {
            (Some(c), Some(e)) => format!("{c} {e:.1} deg"),
            (Some(c), None) => c.clone(),
            _ => "-".into(),
        };
        println!(
            "{:<7} {:<8} {:<7} {:>8} {:>7.1} {:>8.1} {:>7.3}->{:<8.3} {:>9} {:>9} {:>14}",
            r.task,
            r.mode,
            if r.success { "ok" } else { "FAILED" },
            r.commands,
            r.wall_s,
            r.motion_s,
            r.start_value,
            r.end_value,
            deg(r.axis_error_deg),
            r.axis_offset_m.map_or("-".to_string(), |m| format!("{:.0} mm", m * 1e3)),
            est
        );
        if !r.success {
            println!("        why: {}", r.reason);
        }
    }
}

/// Parses `--tasks flap,lever` (all when empty).
pub fn select_tasks(list: &str) -> anyhow::Result<Vec<Task>> {
    if list.trim().is_empty() || list == "all" {
        return Ok(TASKS.to_vec());
    }
    list.split(',')
        .map(|k| {
            TASKS.iter().find(|t| t.key == k.trim()).copied().with_context(|| {
                format!("unknown task {k:?}; tasks: {}", TASKS.iter().map(|t| t.key).collect::<Vec<_>>().join(","))
            })
        })
        .collect()
}
