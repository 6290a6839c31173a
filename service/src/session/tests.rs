//! The driver's robot side against a scripted planner: what it asks the planner, in which
//! order, and what the world model hears back.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::Isometry3;
use surrogate_compute::{BackendChoice, DepthImage, Engine, Intrinsics};
use surrogate_session::{
    Affordance, AutonomyLevel, Command, GraspSummary, JointKind, Phase, PixelRect, SelectOp, Session, Update,
};
use tonic::{Code, Status};

use super::fake_planner::{Call, FakePlanner, Script, event, succeeded};
use super::planner::{ExecutionState, GraspCandidate, JogRequest, PlanGoal, PlanRequest, Planned};
use super::planning::Robot;
use super::robot_link::RobotLink;
use crate::frames::{Frame, FrameStore, Payload};
use crate::perception::{PerceptionApi, ServiceLimits};

const SUPERVISOR: &str = "supervisor";

/// A frame store holding one small frame of a wall 1 m ahead, the camera 1.2 m above the base.
fn store_with_a_frame() -> Arc<FrameStore> {
    let store = Arc::new(FrameStore::new("test", 4));
    let (width, height) = (16, 12);
    store.ingest(Frame {
        id: 0,
        timestamp: prost_types::Timestamp { seconds: 1, nanos: 0 },
        source: Arc::from("test"),
        sequence: 0,
        payload: Payload::Rgbd {
            intrinsics: Intrinsics { width, height, fx: 20.0, fy: 20.0, cx: 8.0, cy: 6.0 },
            depth: DepthImage { width, height, depth_m: vec![1.0; (width * height) as usize] },
            depth_is_mm: true,
            rgb: None,
            labels: None,
        },
        base_from_camera: Some(Isometry3::translation(0.0, 0.0, 1.2)),
        truth: None,
    });
    store
}

fn robot(fake: &Arc<FakePlanner>) -> Robot {
    let engine = Engine::new(BackendChoice::Cpu).expect("the CPU backend");
    let limits = ServiceLimits { max_message_bytes: 1 << 20, request_timeout: Duration::from_secs(30) };
    let perception = PerceptionApi::new(engine, limits, 1).with_frames(store_with_a_frame());
    Robot {
        session: Session::in_memory(),
        perception,
        link: RobotLink::new(Arc::clone(fake) as Arc<dyn super::planner::Planner>),
        contact: None,
    }
}

fn plan(plan_id: u64) -> Planned {
    Planned::new(plan_id, 2.0, &[vec![0.0; 7], vec![0.2; 7]])
}

fn executes(calls: &[Call]) -> Vec<u64> {
    calls
        .iter()
        .filter_map(|c| match c {
            Call::Execute(id) => Some(*id),
            _ => None,
        })
        .collect()
}

#[tokio::test]
async fn a_stow_plans_to_the_planners_home_in_the_live_scene() {
    let fake = Arc::new(FakePlanner::new(Script {
        home: vec![0.5; 7],
        executions: [vec![event(ExecutionState::Executing, 0.5, ""), succeeded(2.0)]].into(),
        ..Script::default()
    }));
    let reason = robot(&fake).stow().await.expect("the stow succeeds");
    assert_eq!(reason, "2.0 s to the rest configuration");
    let calls = fake.calls();
    // Whatever moved stops first; then the plan home, then its execution.
    assert_eq!(calls[0], Call::Cancel);
    assert_eq!(calls[1], Call::HomePositions);
    let Call::Plan(PlanRequest { goal, scene, .. }) = &calls[2] else { panic!("{calls:?}") };
    assert_eq!(goal, &PlanGoal::Joints(vec![0.5; 7]));
    // The live frame, every 4th pixel each way, all of it an obstacle.
    assert_eq!(scene.obstacles_in_base.len(), 4 * 3);
    assert!(scene.touchable_in_base.is_empty());
    assert!(scene.obstacles_in_base.iter().all(|p| (p[2] - 2.2).abs() < 1e-6), "{:?}", scene.obstacles_in_base);
    assert_eq!(executes(&calls), [1]);
}

/// How a stow whose execution reports `last` ends.
async fn stow_ending_with(last: super::planner::ExecutionEvent) -> (crate::error::ServiceError, Vec<Call>) {
    let fake = Arc::new(FakePlanner::new(Script { executions: [vec![last]].into(), ..Script::default() }));
    let e = robot(&fake).stow().await.expect_err("the stow fails");
    (e, fake.calls())
}

#[tokio::test]
async fn a_cancelled_stow_is_a_robot_outcome_in_the_operators_words() {
    let (e, _) = stow_ending_with(event(ExecutionState::Canceled, 0.3, "")).await;
    assert_eq!(e.to_string(), "cancelled");
    assert_eq!(Status::from(e).code(), Code::Aborted);
}

#[tokio::test]
async fn a_heartbeat_stop_ends_the_stow_and_cancels_it() {
    let (e, calls) = stow_ending_with(event(ExecutionState::StoppedHeartbeat, 0.3, "no heartbeat for 300 ms")).await;
    assert_eq!(e.to_string(), "stopped: no heartbeat for 300 ms");
    assert_eq!(calls.last(), Some(&Call::Cancel));
}

#[tokio::test]
async fn stop_all_waits_until_the_arm_has_stopped() {
    let fake = Arc::new(FakePlanner::new(Script {
        cancels: [Some(ExecutionState::Canceling), Some(ExecutionState::Executing), Some(ExecutionState::Canceled)]
            .into(),
        ..Script::default()
    }));
    robot(&fake).link.stop_all().await.expect("the arm stops");
    assert_eq!(fake.calls(), [Call::Cancel, Call::Cancel, Call::Cancel]);
}

#[tokio::test(start_paused = true)]
async fn stop_all_gives_up_on_an_arm_that_keeps_moving() {
    let fake = Arc::new(FakePlanner::new(Script {
        cancels: std::iter::repeat_n(Some(ExecutionState::Canceling), 200).collect(),
        ..Script::default()
    }));
    let e = robot(&fake).link.stop_all().await.expect_err("the arm never stops");
    assert_eq!(e.to_string(), "the arm did not stop within 5 s of a cancel");
    assert_eq!(fake.calls().len(), 100);
}

#[tokio::test]
async fn an_execution_runs_the_approach_the_motion_and_the_retreat_in_turn() {
    let fake = Arc::new(FakePlanner::new(Script::default()));
    let robot = robot(&fake);
    let (success, why) = robot.run_execution(&plan(11), &plan(12), Some(&plan(13))).await;
    assert!(success, "{why}");
    assert_eq!(why, "approach 2.0 s and motion 2.0 s done");
    assert_eq!(executes(&fake.calls()), [11, 12, 13]);
}

#[tokio::test]
async fn a_failed_approach_ends_the_execution_before_the_motion() {
    let fake = Arc::new(FakePlanner::new(Script {
        executions: [vec![event(ExecutionState::Executing, 0.2, ""), event(ExecutionState::Aborted, 0.4, "collision")]]
            .into(),
        ..Script::default()
    }));
    let (success, why) = robot(&fake).run_execution(&plan(11), &plan(12), Some(&plan(13))).await;
    assert!(!success);
    assert_eq!(why, "approach: aborted: collision");
    assert_eq!(executes(&fake.calls()), [11]);
}

#[tokio::test]
async fn a_jog_that_does_not_succeed_is_a_robot_outcome() {
    let fake = Arc::new(FakePlanner::new(Script {
        jog: event(ExecutionState::Aborted, 0.1, "joint 3 at its limit"),
        ..Script::default()
    }));
    let e = robot(&fake).jog(3, 0.05, None).await.expect_err("the jog fails");
    assert_eq!(e.to_string(), "jog ended Aborted: joint 3 at its limit");
    assert_eq!(fake.calls(), [Call::Jog(JogRequest { joint: 3, delta: 0.05, mechanism: None })]);
}

/// The world model at GRASPS_READY for a drawer pulled along -x, grasped at (0.5, 0, 0.5).
fn grasps_ready(session: &Session, grasps: &[GraspCandidate]) {
    let command = |id: &str, c: Command| {
        session.command(SUPERVISOR, id, &c).unwrap_or_else(|e| panic!("{c:?}: {e}"));
    };
    command("1", Command::TakeControl);
    command("2", Command::SetAutonomy(AutonomyLevel::Manual));
    let rect = PixelRect { u_min: 2.0, v_min: 2.0, u_max: 10.0, v_max: 8.0 };
    command("3", Command::Select { op: SelectOp::Add, rect, view: None });
    session.update(&Update::Selection { frame_id: 1, selection_id: 1, points: 48 }).expect("a selection");
    command("4", Command::AcceptSegment);
    let drawer = Affordance {
        joint: JointKind::Prismatic,
        axis_point_m: [0.5, 0.0, 0.5],
        axis_direction: [-1.0, 0.0, 0.0],
        grasp_point_m: [0.5, 0.0, 0.5],
        force_direction: [-1.0, 0.0, 0.0],
        goal: 0.1,
    };
    command("5", Command::SetAffordance(drawer));
    command("6", Command::PlanGrasps);
    let summaries = grasps
        .iter()
        .map(|g| GraspSummary {
            quality: g.quality,
            reason: g.reason.clone(),
            position_m: g.base_from_tool.translation.vector.into(),
            approach: [1.0, 0.0, 0.0],
            reachable: g.reachable,
            unreachable_reason: g.unreachable_reason.clone(),
        })
        .collect();
    session.update(&Update::Grasps(summaries)).expect("grasps");
    assert_eq!(session.snapshot().phase, Phase::GraspsReady);
}

fn candidate(index: u32, at: [f64; 3], quality: f64, reachable: bool) -> GraspCandidate {
    GraspCandidate {
        index,
        base_from_tool: Isometry3::translation(at[0], at[1], at[2]),
        quality,
        reason: format!("grasp {index}"),
        family: "face".into(),
        reachable,
        unreachable_reason: if reachable { String::new() } else { "beyond the arm's reach".into() },
    }
}

#[tokio::test]
async fn the_pick_tries_reachable_grasps_near_the_supervisors_point_first_and_takes_the_one_that_reaches_the_goal() {
    let grasps = vec![
        candidate(0, [0.5, 0.0, 0.5], 0.99, false),
        candidate(1, [1.0, 0.0, 1.0], 0.9, true),
        candidate(2, [0.5, 0.0, 0.52], 0.8, true),
    ];
    let fake = Arc::new(FakePlanner::new(Script {
        grasps: grasps.clone(),
        // The nearest grasp's motion reaches 40% of the goal, the far one's all of it.
        reachable_by_grasp: vec![1.0, 1.0, 0.4],
        ..Script::default()
    }));
    let robot = robot(&fake);
    grasps_ready(&robot.session, &grasps);
    robot.link.lock().grasps = grasps;
    robot.pick_grasp().await.expect("a pick");
    let state = robot.session.snapshot();
    assert_eq!((state.phase, state.chosen_grasp), (Phase::GraspChosen, Some(1)));
    let seeds: Vec<u64> = fake
        .calls()
        .iter()
        .filter_map(|c| match c {
            Call::Plan(p) => Some(p.seed),
            _ => None,
        })
        .collect();
    // Approaches are seeded 1 + the grasp's index: the near one first, the unreachable never.
    assert_eq!(seeds, [3, 2]);
    let (i, _) = robot.link.lock().approach.clone().expect("the chosen grasp's approach is kept");
    assert_eq!(i, 1);
}

#[tokio::test]
async fn with_no_reachable_grasp_the_pick_says_why_in_the_planners_words() {
    let grasps = vec![candidate(0, [0.5, 0.0, 0.5], 0.99, false), candidate(1, [0.6, 0.0, 0.5], 0.9, false)];
    let fake = Arc::new(FakePlanner::new(Script { grasps: grasps.clone(), ..Script::default() }));
    let robot = robot(&fake);
    grasps_ready(&robot.session, &grasps);
    robot.link.lock().grasps = grasps;
    let e = robot.pick_grasp().await.expect_err("nothing to pick");
    assert_eq!(
        e.to_string(),
        "none of the 2 grasp candidates is within the arm's reach (the best: beyond the arm's reach)"
    );
    assert!(fake.calls().is_empty(), "nothing is planned: {:?}", fake.calls());
}
