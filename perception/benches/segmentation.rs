//! Segment-suggestion latency on a 640x480 simulated busy-box frame, CPU backend, with the
//! supervisor's rough rectangle (1.5x the box flap's image bounding box):
//! - `suggest_segments`: from the organised cloud and normals already computed;
//! - `end_to_end`: depth image to suggestions (unproject, the selection's normals,
//!   suggestions), the call-to-answer figure the 50 ms target is about.
//!
//! `cargo bench -p surrogate-perception --bench segmentation`; for p95 run
//! `cargo run --release -p surrogate-perception --example segmentation_latency`.

use criterion::{Criterion, criterion_group, criterion_main};
use surrogate_compute::normals::NormalParams;
use surrogate_compute::{DepthImage, Engine, Intrinsics, Kernels};
use surrogate_perception::segmentation::{
    PixelRect, SelectOp, Selection, SuggestParams, ViewCamera, normals_for_selection, suggest_segments,
};
use surrogate_sim::{Renderer, Scene, VirtualKinect};

// The service's allocator (see its main.rs), so the figures are the service's.
#[cfg(not(target_env = "msvc"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

/// The default busy box's frame and a rectangle 1.5x the flap's bounding box.
fn frame_and_rect() -> (DepthImage, Vec<u8>, PixelRect) {
    let scene = Scene::default_busy_box();
    let frame = Renderer::new(VirtualKinect::default_pr2()).render(&scene, 0, 0.0, 42);
    let flap = scene.label_id(Some("box_flap"), "flap").expect("flap label");
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (i, &l) in frame.labels.iter().enumerate() {
        if l == flap {
            let (u, v) = ((i % 640) as f64, (i / 640) as f64);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
    }
    let (cu, cv, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, (u1 - u0 + 1.0) * 0.75, (v1 - v0 + 1.0) * 0.75);
    let rect = PixelRect { u_min: cu - hu, v_min: cv - hv, u_max: cu + hu, v_max: cv + hv };
    (DepthImage { width: frame.width, height: frame.height, depth_m: frame.depth_m }, frame.rgb, rect)
}

fn bench(c: &mut Criterion) {
    let engine = Engine::cpu();
    let k: &dyn Kernels = engine.cpu_backend();
    let (depth, rgb, rect) = frame_and_rect();
    let intr = Intrinsics::KINECT_640X480;
    let view = ViewCamera::sensor(intr);
    let cloud = k.unproject(&depth, &intr).expect("unproject");
    let mut sel = Selection::for_cloud(&cloud);
    sel.apply(SelectOp::Add, &rect, &view, &cloud).expect("select");
    let normals = normals_for_selection(k, &cloud, &sel, &NormalParams::default()).expect("normals");
    let params = SuggestParams::default();
    let mut g = c.benchmark_group("segmentation_640x480_cpu");
    g.sample_size(30);
    g.bench_function("suggest_segments", |b| {
        b.iter(|| suggest_segments(k, &cloud, &normals, Some(&rgb), &sel, &params).expect("suggest"))
    });
    g.bench_function("end_to_end", |b| {
        b.iter(|| {
            let cloud = k.unproject(&depth, &intr).expect("unproject");
            let mut sel = Selection::for_cloud(&cloud);
            sel.apply(SelectOp::Add, &rect, &view, &cloud).expect("select");
            let normals = normals_for_selection(k, &cloud, &sel, &NormalParams::default()).expect("normals");
            suggest_segments(k, &cloud, &normals, Some(&rgb), &sel, &params).expect("suggest")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
