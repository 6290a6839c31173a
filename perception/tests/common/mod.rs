//! The backends the perception tests run on, shared by every test file, and the busy-box
//! helpers the segmentation and fitting tests share.
#![allow(dead_code, reason = "each test binary uses only some of the shared helpers")]

use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use surrogate_compute::{BackendChoice, Cloud, Engine, Intrinsics, Kernels};
use surrogate_perception::segmentation::{PixelRect, SelectOp, Selection, ViewCamera};
use surrogate_sim::Scene;

pub fn cpu() -> &'static dyn Kernels {
    static CPU: OnceLock<Engine> = OnceLock::new();
    CPU.get_or_init(Engine::cpu).cpu_backend()
}

/// The GPU backend itself, never the engine (its CPU fallback would hide a broken GPU path);
/// `None` with the reason printed when there is no adapter, unless `SURROGATE_REQUIRE_GPU=1`.
pub fn gpu() -> Option<&'static dyn Kernels> {
    static GPU: OnceLock<Result<Engine, String>> = OnceLock::new();
    match GPU.get_or_init(|| Engine::new(BackendChoice::Gpu).map_err(|e| e.to_string())) {
        Ok(e) => e.gpu_backend().map(|g| g as &dyn Kernels),
        Err(reason) => {
            if std::env::var("SURROGATE_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("SURROGATE_REQUIRE_GPU=1 but the GPU backend is unavailable: {reason}");
            }
            eprintln!("skipping GPU: {reason}");
            None
        }
    }
}

/// Layout `layout` (0 = the default busy box) with every joint at a random value drawn from
/// a generator seeded with `seed`.
pub fn busy_box_at_random_joints(layout: u64, seed: u64) -> Scene {
    let mut scene = if layout == 0 { Scene::default_busy_box() } else { Scene::random_busy_box(layout) };
    let mut rng = Pcg64::seed_from_u64(seed);
    let joints: Vec<(String, f64, f64)> =
        scene.mechanisms.iter().map(|m| (m.name.clone(), m.joint.lower, m.joint.upper)).collect();
    for (name, lo, hi) in joints {
        scene.set_joint(&name, rng.random_range(lo..=hi)).expect("within limits");
    }
    scene
}

/// The label ids of a mechanism's `planar_graspable` parts (the natural grasp target).
pub fn graspable_labels(scene: &Scene, mechanism: &str) -> Vec<u16> {
    scene
        .labels()
        .iter()
        .filter(|l| l.mechanism.as_deref() == Some(mechanism) && l.planar_graspable)
        .map(|l| l.id)
        .collect()
}

/// The supervisor's rough selection around a part: `pixels`' box grown 1.5x, drawn on the
/// sensor's 640x480 image of `cloud`.
pub fn rough_selection(cloud: &Cloud, pixels: &[u32]) -> Selection {
    let rect = rough_rect(pixels, cloud.width, cloud.height, 1.5);
    let mut sel = Selection::for_cloud(cloud);
    sel.apply(SelectOp::Add, &rect, &ViewCamera::sensor(Intrinsics::KINECT_640X480), cloud).expect("select");
    sel
}

/// `pixels`' bounding box scaled by `factor` about its centre, clamped to the image.
fn rough_rect(pixels: &[u32], width: u32, height: u32, factor: f64) -> PixelRect {
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &i in pixels {
        let (u, v) = ((i % width) as f64, (i / width) as f64);
        (u0, v0, u1, v1) = (u0.min(u - 0.5), v0.min(v - 0.5), u1.max(u + 0.5), v1.max(v + 0.5));
    }
    let (cu, cv, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, (u1 - u0) / 2.0 * factor, (v1 - v0) / 2.0 * factor);
    PixelRect {
        u_min: (cu - hu).max(-0.5),
        v_min: (cv - hv).max(-0.5),
        u_max: (cu + hu).min(width as f64 - 0.5),
        v_max: (cv + hv).min(height as f64 - 0.5),
    }
}
