//! Kernel conformance: each case runs once per backend (CPU, and GPU where an
//! adapter exists; lavapipe on CI) against independent oracles: closed-form
//! geometry, brute-force references, and PCL's own expected results on its
//! real test clouds.

#![expect(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::needless_range_loop,
    reason = "the checks mirror the kernels' NaN-rejecting comparisons and index loops"
)]

mod common;

use common::{Lcg, cpu, gpu, xyz};
use nalgebra::{Isometry3, Point3 as NP, Translation3, UnitQuaternion, Vector3};
use surrogate_compute::icp::{Association, IcpMethod, IcpParams, IcpTarget};
use surrogate_compute::normals::NormalParams;
use surrogate_compute::ransac::{self, CircleParams, RansacParams};
use surrogate_compute::{Circle3, Cloud, CloudPoint, ComputeError, DepthImage, EdgeMask, Intrinsics, Kernels};

const K: Intrinsics = Intrinsics::KINECT_640X480;

/// Depth of a room corner seen from inside: left wall x = -0.6, floor
/// y = 0.4 (y points down), back wall z = 1.6, each ray taking the nearest
/// wall. Three non-parallel planes constrain all six degrees of freedom.
fn corner_depth() -> DepthImage {
    let mut depth_m = Vec::with_capacity(K.pixel_count());
    for v in 0..K.height {
        for u in 0..K.width {
            let dx = (u as f64 - K.cx) / K.fx;
            let dy = (v as f64 - K.cy) / K.fy;
            let mut t = 1.6f64; // back wall: z = t
            if dx < 0.0 {
                t = t.min(-0.6 / dx);
            }
            if dy > 0.0 {
                t = t.min(0.4 / dy);
            }
            depth_m.push(t as f32);
        }
    }
    // A few holes, as a Kinect has.
    for i in (0..depth_m.len()).step_by(97) {
        depth_m[i] = 0.0;
    }
    DepthImage { width: K.width, height: K.height, depth_m }
}

fn known_motion() -> Isometry3<f64> {
    let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, 1.0, 0.2));
    Isometry3::from_parts(
        Translation3::new(0.01, -0.004, 0.006),
        UnitQuaternion::from_axis_angle(&axis, 2f64.to_radians()),
    )
}

fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

fn is_nan3(p: &CloudPoint) -> bool {
    p.iter().all(|c| c.is_nan())
}

pub fn unproject_matches_pinhole_model(k: &dyn Kernels) {
    let depth = corner_depth();
    let cloud = k.unproject(&depth, &K).expect("unproject");
    assert_eq!((cloud.width, cloud.height), (640, 480), "the grid survives");
    for (i, (p, &z)) in cloud.points.iter().zip(&depth.depth_m).enumerate() {
        let (u, v) = ((i % 640) as f64, (i / 640) as f64);
        if z <= 0.0 {
            assert!(is_nan3(p), "pixel {i} without depth must stay invalid, got {p:?}");
            continue;
        }
        let z = z as f64;
        let want = [(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z];
        for a in 0..3 {
            assert!((p[a] as f64 - want[a]).abs() < 2e-6, "pixel {i}: {p:?} vs {want:?}");
        }
    }
}

pub fn unproject_16uc1_zero_is_invalid(k: &dyn Kernels) {
    let small = Intrinsics { width: 4, height: 2, fx: 500.0, fy: 500.0, cx: 1.5, cy: 0.5 };
    let depth = DepthImage::from_millimetres(4, 2, &[0, 1000, 2000, 0, 1500, 0, 65535, 1]);
    let c = k.unproject(&depth, &small).expect("unproject");
    let valid: Vec<bool> = c.points.iter().map(|p| !is_nan3(p)).collect();
    assert_eq!(valid, [false, true, true, false, true, false, true, true]);
    assert!((c.points[1][2] - 1.0).abs() < 1e-6 && (c.points[6][2] - 65.535).abs() < 1e-4);
}

pub fn unproject_rejects_mismatched_buffers(k: &dyn Kernels) {
    let mut depth = corner_depth();
    depth.depth_m.pop();
    assert!(matches!(k.unproject(&depth, &K), Err(ComputeError::InvalidInput { field: "depth.data", .. })));
    let bad_k = Intrinsics { fx: 0.0, ..K };
    assert!(matches!(
        k.unproject(&corner_depth(), &bad_k),
        Err(ComputeError::InvalidInput { field, .. }) if field.contains("fx")
    ));
}

pub fn edge_projection_keeps_pixels_with_depth(k: &dyn Kernels) {
    let depth = corner_depth();
    let mut data = vec![0u8; K.pixel_count()];
    // A vertical and a horizontal edge line, crossing holes in the depth.
    for v in 0..480 {
        data[v * 640 + 200] = 255;
    }
    for u in 0..640 {
        data[300 * 640 + u] = 1;
    }
    let edges = EdgeMask { width: 640, height: 480, data: data.clone() };
    let got = k.project_edges(&edges, &depth, &K).expect("edges");
    let cloud = cpu().unproject(&depth, &K).expect("unproject");
    let want: Vec<(u32, u32)> = (0..K.pixel_count())
        .filter(|&i| data[i] != 0 && depth.depth_m[i] > 0.0)
        .map(|i| ((i % 640) as u32, (i / 640) as u32))
        .collect();
    assert_eq!(got.len(), want.len());
    for (e, (u, v)) in got.iter().zip(want) {
        assert_eq!((e.u, e.v), (u, v), "row-major order, pixel kept");
        let p = cloud.points[(v * 640 + u) as usize];
        for a in 0..3 {
            assert!((e.point[a] - p[a]).abs() < 1e-6);
        }
    }
}

pub fn stride_keeps_every_fourth_pixel(k: &dyn Kernels) {
    let cloud = k.unproject(&corner_depth(), &K).expect("unproject");
    let s = k.stride_downsample(&cloud, 4).expect("stride");
    assert_eq!((s.width, s.height), (160, 120));
    for ov in 0..120 {
        for ou in 0..160 {
            let a = s.points[ov * 160 + ou];
            let b = cloud.points[ov * 4 * 640 + ou * 4];
            assert!(a == b || (is_nan3(&a) && is_nan3(&b)));
        }
    }
    let odd = k.stride_downsample(&cloud, 3).expect("stride 3");
    assert_eq!((odd.width, odd.height), (214, 160), "ceil(640 / 3) x ceil(480 / 3)");
    assert!(matches!(k.stride_downsample(&cloud, 0), Err(ComputeError::InvalidInput { field: "factor", .. })));
}

pub fn voxel_grid_bun0_matches_pcl(k: &dyn Kernels) {
    let pts = xyz("bun0.pcd");
    let out = k.voxel_downsample(&pts, 0.02).expect("voxel");
    assert_eq!(out.len(), 103, "PCL test_filters VoxelGrid: 103 points");
    // PCL: the same grid limited to z in [0.05, 0.1] gives 14 points, the
    // first at (-0.026125, 0.039788).
    let band: Vec<CloudPoint> = pts.iter().copied().filter(|p| p[2] >= 0.05 && p[2] <= 0.1).collect();
    let out = k.voxel_downsample(&band, 0.02).expect("voxel");
    assert_eq!(out.len(), 14);
    assert!((out[0][0] - -0.026125).abs() < 1e-4 && (out[0][1] - 0.039788).abs() < 1e-4, "{:?}", out[0]);
}

/// Brute-force oracle: a map from voxel to the f64 mean of its points.
pub fn voxel_grid_matches_brute_force(k: &dyn Kernels) {
    let mut rng = Lcg(7);
    let mut pts: Vec<CloudPoint> =
        (0..20_000).map(|_| [rng.next_f32() * 2.0 - 1.0, rng.next_f32() - 0.5, rng.next_f32() * 3.0 + 0.5]).collect();
    pts[5] = [f32::NAN; 3];
    let leaf = 0.05f32;
    let got = k.voxel_downsample(&pts, leaf).expect("voxel");
    let mut map = std::collections::BTreeMap::<(i32, i32, i32), (f64, f64, f64, f64)>::new();
    for p in pts.iter().filter(|p| p[0].is_finite()) {
        let key = |c: f32| (c * (1.0 / leaf)).floor() as i32;
        // PCL order: x fastest, then y, then z: sort by (z, y, x).
        let e = map.entry((key(p[2]), key(p[1]), key(p[0]))).or_default();
        e.0 += p[0] as f64;
        e.1 += p[1] as f64;
        e.2 += p[2] as f64;
        e.3 += 1.0;
    }
    assert_eq!(got.len(), map.len());
    for (g, (_, s)) in got.iter().zip(&map) {
        let want = [s.0 / s.3, s.1 / s.3, s.2 / s.3];
        for a in 0..3 {
            assert!((g[a] as f64 - want[a]).abs() < 1e-6, "{g:?} vs {want:?}");
        }
    }
}

pub fn voxel_rejects_bad_leaf_and_partial_nan(k: &dyn Kernels) {
    let pts = vec![[0.0, 0.0, 1.0], [0.1, 0.2, 1.3]];
    for leaf in [0.0, -1.0, f32::NAN, 1e9] {
        assert!(
            matches!(k.voxel_downsample(&pts, leaf), Err(ComputeError::InvalidInput { field: "leaf_size_m", .. })),
            "{leaf}"
        );
    }
    let bad = vec![[0.0, f32::NAN, 1.0]];
    assert!(matches!(k.voxel_downsample(&bad, 0.1), Err(ComputeError::InvalidInput { field: "points", .. })));
    let far = vec![[0.0, 0.0, f32::INFINITY]];
    assert!(matches!(k.voxel_downsample(&far, 0.1), Err(ComputeError::InvalidInput { field: "points", .. })));
    assert_eq!(k.voxel_downsample(&[], 0.1).expect("empty"), Vec::<CloudPoint>::new());
}

pub fn window_normals_of_planes(k: &dyn Kernels) {
    let cloud = k.unproject(&corner_depth(), &K).expect("unproject");
    let normals = k.normals_organized(&cloud, &NormalParams::default()).expect("normals");
    assert_eq!(normals.len(), cloud.len());
    let (mut checked, mut bad) = (0, 0);
    for (i, (p, n)) in cloud.points.iter().zip(&normals).enumerate() {
        let (u, v) = (i % 640, i / 640);
        if is_nan3(p) || u < 8 || v < 8 || u > 631 || v > 471 {
            continue;
        }
        // Which wall is this pixel on, away from the creases?
        let want = if (p[2] - 1.6).abs() < 1e-4 && p[0] > -0.55 && p[1] < 0.35 {
            [0.0, 0.0, -1.0]
        } else if (p[0] + 0.6).abs() < 1e-4 && p[2] < 1.55 && p[1] < 0.35 {
            [1.0, 0.0, 0.0]
        } else if (p[1] - 0.4).abs() < 1e-4 && p[2] < 1.55 && p[0] > -0.55 {
            [0.0, -1.0, 0.0]
        } else {
            continue;
        };
        checked += 1;
        let dot: f32 = (0..3).map(|a| n[a] * want[a]).sum();
        if !(dot > (1e-3f32).cos()) {
            bad += 1;
        }
    }
    assert!(checked > 200_000, "checked {checked}");
    assert_eq!(bad, 0, "normals off the wall normal (facing the camera) by more than 1e-3 rad");
}

pub fn normals_need_organised_cloud(k: &dyn Kernels) {
    let c = Cloud::unorganized(vec![[0.0, 0.0, 1.0]; 10]);
    assert!(matches!(
        k.normals_organized(&c, &NormalParams::default()),
        Err(ComputeError::InvalidInput { field: "cloud", .. })
    ));
}

/// PCL's registration test: bun0 -> bun4, point-to-point, 0.05 m.
pub fn icp_bun0_to_bun4_matches_pcl(k: &dyn Kernels) {
    let source = xyz("bun0.pcd");
    let target = Cloud::unorganized(xyz("bun4.pcd"));
    let params = IcpParams { max_iterations: 50, ..IcpParams::default() };
    let t = IcpTarget { cloud: &target, normals: None, association: Association::NearestNeighbor };
    let r = k.icp(&source, &t, &params).expect("icp");
    let want = [
        [0.8806, 0.03648, -0.4724, 0.03453],
        [-0.02354, 0.9992, 0.03326, -0.001519],
        [0.4732, -0.01817, 0.8808, 0.04116],
    ];
    let m = r.target_from_source.to_homogeneous();
    for (i, row) in want.iter().enumerate() {
        for (j, w) in row.iter().enumerate() {
            let tol = if (i, j) == (0, 1) { 1e-2 } else { 1e-3 };
            assert!((m[(i, j)] - w).abs() < tol, "entry ({i},{j}) {} vs {w}\n{m}", m[(i, j)]);
        }
    }
    assert!(r.converged(), "{r:?}");
    assert_eq!(r.correspondences, 397);
}

fn corner_registration(k: &dyn Kernels, method: IcpMethod, association: Association) -> (f64, f64, u32) {
    let target = k.unproject(&corner_depth(), &K).expect("unproject");
    let normals = k.normals_organized(&target, &NormalParams::default()).expect("normals");
    let truth = known_motion(); // target_from_source
    let source_from_target = truth.inverse();
    let source: Vec<CloudPoint> = k
        .stride_downsample(&target, 6)
        .expect("stride")
        .finite_points()
        .iter()
        .map(|p| {
            let q = source_from_target * NP::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let params = IcpParams {
        method,
        max_iterations: 60,
        max_correspondence_distance_m: 0.1,
        translation_epsilon_m: 1e-6,
        rotation_epsilon_rad: 1e-6,
        ..IcpParams::default()
    };
    let t = IcpTarget { cloud: &target, normals: Some(&normals), association };
    let r = k.icp(&source, &t, &params).expect("icp");
    let (dt, dr) = pose_error(&r.target_from_source, &truth);
    (dt, dr, r.iterations)
}

pub fn icp_point_to_plane_projective_recovers_motion(k: &dyn Kernels) {
    let (dt, dr, it) = corner_registration(k, IcpMethod::PointToPlane, Association::Projective(K));
    assert!(dt < 5e-4 && dr < 0.05f64.to_radians(), "error {dt} m, {} deg after {it} iterations", dr.to_degrees());
}

pub fn icp_point_to_plane_nearest_recovers_motion(k: &dyn Kernels) {
    let (dt, dr, it) = corner_registration(k, IcpMethod::PointToPlane, Association::NearestNeighbor);
    assert!(dt < 5e-4 && dr < 0.1f64.to_radians(), "error {dt} m, {} deg after {it} iterations", dr.to_degrees());
}

pub fn icp_rejects_bad_parameters(k: &dyn Kernels) {
    let target = Cloud::unorganized(xyz("bun4.pcd"));
    let source = xyz("bun0.pcd");
    let t = IcpTarget { cloud: &target, normals: None, association: Association::NearestNeighbor };
    let cases: [(IcpParams, &str); 4] = [
        (IcpParams { max_iterations: 0, ..Default::default() }, "max_iterations"),
        (IcpParams { max_iterations: 1_000_000, ..Default::default() }, "max_iterations"),
        (IcpParams { max_correspondence_distance_m: -1.0, ..Default::default() }, "max_correspondence_distance_m"),
        (IcpParams { method: IcpMethod::PointToPlane, ..Default::default() }, "target_normals"),
    ];
    for (p, field) in cases {
        match k.icp(&source, &t, &p) {
            Err(ComputeError::InvalidInput { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: expected InvalidInput, got {other:?}"),
        }
    }
    let proj = IcpTarget { association: Association::Projective(K), ..t };
    assert!(matches!(
        k.icp(&source, &proj, &IcpParams::default()),
        Err(ComputeError::InvalidInput { field: "target", .. })
    ));
}

/// PCL's sample-consensus plane test on sac_plane_test.pcd at 0.03 m.
pub fn ransac_plane_matches_pcl(k: &dyn Kernels) {
    let pts = xyz("sac_plane_test.pcd");
    let params = RansacParams { distance_threshold_m: 0.03, hypotheses: 1000, seed: 1 };
    let fit = ransac::fit_plane(k, &pts, &params).expect("ransac").expect("a plane");
    assert!(fit.inliers.len() > 2000, "{} inliers", fit.inliers.len());
    let n = fit.plane.normal;
    let d = fit.plane.d;
    let want = [-0.8964, -0.5868, -1.208];
    for a in 0..3 {
        assert!((n[a] / d - want[a]).abs() < 0.1, "n/d = {:?}", [n[0] / d, n[1] / d, n[2] / d]);
    }
    assert_eq!(fit.hypotheses_scored, 1000);
}

/// The table of PCL's organised stereo scene (reference plane from the data
/// README: our research RANSAC, not a PCL number).
pub fn ransac_table_plane_in_real_scene(k: &dyn Kernels) {
    let pts = xyz("table_scene_mug_stereo_textured.pcd");
    let params = RansacParams { distance_threshold_m: 0.01, hypotheses: 500, seed: 3 };
    let fit = ransac::fit_plane(k, &pts, &params).expect("ransac").expect("a plane");
    let want = Vector3::new(0.0162, -0.8378, -0.5457).normalize();
    let n = Vector3::from(fit.plane.normal);
    let angle = n.dot(&want).abs().min(1.0).acos().to_degrees();
    assert!(angle < 2.0, "table normal off by {angle} deg");
    let count = fit.inliers.len() as f64;
    assert!((count - 123_740.0).abs() / 123_740.0 < 0.05, "{count} inliers");
}

/// Counting oracle in f64: the backend may differ only for points within
/// float rounding of the threshold.
pub fn plane_scores_match_brute_force(k: &dyn Kernels) {
    let pts = xyz("milk_cartoon_all_small_clorox.pcd");
    let hyps = ransac::plane_hypotheses(&pts, &RansacParams { distance_threshold_m: 0.01, hypotheses: 64, seed: 11 });
    let got = k.score_planes(&pts, &hyps, 0.01).expect("score");
    for (h, g) in hyps.iter().zip(&got) {
        let want = pts
            .iter()
            .filter(|p| p[0].is_finite())
            .filter(|p| ((h[0] * p[0] + h[1] * p[1] + h[2] * p[2] + h[3]) as f64).abs() <= 0.01)
            .count() as f64;
        assert!((*g as f64 - want).abs() <= (want * 1e-4).max(2.0), "{g} vs {want}");
    }
}

pub fn ransac_circle_recovers_rim(k: &dyn Kernels) {
    let mut rng = Lcg(5);
    let centre = Vector3::new(0.1, -0.05, 1.0);
    let normal = Vector3::new(0.2, -0.3, -1.0).normalize();
    let e1 = normal.cross(&Vector3::x()).normalize();
    let e2 = normal.cross(&e1);
    let r = 0.15;
    let mut pts: Vec<CloudPoint> = (0..600)
        .map(|i| {
            // 240 degrees of rim with 1 mm noise.
            let a = (i as f64 / 600.0) * 240f64.to_radians();
            let p = centre + e1 * (r * a.cos()) + e2 * (r * a.sin());
            [p.x as f32 + rng.gauss() * 1e-3, p.y as f32 + rng.gauss() * 1e-3, p.z as f32 + rng.gauss() * 1e-3]
        })
        .collect();
    // Clutter.
    pts.extend((0..300).map(|_| [rng.next_f32() * 0.6 - 0.3, rng.next_f32() * 0.6 - 0.3, 0.8 + rng.next_f32() * 0.4]));
    let params = CircleParams {
        ransac: RansacParams { distance_threshold_m: 0.004, hypotheses: 2000, seed: 2 },
        min_radius_m: 0.02,
        max_radius_m: 0.5,
    };
    let fit = ransac::fit_circle(k, &pts, &params).expect("ransac").expect("a circle");
    let c = fit.circle;
    let dc = (Vector3::new(c.center[0] as f64, c.center[1] as f64, c.center[2] as f64) - centre).norm();
    let dn =
        Vector3::new(c.normal[0] as f64, c.normal[1] as f64, c.normal[2] as f64).dot(&normal).abs().min(1.0).acos();
    assert!(dc < 2e-3, "centre off by {dc} m");
    assert!((c.radius_m as f64 - r).abs() < 2e-3, "radius {}", c.radius_m);
    assert!(dn < 1f64.to_radians(), "axis off by {} deg", dn.to_degrees());
    assert!(fit.inliers.len() >= 550, "{} inliers", fit.inliers.len());
}

pub fn circle_scores_match_brute_force(k: &dyn Kernels) {
    let pts = xyz("milk.pcd");
    let circles: Vec<Circle3> = (0..32)
        .map(|i| Circle3 {
            center: [-0.06 + i as f32 * 0.002, -0.14, 0.8],
            normal: [0.0, 0.6, -0.8],
            radius_m: 0.02 + i as f32 * 0.003,
        })
        .collect();
    let got = k.score_circles(&pts, &circles, 0.005).expect("score");
    for (c, g) in circles.iter().zip(&got) {
        let want = pts.iter().filter(|p| ransac::circle_distance(p, c) <= 0.005).count() as f64;
        assert!((*g as f64 - want).abs() <= (want * 1e-3).max(2.0), "{g} vs {want}");
    }
}

pub fn scoring_rejects_bad_input(k: &dyn Kernels) {
    let pts = vec![[0.0, 0.0, 1.0]; 8];
    assert!(matches!(
        k.score_planes(&pts, &[[0.0, 0.0, 1.0, -1.0]], 0.0),
        Err(ComputeError::InvalidInput { field: "distance_threshold_m", .. })
    ));
    assert!(matches!(
        k.score_planes(&pts, &[[f32::NAN, 0.0, 1.0, -1.0]], 0.01),
        Err(ComputeError::InvalidInput { field: "hypotheses", .. })
    ));
    assert!(matches!(
        k.score_planes(&[[1.0, f32::NAN, 0.0]], &[[0.0, 0.0, 1.0, -1.0]], 0.01),
        Err(ComputeError::InvalidInput { field: "points", .. })
    ));
    assert_eq!(k.score_planes(&[], &[[0.0, 0.0, 1.0, -1.0]], 0.01).expect("empty"), vec![0]);
}

macro_rules! per_backend {
    ($($case:ident),* $(,)?) => {
        mod on_cpu {
            $( #[test] fn $case() { super::$case(super::cpu()) } )*
        }
        mod on_gpu {
            $( #[test] fn $case() { if let Some(b) = super::gpu() { super::$case(b) } } )*
        }
    };
}

per_backend!(
    unproject_matches_pinhole_model,
    unproject_16uc1_zero_is_invalid,
    unproject_rejects_mismatched_buffers,
    edge_projection_keeps_pixels_with_depth,
    stride_keeps_every_fourth_pixel,
    voxel_grid_bun0_matches_pcl,
    voxel_grid_matches_brute_force,
    voxel_rejects_bad_leaf_and_partial_nan,
    window_normals_of_planes,
    normals_need_organised_cloud,
    icp_bun0_to_bun4_matches_pcl,
    icp_point_to_plane_projective_recovers_motion,
    icp_point_to_plane_nearest_recovers_motion,
    icp_rejects_bad_parameters,
    ransac_plane_matches_pcl,
    ransac_table_plane_in_real_scene,
    plane_scores_match_brute_force,
    ransac_circle_recovers_rim,
    circle_scores_match_brute_force,
    scoring_rejects_bad_input,
);
