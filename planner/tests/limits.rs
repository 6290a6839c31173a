//! Property tests: every trajectory point the planner emits (time parameterisation and the
//! executor's commands under random pause/resume/heartbeat loss) is inside the joint position
//! and velocity limits.
#![expect(clippy::unwrap_used, reason = "tests")]
#![allow(clippy::needless_range_loop, reason = "joint-indexed comparisons read clearer")]

use std::time::Duration;

use proptest::prelude::*;
use surrogate_planner::execution::{Executor, SimulatedRobot};
use surrogate_planner::robot::{Chain, ChainOptions, RobotModel};
use surrogate_planner::trajectory::{Limits, Trajectory};

fn chain() -> Chain {
    Chain::new(
        &RobotModel::pr2(),
        "base_link",
        "r_gripper_tool_frame",
        &ChainOptions { locked: vec![("torso_lift_joint".into(), 0.15)], soft_limits: true },
    )
    .unwrap()
}

/// Waypoints as fractions of each joint's sample range.
fn waypoints(c: &Chain, fr: &[Vec<f64>]) -> Vec<Vec<f64>> {
    fr.iter()
        .map(|w| {
            w.iter()
                .zip(&c.joints)
                .map(|(f, j)| {
                    let (lo, hi) = j.sample_range();
                    lo + (hi - lo) * f
                })
                .collect()
        })
        .collect()
}

fn check_point(c: &Chain, limits: &Limits, q: &[f64], v: &[f64]) -> Result<(), TestCaseError> {
    prop_assert!(c.within_limits(q), "position outside the limits: {:?}", q);
    for (i, (x, vmax)) in v.iter().zip(&limits.velocity).enumerate() {
        prop_assert!(x.abs() <= vmax * (1.0 + 1e-9), "joint {i} velocity {x} above {vmax}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn parameterised_points_stay_within_limits(
        fr in prop::collection::vec(prop::collection::vec(0.0f64..=1.0, 7), 2..8),
        scale in 0.05f64..=1.0,
    ) {
        let c = chain();
        let wps = waypoints(&c, &fr);
        let limits = Limits::for_chain(&c, scale);
        let t = Trajectory::from_waypoints(&wps, &limits).unwrap();
        let pts = t.sampled(0.01);
        for p in &pts {
            check_point(&c, &limits, &p.positions, &p.velocities)?;
        }
        let first = &pts[0];
        let last = &pts[pts.len() - 1];
        for k in 0..7 {
            prop_assert!((first.positions[k] - wps[0][k]).abs() < 1e-9);
            prop_assert!((last.positions[k] - wps[wps.len() - 1][k]).abs() < 1e-9);
            prop_assert!(first.velocities[k].abs() < 1e-9 && last.velocities[k].abs() < 1e-9);
        }
        // Every waypoint is passed through.
        for w in &wps {
            let hit = pts.windows(2).any(|s| {
                let d = |p: &Vec<f64>| p.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                d(&s[0].positions) < 0.05 || d(&s[1].positions) < 0.05
            });
            prop_assert!(hit);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn executor_commands_stay_within_limits(
        fr in prop::collection::vec(prop::collection::vec(0.0f64..=1.0, 7), 2..4),
        events in prop::collection::vec((0u64..1500, 0u8..4), 0..6),
    ) {
        let rt = tokio::runtime::Builder::new_current_thread().enable_time().start_paused(true).build().unwrap();
        let c = chain();
        let wps = waypoints(&c, &fr);
        let limits = Limits::for_chain(&c, 1.0);
        let t = Trajectory::from_waypoints(&wps, &limits).unwrap();
        let result: Result<(), TestCaseError> = rt.block_on(async {
            let exec = Executor::spawn(SimulatedRobot::new(wps[0].clone()), c.clone(), limits.acceleration.clone(), None);
            let mut states = exec.joint_states();
            exec.heartbeat();
            exec.execute(t.clone(), None).await.unwrap();
            let mut events = events.clone();
            events.sort();
            let mut now = 0u64;
            let mut beating = true;
            let end_ms = (t.duration_s() * 1000.0) as u64 + 3000;
            let mut ev = events.into_iter().peekable();
            while now < end_ms {
                if let Some(&(at, kind)) = ev.peek() && at <= now {
                    ev.next();
                    match kind {
                        0 => { let _ = exec.pause().await; }
                        1 => { exec.heartbeat(); let _ = exec.resume().await; }
                        2 => beating = false,
                        _ => { beating = true; exec.heartbeat(); let _ = exec.resume().await; }
                    }
                }
                if beating {
                    exec.heartbeat();
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
                now += 10;
                while let Ok(js) = states.try_recv() {
                    check_point(&c, &limits, &js.positions, &js.velocities)?;
                }
            }
            Ok(())
        });
        result?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// A goal with a value outside its joint's limits is rejected naming that joint's index,
    /// never clipped and planned.
    #[test]
    fn invalid_goals_are_rejected_naming_the_joint(
        fr in prop::collection::vec(0.0f64..=1.0, 7),
        bad in 0usize..7,
        beyond in prop::sample::select(vec![-1.0f64, 1.0]),
        by in 1e-6f64..3.0,
    ) {
        let planner = surrogate_planner::Planner::pr2_right_arm(0.15).unwrap();
        let c = &planner.chain;
        let mut goal = waypoints(c, &[fr])[0].clone();
        let j = &c.joints[bad];
        // Continuous joints have no position limit: NaN stands in for the invalid value.
        goal[bad] = if j.lower.is_finite() {
            if beyond > 0.0 { j.upper + by } else { j.lower - by }
        } else {
            f64::NAN
        };
        let home = planner.config.home.clone();
        let err = planner
            .plan_to_configuration(&home, &goal, &surrogate_planner::rrt::RrtOptions::default(), 1.0)
            .unwrap_err();
        let field = format!("goal.joint_positions[{bad}]");
        prop_assert!(
            matches!(&err, surrogate_planner::PlannerError::InvalidArgument { field: f, .. } if *f == field),
            "{err}"
        );
    }
}
