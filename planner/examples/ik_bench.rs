//! IK benchmark: random reachable poses of the PR2 right arm (FK of uniform random joint
//! samples), tolerance 1e-5 m / 1e-5 rad, 5 ms budget, one JSON line.
//!
//! `cargo run --release -p surrogate-planner --example ik_bench -- [N] [SEED] [MAX_ITERATIONS]`

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use surrogate_planner::ik::{IkOptions, IkSolver};
use surrogate_planner::robot::{Chain, ChainOptions, RobotModel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10_000);
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1);
    let max_iterations: usize =
        args.next().map(|s| s.parse()).transpose()?.unwrap_or(IkOptions::default().max_iterations);
    let chain = Chain::new(&RobotModel::pr2(), "torso_lift_link", "r_gripper_tool_frame", &ChainOptions::default())?;
    let mut ik = IkSolver::new(chain.clone());
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let targets: Vec<_> = (0..n).map(|_| chain.fk(&chain.random_config(&mut rng))).collect();
    let mut solved = 0usize;
    let mut total = Duration::ZERO;
    let mut times = Vec::with_capacity(n);
    let mut attempts = 0usize;
    for (i, t) in targets.iter().enumerate() {
        let options = IkOptions {
            budget: Some(Duration::from_millis(5)),
            rng_seed: i as u64,
            max_iterations,
            ..IkOptions::default()
        };
        let t0 = Instant::now();
        let r = ik.solve(t, None, &options);
        let dt = t0.elapsed();
        total += dt;
        times.push(dt.as_secs_f64() * 1e3);
        if let Ok(s) = r {
            solved += 1;
            attempts += s.attempts;
        }
    }
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| times[((times.len() as f64 - 1.0) * p).round() as usize];
    println!(
        "{{\"bench\":\"ik_pr2_right_arm\",\"chain\":\"torso_lift_link->r_gripper_tool_frame\",\"poses\":{n},\"seed\":{seed},\
         \"tolerance\":1e-5,\"budget_ms\":5,\"solved\":{solved},\"success_rate\":{:.5},\"mean_ms\":{:.4},\
         \"median_ms\":{:.4},\"p99_ms\":{:.4},\"mean_attempts_solved\":{:.2}}}",
        solved as f64 / n as f64,
        total.as_secs_f64() * 1e3 / n as f64,
        pct(0.5),
        pct(0.99),
        attempts as f64 / solved.max(1) as f64
    );
    Ok(())
}
