//! Motion-planning benchmark in the simulated busy box: render a Kinect frame, unproject it into
//! base_link, plan grasps on each mechanism's graspable part, take the best pre-grasp with a
//! collision-free IK solution as the goal, and run seeded RRT-Connect queries from home.
//! Prints one JSON line per layout and a summary line.
//!
//! `cargo run --release -p surrogate-planner --example plan_bench -- [SEEDS_PER_GOAL] [LAYOUTS]`

#[path = "../tests/common/busybox.rs"]
mod busybox;

use std::time::Duration;

use surrogate_planner::Planner;
use surrogate_planner::rrt::RrtOptions;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seeds: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(20);
    let layouts: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(3);
    let mut times = Vec::new();
    let mut checks = Vec::new();
    let (mut solved, mut total) = (0usize, 0usize);
    for layout in 0..layouts {
        // Layout 0 is the default busy box; then random layouts.
        let bb = busybox::BusyBox::render(if layout == 0 { None } else { Some(layout) }, layout);
        // Torso up: top-down pre-grasps over the front row need the height.
        let mut planner = Planner::pr2_right_arm(0.3)?;
        let (queries, skipped) = busybox::pregrasp_queries(&bb, &mut planner);
        let home = planner.config.home.clone();
        let mut layout_solved = 0;
        for q in &queries {
            planner.set_world(q.world.clone());
            for seed in 0..seeds {
                total += 1;
                let opts = RrtOptions { rng_seed: seed, budget: Duration::from_secs(10), ..RrtOptions::default() };
                match planner.plan_to_configuration(&home, &q.goal, &opts, 1.0) {
                    Ok(m) => {
                        solved += 1;
                        layout_solved += 1;
                        times.push(m.stats.planning_time_s * 1e3);
                        checks.push(m.stats.validity_checks as f64);
                    }
                    Err(e) => eprintln!("layout {layout} {} seed {seed}: {e}", q.mechanism),
                }
            }
        }
        let names: Vec<&str> = queries.iter().map(|q| q.mechanism.as_str()).collect();
        println!(
            "{{\"layout\":{layout},\"goals\":{names:?},\"skipped\":{:?},\"queries\":{},\"solved\":{layout_solved}}}",
            skipped.iter().map(|(n, r)| format!("{n}: {r}")).collect::<Vec<_>>(),
            queries.len() as u64 * seeds
        );
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
    };
    let mean_checks = checks.iter().sum::<f64>() / checks.len().max(1) as f64;
    let p90 = {
        let mut t = times.clone();
        t.sort_by(f64::total_cmp);
        if t.is_empty() { f64::NAN } else { t[(t.len() * 9) / 10] }
    };
    println!(
        "{{\"bench\":\"rrt_connect_busy_box_pregrasp\",\"queries\":{total},\"solved\":{solved},\"success_rate\":{:.4},\
         \"median_ms\":{:.2},\"p90_ms\":{:.2},\"median_validity_checks\":{:.0},\"mean_validity_checks\":{:.0}}}",
        solved as f64 / total.max(1) as f64,
        med(&mut times),
        p90,
        med(&mut checks),
        mean_checks
    );
    Ok(())
}
