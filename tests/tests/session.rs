//! The shared world model over gRPC on the simulated busy box: a supervisor's commands, the
//! robot's own steps at each autonomy level, watchers, control, retries and the journal.

#![allow(clippy::unwrap_used, reason = "tests: a failed expectation should panic")]

use std::time::Duration;

use surrogate_compute::BackendChoice;
use surrogate_proto::v1::{
    AutonomyLevel, CommandRequest, Empty, FrameContent, FrameView, GetFrameRequest, GetSceneRequest, GetSceneResponse,
    JointKind, PixelRect, RgbdFrame, SelectOp, SelectionStep, TaskPhase, WatchRequest, WorldEvent, WorldState,
    command_request::Action, world_event,
};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::sim::SimConfig;
use surrogate_tests::{TestServer, request};
use tokio_stream::StreamExt as _;

async fn sim_server(journal: Option<std::path::PathBuf>) -> anyhow::Result<TestServer> {
    let config = ServerConfig {
        source: SourceConfig::Sim(SimConfig { seed: 11, rate_hz: 10.0, ..SimConfig::default() }),
        session_journal: journal,
        ..ServerConfig::default()
    };
    TestServer::with_config(BackendChoice::Cpu, config).await
}

async fn latest_frame(server: &TestServer) -> anyhow::Result<RgbdFrame> {
    let view = FrameView { content: FrameContent::Images as i32, include_labels: true, ..FrameView::default() };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        match server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: Some(view) })).await {
            Ok(r) => return r.into_inner().frame.ok_or_else(|| anyhow::anyhow!("no frame")),
            Err(s) if s.code() == tonic::Code::NotFound && tokio::time::Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Err(s) => return Err(s.into()),
        }
    }
}

/// The supervisor's rough rectangle around a mechanism's graspable part (1.5x its box).
fn rough_rect(frame: &RgbdFrame, scene: &GetSceneResponse, mechanism: &str) -> PixelRect {
    let ids: Vec<u16> =
        scene.labels.iter().filter(|l| l.mechanism == mechanism && l.planar_graspable).map(|l| l.id as u16).collect();
    let labels = frame.labels.as_ref().map(|l| l.data.clone()).unwrap_or_default();
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for i in 0..labels.len() / 2 {
        if ids.contains(&u16::from_le_bytes([labels[2 * i], labels[2 * i + 1]])) {
            let (u, v) = ((i % 640) as f64, (i / 640) as f64);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
    }
    let (cu, cv, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, 0.75 * (u1 - u0 + 1.0), 0.75 * (v1 - v0 + 1.0));
    PixelRect {
        u_min: (cu - hu).max(0.0),
        v_min: (cv - hv).max(0.0),
        u_max: (cu + hu).min(639.0),
        v_max: (cv + hv).min(479.0),
    }
}

struct Supervisor {
    client: surrogate_proto::v1::session_service_client::SessionServiceClient<tonic::transport::Channel>,
    id: &'static str,
    sent: u32,
}

impl Supervisor {
    async fn send(&mut self, action: Action) -> Result<surrogate_proto::v1::CommandResponse, tonic::Status> {
        self.sent += 1;
        let command_id = format!("{}-{}", self.id, self.sent);
        self.send_as(action, &command_id).await
    }

    async fn send_as(
        &mut self,
        action: Action,
        command_id: &str,
    ) -> Result<surrogate_proto::v1::CommandResponse, tonic::Status> {
        let req =
            CommandRequest { client_id: self.id.to_string(), command_id: command_id.to_string(), action: Some(action) };
        self.client.command(request(req)).await.map(tonic::Response::into_inner)
    }
}

fn state_of(e: &WorldEvent) -> Option<&WorldState> {
    match e.kind.as_ref()? {
        world_event::Kind::Snapshot(s) => Some(s),
        world_event::Kind::Change(c) => c.state.as_ref(),
    }
}

#[tokio::test]
async fn approve_level_prepares_the_lever_from_one_rectangle_and_every_watcher_sees_it() -> anyhow::Result<()> {
    let server = sim_server(None).await?;
    let scene = server.simulator().get_scene(request(GetSceneRequest {})).await?.into_inner();
    let frame = latest_frame(&server).await?;
    let mut w1 = server.session().watch(request(WatchRequest {})).await?.into_inner();
    let mut w2 = server.session().watch(request(WatchRequest {})).await?.into_inner();
    let mut sup = Supervisor { client: server.session(), id: "alice", sent: 0 };

    sup.send(Action::TakeControl(Empty {})).await?;
    sup.send(Action::SetAutonomy(AutonomyLevel::Approve as i32)).await?;
    let rect = rough_rect(&frame, &scene, "lever");
    let r = sup.send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: Some(rect) })).await?;
    // The robot accepted the best suggestion and fitted the lever; grasps need the planner.
    let state = match w1.next().await {
        Some(Ok(_)) => {
            let mut last = None;
            while let Some(Ok(e)) = w1.next().await {
                let s = state_of(&e).cloned();
                let done = s.as_ref().is_some_and(|s| s.version >= r.version);
                last = s;
                if done {
                    break;
                }
            }
            last.ok_or_else(|| anyhow::anyhow!("no state"))?
        }
        other => anyhow::bail!("watch: {other:?}"),
    };
    assert_eq!(
        state.phase(),
        TaskPhase::AffordanceSet,
        "{:?}",
        state.events.iter().map(|e| &e.text).collect::<Vec<_>>()
    );
    assert!(state.segment_points.is_some_and(|p| p > 300), "{:?}", state.segment_points);
    let a = state.affordance.as_ref().ok_or_else(|| anyhow::anyhow!("no affordance"))?;
    assert_eq!(a.joint(), JointKind::Revolute);
    // Against the lever's true axis.
    let lever = scene.mechanisms.iter().find(|m| m.name == "lever").ok_or_else(|| anyhow::anyhow!("no lever"))?;
    let t = lever.axis_direction_in_base.unwrap_or_default();
    let d = a.axis_direction_in_base.unwrap_or_default();
    let cos = (t.x * d.x + t.y * d.y + t.z * d.z).abs();
    assert!(cos > 5f64.to_radians().cos(), "lever axis {d:?} vs {t:?}");
    assert!(state.events.iter().any(|e| e.text.contains("planner")), "the missing planner is said");
    assert!(sup.sent <= 6);

    // The second watcher saw the same versions, in order, ending at the same one.
    let mut versions = Vec::new();
    while let Some(Ok(e)) = w2.next().await {
        let v = state_of(&e).map_or(0, |s| s.version);
        versions.push(v);
        if v >= r.version {
            break;
        }
    }
    assert!(versions.windows(2).all(|p| p[1] == p[0] + 1), "{versions:?}");
    assert_eq!(versions.last(), Some(&r.version));
    server.stop().await
}

#[tokio::test]
async fn commands_out_of_order_retried_or_without_control() -> anyhow::Result<()> {
    let server = sim_server(None).await?;
    let mut alice = Supervisor { client: server.session(), id: "alice", sent: 0 };
    let mut bob = Supervisor { client: server.session(), id: "bob", sent: 0 };
    let s = alice.send(Action::Execute(Empty {})).await.unwrap_err();
    assert_eq!(s.code(), tonic::Code::PermissionDenied, "{s:?}");
    alice.send(Action::TakeControl(Empty {})).await?;
    let s = bob.send(Action::TakeControl(Empty {})).await.unwrap_err();
    assert_eq!(s.code(), tonic::Code::PermissionDenied);
    assert!(s.message().contains("alice"), "{}", s.message());
    let s = alice.send(Action::Execute(Empty {})).await.unwrap_err();
    assert_eq!(s.code(), tonic::Code::FailedPrecondition);
    assert!(s.message().contains("Idle"), "says the phase: {}", s.message());
    let s = alice.send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: None })).await.unwrap_err();
    assert_eq!(s.code(), tonic::Code::InvalidArgument);
    assert!(s.message().contains("select.rect"), "{}", s.message());
    let s = alice.send(Action::SetAutonomy(9)).await.unwrap_err();
    assert!(s.message().contains("set_autonomy"), "{}", s.message());
    // Retried: acts once.
    let first = alice.send_as(Action::SetAutonomy(AutonomyLevel::Suggest as i32), "same").await?;
    let again = alice.send_as(Action::SetAutonomy(AutonomyLevel::Suggest as i32), "same").await?;
    assert!(!first.duplicate && again.duplicate);
    assert_eq!(first.version, again.version);
    server.stop().await
}

#[tokio::test]
async fn a_restarted_service_resumes_the_task_from_its_journal() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let journal = dir.path().join("world.jsonl");
    let version = {
        let server = sim_server(Some(journal.clone())).await?;
        let scene = server.simulator().get_scene(request(GetSceneRequest {})).await?.into_inner();
        let frame = latest_frame(&server).await?;
        let mut sup = Supervisor { client: server.session(), id: "alice", sent: 0 };
        sup.send(Action::TakeControl(Empty {})).await?;
        sup.send(Action::SetAutonomy(AutonomyLevel::Suggest as i32)).await?;
        let rect = rough_rect(&frame, &scene, "drawer");
        let r = sup.send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: Some(rect) })).await?;
        assert_eq!(r.phase(), TaskPhase::Suggested);
        server.stop().await?;
        r.version
    };
    let server = sim_server(Some(journal)).await?;
    let mut w = server.session().watch(request(WatchRequest {})).await?.into_inner();
    let first = w.next().await.ok_or_else(|| anyhow::anyhow!("no snapshot"))??;
    let state = state_of(&first).ok_or_else(|| anyhow::anyhow!("no state"))?;
    assert_eq!(state.version, version);
    assert_eq!(state.phase(), TaskPhase::Suggested);
    assert_eq!(state.controller, "alice");
    assert!(!state.suggestions.is_empty());
    server.stop().await
}
