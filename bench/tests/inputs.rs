//! The benchmark inputs are what the comparison claims they are: the right
//! sizes, deterministic, and read back bit for bit by `import`.

use surrogate_bench::export::{export, import};
use surrogate_bench::inputs::{ICP_POINTS, ICP_ROTATION_DEG, ICP_TRANSLATION_M, Inputs, pose_error};
use surrogate_bench::params::BenchParams;
use surrogate_compute::types::is_finite;

fn generate() -> Inputs {
    match Inputs::generate(7, None) {
        Ok(i) => i,
        Err(e) => panic!("generating inputs: {e:#}"),
    }
}

#[test]
fn synthetic_frame_is_kinect_sized_with_holes() {
    let a = generate();
    assert_eq!((a.depth.width, a.depth.height), (640, 480));
    assert_eq!(a.organized.points.len(), 640 * 480);
    let n = a.synthetic_points.len();
    // ~300k valid points, but some dropouts and shadow bands.
    assert!((280_000..307_200).contains(&n), "{n} finite points");
    assert!(a.synthetic_points.iter().all(is_finite));
}

#[test]
fn icp_case_has_known_motion_and_normals() {
    let a = generate();
    let icp = &a.icp;
    assert_eq!(icp.source.len(), ICP_POINTS);
    assert_eq!(icp.target.len(), ICP_POINTS);
    assert_eq!(icp.target_normals.len(), ICP_POINTS);
    assert!(icp.target_normals.iter().all(is_finite));
    let (rot, trans) = pose_error(&icp.ground_truth, &nalgebra::Isometry3::identity());
    assert!((rot - ICP_ROTATION_DEG).abs() < 1e-9, "{rot}");
    // The motion is about the segment centre, so its translation from the
    // camera origin is not just the 1 cm shift; the shift itself is exact.
    let t = icp.translation;
    assert!(((t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() - ICP_TRANSLATION_M).abs() < 1e-12);
    assert!(trans > 0.0);
}

#[test]
fn generation_is_deterministic() {
    let (a, b) = (generate(), generate());
    assert_eq!(a.depth.depth_m.len(), b.depth.depth_m.len());
    assert!(a.depth.depth_m.iter().zip(&b.depth.depth_m).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(a.icp.source, b.icp.source);
    assert_eq!(a.icp.target_normals, b.icp.target_normals);
}

#[test]
fn export_then_import_round_trips() {
    let a = generate();
    let dir = std::env::temp_dir().join(format!("surrogate-bench-test-{}", std::process::id()));
    let params = BenchParams::default();
    if let Err(e) = export(&a, &params, &dir) {
        panic!("export: {e:#}");
    }
    let (b, p) = match import(&dir) {
        Ok(x) => x,
        Err(e) => panic!("import: {e:#}"),
    };
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(p, params);
    assert_eq!(a.synthetic_points, b.synthetic_points);
    assert_eq!(a.icp.source, b.icp.source);
    assert_eq!(a.icp.target, b.icp.target);
    assert_eq!(a.icp.target_normals, b.icp.target_normals);
    assert!(
        a.organized
            .points
            .iter()
            .flatten()
            .zip(b.organized.points.iter().flatten())
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
    let (rot, trans) = pose_error(&a.icp.ground_truth, &b.icp.ground_truth);
    assert!(rot < 1e-9 && trans < 1e-12);
    assert_eq!(a.table_scene.as_ref().map(|c| c.points.len()), b.table_scene.as_ref().map(|c| c.points.len()));
}
