//! The executor on tokio's paused clock: following, 100 Hz joint states, pause/resume/cancel,
//! the heartbeat watchdog (no stop at 240 ms, stopping within one tick after 250 ms, no resume on
//! a returning heartbeat), controlled deceleration, and a held mechanism following the tool.
#![expect(clippy::unwrap_used, reason = "tests")]

use std::sync::{Arc, Mutex};
use std::time::Duration;

use surrogate_planner::Planner;
use surrogate_planner::execution::{
    ExecStatus, ExecutionState, Executor, HeldJoint, MechanismHold, MechanismSink, SimulatedRobot, SinkFuture,
};
use surrogate_planner::trajectory::{Limits, Trajectory};
use tokio::time::sleep;

fn setup(sink: Option<Arc<dyn MechanismSink>>) -> (Executor, Trajectory, Planner) {
    let planner = Planner::pr2_right_arm(0.15).unwrap();
    let home = planner.config.home.clone();
    let mut goal = home.clone();
    goal[0] += 0.6;
    goal[2] += 0.4;
    let limits = Limits::for_chain(&planner.chain, 0.5);
    let traj = Trajectory::from_waypoints(&[home.clone(), goal], &limits).unwrap();
    let exec = Executor::spawn(SimulatedRobot::new(home), planner.chain.clone(), limits.acceleration, sink);
    (exec, traj, planner)
}

fn status(e: &Executor) -> ExecStatus {
    e.status().borrow().clone()
}

/// Sleeps in ticks until `pred` holds or `limit` passes; returns the time waited.
async fn wait_until(e: &Executor, limit: Duration, pred: impl Fn(&ExecStatus) -> bool) -> Duration {
    let start = tokio::time::Instant::now();
    while !pred(&status(e)) {
        assert!(start.elapsed() < limit, "timed out in state {:?}", status(e).state);
        sleep(Duration::from_millis(10)).await;
    }
    start.elapsed()
}

/// Keeps the heartbeat fresh for `d`.
async fn heartbeat_for(e: &Executor, d: Duration) {
    let start = tokio::time::Instant::now();
    while start.elapsed() < d {
        e.heartbeat();
        sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(start_paused = true)]
async fn follows_the_trajectory_and_streams_100_hz() {
    let (exec, traj, _) = setup(None);
    let mut states = exec.joint_states();
    exec.heartbeat();
    exec.execute(traj.clone(), None).await.unwrap();
    let dur = Duration::from_secs_f64(traj.duration_s());
    heartbeat_for(&exec, dur + Duration::from_millis(100)).await;
    assert_eq!(status(&exec).state, ExecutionState::Succeeded);
    let end = status(&exec).positions;
    for (a, b) in end.iter().zip(traj.end_positions()) {
        assert!((a - b).abs() < 1e-9);
    }
    let mut n = 0;
    let mut times = Vec::new();
    loop {
        match states.try_recv() {
            Ok(s) => {
                n += 1;
                times.push(s.time_s);
            }
            // The channel keeps the last 64 states; older ones were skipped.
            Err(tokio::sync::broadcast::error::TryRecvError::Lagged(_)) => continue,
            Err(_) => break,
        }
    }
    // 100 Hz: one state per 10 ms tick (the channel keeps the last 64).
    assert!(n >= 60, "{n} states");
    for w in times.windows(2) {
        assert!((w[1] - w[0] - 0.01).abs() < 1e-6, "{} -> {}", w[0], w[1]);
    }
}

#[tokio::test(start_paused = true)]
async fn heartbeat_watchdog_stops_and_needs_a_fresh_resume() {
    let (exec, traj, planner) = setup(None);
    exec.heartbeat();
    exec.execute(traj.clone(), None).await.unwrap();
    heartbeat_for(&exec, Duration::from_millis(300)).await;
    // Last heartbeat now.
    exec.heartbeat();
    sleep(Duration::from_millis(240)).await;
    let s = status(&exec);
    assert_eq!((s.state, s.rate), (ExecutionState::Executing, 1.0), "no stop before 250 ms");
    // The stop starts at the first tick at or after 250 ms.
    sleep(Duration::from_millis(20)).await;
    let s = status(&exec);
    assert_eq!(s.state, ExecutionState::StoppingHeartbeat, "{s:?}");
    assert!(s.rate < 1.0);
    // Controlled deceleration: commanded velocities fall smoothly to zero.
    let acc = Limits::for_chain(&planner.chain, 1.0).acceleration;
    let mut states = exec.joint_states();
    let waited = wait_until(&exec, Duration::from_secs(2), |s| s.state == ExecutionState::StoppedHeartbeat).await;
    assert!(waited < Duration::from_secs(1), "stop took {waited:?}");
    let mut prev: Option<Vec<f64>> = None;
    let mut last_v = Vec::new();
    while let Ok(js) = states.try_recv() {
        if let Some(p) = &prev {
            for ((a, b), amax) in js.velocities.iter().zip(p).zip(&acc) {
                assert!((a - b).abs() <= 2.0 * amax * 0.01 + 1e-9, "velocity jump {} in one tick", (a - b).abs());
            }
        }
        prev = Some(js.velocities.clone());
        last_v = js.velocities;
    }
    assert!(last_v.iter().all(|v| v.abs() < 1e-12), "at rest: {last_v:?}");
    let held = status(&exec).positions;
    // The heartbeat coming back does not restart motion.
    heartbeat_for(&exec, Duration::from_millis(500)).await;
    assert_eq!(status(&exec).state, ExecutionState::StoppedHeartbeat);
    assert_eq!(status(&exec).positions, held);
    // A resume without a fresh heartbeat is refused; with one it continues to the end.
    sleep(Duration::from_millis(300)).await;
    assert!(exec.resume().await.is_err());
    exec.heartbeat();
    exec.resume().await.unwrap();
    assert_eq!(status(&exec).state, ExecutionState::Executing);
    heartbeat_for(&exec, Duration::from_secs_f64(traj.duration_s() + 1.0)).await;
    assert_eq!(status(&exec).state, ExecutionState::Succeeded);
}

#[tokio::test(start_paused = true)]
async fn pause_resume_cancel_at_any_time() {
    let (exec, traj, _) = setup(None);
    exec.heartbeat();
    assert!(exec.pause().await.is_err(), "nothing to pause");
    exec.execute(traj.clone(), None).await.unwrap();
    heartbeat_for(&exec, Duration::from_millis(400)).await;
    exec.pause().await.unwrap();
    assert_eq!(status(&exec).state, ExecutionState::Pausing);
    let stop_started = status(&exec).trajectory_time_s;
    heartbeat_for(&exec, Duration::from_millis(600)).await;
    let s = status(&exec);
    assert_eq!(s.state, ExecutionState::Paused);
    assert!(s.trajectory_time_s > stop_started, "decelerates along the path, not a jump stop");
    let held = s.positions.clone();
    heartbeat_for(&exec, Duration::from_millis(500)).await;
    assert_eq!(status(&exec).positions, held, "holds while paused");
    // Paused executions survive a stale heartbeat and resume on command.
    exec.heartbeat();
    exec.resume().await.unwrap();
    heartbeat_for(&exec, Duration::from_millis(300)).await;
    assert!(status(&exec).trajectory_time_s > s.trajectory_time_s);
    // A second execute while one runs is refused.
    assert!(exec.execute(traj.clone(), None).await.is_err());
    exec.cancel().await.unwrap();
    heartbeat_for(&exec, Duration::from_millis(800)).await;
    assert_eq!(status(&exec).state, ExecutionState::Canceled);
    // Now the robot is mid-path: the same trajectory no longer starts where the robot is.
    let err = exec.execute(traj, None).await.unwrap_err();
    assert!(err.to_string().contains("starts"), "{err}");
}

#[tokio::test(start_paused = true)]
async fn execute_needs_a_fresh_heartbeat() {
    let (exec, traj, _) = setup(None);
    assert!(exec.execute(traj.clone(), None).await.is_err(), "never a heartbeat");
    exec.heartbeat();
    sleep(Duration::from_millis(300)).await;
    assert!(exec.execute(traj.clone(), None).await.is_err(), "stale heartbeat");
    exec.heartbeat();
    assert!(exec.execute(traj, None).await.is_ok());
}

#[derive(Default)]
struct RecordingSink(Mutex<Vec<(String, f64)>>);

impl MechanismSink for RecordingSink {
    fn set_joint(&self, name: String, value: f64) -> SinkFuture {
        if let Ok(mut v) = self.0.lock() {
            v.push((name, value));
        }
        Box::pin(async { Ok(()) })
    }
}

#[tokio::test(start_paused = true)]
async fn held_mechanism_follows_the_tool() {
    let sink = Arc::new(RecordingSink::default());
    let (exec, _, planner) = setup(Some(sink.clone() as Arc<dyn MechanismSink>));
    let home = planner.config.home.clone();
    let mut goal = home.clone();
    goal[1] -= 0.2;
    let traj =
        Trajectory::from_waypoints(&[home.clone(), goal.clone()], &Limits::for_chain(&planner.chain, 0.5)).unwrap();
    let p0 = planner.chain.fk(&home).translation.vector;
    let p1 = planner.chain.fk(&goal).translation.vector;
    let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(1.0, 0.0, 0.0));
    let hold = MechanismHold {
        name: "drawer".into(),
        joint: HeldJoint::Prismatic { axis_in_base: axis },
        initial_value: 0.05,
        lower: -1.0,
        upper: 1.0,
    };
    exec.heartbeat();
    exec.execute(traj.clone(), Some(hold)).await.unwrap();
    heartbeat_for(&exec, Duration::from_secs_f64(traj.duration_s() + 0.3)).await;
    assert_eq!(status(&exec).state, ExecutionState::Succeeded);
    let expected = 0.05 + (p1 - p0).dot(&axis);
    let sent = sink.0.lock().unwrap().clone();
    assert!(sent.len() > 5, "{} updates", sent.len());
    assert!(sent.iter().all(|(n, _)| n == "drawer"));
    let last = sent.last().unwrap().1;
    assert!((last - expected).abs() < 1e-9, "{last} vs {expected}");
    assert!((status(&exec).mechanism_value.unwrap() - expected).abs() < 1e-9);
}

#[test]
fn revolute_hold_measures_the_angle_about_the_axis() {
    let axis = nalgebra::Vector3::z_axis();
    let o = nalgebra::Point3::new(1.0, 0.0, 0.5);
    let hold = MechanismHold {
        name: "valve".into(),
        joint: HeldJoint::Revolute { axis_origin_in_base: o, axis_in_base: axis },
        initial_value: 0.2,
        lower: -6.0,
        upper: 6.0,
    };
    let p0 = nalgebra::Point3::new(1.1, 0.0, 0.6);
    let rot = nalgebra::UnitQuaternion::from_axis_angle(&axis, 0.7);
    let p1 = o + rot * (p0 - o);
    assert!((hold.value_for(&p0, &p1) - 0.9).abs() < 1e-12);
    // The mechanism stops at its limit.
    let clamp = MechanismHold { upper: 0.5, ..hold };
    assert_eq!(clamp.value_for(&p0, &p1), 0.5);
}
