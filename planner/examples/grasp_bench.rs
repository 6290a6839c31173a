//! Grasp-planning time on 5,000-point segments: the simulated busy box's graspable parts
//! (subsampled or repeated to exactly 5,000 points), many runs each. One JSON line.
//!
//! `cargo run --release -p surrogate-planner --example grasp_bench -- [RUNS]`

#[path = "../tests/common/busybox.rs"]
mod busybox;

use std::time::Instant;

use surrogate_planner::grasp::{GraspOptions, plan_grasps};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs: usize = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(50);
    let bb = busybox::BusyBox::render(None, 1);
    let mut times = Vec::new();
    let mut parts = Vec::new();
    for name in surrogate_sim::MECHANISM_NAMES {
        let seg = bb.graspable_segment(name);
        if seg.len() < 50 {
            continue;
        }
        // Exactly 5,000 points: the segment cycled (a denser cloud of the same part).
        let seg5k: Vec<_> = seg.iter().cycle().take(5000).copied().collect();
        let n = bb.normal_towards_camera(&seg);
        let mut count = 0;
        for _ in 0..runs {
            let t0 = Instant::now();
            let g = plan_grasps(&seg5k, &n, Some(&bb.support_plane()), &GraspOptions::default())?;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            count = g.len();
        }
        parts.push(format!("{name}:{}pts:{count}grasps", seg.len()));
    }
    times.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    println!(
        "{{\"bench\":\"grasps_5k_point_segment\",\"parts\":{parts:?},\"runs\":{},\"mean_ms\":{mean:.3},\"median_ms\":{:.3},\"max_ms\":{:.3}}}",
        times.len(),
        times[times.len() / 2],
        times[times.len() - 1]
    );
    Ok(())
}
