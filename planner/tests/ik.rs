//! IK accuracy on reachable poses of the PR2 right arm (fixed seeds), limits respected,
//! determinism, and rejection of bad seeds.
#![expect(clippy::unwrap_used, reason = "tests")]

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use surrogate_planner::ik::{IkOptions, IkSolver};
use surrogate_planner::robot::{Chain, ChainOptions, RobotModel, pose_error};

fn right_arm() -> Chain {
    Chain::new(&RobotModel::pr2(), "torso_lift_link", "r_gripper_tool_frame", &ChainOptions::default()).unwrap()
}

#[test]
fn solves_random_reachable_poses() {
    let chain = right_arm();
    let mut ik = IkSolver::new(chain.clone());
    let mut rng = Pcg64Mcg::seed_from_u64(2026);
    // Attempts instead of a wall-clock budget: the result must not depend on machine load.
    let options = IkOptions { budget: None, max_attempts: 100, ..IkOptions::default() };
    let n = 300;
    let mut solved = 0;
    for i in 0..n {
        let q_true = chain.random_config(&mut rng);
        let target = chain.fk(&q_true);
        let options = IkOptions { rng_seed: i, ..options.clone() };
        if let Ok(sol) = ik.solve(&target, None, &options) {
            assert!(chain.within_limits(&sol.q), "solution outside the limits: {:?}", sol.q);
            let e = pose_error(&chain.fk(&sol.q), &target);
            assert!(e.fixed_rows::<3>(0).norm() <= 1e-5 && e.fixed_rows::<3>(3).norm() <= 1e-5, "{e}");
            solved += 1;
        }
    }
    let rate = solved as f64 / n as f64;
    assert!(rate >= 0.995, "solved {solved}/{n}");
}

#[test]
fn deterministic_for_a_seed_and_seeded_start_stays_near() {
    let chain = right_arm();
    let mut ik = IkSolver::new(chain.clone());
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    let options = IkOptions { budget: None, max_attempts: 50, rng_seed: 11, ..IkOptions::default() };
    for _ in 0..20 {
        let q = chain.random_config(&mut rng);
        let target = chain.fk(&q);
        let a = ik.solve(&target, None, &options).unwrap();
        let b = ik.solve(&target, None, &options).unwrap();
        assert_eq!(a, b);
        // From a seed 0.01 rad away the seed attempt converges to the nearby solution.
        let seed: Vec<f64> = q.iter().zip(&chain.joints).map(|(v, j)| (v + 0.01).min(j.upper)).collect();
        let s = ik.solve(&target, Some(&seed), &options).unwrap();
        assert_eq!(s.attempts, 1);
        let d = s.q.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(d < 0.05, "{d}");
    }
}

#[test]
fn unreachable_pose_and_bad_seed_are_errors() {
    let chain = right_arm();
    let mut ik = IkSolver::new(chain.clone());
    let far = nalgebra::Isometry3::translation(3.0, 0.0, 0.0);
    let options = IkOptions { budget: None, max_attempts: 5, ..IkOptions::default() };
    assert!(ik.solve(&far, None, &options).is_err());
    let err = ik.solve(&far, Some(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), &options).unwrap_err();
    assert!(err.to_string().contains("seed[3]"), "{err}");
    assert!(ik.solve(&far, Some(&[f64::NAN; 7]), &options).is_err());
}
