//! The session client: the gRPC calls the supervisor makes to the session, frame and
//! simulator services, and the control it holds.

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};

use surrogate_proto::geometry::isometry_or_identity;
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::frame_service_client::FrameServiceClient;
use surrogate_proto::v1::session_service_client::SessionServiceClient;
use surrogate_proto::v1::simulator_service_client::SimulatorServiceClient;
use surrogate_proto::v1::{
    self as pb, CommandRequest, FrameContent, FrameView, GetFrameRequest, GetSceneRequest, SessionHeartbeatRequest,
    WatchRequest, world_event,
};
use tokio::sync::watch;
use tokio_stream::StreamExt as _;
use tonic::transport::Channel;

use super::view::{View, decode_depth, decode_mono16};

/// Heartbeat period: well inside the robot's 250 ms watchdog, with room for a busy machine.
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(50);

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
    pub(super) counted: u32,
    pub(super) latest: watch::Receiver<Option<pb::WorldState>>,
    heartbeat: Option<tokio::task::JoinHandle<()>>,
    /// Why the robot refused the last joint step (teleoperation), for a report that gets stuck.
    pub(super) last_refusal: String,
}

/// The true mechanism and its part labels, from GetScene.
#[derive(Debug)]
pub(super) struct Truth {
    pub(super) state: pb::MechanismState,
    /// The part the supervisor aims at (the planar graspable one), and all moving parts.
    pub(super) target_labels: Vec<u16>,
    pub(super) moving_labels: Vec<u16>,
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

    pub(super) async fn act(&mut self, action: Action, counted: bool) -> anyhow::Result<pb::WorldState> {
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

    pub(super) async fn truth(&mut self, mechanism: &str) -> anyhow::Result<(Truth, pb::GetSceneResponse)> {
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

    pub(super) async fn view(&mut self) -> anyhow::Result<View> {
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
            base_from_camera: isometry_or_identity(f.base_from_camera.as_ref()),
        })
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

pub(super) fn last_event(s: &pb::WorldState) -> String {
    s.events.last().map(|e| e.text.clone()).unwrap_or_default()
}
