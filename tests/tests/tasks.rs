//! The busy-box tasks end to end over gRPC on the CPU backend: the service (the simulated
//! busy box laid out for the PR2's right arm) and the planner service, each on 127.0.0.1:0,
//! wired to each other as in the README's main command, driven by the scripted supervisor of
//! `surrogate-cli tasks`. Success is the simulator's true joint value reaching the goal.
//!
//! One test function per story, each with its own pair of servers, one after another (a
//! lock): on a 2-core machine two stacks at once would squeeze the 250 ms heartbeat watchdog.

#![allow(clippy::unwrap_used, reason = "tests: a failed expectation should panic")]

use std::time::Duration;

use surrogate_cli::tasks::{Mode, Supervisor, TASKS, Task, TaskReport};
use surrogate_compute::BackendChoice;
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::{self as pb, TaskPhase};
use surrogate_tests::{TestServer, request};

mod common;
use common::{SERIAL, Stack, latest_frame, rough_rect, service_config, stack};
use tokio::net::TcpListener;

async fn supervisor(stack: &Stack, id: &str) -> Supervisor {
    let mut sup = Supervisor::connect(stack.service().channel.clone(), id).await.unwrap();
    // The first frames take a moment to render.
    sup.wait_until(Duration::from_secs(30), |_| true).await.unwrap();
    sup
}

fn assert_success(r: &TaskReport, max_commands: Option<u32>) {
    assert!(r.success, "{} at the {} level failed: {}\n{}", r.task, r.mode, r.reason, r.json());
    if let Some(max) = max_commands {
        assert!(r.commands <= max, "{} at the {} level took {} commands (at most {max})", r.task, r.mode, r.commands);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn every_task_succeeds_at_the_approve_and_manual_levels() {
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let mut sup = supervisor(&stack, "scripted").await;
    sup.take_control().await.unwrap();
    let mut reports = Vec::new();
    for mode in [Mode::Approve, Mode::Manual] {
        for task in &TASKS {
            let start = sup.joint_value(task.mechanism).await.unwrap();
            let r = sup.run(task, mode).await.unwrap();
            println!("{}", r.json());
            reports.push(r);
            sup.reset(task.mechanism, start).await.unwrap();
            // Each run starts from the arm's rest configuration (the teleoperated baseline
            // after the last starts where the arm is: from the tuck it would take more steps).
            if !(mode == Mode::Manual && task.key == TASKS[TASKS.len() - 1].key) {
                let stowed = sup.stow_arm().await.unwrap();
                assert!(stowed.starts_with("arm stowed"), "{stowed}");
            }
        }
    }
    // The baseline: the lever by joint-by-joint teleoperation.
    let start = sup.joint_value("lever").await.unwrap();
    let teleop = sup.run(&lever(), Mode::Teleop).await.unwrap();
    println!("{}", teleop.json());
    sup.reset("lever", start).await.unwrap();
    reports.push(teleop);
    surrogate_cli::tasks::print_table(&reports);
    for r in &reports {
        // The target: at most 6 supervisor commands from selection to execution.
        assert_success(r, (r.mode == "approve").then_some(6));
    }
    // Manual takes more of the supervisor than approving what the robot prepared.
    let commands = |mode: &str| reports.iter().filter(|r| r.mode == mode).map(|r| r.commands).sum::<u32>();
    assert!(commands("manual") > commands("approve"));
    let lever_approve = reports.iter().find(|r| r.task == "lever" && r.mode == "approve").unwrap();
    assert!(commands("teleop") > 5 * lever_approve.commands, "teleoperation takes many more commands");
}

/// Commands sent together are carried out one at a time: grasps planned again while the
/// supervisor raises the level to approve. The robot's steps at the new level wait for the new
/// grasps and pick once; interleaved, it would pick from the old list while the new one was
/// being made (the pick, or the new list, then arrives in a phase that no longer takes it).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn commands_sent_together_are_carried_out_one_at_a_time() {
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let server = stack.service();
    let (mut sup, ready) = lever_grasps_ready(&stack).await;
    let command = |id: &str, action: Action| {
        let mut client = pb::session_service_client::SessionServiceClient::new(server.channel.clone());
        let req = command_request("alice", id, action);
        async move { client.command(req).await }
    };
    let plan = command("together-1", Action::PlanGrasps(pb::Empty {}));
    let approve = async {
        // After the plan's command has been taken.
        tokio::time::sleep(Duration::from_millis(100)).await;
        command("together-2", Action::SetAutonomy(pb::AutonomyLevel::Approve as i32)).await
    };
    let (plan, approve) = tokio::join!(plan, approve);
    plan.unwrap();
    approve.unwrap();
    let done = sup.wait_until(Duration::from_secs(60), |s| s.phase() == TaskPhase::Previewed).await.unwrap();
    let since: Vec<&str> = done.events.iter().filter(|e| e.version > ready.version).map(|e| e.text.as_str()).collect();
    assert!(!since.iter().any(|e| e.starts_with("fault")), "{since:#?}");
    assert_eq!(since.iter().filter(|e| e.ends_with("grasp candidates")).count(), 1, "{since:#?}");
    assert_eq!(since.iter().filter(|e| e.contains("the robot picked grasp")).count(), 1, "{since:#?}");
}

/// A command's work runs to its end when its caller stops waiting (a deadline passed, a tab
/// closed): the world model has taken the command, and every watcher sees what came of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_command_is_carried_out_after_its_caller_stops_waiting() {
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let (mut sup, ready) = lever_grasps_ready(&stack).await;
    let mut client = pb::session_service_client::SessionServiceClient::new(stack.service().channel.clone());
    let mut req = command_request("alice", "short-deadline", Action::PlanGrasps(pb::Empty {}));
    // Planning grasps with the reach check takes seconds; the caller gives up much sooner.
    req.set_timeout(Duration::from_millis(150));
    let err = client.command(req).await.unwrap_err();
    assert!(matches!(err.code(), tonic::Code::DeadlineExceeded | tonic::Code::Cancelled), "{err:?}");
    let planned =
        |s: &pb::WorldState| s.events.iter().any(|e| e.version > ready.version && e.text.ends_with("grasp candidates"));
    let done = sup.wait_until(Duration::from_secs(60), planned).await.unwrap();
    assert_eq!(done.phase(), TaskPhase::GraspsReady, "{:?}", done.events.last());
}

/// A client without control is refused at once, not after the work under way: a watcher's key
/// press answers while the controller's grasps are still being planned.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_client_without_control_is_refused_while_work_is_under_way() {
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let (_sup, _ready) = lever_grasps_ready(&stack).await;
    let client = || pb::session_service_client::SessionServiceClient::new(stack.service().channel.clone());
    let (mut alice, mut bob) = (client(), client());
    let plan = alice.command(command_request("alice", "plan-again", Action::PlanGrasps(pb::Empty {})));
    tokio::pin!(plan);
    let refused = async {
        // After Alice's command has been taken.
        tokio::time::sleep(Duration::from_millis(100)).await;
        bob.command(command_request("bob", "bob-1", Action::NextSuggestion(pb::Empty {}))).await
    };
    tokio::select! {
        r = &mut plan => panic!("the plan answered before the refusal: {r:?}"),
        r = refused => assert_eq!(r.unwrap_err().code(), tonic::Code::PermissionDenied),
    }
    plan.await.unwrap();
}

/// A command as a client sends it itself, beside the scripted supervisor.
fn command_request(client: &str, id: &str, action: Action) -> tonic::Request<pb::CommandRequest> {
    request(pb::CommandRequest { client_id: client.into(), command_id: id.into(), action: Some(action) })
}

/// The lever's grasps at the suggest level, planned by the robot for the accepted segment.
async fn lever_grasps_ready(stack: &Stack) -> (Supervisor, pb::WorldState) {
    let server = stack.service();
    let scene = server.simulator().get_scene(request(pb::GetSceneRequest {})).await.unwrap().into_inner();
    let frame = latest_frame(server).await.unwrap();
    let mut sup = supervisor(stack, "alice").await;
    sup.take_control().await.unwrap();
    sup.send(Action::SetAutonomy(pb::AutonomyLevel::Suggest as i32)).await.unwrap();
    let rect = rough_rect(&frame, &scene, "lever");
    let step = pb::SelectionStep { op: pb::SelectOp::Add as i32, rect: Some(rect), view: None };
    sup.send(Action::Select(step)).await.unwrap();
    let ready = sup.send(Action::AcceptSegment(pb::Empty {})).await.unwrap();
    assert_eq!(ready.phase(), TaskPhase::GraspsReady, "{:?}", ready.events.last());
    (sup, ready)
}

fn lever() -> Task {
    *TASKS.iter().find(|t| t.key == "lever").unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_lost_heartbeat_stops_the_arm_and_only_the_controller_resumes_it() {
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let mut sup = supervisor(&stack, "alice").await;
    let mut other = supervisor(&stack, "bob").await;
    sup.take_control().await.unwrap();
    let pending = sup.begin(&lever(), Mode::Approve).await.unwrap();
    assert!(pending.executing, "{}", pending.report.reason);
    sup.wait_until(Duration::from_secs(20), |s| s.progress.as_ref().is_some_and(|p| p.time_s > 0.3)).await.unwrap();

    // Bob watches; his heartbeat does not count and he may not command the arm.
    let mut bob_session = pb::session_service_client::SessionServiceClient::new(stack.service().channel.clone());
    let hb = bob_session.heartbeat(pb::SessionHeartbeatRequest { client_id: "bob".into() }).await.unwrap_err();
    assert_eq!(hb.code(), tonic::Code::PermissionDenied, "{}", hb.message());
    let err = other.send(Action::Pause(pb::Empty {})).await.unwrap_err();
    let status = err.downcast_ref::<tonic::Status>().or_else(|| err.root_cause().downcast_ref::<tonic::Status>());
    assert_eq!(status.map(tonic::Status::code), Some(tonic::Code::PermissionDenied), "{err:#}");

    // Alice's connection "drops": the robot stops by itself and the task pauses.
    sup.stop_heartbeat();
    let paused = sup.wait_until(Duration::from_secs(5), |s| s.phase() == TaskPhase::Paused).await.unwrap();
    let event = paused.events.last().unwrap().text.clone();
    assert!(event.contains("heartbeat"), "{event}");
    let t_stop = paused.progress.as_ref().unwrap().time_s;
    tokio::time::sleep(Duration::from_millis(800)).await;
    let still = sup.world().unwrap();
    assert_eq!(still.phase(), TaskPhase::Paused, "heartbeats returning alone must not restart motion");
    let t_later = still.progress.as_ref().unwrap().time_s;
    assert!(t_later - t_stop < 0.5, "the arm kept going: {t_stop} -> {t_later}");

    // Resume without a fresh heartbeat: the planner refuses, and the world model says the
    // task is still paused, not executing.
    let _ = sup.send(Action::Resume(pb::Empty {})).await;
    let refused = sup
        .wait_until(Duration::from_secs(5), |s| s.events.iter().any(|e| e.text.contains("resume refused")))
        .await
        .unwrap();
    assert_eq!(refused.phase(), TaskPhase::Paused, "{:?}", refused.events.last());

    // Back online, she resumes; the arm moves on.
    sup.start_heartbeat();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(sup.world().unwrap().phase(), TaskPhase::Paused);
    sup.send(Action::Resume(pb::Empty {})).await.unwrap();
    sup.wait_until(Duration::from_secs(10), |s| s.progress.as_ref().is_some_and(|p| p.time_s > t_later + 0.2))
        .await
        .unwrap();

    // She pauses again and starts the task afresh from where the arm stands: the motion the
    // planner still held for the old task must not block the new one.
    sup.send(Action::Pause(pb::Empty {})).await.unwrap();
    sup.wait_until(Duration::from_secs(5), |s| s.phase() == TaskPhase::Paused).await.unwrap();
    drop(pending);
    let again = sup.begin(&lever(), Mode::Approve).await.unwrap();
    assert!(again.executing, "{}", again.report.reason);
    let r = sup.finish(again).await.unwrap();
    println!("{}", r.json());
    assert_success(&r, None);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_restarted_service_resumes_the_task_from_its_journal_after_confirmation() {
    let dir = tempfile::tempdir().unwrap();
    let journal = dir.path().join("session.jsonl");
    let _serial = SERIAL.lock().await;
    let mut stack = stack(Some(journal.clone())).await;
    let task = *TASKS.iter().find(|t| t.key == "drawer").unwrap();
    let (start, version_before) = {
        let mut sup = supervisor(&stack, "alice").await;
        sup.take_control().await.unwrap();
        let start = sup.joint_value(task.mechanism).await.unwrap();
        let pending = sup.begin(&task, Mode::Approve).await.unwrap();
        assert!(pending.executing, "{}", pending.report.reason);
        let s = sup
            .wait_until(Duration::from_secs(20), |s| s.progress.as_ref().is_some_and(|p| p.time_s > 0.5))
            .await
            .unwrap();
        sup.stop_heartbeat();
        (start, s.version)
    };
    // The service goes down mid-motion (the planner stops the arm: no more heartbeats)
    // and comes back on the same port with the same journal.
    let old = stack.service.take().unwrap();
    let addr = old.addr;
    old.stop().await.unwrap();
    let engine = surrogate_tests::engine(BackendChoice::Cpu).await.unwrap().unwrap();
    // The port is free again once the old server has stopped.
    let listener = TcpListener::bind(addr).await.unwrap();
    let config = service_config(&stack.planner_url, Some(journal.clone()));
    stack.service = Some(TestServer::start_on(listener, engine, config).await.unwrap());

    let mut sup = supervisor(&stack, "alice").await;
    let s = sup.world().unwrap();
    assert_eq!(s.phase(), TaskPhase::Interrupted, "{:?}", s.events.last());
    assert!(s.version > version_before, "the journal's versions go on");
    assert_eq!(s.controller, "alice", "control survives the restart");
    // Nothing moves until she confirms; then the robot plans again from where the arm is.
    sup.start_heartbeat();
    let s = sup.send(Action::ConfirmResume(pb::Empty {})).await.unwrap();
    assert_eq!(s.phase(), TaskPhase::Previewed, "{:?}", s.events.iter().rev().take(6).collect::<Vec<_>>());
    assert!(
        s.events.iter().any(|e| e.text.contains("selection made again")),
        "the selection is made again on a fresh frame"
    );
    sup.send(Action::Execute(pb::Empty {})).await.unwrap();
    let end = sup
        .wait_until(Duration::from_secs(60), |s| matches!(s.phase(), TaskPhase::Succeeded | TaskPhase::Failed))
        .await
        .unwrap();
    assert_eq!(end.phase(), TaskPhase::Succeeded, "{:?}", end.events.last());
    // The restarted simulator starts from its layout; the pull still has to reach the goal.
    let value = sup.joint_value(task.mechanism).await.unwrap();
    assert!(value - start >= 0.9 * task.goal, "drawer at {value} from {start}");
}

/// A GUI draws the robot from WatchRobot: the planner's robot with its URDF and the joints it
/// holds (the torso at 0.3 m), then the arm's joint states in the chain's order.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn watch_robot_gives_the_urdf_then_the_arm_joint_states() {
    use tokio_stream::StreamExt as _;
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let mut client = stack.service().session();
    let bad = client.watch_robot(pb::WatchRobotRequest { max_rate_hz: -1.0 }).await.unwrap_err();
    assert_eq!(bad.code(), tonic::Code::InvalidArgument);
    assert!(bad.message().contains("max_rate_hz"), "{}", bad.message());
    let mut updates = client.watch_robot(pb::WatchRobotRequest { max_rate_hz: 20.0 }).await.unwrap().into_inner();
    let Some(pb::robot_update::Kind::Robot(robot)) = updates.next().await.unwrap().unwrap().kind else {
        panic!("the first update is the robot");
    };
    assert!(robot.urdf_xml.contains("<robot") && robot.urdf_xml.contains("r_shoulder_pan_joint"));
    let torso = robot.held_joints.iter().find(|j| j.name == "torso_lift_joint").map(|j| j.position);
    assert_eq!(torso, Some(0.3), "{:?}", robot.held_joints);
    assert!(robot.held_joints.iter().all(|h| robot.joints.iter().all(|j| j.name != h.name)));
    let names: Vec<&str> = robot.joints.iter().map(|j| j.name.as_str()).collect();
    let t0 = std::time::Instant::now();
    for _ in 0..5 {
        let Some(pb::robot_update::Kind::JointStates(js)) = updates.next().await.unwrap().unwrap().kind else {
            panic!("then joint states");
        };
        assert_eq!(js.names.iter().map(String::as_str).collect::<Vec<_>>(), names);
        assert_eq!(js.positions.len(), names.len());
    }
    // 20 Hz: five states take about 0.2 s, not the planner's 100 Hz.
    assert!(t0.elapsed() >= Duration::from_millis(150), "{:?}", t0.elapsed());
}
