//! GPU and CPU give the same answers (vello's compare_gpu_cpu): every kernel
//! on the same 640x480-sized input, with the tolerance stated per kernel.
//! Skips, printing why, where there is no adapter, unless
//! `SURROGATE_REQUIRE_GPU=1` (CI), where a missing adapter fails.

mod common;

use common::{cpu, gpu, xyz};
use surrogate_compute::icp::{Association, IcpMethod, IcpParams, IcpTarget};
use surrogate_compute::normals::NormalParams;
use surrogate_compute::ransac::{self, RansacParams};
use surrogate_compute::{Circle3, Cloud, CloudPoint, DepthImage, EdgeMask, Intrinsics, Kernels};

const K: Intrinsics = Intrinsics::KINECT_640X480;

fn scene() -> Cloud {
    let pts = xyz("milk_cartoon_all_small_clorox.pcd");
    Cloud { width: 640, height: 480, points: pts }
}

/// The real Kinect scene's z as a depth image, so unprojection sees real
/// holes and edges.
fn scene_depth() -> DepthImage {
    let c = scene();
    DepthImage {
        width: 640,
        height: 480,
        depth_m: c.points.iter().map(|p| if p[2].is_finite() { p[2] } else { 0.0 }).collect(),
    }
}

fn same_point(a: &CloudPoint, b: &CloudPoint, tol: f32) -> bool {
    let nan_a = a.iter().all(|c| c.is_nan());
    let nan_b = b.iter().all(|c| c.is_nan());
    if nan_a || nan_b {
        return nan_a && nan_b;
    }
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol * (1.0 + b[i].abs()))
}

fn backends() -> Option<(&'static dyn Kernels, &'static dyn Kernels)> {
    gpu().map(|g| (g, cpu()))
}

#[test]
fn unproject_and_edges_agree() {
    let Some((g, c)) = backends() else { return };
    let depth = scene_depth();
    let (a, b) = (g.unproject(&depth, &K).expect("gpu"), c.unproject(&depth, &K).expect("cpu"));
    assert_eq!((a.width, a.height), (b.width, b.height));
    let bad = a.points.iter().zip(&b.points).filter(|(x, y)| !same_point(x, y, 1e-6)).count();
    assert_eq!(bad, 0, "unprojected points differ beyond 1e-6 relative");

    let mask = EdgeMask {
        width: 640,
        height: 480,
        data: (0..K.pixel_count()).map(|i| ((i * 7919) % 13 == 0) as u8).collect(),
    };
    let (a, b) = (g.project_edges(&mask, &depth, &K).expect("gpu"), c.project_edges(&mask, &depth, &K).expect("cpu"));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((x.u, x.v), (y.u, y.v));
        assert!(same_point(&x.point, &y.point, 1e-6));
    }
}

#[test]
fn stride_and_voxel_agree() {
    let Some((g, c)) = backends() else { return };
    let cloud = scene();
    assert_eq!(g.stride_downsample(&cloud, 4).expect("gpu").points.len(), 160 * 120);
    let (a, b) = (g.stride_downsample(&cloud, 4).expect("gpu"), c.stride_downsample(&cloud, 4).expect("cpu"));
    assert!(a.points.iter().zip(&b.points).all(|(x, y)| same_point(x, y, 0.0)), "stride is a copy: exact");
    for leaf in [0.005, 0.01, 0.02] {
        let (a, b) = (
            g.voxel_downsample(&cloud.points, leaf).expect("gpu"),
            c.voxel_downsample(&cloud.points, leaf).expect("cpu"),
        );
        assert_eq!(a.len(), b.len(), "leaf {leaf}: voxel indices are computed identically");
        assert!(a.iter().zip(&b).all(|(x, y)| same_point(x, y, 1e-6)), "leaf {leaf}");
    }
}

#[test]
fn normals_agree() {
    let Some((g, c)) = backends() else { return };
    let cloud = scene();
    let p = NormalParams::default();
    let (a, b) = (g.normals_organized(&cloud, &p).expect("gpu"), c.normals_organized(&cloud, &p).expect("cpu"));
    let mut mismatched_validity = 0;
    let mut off = 0;
    let mut both = 0;
    for (x, y) in a.iter().zip(&b) {
        match (x[0].is_nan(), y[0].is_nan()) {
            (true, true) => {}
            (false, false) => {
                both += 1;
                let dot = x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
                if dot < (1e-3f32).cos() {
                    off += 1;
                }
            }
            _ => mismatched_validity += 1,
        }
    }
    // Float rounding can move a neighbour across the distance cut-off or an
    // eigen-gap; allow it for one pixel in 10,000.
    assert!(both > 200_000);
    assert!(mismatched_validity * 10_000 <= both, "{mismatched_validity} pixels valid on one backend only");
    assert!(off * 10_000 <= both, "{off} of {both} normals differ by more than 1e-3 rad");
}

#[test]
fn icp_agrees() {
    let Some((g, c)) = backends() else { return };
    let source = xyz("bun0.pcd");
    let target = Cloud::unorganized(xyz("bun4.pcd"));
    let t = IcpTarget { cloud: &target, normals: None, association: Association::NearestNeighbor };
    let p = IcpParams::default();
    let (a, b) = (g.icp(&source, &t, &p).expect("gpu"), c.icp(&source, &t, &p).expect("cpu"));
    let d = a.target_from_source.inverse() * b.target_from_source;
    assert!(d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-5, "{a:?}\n{b:?}");
    assert_eq!(a.correspondences, b.correspondences);

    // Projective point-to-plane on the organised Kinect scene.
    let scene = scene();
    let normals = c.normals_organized(&scene, &NormalParams::default()).expect("normals");
    let src: Vec<CloudPoint> = c.stride_downsample(&scene, 8).expect("stride").finite_points();
    let moved =
        nalgebra::Isometry3::new(nalgebra::Vector3::new(0.005, -0.003, 0.004), nalgebra::Vector3::new(0.0, 0.02, 0.01));
    let src: Vec<CloudPoint> = src
        .iter()
        .map(|p| {
            let q = moved * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let t = IcpTarget { cloud: &scene, normals: Some(&normals), association: Association::Projective(K) };
    let p = IcpParams { method: IcpMethod::PointToPlane, max_iterations: 30, ..IcpParams::default() };
    let (a, b) = (g.icp(&src, &t, &p).expect("gpu"), c.icp(&src, &t, &p).expect("cpu"));
    let d = a.target_from_source.inverse() * b.target_from_source;
    assert!(d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-5, "{a:?}\n{b:?}");
}

#[test]
fn ransac_scores_agree() {
    let Some((g, c)) = backends() else { return };
    let pts = scene().points;
    let hyps = ransac::plane_hypotheses(&pts, &RansacParams { distance_threshold_m: 0.01, hypotheses: 1000, seed: 4 });
    let (a, b) = (g.score_planes(&pts, &hyps, 0.01).expect("gpu"), c.score_planes(&pts, &hyps, 0.01).expect("cpu"));
    for (x, y) in a.iter().zip(&b) {
        assert!((*x as f64 - *y as f64).abs() <= (*y as f64 * 1e-3).max(2.0), "plane count {x} vs {y}");
    }
    let circles: Vec<Circle3> = (0..200)
        .map(|i| Circle3 {
            center: [0.0, -0.05, 0.9 + i as f32 * 1e-3],
            normal: [0.0, -0.8, -0.6],
            radius_m: 0.05 + i as f32 * 1e-3,
        })
        .collect();
    let (a, b) =
        (g.score_circles(&pts, &circles, 0.005).expect("gpu"), c.score_circles(&pts, &circles, 0.005).expect("cpu"));
    for (x, y) in a.iter().zip(&b) {
        assert!((*x as f64 - *y as f64).abs() <= (*y as f64 * 1e-3).max(2.0), "circle count {x} vs {y}");
    }
}
