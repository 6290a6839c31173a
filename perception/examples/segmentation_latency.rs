//! Call-to-answer latency of segment suggestions on the CPU backend on a 640x480 simulated
//! busy-box frame: 15 timed calls (after 2 warm-up calls) per mechanism of the default busy
//! box, each with a rectangle 1.5x its graspable part's image bounding box, end to end from
//! the depth image (unproject, selection, the selection's normals, suggestions) and
//! suggestions alone. Prints one JSON line with the figures over all calls and the slowest
//! mechanism's median; the 50 ms target applies to the end-to-end figures.
//!
//! `cargo run --release -p surrogate-perception --example segmentation_latency`

use std::time::Instant;

use surrogate_compute::normals::NormalParams;
use surrogate_compute::{Engine, Intrinsics, Kernels};
use surrogate_perception::segmentation::{
    PixelRect, SelectOp, Selection, SuggestParams, ViewCamera, normals_for_selection, suggest_segments,
};
use surrogate_sim::{Renderer, Scene, VirtualKinect};

// The service's allocator (see its main.rs), so the figures are the service's.
#[cfg(not(target_env = "msvc"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn percentile_ms(samples_s: &mut [f64], p: f64) -> f64 {
    samples_s.sort_by(f64::total_cmp);
    samples_s[((samples_s.len() - 1) as f64 * p).round() as usize] * 1e3
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let engine = Engine::cpu();
    let k: &dyn Kernels = engine.cpu_backend();
    let scene = Scene::default_busy_box();
    let frame = Renderer::new(VirtualKinect::default_pr2()).render(&scene, 0, 0.0, 42);
    let depth = surrogate_compute::DepthImage { width: frame.width, height: frame.height, depth_m: frame.depth_m };
    let intr = Intrinsics::KINECT_640X480;
    let view = ViewCamera::sensor(intr);
    let params = SuggestParams::default();
    let (mut e2e_s, mut suggest_s) = (Vec::new(), Vec::new());
    let mut slowest = (String::new(), 0.0f64);
    for m in &scene.mechanisms {
        let labels: Vec<u16> = scene
            .labels()
            .iter()
            .filter(|l| l.mechanism.as_deref() == Some(m.name.as_str()) && l.planar_graspable)
            .map(|l| l.id)
            .collect();
        let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for (i, l) in frame.labels.iter().enumerate() {
            if labels.contains(l) {
                let (u, v) = ((i % 640) as f64, (i / 640) as f64);
                (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
            }
        }
        if u0 > u1 {
            continue;
        }
        let (cu, cv, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, (u1 - u0 + 1.0) * 0.75, (v1 - v0 + 1.0) * 0.75);
        let rect = PixelRect { u_min: cu - hu, v_min: cv - hv, u_max: cu + hu, v_max: cv + hv };
        let mut this = Vec::new();
        for i in 0..17 {
            let t0 = Instant::now();
            let cloud = k.unproject(&depth, &intr)?;
            let mut sel = Selection::for_cloud(&cloud);
            sel.apply(SelectOp::Add, &rect, &view, &cloud)?;
            let normals = normals_for_selection(k, &cloud, &sel, &NormalParams::default())?;
            let t1 = Instant::now();
            let s = suggest_segments(k, &cloud, &normals, Some(&frame.rgb), &sel, &params)?;
            let t2 = Instant::now();
            std::hint::black_box(s);
            // The first calls warm caches and the thread pool.
            if i >= 2 {
                this.push((t2 - t0).as_secs_f64());
                suggest_s.push((t2 - t1).as_secs_f64());
            }
        }
        e2e_s.extend_from_slice(&this);
        let median = percentile_ms(&mut this, 0.5);
        if median > slowest.1 {
            slowest = (m.name.clone(), median);
        }
    }
    println!(
        "{{\"calls\":{},\"median_ms\":{:.2},\"p95_ms\":{:.2},\"suggest_only_median_ms\":{:.2},\"suggest_only_p95_ms\":{:.2},\"slowest\":\"{}\",\"slowest_median_ms\":{:.2},\"threads\":{}}}",
        e2e_s.len(),
        percentile_ms(&mut e2e_s, 0.5),
        percentile_ms(&mut e2e_s, 0.95),
        percentile_ms(&mut suggest_s, 0.5),
        percentile_ms(&mut suggest_s, 0.95),
        slowest.0,
        slowest.1,
        rayon::current_num_threads()
    );
    Ok(())
}
