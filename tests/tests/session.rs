//! The shared world model over gRPC on the simulated busy box: a supervisor's commands, the
//! robot's own steps at each autonomy level, watchers, control, retries and the journal.

#![allow(clippy::unwrap_used, reason = "tests: a failed expectation should panic")]

use std::time::Duration;

use surrogate_compute::BackendChoice;
use surrogate_proto::v1::{
    AutonomyLevel, CommandRequest, Empty, FrameContent, FrameView, GetFrameRequest, GetSceneRequest, JointKind,
    PixelRect, SelectOp, SelectionStep, TaskPhase, WatchRequest, WorldEvent, WorldState, command_request::Action,
    world_event,
};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::sim::SimConfig;
use surrogate_tests::{TestServer, request};
use tokio_stream::StreamExt as _;

mod common;
use common::{latest_frame, rough_rect};

async fn sim_server(journal: Option<std::path::PathBuf>) -> anyhow::Result<TestServer> {
    let config = ServerConfig {
        source: SourceConfig::Sim(SimConfig { seed: 11, rate_hz: 10.0, ..SimConfig::default() }),
        session_journal: journal,
        ..ServerConfig::default()
    };
    TestServer::with_config(BackendChoice::Cpu, config).await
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
    let r = sup.send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: Some(rect), view: None })).await?;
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

    // The step it could not take is not tried (and reported) again while nothing changes:
    // handing control over and back leaves one report.
    sup.send(Action::ReleaseControl(Empty {})).await?;
    sup.send(Action::TakeControl(Empty {})).await?;
    let mut w3 = server.session().watch(request(WatchRequest {})).await?.into_inner();
    let snapshot = match w3.next().await {
        Some(Ok(e)) => state_of(&e).cloned().ok_or_else(|| anyhow::anyhow!("no snapshot"))?,
        other => anyhow::bail!("watch: {other:?}"),
    };
    let reports = snapshot.events.iter().filter(|e| e.text.contains("needs the planner")).count();
    assert_eq!(reports, 1, "{:?}", snapshot.events.iter().map(|e| &e.text).collect::<Vec<_>>());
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
    let s = alice
        .send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: None, view: None }))
        .await
        .unwrap_err();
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
        let r =
            sup.send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: Some(rect), view: None })).await?;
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

/// A GUI draws in its own camera: a rectangle drawn in a view at half the sensor's resolution
/// (same pose) selects the same points as the full-size one; GetSelection gives those points
/// and the robot's suggestion in the base frame; a bad view is refused naming its field and
/// changes nothing; WatchRobot without a planner says so.
#[tokio::test]
async fn a_rectangle_drawn_in_a_gui_view_selects_and_the_points_come_back() -> anyhow::Result<()> {
    use surrogate_proto::v1::{CameraInfo, GetSelectionRequest, Transform, ViewCamera, WatchRobotRequest};
    let server = sim_server(None).await?;
    let scene = server.simulator().get_scene(request(GetSceneRequest {})).await?.into_inner();
    let frame = latest_frame(&server).await?;
    let mut sup = Supervisor { client: server.session(), id: "alice", sent: 0 };
    sup.send(Action::TakeControl(Empty {})).await?;
    sup.send(Action::SetAutonomy(AutonomyLevel::Suggest as i32)).await?;
    let rect = rough_rect(&frame, &scene, "lever");

    let none = server.session().get_selection(request(GetSelectionRequest {})).await.unwrap_err();
    assert_eq!(none.code(), tonic::Code::NotFound, "{none:?}");

    sup.send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: Some(rect), view: None })).await?;
    let sensor = server.session().get_selection(request(GetSelectionRequest {})).await?.into_inner();
    let sensor_points = sensor.selected_in_base.as_ref().map_or(0, |c| c.width * c.height);
    assert!(sensor_points > 300, "{sensor_points}");
    sup.send(Action::NewTask(Empty {})).await?;

    let k = frame.camera_info.as_ref().map(|c| c.k.clone()).unwrap_or_default();
    let half = |k: &[f64]| vec![k[0] / 2.0, 0.0, k[2] / 2.0, 0.0, k[4] / 2.0, k[5] / 2.0, 0.0, 0.0, 1.0];
    let identity = Transform {
        translation: Some(surrogate_proto::v1::Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
        rotation: Some(surrogate_proto::v1::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    };
    let view = |k: Vec<f64>| ViewCamera {
        camera_info: Some(CameraInfo { width: 320, height: 240, k, ..CameraInfo::default() }),
        view_from_camera: Some(identity),
    };
    let small = PixelRect {
        u_min: rect.u_min / 2.0,
        v_min: rect.v_min / 2.0,
        u_max: rect.u_max / 2.0,
        v_max: rect.v_max / 2.0,
    };
    let before = sup.send(Action::SetAutonomy(AutonomyLevel::Suggest as i32)).await?.version;
    let bad = sup
        .send(Action::Select(SelectionStep {
            op: SelectOp::Add as i32,
            rect: Some(small),
            view: Some(view(vec![0.0; 9])),
        }))
        .await
        .unwrap_err();
    assert_eq!(bad.code(), tonic::Code::InvalidArgument, "{bad:?}");
    assert!(bad.message().contains("select.view.camera_info.k"), "{}", bad.message());
    let after = sup.send(Action::SetAutonomy(AutonomyLevel::Suggest as i32)).await?.version;
    assert_eq!(after, before + 1, "the refused view changed nothing");

    let r = sup
        .send(Action::Select(SelectionStep { op: SelectOp::Add as i32, rect: Some(small), view: Some(view(half(&k))) }))
        .await?;
    assert_eq!(r.phase(), TaskPhase::Suggested);
    let got = server.session().get_selection(request(GetSelectionRequest {})).await?.into_inner();
    let points = got.selected_in_base.as_ref().map_or(0, |c| c.width * c.height);
    let share = f64::from(points) / f64::from(sensor_points);
    assert!((0.9..1.1).contains(&share), "half-size view selected {points} of the sensor's {sensor_points}");
    let segment = got.segment_in_base.as_ref().map_or(0, |c| c.width * c.height);
    assert!(segment > 100 && segment <= points, "segment {segment} of {points}");
    // The points are in the base frame: near the lever's true position.
    let cloud = got.selected_in_base.unwrap_or_default();
    let lever =
        scene.mechanisms.iter().find(|m| m.name == "lever").and_then(|m| m.axis_origin_in_base).unwrap_or_default();
    let f = |i: usize| f32::from_le_bytes([cloud.data[i], cloud.data[i + 1], cloud.data[i + 2], cloud.data[i + 3]]);
    let step = cloud.point_step as usize;
    let n = cloud.data.len() / step;
    let mean: Vec<f64> =
        (0..3).map(|c| (0..n).map(|p| f64::from(f(p * step + 4 * c))).sum::<f64>() / n as f64).collect();
    let d = ((mean[0] - lever.x).powi(2) + (mean[1] - lever.y).powi(2) + (mean[2] - lever.z).powi(2)).sqrt();
    assert!(d < 0.3, "selection centroid {mean:?} is {d} m from the lever's axis point {lever:?}");
    // The world model keeps the view the rectangle was drawn in.
    let mut w = server.session().watch(request(WatchRequest {})).await?.into_inner();
    let snap = w.next().await.ok_or_else(|| anyhow::anyhow!("no snapshot"))??;
    let step0 = state_of(&snap).and_then(|s| s.selection.first().cloned()).ok_or_else(|| anyhow::anyhow!("no step"))?;
    assert_eq!(step0.view.and_then(|v| v.camera_info).map(|c| c.width), Some(320));

    // The frozen frame is served after it has left the ring (so a second GUI can show it).
    use surrogate_proto::v1::GetFrameSourceRequest;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while server.frames().get_frame_source(request(GetFrameSourceRequest {})).await?.into_inner().oldest_frame_id
        <= got.frame_id
    {
        assert!(tokio::time::Instant::now() < deadline, "the ring never moved past frame {}", got.frame_id);
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let view = FrameView { content: FrameContent::Images as i32, ..FrameView::default() };
    let frozen =
        server.frames().get_frame(request(GetFrameRequest { frame_id: got.frame_id, view: Some(view) })).await?;
    assert_eq!(frozen.into_inner().frame.map(|f| f.frame_id), Some(got.frame_id));

    let s = server.session().watch_robot(request(WatchRobotRequest { max_rate_hz: 0.0 })).await.unwrap_err();
    assert_eq!(s.code(), tonic::Code::Unavailable, "{s:?}");
    assert!(s.message().contains("planner"), "{}", s.message());
    server.stop().await
}
