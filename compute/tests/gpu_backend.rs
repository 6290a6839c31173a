//! Smoke tests of the wgpu backend against the CPU backend, kernel by kernel
//! on small inputs (the full conformance and parity suites are
//! `conformance.rs` and `parity.rs`), plus what only the GPU backend has:
//! chunking past the binding limit, the buffer pool, concurrent callers and
//! device loss. Without an adapter each test prints "skipping: <reason>" and
//! passes, unless `SURROGATE_REQUIRE_GPU=1`.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Vector3};
use surrogate_compute::cpu::CpuBackend;
use surrogate_compute::gpu::{GpuBackend, GpuOptions};
use surrogate_compute::icp::{Association, IcpMethod, IcpParams, IcpTarget};
use surrogate_compute::normals::NormalParams;
use surrogate_compute::ransac::{self, CircleParams, RansacParams};
use surrogate_compute::{
    BackendChoice, BackendKind, Circle3, Cloud, CloudPoint, ComputeError, DepthImage, EdgeMask, Engine, Intrinsics,
    Kernels,
};

fn require_gpu() -> bool {
    std::env::var("SURROGATE_REQUIRE_GPU").as_deref() == Ok("1")
}

fn skip(reason: &str) {
    assert!(!require_gpu(), "SURROGATE_REQUIRE_GPU=1 but no GPU backend: {reason}");
    eprintln!("skipping: {reason}");
}

fn shared(
    cell: &'static OnceLock<Result<GpuBackend, String>>,
    options: impl FnOnce() -> GpuOptions,
) -> Option<&'static GpuBackend> {
    match cell.get_or_init(|| GpuBackend::with_options(options()).map_err(|e| e.to_string())) {
        Ok(g) => Some(g),
        Err(reason) => {
            skip(reason);
            None
        }
    }
}

/// One device per test binary: lavapipe devices are expensive.
fn gpu() -> Option<&'static GpuBackend> {
    static GPU: OnceLock<Result<GpuBackend, String>> = OnceLock::new();
    shared(&GPU, GpuOptions::default)
}

/// A second device whose bindings hold only 4 KiB, so every kernel runs in
/// chunks, and whose nearest-neighbour ICP always takes the grid.
fn chunked_gpu() -> Option<&'static GpuBackend> {
    static GPU: OnceLock<Result<GpuBackend, String>> = OnceLock::new();
    shared(&GPU, || GpuOptions { max_binding_bytes: Some(4096), nn_brute_max_pairs: 0, ..GpuOptions::default() })
}

fn cpu() -> CpuBackend {
    CpuBackend::new()
}

struct Lcg(u64);

impl Lcg {
    fn f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / ((1u64 << 24) as f32)
    }
}

const K: Intrinsics = Intrinsics { width: 40, height: 30, fx: 150.0, fy: 156.0, cx: 19.5, cy: 14.5 };

/// A tilted, wavy surface with every kind of missing depth.
fn depth(k: &Intrinsics) -> DepthImage {
    let mut depth_m = Vec::with_capacity(k.pixel_count());
    for v in 0..k.height {
        for u in 0..k.width {
            depth_m.push(1.0 + 0.01 * u as f32 + 0.05 * (v as f32 * 0.3).sin());
        }
    }
    for (i, bad) in [0.0, -1.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0].into_iter().enumerate() {
        let n = depth_m.len();
        depth_m[(i * 37 + 5) % n] = bad;
    }
    DepthImage { width: k.width, height: k.height, depth_m }
}

fn same(a: &CloudPoint, b: &CloudPoint) -> bool {
    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
}

fn max_abs_diff(a: &[CloudPoint], b: &[CloudPoint]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |i| (p[i] - q[i]).abs()))
        .filter(|d| !d.is_nan())
        .fold(0.0, f32::max)
}

fn nan_pattern(a: &[CloudPoint]) -> Vec<bool> {
    a.iter().map(|p| p[0].is_nan()).collect()
}

#[test]
fn unproject_and_edges_match_cpu() {
    let Some(g) = gpu() else { return };
    let d = depth(&K);
    let (a, b) = (g.unproject(&d, &K).expect("gpu"), cpu().unproject(&d, &K).expect("cpu"));
    assert_eq!((a.width, a.height), (b.width, b.height));
    assert_eq!(nan_pattern(&a.points), nan_pattern(&b.points));
    let diff = max_abs_diff(&a.points, &b.points);
    eprintln!("unproject: max |gpu - cpu| = {diff:e} m");
    assert!(diff <= 1e-5, "{diff}");

    let mut rng = Lcg(3);
    let mask = EdgeMask {
        width: K.width,
        height: K.height,
        data: (0..K.pixel_count()).map(|_| (rng.f32() < 0.3) as u8 * 255).collect(),
    };
    let (a, b) = (g.project_edges(&mask, &d, &K).expect("gpu"), cpu().project_edges(&mask, &d, &K).expect("cpu"));
    assert_eq!(a.iter().map(|e| (e.u, e.v)).collect::<Vec<_>>(), b.iter().map(|e| (e.u, e.v)).collect::<Vec<_>>());
    let pa: Vec<CloudPoint> = a.iter().map(|e| e.point).collect();
    let pb: Vec<CloudPoint> = b.iter().map(|e| e.point).collect();
    assert!(max_abs_diff(&pa, &pb) <= 1e-5);
}

#[test]
fn stride_is_a_bit_exact_copy() {
    let Some(g) = gpu() else { return };
    let mut cloud = cpu().unproject(&depth(&K), &K).expect("cpu");
    // Stride does not validate points: odd bit patterns must survive as they are.
    cloud.points[0] = [f32::from_bits(0x7fc0_1234), -0.0, f32::INFINITY];
    for factor in [1, 3, 4, 7] {
        let (a, b) =
            (g.stride_downsample(&cloud, factor).expect("gpu"), cpu().stride_downsample(&cloud, factor).expect("cpu"));
        assert_eq!((a.width, a.height), (b.width, b.height));
        assert!(
            a.points.iter().zip(&b.points).all(|(x, y)| x.map(f32::to_bits) == y.map(f32::to_bits)),
            "factor {factor}"
        );
    }
    let flat = Cloud::unorganized(cloud.points.clone());
    let (a, b) = (g.stride_downsample(&flat, 5).expect("gpu"), cpu().stride_downsample(&flat, 5).expect("cpu"));
    assert_eq!((a.width, a.height), (b.width, b.height));
    assert!(a.points.iter().zip(&b.points).all(|(x, y)| x.map(f32::to_bits) == y.map(f32::to_bits)));
    let empty = Cloud::unorganized(Vec::new());
    assert_eq!(g.stride_downsample(&empty, 2).expect("empty"), cpu().stride_downsample(&empty, 2).expect("empty"));
}

fn random_points(n: usize, seed: u64) -> Vec<CloudPoint> {
    let mut rng = Lcg(seed);
    let mut pts: Vec<CloudPoint> =
        (0..n).map(|_| [rng.f32() * 2.0 - 1.0, rng.f32() - 0.5, 1.0 + rng.f32() * 2.0]).collect();
    pts[n / 2] = [f32::NAN; 3];
    pts
}

#[test]
fn voxel_grid_matches_cpu() {
    let Some(g) = gpu() else { return };
    let pts = random_points(5000, 11);
    for leaf in [0.01, 0.05, 0.3] {
        let (a, b) = (g.voxel_downsample(&pts, leaf).expect("gpu"), cpu().voxel_downsample(&pts, leaf).expect("cpu"));
        assert_eq!(a.len(), b.len(), "leaf {leaf}");
        assert!(a.iter().zip(&b).all(|(x, y)| same(x, y)), "leaf {leaf}: same keys, same shared centroids");
    }
}

/// In f64 via atan2: an f32 acos of a dot product near 1 cannot resolve
/// angles below ~5e-4 rad.
fn angle(a: &CloudPoint, b: &CloudPoint) -> f32 {
    let (a, b) = (a.map(f64::from), b.map(f64::from));
    let cross = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    (cross.iter().map(|c| c * c).sum::<f64>().sqrt()).atan2(dot) as f32
}

#[test]
fn normals_match_cpu() {
    let Some(g) = gpu() else { return };
    let cloud = cpu().unproject(&depth(&K), &K).expect("cpu");
    for params in [NormalParams::default(), NormalParams { window_radius_px: 1, max_distance_m: 0.5, min_neighbors: 3 }]
    {
        let (a, b) = (
            g.normals_organized(&cloud, &params).expect("gpu"),
            cpu().normals_organized(&cloud, &params).expect("cpu"),
        );
        assert_eq!(nan_pattern(&a), nan_pattern(&b), "{params:?}");
        let worst = a.iter().zip(&b).filter(|(x, _)| !x[0].is_nan()).map(|(x, y)| angle(x, y)).fold(0.0, f32::max);
        eprintln!("normals {params:?}: max angle gpu vs cpu = {worst:e} rad");
        assert!(worst < 1e-3, "{worst}");
    }
}

/// An organised target, its normals, and a source moved off it by `truth`.
fn icp_scene() -> (Cloud, Vec<CloudPoint>, Vec<CloudPoint>, Isometry3<f64>) {
    let target = cpu().unproject(&depth(&K), &K).expect("cpu");
    let normals = cpu().normals_organized(&target, &NormalParams::default()).expect("cpu");
    let truth = Isometry3::new(Vector3::new(0.004, -0.003, 0.002), Vector3::new(0.01, -0.008, 0.005));
    let source = target
        .finite_points()
        .iter()
        .step_by(2)
        .map(|p| {
            let q = truth.inverse() * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    (target, normals, source, truth)
}

fn compare_icp(g: &dyn Kernels, label: &str, method: IcpMethod, association: Association) {
    let (target, normals, source, _) = icp_scene();
    let t = IcpTarget { cloud: &target, normals: Some(&normals), association };
    let p = IcpParams {
        method,
        max_iterations: 30,
        max_correspondence_distance_m: 0.05,
        translation_epsilon_m: 1e-6,
        rotation_epsilon_rad: 1e-6,
        ..IcpParams::default()
    };
    let (a, b) = (g.icp(&source, &t, &p).expect("gpu"), cpu().icp(&source, &t, &p).expect("cpu"));
    let d = a.target_from_source.inverse() * b.target_from_source;
    let (dt, dr) = (d.translation.vector.norm(), d.rotation.angle());
    eprintln!(
        "icp {label}: gpu vs cpu {dt:e} m, {dr:e} rad; iterations {} / {}; pairs {} / {}",
        a.iterations, b.iterations, a.correspondences, b.correspondences
    );
    assert!(dt < 1e-5 && dr < 1e-5, "{label}: {dt} m {dr} rad\n{a:?}\n{b:?}");
    assert!(a.correspondences.abs_diff(b.correspondences) <= 1 + b.correspondences / 1000, "{label}");
}

#[test]
fn icp_matches_cpu() {
    let Some(g) = gpu() else { return };
    compare_icp(g, "projective point-to-plane", IcpMethod::PointToPlane, Association::Projective(K));
    compare_icp(g, "projective point-to-point", IcpMethod::PointToPoint, Association::Projective(K));
    compare_icp(g, "nn (brute) point-to-point", IcpMethod::PointToPoint, Association::NearestNeighbor);
    compare_icp(g, "nn (brute) point-to-plane", IcpMethod::PointToPlane, Association::NearestNeighbor);
}

#[test]
fn icp_grid_association_matches_cpu() {
    let Some(g) = chunked_gpu() else { return };
    // Small enough for 4 KiB bindings: a 10 x 10 target, the source in chunks.
    let k = Intrinsics { width: 10, height: 10, fx: 12.0, fy: 12.0, cx: 4.5, cy: 4.5 };
    let target = cpu().unproject(&depth(&k), &k).expect("cpu");
    let normals = cpu()
        .normals_organized(&target, &NormalParams { window_radius_px: 2, max_distance_m: 0.5, min_neighbors: 4 })
        .expect("cpu");
    let mut rng = Lcg(9);
    let finite = target.finite_points();
    let source: Vec<CloudPoint> = (0..1000)
        .map(|i| {
            let q = finite[i % finite.len()];
            [q[0] + (rng.f32() - 0.5) * 0.02, q[1] + (rng.f32() - 0.5) * 0.02, q[2] + (rng.f32() - 0.5) * 0.02]
        })
        .collect();
    for method in [IcpMethod::PointToPoint, IcpMethod::PointToPlane] {
        let t = IcpTarget { cloud: &target, normals: Some(&normals), association: Association::NearestNeighbor };
        let p = IcpParams { method, max_iterations: 20, max_correspondence_distance_m: 0.2, ..IcpParams::default() };
        let (a, b) = (g.icp(&source, &t, &p).expect("gpu"), cpu().icp(&source, &t, &p).expect("cpu"));
        let d = a.target_from_source.inverse() * b.target_from_source;
        eprintln!(
            "icp nn (grid, chunked) {method:?}: gpu vs cpu {:e} m, {:e} rad; pairs {} / {}",
            d.translation.vector.norm(),
            d.rotation.angle(),
            a.correspondences,
            b.correspondences
        );
        assert_eq!(a.correspondences, b.correspondences, "{method:?}");
        assert!(d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-5, "{method:?}\n{a:?}\n{b:?}");
    }
}

#[test]
fn scores_match_cpu() {
    let Some(g) = gpu() else { return };
    let pts = random_points(3000, 5);
    let params = RansacParams { distance_threshold_m: 0.02, hypotheses: 300, seed: 1 };
    let planes = ransac::plane_hypotheses(&pts, &params);
    let (a, b) =
        (g.score_planes(&pts, &planes, 0.02).expect("gpu"), cpu().score_planes(&pts, &planes, 0.02).expect("cpu"));
    let worst = a.iter().zip(&b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
    eprintln!("plane scores: max |gpu - cpu| = {worst} of up to {} points", pts.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.abs_diff(*y) as f64 <= (*y as f64 * 1e-3).max(1.0)));

    let circles =
        ransac::circle_hypotheses(&pts, &CircleParams { ransac: params, min_radius_m: 0.05, max_radius_m: 2.0 });
    let (a, b) =
        (g.score_circles(&pts, &circles, 0.02).expect("gpu"), cpu().score_circles(&pts, &circles, 0.02).expect("cpu"));
    let worst = a.iter().zip(&b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
    eprintln!("circle scores: max |gpu - cpu| = {worst}");
    assert!(a.iter().zip(&b).all(|(x, y)| x.abs_diff(*y) as f64 <= (*y as f64 * 1e-3).max(1.0)));
    assert_eq!(g.score_planes(&pts, &[], 0.02).expect("none"), Vec::<u32>::new());
    assert_eq!(g.score_circles(&[], &circles[..3], 0.02).expect("no points"), vec![0; 3]);
}

#[test]
fn chunked_backend_matches_cpu() {
    let Some(g) = chunked_gpu() else { return };
    let c = cpu();
    let d = depth(&K);
    // 1200 pixels: unproject and edges in 16-byte items over 4 KiB.
    let (a, b) = (g.unproject(&d, &K).expect("gpu"), c.unproject(&d, &K).expect("cpu"));
    assert_eq!(nan_pattern(&a.points), nan_pattern(&b.points));
    assert!(max_abs_diff(&a.points, &b.points) <= 1e-5);
    let mask =
        EdgeMask { width: K.width, height: K.height, data: (0..K.pixel_count()).map(|i| (i % 3 == 0) as u8).collect() };
    assert_eq!(g.project_edges(&mask, &d, &K).expect("gpu").len(), c.project_edges(&mask, &d, &K).expect("cpu").len());
    let cloud = b;
    for factor in [1, 2, 3] {
        let (x, y) =
            (g.stride_downsample(&cloud, factor).expect("gpu"), c.stride_downsample(&cloud, factor).expect("cpu"));
        assert!(x.points.iter().zip(&y.points).all(|(p, q)| same(p, q)) && x.points.len() == y.points.len());
    }
    let flat = Cloud::unorganized(cloud.points.clone());
    let (x, y) = (g.stride_downsample(&flat, 2).expect("gpu"), c.stride_downsample(&flat, 2).expect("cpu"));
    assert!(x.points.iter().zip(&y.points).all(|(p, q)| same(p, q)) && x.points.len() == y.points.len());
    let (x, y) = (
        g.normals_organized(&cloud, &NormalParams::default()).expect("gpu"),
        c.normals_organized(&cloud, &NormalParams::default()).expect("cpu"),
    );
    assert_eq!(nan_pattern(&x), nan_pattern(&y), "band chunks with halo");
    assert!(x.iter().zip(&y).filter(|(p, _)| !p[0].is_nan()).all(|(p, q)| angle(p, q) < 1e-3));
    let pts = random_points(2000, 21);
    assert_eq!(g.voxel_downsample(&pts, 0.1).expect("gpu"), c.voxel_downsample(&pts, 0.1).expect("cpu"));
    let planes = ransac::plane_hypotheses(&pts, &RansacParams { distance_threshold_m: 0.05, hypotheses: 100, seed: 2 });
    let (x, y) = (g.score_planes(&pts, &planes, 0.05).expect("gpu"), c.score_planes(&pts, &planes, 0.05).expect("cpu"));
    assert!(x.iter().zip(&y).all(|(p, q)| p.abs_diff(*q) <= 1), "point chunks accumulate");
}

#[test]
fn invalid_input_is_rejected_like_cpu() {
    let Some(g) = gpu() else { return };
    let c = cpu();
    let d = depth(&K);
    let wrong = Intrinsics { width: 41, ..K };
    assert_eq!(g.unproject(&d, &wrong).err(), c.unproject(&d, &wrong).err());
    let mask = EdgeMask { width: 40, height: 30, data: vec![1; 10] };
    assert_eq!(g.project_edges(&mask, &d, &K).err(), c.project_edges(&mask, &d, &K).err());
    let cloud = c.unproject(&d, &K).expect("cpu");
    assert_eq!(g.stride_downsample(&cloud, 65).err(), c.stride_downsample(&cloud, 65).err());
    let partial = vec![[1.0, f32::NAN, 2.0]];
    assert_eq!(g.voxel_downsample(&partial, 0.1).err(), c.voxel_downsample(&partial, 0.1).err());
    let bad_normals = NormalParams { window_radius_px: 0, ..NormalParams::default() };
    assert_eq!(g.normals_organized(&cloud, &bad_normals).err(), c.normals_organized(&cloud, &bad_normals).err());
    let circle = Circle3 { center: [0.0; 3], normal: [0.0, 0.0, 1.0], radius_m: f32::INFINITY };
    assert_eq!(
        g.score_circles(&cloud.points, &[circle], 0.01).err(),
        c.score_circles(&cloud.points, &[circle], 0.01).err()
    );
    let t = IcpTarget { cloud: &cloud, normals: None, association: Association::Projective(K) };
    let p = IcpParams { method: IcpMethod::PointToPlane, ..IcpParams::default() };
    let e = g.icp(&cloud.points, &t, &p).err();
    assert!(matches!(e, Some(ComputeError::InvalidInput { field: "target_normals", .. })), "{e:?}");
    assert_eq!(e, c.icp(&cloud.points, &t, &p).err());
}

#[test]
fn info_describes_the_adapter() {
    let Some(g) = gpu() else { return };
    let info = g.info();
    eprintln!("{info:?}");
    assert_eq!(info.kind, BackendKind::Gpu);
    assert!(!info.adapter_name.is_empty() && !info.driver.is_empty() && !info.device_type.is_empty());
}

#[test]
fn pool_reuses_buffers_and_callers_may_share_the_backend() {
    let Some(g) = gpu() else { return };
    let d = depth(&K);
    let want = cpu().unproject(&d, &K).expect("cpu");
    g.unproject(&d, &K).expect("warm up");
    let (n, bytes) = g.pooled_buffers();
    assert!(n > 0 && bytes > 0, "buffers go back to the pool");
    std::thread::scope(|s| {
        for _ in 0..4 {
            s.spawn(|| {
                for _ in 0..3 {
                    let got = g.unproject(&d, &K).expect("gpu");
                    assert!(
                        got.points
                            .iter()
                            .zip(&want.points)
                            .all(|(a, b)| (a[0].is_nan() && b[0].is_nan()) || (a[2] - b[2]).abs() <= 1e-6)
                    );
                }
            });
        }
    });
    let (n2, _) = g.pooled_buffers();
    assert!(n2 <= n * 4, "the pool is bounded per key: {n} -> {n2}");
}

#[test]
fn device_loss_falls_back_to_cpu() {
    // Its own device: the shared one must survive for the other tests.
    let engine = match Engine::new(BackendChoice::Gpu) {
        Ok(e) => e,
        Err(e) => return skip(&e.to_string()),
    };
    let d = depth(&K);
    assert_eq!(engine.active_kind(), BackendKind::Gpu);
    let before = engine.unproject(&d, &K).expect("on the GPU");
    let gpu = engine.gpu_backend().expect("a GPU backend");
    gpu.simulate_device_loss();
    assert!(gpu.lost_reason().is_some());
    assert!(matches!(gpu.unproject(&d, &K), Err(ComputeError::DeviceLost(_))));
    let after = engine.unproject(&d, &K).expect("the engine falls back to the CPU");
    assert_eq!(nan_pattern(&before.points), nan_pattern(&after.points));
    assert!(max_abs_diff(&before.points, &after.points) <= 1e-5);
    let status = engine.status();
    assert!(status.gpu_lost_reason.is_some(), "{status:?}");
    assert_eq!(status.active.kind, BackendKind::Cpu);
    assert_eq!(engine.active_kind(), BackendKind::Cpu);
}
