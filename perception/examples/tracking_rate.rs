//! Tracking rate and accuracy on the simulated busy box: a mechanism driven back and forth at
//! constant speed (30 deg/s revolute, 5 cm/s prismatic), frames pre-rendered so only the
//! tracker's per-frame work is timed: normals around the predicted footprint plus ICP
//! (`update_with_roi_normals`, as the service's TrackSegment does). Prints one JSON line.
//!
//! The default is the drawer (its front and sides at ~1 m: a ~7-7.7k point segment, thinned
//! to 2000 model points), the 640x480 stream with a 5k-20k point segment that the rate
//! target names; `--mechanism lever` measures the accuracy case (1.7k points). The targets
//! are in docs/perception.md.
//!
//! `cargo run --release -p surrogate-perception --example tracking_rate -- [--frames 300]
//!  [--mechanism drawer|lever|...] [--speed PER_S] [--normals roi|full] [--prediction hold|velocity]
//!  [--backend cpu|gpu] [--association window|nn|projective] [--iterations 30] [--leaf 0]
//!  [--max-points 2000] [--coarse 1000] [--tangential 0.2] [--window 3] [--huber 0.003] [--smoothing 2]
//!  [--layout SEED] [--noise on|off] [--normal-window 3] [--normal-dist 0.03]`
//!
//! `TRACKING_VERBOSE=1` prints per-frame figures on stderr, with the axis of the rotation
//! error in the moving part's frame (which direction is weakly constrained).

use std::time::Instant;

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3};
use surrogate_compute::normals::NormalParams;
use surrogate_compute::{BackendChoice, CloudPoint, DepthImage, Engine, Intrinsics, Kernels};
use surrogate_perception::surface_smoothing::SurfaceSmoothing;
use surrogate_perception::tracking::{Prediction, TrackAssociation, TrackState, Tracker, TrackerParams};
use surrogate_sim::{JointKind, NoiseModel, Renderer, Scene, VirtualKinect};

// The service's allocator (see its main.rs), so the figures are the service's.
#[cfg(not(target_env = "msvc"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

const K: Intrinsics = Intrinsics::KINECT_640X480;
const FRAME_RATE_HZ: f64 = 30.0;

struct Args {
    frames: usize,
    mechanism: String,
    /// `None`: 30 deg/s for a revolute joint, 5 cm/s for a prismatic one.
    speed_per_s: Option<f64>,
    roi_normals: bool,
    prediction: Prediction,
    gpu: bool,
    association: TrackAssociation,
    iterations: u32,
    refine: u32,
    leaf_m: f32,
    max_points: usize,
    tangential_weight: f64,
    window_radius_px: u32,
    huber_m: f64,
    layout: Option<u64>,
    noise: bool,
    normals: NormalParams,
    coarse: usize,
    /// Surface smoothing radius, pixels (0: off).
    smoothing_radius_px: u32,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        frames: 300,
        mechanism: "drawer".into(),
        speed_per_s: None,
        roi_normals: true,
        prediction: TrackerParams::default().prediction,
        gpu: false,
        association: TrackerParams::default().association,
        iterations: TrackerParams::default().max_iterations,
        refine: TrackerParams::default().refine_point_to_point_iterations,
        leaf_m: TrackerParams::default().voxel_leaf_m,
        max_points: TrackerParams::default().max_model_points,
        tangential_weight: TrackerParams::default().tangential_weight,
        window_radius_px: TrackerParams::default().window_radius_px,
        huber_m: TrackerParams::default().huber_m,
        layout: None,
        coarse: TrackerParams::default().coarse_model_points,
        smoothing_radius_px: TrackerParams::default().surface_smoothing.radius_px,
        noise: true,
        normals: NormalParams::default(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--frames" => a.frames = value()?.parse().map_err(|e| format!("--frames: {e}"))?,
            "--mechanism" => a.mechanism = value()?,
            "--speed" => a.speed_per_s = Some(value()?.parse().map_err(|e| format!("--speed: {e}"))?),
            "--normals" => a.roi_normals = value()? == "roi",
            "--prediction" => {
                a.prediction = if value()? == "hold" { Prediction::Hold } else { Prediction::ConstantVelocity }
            }
            "--backend" => a.gpu = value()? == "gpu",
            "--association" => {
                a.association = match value()?.as_str() {
                    "projective" => TrackAssociation::Projective,
                    "nn" => TrackAssociation::NearestNeighborInRoi,
                    "window" => TrackAssociation::ProjectiveWindow,
                    other => return Err(format!("--association: unknown {other}")),
                }
            }
            "--refine" => a.refine = value()?.parse().map_err(|e| format!("--refine: {e}"))?,
            "--iterations" => a.iterations = value()?.parse().map_err(|e| format!("--iterations: {e}"))?,
            "--tangential" => a.tangential_weight = value()?.parse().map_err(|e| format!("--tangential: {e}"))?,
            "--window" => a.window_radius_px = value()?.parse().map_err(|e| format!("--window: {e}"))?,
            "--huber" => a.huber_m = value()?.parse().map_err(|e| format!("--huber: {e}"))?,
            "--normal-window" => a.normals.window_radius_px = value()?.parse().map_err(|e| format!("{e}"))?,
            "--normal-dist" => a.normals.max_distance_m = value()?.parse().map_err(|e| format!("{e}"))?,
            "--coarse" => a.coarse = value()?.parse().map_err(|e| format!("--coarse: {e}"))?,
            "--smoothing" => a.smoothing_radius_px = value()?.parse().map_err(|e| format!("--smoothing: {e}"))?,
            "--noise" => a.noise = value()? != "off",
            "--layout" => a.layout = Some(value()?.parse().map_err(|e| format!("--layout: {e}"))?),
            "--leaf" => a.leaf_m = value()?.parse().map_err(|e| format!("--leaf: {e}"))?,
            "--max-points" => a.max_points = value()?.parse().map_err(|e| format!("--max-points: {e}"))?,
            other => return Err(format!("unknown flag {other}")),
        }
    }
    Ok(a)
}

/// Triangle wave at constant speed inside the joint's limits (kept 0.05 away from them).
fn joint_value(t_s: f64, lower: f64, upper: f64, speed: f64) -> f64 {
    let (lo, hi) = (lower + 0.05, upper - 0.05);
    let span = hi - lo;
    let start = lo + 0.1 * span;
    let s = (start - lo + speed * t_s) % (2.0 * span);
    if s <= span { lo + s } else { hi - (s - span) }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let engine = if args.gpu { Engine::new(BackendChoice::Gpu)? } else { Engine::cpu() };
    let k: &dyn Kernels = if args.gpu {
        engine.gpu_backend().map(|g| g as &dyn Kernels).ok_or("no GPU backend")?
    } else {
        engine.cpu_backend()
    };
    let mut scene = match args.layout {
        Some(seed) => Scene::random_busy_box(seed),
        None => Scene::default_busy_box(),
    };
    let (lower, upper, speed_per_s) = {
        let m = scene.mechanism(&args.mechanism).ok_or("unknown mechanism")?;
        let default_speed = match m.joint.kind {
            JointKind::Revolute => 30f64.to_radians(),
            JointKind::Prismatic => 0.05,
        };
        (m.joint.lower, m.joint.upper, args.speed_per_s.unwrap_or(default_speed))
    };
    let moving: Vec<u16> = scene
        .labels()
        .iter()
        .filter(|l| l.moving && l.mechanism.as_deref() == Some(args.mechanism.as_str()))
        .map(|l| l.id)
        .collect();
    let camera = if args.noise {
        VirtualKinect::default_pr2()
    } else {
        VirtualKinect { noise: NoiseModel::off(), ..VirtualKinect::default_pr2() }
    };
    let renderer = Renderer::new(camera);

    // Pre-render: whole-millimetre depth is exact as u16, a quarter of the memory of clouds.
    let mut depths_mm = Vec::with_capacity(args.frames);
    let mut truths = Vec::with_capacity(args.frames);
    let mut model: Vec<CloudPoint> = Vec::new();
    let mut model_indices: Vec<u32> = Vec::new();
    let mut first_cloud = None;
    for i in 0..args.frames {
        let t_s = i as f64 / FRAME_RATE_HZ;
        scene.set_joint(&args.mechanism, joint_value(t_s, lower, upper, speed_per_s))?;
        let f = renderer.render(&scene, i as u64, t_s, 42);
        let mm: Vec<u16> =
            f.depth_m.iter().map(|&d| if d.is_finite() && d > 0.0 { (d * 1000.0).round() as u16 } else { 0 }).collect();
        if i == 0 {
            let cloud = k.unproject(&DepthImage::from_millimetres(f.width, f.height, &mm), &K)?;
            model_indices = (0..cloud.points.len() as u32)
                .filter(|&j| {
                    moving.contains(&f.labels[j as usize]) && cloud.points[j as usize].iter().all(|c| c.is_finite())
                })
                .collect();
            model = model_indices.iter().map(|&j| cloud.points[j as usize]).collect();
            first_cloud = Some(cloud);
        }
        let base_from_moving = f
            .truth
            .mechanisms
            .iter()
            .find(|m| m.name == args.mechanism)
            .ok_or("mechanism truth")?
            .base_from_moving
            .to_isometry();
        truths.push((f.truth.base_from_camera.to_isometry(), base_from_moving));
        depths_mm.push(mm);
    }

    // Per-frame figures on stderr, for tuning.
    let verbose = std::env::var_os("TRACKING_VERBOSE").is_some();
    if verbose {
        let (mut knob, mut z) = (0usize, 0f64);
        for p in &model {
            z += p[2] as f64;
        }
        let f0 = Renderer::new(VirtualKinect::default_pr2()).render(&scene, 0, 0.0, 42);
        for l in &f0.labels {
            if scene.labels().iter().any(|i| i.id == *l && i.part == "knob" && moving.contains(l)) {
                knob += 1;
            }
        }
        eprintln!(
            "segment {} points, mean z {:.3} m, knob pixels (last frame) {knob}",
            model.len(),
            z / model.len() as f64
        );
    }
    let params = TrackerParams {
        prediction: args.prediction,
        voxel_leaf_m: args.leaf_m,
        association: args.association,
        max_iterations: args.iterations,
        refine_point_to_point_iterations: args.refine,
        max_model_points: args.max_points,
        coarse_model_points: args.coarse,
        surface_smoothing: SurfaceSmoothing { radius_px: args.smoothing_radius_px, ..SurfaceSmoothing::default() },
        tangential_weight: args.tangential_weight,
        window_radius_px: args.window_radius_px,
        huber_m: args.huber_m,
        normals: args.normals,
        ..TrackerParams::default()
    };
    // As the service builds it: from the organised first frame.
    let mut tracker = Tracker::from_organized(k, first_cloud.as_ref().ok_or("no frames")?, &model_indices, params)?;
    let mut c = Vector3::zeros();
    for p in tracker.model_points() {
        c += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    }
    let c = NPoint3::from(c / tracker.model_points().len() as f64);
    let (base_from_camera_0, base_from_moving_0) = truths[0];

    let (mut ms, mut t_err_mm, mut r_err_deg) = (vec![], vec![], vec![]);
    let mut not_tracking = 0usize;
    for (mm, (base_from_camera, base_from_moving)) in depths_mm.iter().zip(&truths) {
        let cloud = k.unproject(&DepthImage::from_millimetres(K.width, K.height, mm), &K)?;
        let start = Instant::now();
        let u = if args.roi_normals {
            tracker.update_with_roi_normals(k, &cloud, &K, Some(base_from_camera))?
        } else {
            let normals = k.normals_organized(&cloud, &args.normals)?;
            tracker.update(k, &cloud, &normals, &K, Some(base_from_camera))?
        };
        ms.push(start.elapsed().as_secs_f64() * 1e3);
        if u.state != TrackState::Tracking {
            not_tracking += 1;
        }
        let truth: Isometry3<f64> =
            base_from_camera.inverse() * base_from_moving * base_from_moving_0.inverse() * base_from_camera_0;
        t_err_mm.push((u.camera_from_segment * c - truth * c).norm() * 1e3);
        r_err_deg.push((u.camera_from_segment.rotation * truth.rotation.inverse()).angle().to_degrees());
        if verbose {
            // The error's rotation axis in the moving part's frame: which motion is weak.
            let e = u.camera_from_segment.rotation * truth.rotation.inverse();
            let axis =
                e.axis().map(|a| (base_from_moving.rotation.inverse() * base_from_camera.rotation) * a.into_inner());
            eprint!(
                "axis_in_part={:?} ",
                axis.map(|a| [
                    (a.x * 100.0).round() / 100.0,
                    (a.y * 100.0).round() / 100.0,
                    (a.z * 100.0).round() / 100.0
                ])
            );
            eprintln!(
                "{} {:?} it={} fit={:.3} inl={:.3} rmse={:.4} err={:.2}mm {:.3}deg {:?}",
                u.sequence,
                u.state,
                u.iterations,
                u.fitness,
                u.inlier_ratio,
                u.inlier_rmse_m,
                t_err_mm[t_err_mm.len() - 1],
                r_err_deg[r_err_deg.len() - 1],
                u.reason
            );
        }
    }
    let total_s: f64 = ms.iter().sum::<f64>() / 1e3;
    for v in [&mut ms, &mut t_err_mm, &mut r_err_deg] {
        v.sort_by(f64::total_cmp);
    }
    let line = serde_json::json!({
        "frames": args.frames,
        "backend": k.info().kind.to_string(),
        "mechanism": args.mechanism,
        "speed_per_s": speed_per_s,
        // Timings on a shared machine mean little without its load.
        "load_average_1m": std::fs::read_to_string("/proc/loadavg")
            .ok()
            .and_then(|l| l.split_whitespace().next().and_then(|v| v.parse::<f64>().ok())),
        "threads": rayon::current_num_threads(),
        "segment_points": model.len(),
        "model_points": tracker.model_points().len(),
        "normals": if args.roi_normals { "roi" } else { "full_frame" },
        "association": format!("{:?}", args.association),
        "prediction": format!("{:?}", args.prediction),
        "fps": args.frames as f64 / total_s,
        "ms_median": percentile(&ms, 0.5),
        "ms_p95": percentile(&ms, 0.95),
        "median_translation_error_mm": percentile(&t_err_mm, 0.5),
        "p95_translation_error_mm": percentile(&t_err_mm, 0.95),
        "median_rotation_error_deg": percentile(&r_err_deg, 0.5),
        "p95_rotation_error_deg": percentile(&r_err_deg, 0.95),
        "frames_not_tracking": not_tracking,
    });
    println!("{line}");
    Ok(())
}
