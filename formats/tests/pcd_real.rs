//! Reads the real PCL test clouds in `tests/data/clouds/` and checks them
//! against the numbers in that folder's README (point counts, finite-point
//! counts, bounding boxes).

use surrogate_formats::{PcdCloud, PcdData, PcdType, read_pcd};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/clouds/");

fn load(name: &str) -> PcdCloud {
    let path = format!("{DIR}{name}");
    match read_pcd(&path) {
        Ok(cloud) => cloud,
        Err(e) => panic!("{path}: {e}"),
    }
}

/// Three values from text, parsed like the file's own digits.
fn f32s(text: &str) -> [f32; 3] {
    let v: Vec<f32> = text.split(' ').map(|t| t.parse().expect("number")).collect();
    [v[0], v[1], v[2]]
}

fn finite(xyz: &[[f32; 3]]) -> Vec<[f32; 3]> {
    xyz.iter().copied().filter(|p| p.iter().all(|v| v.is_finite())).collect()
}

/// Per-axis (min, max) of finite points.
fn bbox(xyz: &[[f32; 3]]) -> [(f32, f32); 3] {
    let mut b = [(f32::INFINITY, f32::NEG_INFINITY); 3];
    for p in finite(xyz) {
        for (axis, v) in b.iter_mut().zip(p) {
            axis.0 = axis.0.min(v);
            axis.1 = axis.1.max(v);
        }
    }
    b
}

/// README bounding boxes are rounded to 3 decimals.
fn assert_bbox(name: &str, got: [(f32, f32); 3], want: [(f32, f32); 3]) {
    for (axis, (g, w)) in ["x", "y", "z"].iter().zip(got.iter().zip(want)) {
        assert!(
            (g.0 - w.0).abs() <= 1e-3 && (g.1 - w.1).abs() <= 1e-3,
            "{name}: {axis} range {g:?}, README says {w:?}"
        );
    }
}

fn assert_all_finite(name: &str, xyz: &[[f32; 3]]) {
    assert_eq!(finite(xyz).len(), xyz.len(), "{name}: non-finite points");
}

#[test]
fn bun0_ascii_with_normals_and_curvature() {
    let c = load("bun0.pcd");
    assert_eq!(c.header.version, "0.7");
    assert_eq!(c.header.data, PcdData::Ascii);
    assert_eq!((c.len(), c.width(), c.height()), (397, 397, 1));
    assert!(!c.is_organized());
    let xyz = c.xyz().expect("xyz");
    assert_all_finite("bun0", &xyz);
    // First data line of the file, digits as written there.
    assert_eq!(xyz[0], f32s("0.0054215998 0.11349 0.040748999"));
    let normals = c.normals().expect("normals").expect("bun0 has normals");
    assert_eq!(normals.len(), 397);
    assert_eq!(normals[0], f32s("-0.16884723 -0.45159745 -0.87609947"));
    let curvature = c.field_f64("curvature").expect("curvature");
    assert_eq!(curvature.len(), 397);
    assert_eq!(curvature[0], f64::from(f32s("0.0030943851 0 0")[0]));
    assert_eq!(c.rgba(), None);
    assert_bbox("bun0", bbox(&xyz), [(-0.094, 0.060), (0.037, 0.184), (-0.055, 0.058)]);
}

#[test]
fn bun4_old_version_without_viewpoint() {
    let c = load("bun4.pcd");
    assert_eq!(c.header.version, ".5");
    assert_eq!(c.header.viewpoint, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!(c.len(), 361);
    assert_eq!(c.normals().expect("no partial normals"), None);
    let xyz = c.xyz().expect("xyz");
    assert_all_finite("bun4", &xyz);
    assert_eq!(xyz[0], f32s("0.053026 0.11349 0.077131"));
    assert_bbox("bun4", bbox(&xyz), [(-0.062, 0.082), (0.037, 0.185), (-0.043, 0.093)]);
}

#[test]
fn sac_plane_test() {
    let c = load("sac_plane_test.pcd");
    assert_eq!(c.len(), 3283);
    assert!(c.has_field("normal_x") && c.has_field("curvature"));
    let xyz = c.xyz().expect("xyz");
    assert_all_finite("sac_plane_test", &xyz);
    assert_bbox("sac_plane_test", bbox(&xyz), [(0.667, 1.452), (-0.579, 0.447), (-0.343, 0.303)]);
}

#[test]
fn milk_binary_compressed_all_finite() {
    let c = load("milk.pcd");
    assert_eq!(c.header.data, PcdData::BinaryCompressed);
    assert_eq!((c.len(), c.width(), c.height()), (13704, 13704, 1));
    let xyz = c.xyz().expect("xyz");
    assert_all_finite("milk", &xyz);
    assert_bbox("milk", bbox(&xyz), [(-0.140, 0.014), (-0.264, -0.012), (0.714, 0.891)]);
}

fn check_scene(name: &str, finite_points: usize, want_bbox: [(f32, f32); 3]) -> PcdCloud {
    let c = load(name);
    assert_eq!(c.header.data, PcdData::BinaryCompressed);
    assert_eq!((c.width(), c.height(), c.len()), (640, 480, 307_200));
    assert!(c.is_organized());
    let rgba_field = c.header.fields.iter().find(|f| f.name == "rgba").expect("rgba field");
    assert_eq!((rgba_field.kind, rgba_field.size), (PcdType::Unsigned, 4));
    let xyz = c.xyz().expect("xyz");
    assert_eq!(xyz.len(), 307_200, "{name}: grid kept, NaN points included");
    assert_eq!(finite(&xyz).len(), finite_points, "{name}: finite points");
    assert_bbox(name, bbox(&xyz), want_bbox);
    let rgba = c.rgba().expect("rgba");
    assert_eq!(rgba.len(), 307_200);
    assert!(rgba.iter().any(|&c| c != 0), "{name}: colours all zero");
    c
}

#[test]
fn table_scene_mug_organised_640x480() {
    let c =
        check_scene("table_scene_mug_stereo_textured.pcd", 209_280, [(-0.456, 0.715), (-0.511, 0.179), (0.690, 2.593)]);
    // README: quaternion w=0, x=1 (180 degrees about x).
    assert_eq!(c.header.viewpoint, [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
}

#[test]
fn milk_cartoon_organised_640x480() {
    check_scene("milk_cartoon_all_small_clorox.pcd", 241_407, [(-1.061, 1.152), (-0.869, 0.220), (0.501, 2.063)]);
}

/// README: `milk.pcd` is an exact subset of the scene (500 of 500 sampled
/// points match). Checks both binary_compressed decodes agree bit for bit.
#[test]
fn milk_is_subset_of_scene() {
    let scene: std::collections::HashSet<[u32; 3]> =
        load("milk_cartoon_all_small_clorox.pcd").xyz().expect("xyz").iter().map(|p| p.map(f32::to_bits)).collect();
    let milk = load("milk.pcd").xyz().expect("xyz");
    let matched = milk.iter().step_by(27).filter(|p| scene.contains(&p.map(f32::to_bits))).count();
    assert_eq!(matched, milk.iter().step_by(27).count());
}

/// Every real file survives a write/read in each encoding unchanged.
#[test]
fn real_clouds_round_trip_in_every_encoding() {
    for name in ["bun0.pcd", "bun4.pcd", "milk.pcd", "table_scene_mug_stereo_textured.pcd"] {
        let c = load(name);
        let xyz = c.xyz().expect("xyz");
        for data in [PcdData::Ascii, PcdData::Binary, PcdData::BinaryCompressed] {
            let bytes = c.to_bytes(data).expect("encodes");
            let back = surrogate_formats::parse_pcd(&bytes).expect("reparses");
            assert_eq!(back.header.data, data);
            assert_eq!(back.header.fields, c.header.fields, "{name} {data:?}");
            assert_eq!((back.width(), back.height()), (c.width(), c.height()));
            assert_eq!(back.header.viewpoint, c.header.viewpoint);
            let back_xyz = back.xyz().expect("xyz");
            let bits = |v: &[[f32; 3]]| -> Vec<[u32; 3]> {
                v.iter().map(|p| p.map(|x| if x.is_nan() { u32::MAX } else { x.to_bits() })).collect()
            };
            assert_eq!(bits(&back_xyz), bits(&xyz), "{name} {data:?}");
            assert_eq!(back.rgba(), c.rgba(), "{name} {data:?}");
            assert_eq!(back.field_f64("curvature"), c.field_f64("curvature"));
        }
    }
}

/// README: the same carton as milk.pcd with colour; every point finite.
#[test]
fn milk_color_binary_compressed_with_rgba() {
    let c = load("milk_color.pcd");
    assert_eq!(c.len(), 13_704);
    let xyz = c.xyz().expect("xyz");
    assert_all_finite("milk_color.pcd", &xyz);
    let rgba = c.rgba().expect("rgba field");
    assert_eq!(rgba.len(), 13_704);
    let distinct: std::collections::BTreeSet<u32> = rgba.iter().map(|v| v & 0x00ff_ffff).collect();
    assert!(distinct.len() > 100, "{} distinct colours", distinct.len());
    assert_bbox("milk_color.pcd", bbox(&xyz), bbox(&load("milk.pcd").xyz().expect("xyz")));
}
