//! Call-to-answer latency of segment suggestions on the CPU backend: 100 calls on a 640x480
//! simulated busy-box frame (rectangle 1.5x the box flap's bounding box), end to end from
//! the depth image (unproject, normals, selection, suggestions) and suggestions alone.
//! Prints one JSON line; the 50 ms target applies to the end-to-end figures.
//!
//! `cargo run --release -p surrogate-perception --example segmentation_latency`

use std::time::Instant;

use surrogate_compute::normals::NormalParams;
use surrogate_compute::{Engine, Intrinsics, Kernels};
use surrogate_perception::segmentation::{PixelRect, SelectOp, Selection, SuggestParams, ViewCamera, suggest_segments};
use surrogate_sim::{Renderer, Scene, VirtualKinect};

fn percentile_ms(samples_s: &mut [f64], p: f64) -> f64 {
    samples_s.sort_by(f64::total_cmp);
    samples_s[((samples_s.len() - 1) as f64 * p).round() as usize] * 1e3
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let engine = Engine::cpu();
    let k: &dyn Kernels = engine.cpu_backend();
    let scene = Scene::default_busy_box();
    let frame = Renderer::new(VirtualKinect::default_pr2()).render(&scene, 0, 0.0, 42);
    let flap = scene.label_id(Some("box_flap"), "flap").ok_or("no flap label")?;
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (i, &l) in frame.labels.iter().enumerate() {
        if l == flap {
            let (u, v) = ((i % 640) as f64, (i / 640) as f64);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
    }
    let (cu, cv, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, (u1 - u0 + 1.0) * 0.75, (v1 - v0 + 1.0) * 0.75);
    let rect = PixelRect { u_min: cu - hu, v_min: cv - hv, u_max: cu + hu, v_max: cv + hv };
    let depth = surrogate_compute::DepthImage { width: frame.width, height: frame.height, depth_m: frame.depth_m };
    let intr = Intrinsics::KINECT_640X480;
    let view = ViewCamera::sensor(intr);
    let params = SuggestParams::default();
    let (mut e2e_s, mut suggest_s) = (Vec::new(), Vec::new());
    let mut suggestions = 0;
    for i in 0..110 {
        let t0 = Instant::now();
        let cloud = k.unproject(&depth, &intr)?;
        let normals = k.normals_organized(&cloud, &NormalParams::default())?;
        let mut sel = Selection::for_cloud(&cloud);
        sel.apply(SelectOp::Add, &rect, &view, &cloud)?;
        let t1 = Instant::now();
        let s = suggest_segments(k, &cloud, &normals, &sel, &params)?;
        let t2 = Instant::now();
        // The first calls warm caches and the thread pool.
        if i >= 10 {
            e2e_s.push((t2 - t0).as_secs_f64());
            suggest_s.push((t2 - t1).as_secs_f64());
        }
        suggestions = s.len();
    }
    println!(
        "{{\"calls\":{},\"median_ms\":{:.2},\"p95_ms\":{:.2},\"suggest_only_median_ms\":{:.2},\"suggest_only_p95_ms\":{:.2},\"suggestions\":{},\"threads\":{}}}",
        e2e_s.len(),
        percentile_ms(&mut e2e_s, 0.5),
        percentile_ms(&mut e2e_s, 0.95),
        percentile_ms(&mut suggest_s, 0.5),
        percentile_ms(&mut suggest_s, 0.95),
        suggestions,
        rayon::current_num_threads()
    );
    Ok(())
}
