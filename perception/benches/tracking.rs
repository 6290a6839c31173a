//! Per-frame tracking cost on 640x480 simulated frames, CPU backend, the way the service's
//! TrackSegment runs it: `update_with_roi_normals` (normals around the predicted footprint,
//! then ICP). The rate case is the drawer sliding at 5 cm/s: its front and sides at ~1 m are a
//! ~7k point segment (the rate target's 5k-20k range), thinned to 2000 model points. The lever
//! turning at 30 deg/s (1.7k points, the accuracy case) is measured beside it.
//!
//! `cargo bench -p surrogate-perception --bench tracking`

use criterion::{Criterion, criterion_group, criterion_main};
use surrogate_compute::{Cloud, DepthImage, Engine, Intrinsics, Kernels};
use surrogate_perception::tracking::{TrackState, Tracker, TrackerParams};
use surrogate_sim::{Renderer, Scene, VirtualKinect};

// The service's allocator (see its main.rs), so the figures are the service's.
#[cfg(not(target_env = "msvc"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

const K: Intrinsics = Intrinsics::KINECT_640X480;
const FRAMES: usize = 16;

struct Case {
    name: &'static str,
    mechanism: &'static str,
    /// Joint value of frame 0 and its change per frame (30 frames/s).
    q0: f64,
    dq_per_frame: f64,
}

/// Frames of `mechanism` moving, and the segment: its moving parts' pixels in frame 0.
fn render(k: &dyn Kernels, case: &Case) -> (Vec<u32>, Vec<Cloud>) {
    let mut scene = Scene::default_busy_box();
    let renderer = Renderer::new(VirtualKinect::default_pr2());
    let moving: Vec<u16> = scene
        .labels()
        .iter()
        .filter(|l| l.moving && l.mechanism.as_deref() == Some(case.mechanism))
        .map(|l| l.id)
        .collect();
    let mut model = Vec::new();
    let mut clouds = Vec::new();
    for i in 0..FRAMES {
        scene.set_joint(case.mechanism, case.q0 + case.dq_per_frame * i as f64).expect("joint within limits");
        let f = renderer.render(&scene, i as u64, i as f64 / 30.0, 42);
        let cloud =
            k.unproject(&DepthImage { width: f.width, height: f.height, depth_m: f.depth_m }, &K).expect("unproject");
        if i == 0 {
            model = (0..cloud.points.len() as u32)
                .filter(|&j| {
                    moving.contains(&f.labels[j as usize]) && cloud.points[j as usize].iter().all(|c| c.is_finite())
                })
                .collect();
        }
        clouds.push(cloud);
    }
    (model, clouds)
}

fn bench_tracking(c: &mut Criterion) {
    let engine = Engine::cpu();
    let k: &dyn Kernels = engine.cpu_backend();
    let cases = [
        Case { name: "drawer", mechanism: "drawer", q0: 0.02, dq_per_frame: 0.05 / 30.0 },
        Case { name: "lever", mechanism: "lever", q0: -0.5, dq_per_frame: 1f64.to_radians() },
    ];
    let params = TrackerParams::default();
    let mut group = c.benchmark_group("tracking_update_with_roi_normals_640x480_cpu");
    group.sample_size(30);
    for case in &cases {
        let (model, clouds) = render(k, case);
        // As the service builds it: from the organised first frame.
        let new_tracker = || Tracker::from_organized(k, &clouds[0], &model, params).expect("tracker");
        let model_points = new_tracker().model_points().len();
        eprintln!("{}: segment {} points, model {} points", case.name, model.len(), model_points);
        let label = format!("{}_{}_segment_points_{}_model_points", case.name, model.len(), model_points);
        let mut tracker = new_tracker();
        // Ping-pong through the frames so consecutive updates are always neighbours.
        let order: Vec<usize> = (0..FRAMES).chain((1..FRAMES - 1).rev()).collect();
        let mut i = 0usize;
        group.bench_function(label, |b| {
            b.iter(|| {
                let cloud = &clouds[order[i % order.len()]];
                i += 1;
                let u = tracker.update_with_roi_normals(k, cloud, &K, None).expect("update");
                // A lost track skips ICP and would flatter the figure.
                assert_eq!(u.state, TrackState::Tracking, "{:?}", u.reason);
                u.iterations
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_tracking);
criterion_main!(benches);
