//! PLY: round trips in all three encodings, hand-written files with other
//! elements, real PCL clouds converted to PLY and back, malformed input.

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use surrogate_formats::{FormatError, PlyCloud, PlyEncoding, parse_ply, read_pcd, read_ply, to_ply_bytes, write_ply};

const ALL: [PlyEncoding; 3] = [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian, PlyEncoding::BinaryBigEndian];
const CLOUDS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/clouds/");

fn config(cases: u32, seed: u64) -> ProptestConfig {
    ProptestConfig { cases, rng_seed: RngSeed::Fixed(seed), ..ProptestConfig::default() }
}

fn bits(v: &[[f32; 3]]) -> Vec<[u32; 3]> {
    v.iter().map(|p| p.map(f32::to_bits)).collect()
}

/// Binary encodings must be bit exact; ascii cannot carry NaN payloads or
/// signs, so there any NaN matches any NaN and everything else is bitwise.
fn same(a: &[[f32; 3]], b: &[[f32; 3]], encoding: PlyEncoding) -> bool {
    if encoding != PlyEncoding::Ascii {
        return bits(a) == bits(b);
    }
    a.len() == b.len()
        && a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits())
}

#[track_caller]
fn assert_same_cloud(back: &PlyCloud, cloud: &PlyCloud, encoding: PlyEncoding) {
    assert!(same(&back.points, &cloud.points, encoding), "points differ ({encoding:?})");
    match (&back.normals, &cloud.normals) {
        (Some(a), Some(b)) => assert!(same(a, b, encoding), "normals differ ({encoding:?})"),
        (a, b) => assert_eq!(a.is_some(), b.is_some(), "normals presence ({encoding:?})"),
    }
    assert_eq!(back.colors, cloud.colors, "{encoding:?}");
    assert_eq!(back.grid, cloud.grid, "{encoding:?}");
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        // Every bit pattern: NaN payloads, signalling NaNs, subnormals, -0.
        any::<u32>().prop_map(f32::from_bits),
        Just(f32::NAN),
        -10.0f32..10.0,
    ]
}

fn cloud_strategy() -> impl Strategy<Value = PlyCloud> {
    (0u32..7, 0u32..6, any::<bool>(), any::<bool>(), any::<bool>()).prop_flat_map(|(w, h, grid, normals, colors_on)| {
        let n = (w * h) as usize;
        let triples = || proptest::collection::vec([any_f32(), any_f32(), any_f32()], n);
        let normals = if normals { triples().prop_map(Some).boxed() } else { Just(None).boxed() };
        let colors = proptest::collection::vec(any::<[u8; 4]>(), n);
        let colors = if colors_on { colors.prop_map(Some).boxed() } else { Just(None).boxed() };
        (triples(), normals, colors).prop_map(move |(points, normals, colors)| PlyCloud {
            points,
            normals,
            colors,
            grid: grid.then_some((w, h)),
        })
    })
}

proptest! {
    #![proptest_config(config(256, 0x9e37_79b9))]

    #[test]
    fn round_trips_in_every_encoding(cloud in cloud_strategy()) {
        for encoding in ALL {
            let bytes = to_ply_bytes(&cloud, encoding).expect("encodes");
            let back = parse_ply(&bytes).expect("parses");
            assert_same_cloud(&back, &cloud, encoding);
            // Writing what was read gives the same bytes.
            prop_assert_eq!(to_ply_bytes(&back, encoding).expect("re-encodes"), bytes);
        }
    }
}

#[test]
fn organised_grid_with_nan_holes_and_signalling_nan() {
    let (w, h) = (4u32, 3u32);
    let mut points: Vec<[f32; 3]> = (0..w * h).map(|i| [i as f32 * 0.25, -(i as f32), 1.0 / 3.0]).collect();
    points[1] = [f32::NAN; 3];
    points[5] = [f32::from_bits(0x7f80_0001), f32::from_bits(0xffc0_1234), 0.0]; // sNaN, negative qNaN
    let cloud = PlyCloud { points, normals: None, colors: Some(vec![[1, 2, 3, 4]; 12]), grid: Some((w, h)) };
    for encoding in ALL {
        let back = parse_ply(&to_ply_bytes(&cloud, encoding).expect("encodes")).expect("parses");
        assert_same_cloud(&back, &cloud, encoding);
        assert!(back.points[1][0].is_nan() && back.points[5][0].is_nan());
    }
}

#[test]
fn writer_validates_lengths() {
    let base = PlyCloud { points: vec![[0.0; 3]; 6], ..PlyCloud::default() };
    let cases = [
        PlyCloud { normals: Some(vec![[0.0; 3]; 5]), ..base.clone() },
        PlyCloud { colors: Some(vec![[0; 4]; 7]), ..base.clone() },
        PlyCloud { grid: Some((4, 2)), ..base.clone() },
    ];
    for cloud in cases {
        let err = to_ply_bytes(&cloud, PlyEncoding::Ascii);
        assert!(matches!(err, Err(FormatError::Data { .. })), "{err:?}");
    }
    assert!(to_ply_bytes(&PlyCloud { grid: Some((3, 2)), ..base }, PlyEncoding::Ascii).is_ok());
}

#[test]
fn ascii_header_layout() {
    let cloud = PlyCloud {
        points: vec![[1.5, f32::NAN, -2.0], [0.0, 1e-30, 3.0]],
        normals: Some(vec![[0.0, 0.0, 1.0]; 2]),
        colors: Some(vec![[255, 0, 10, 255], [1, 2, 3, 4]]),
        grid: Some((2, 1)),
    };
    let text = String::from_utf8(to_ply_bytes(&cloud, PlyEncoding::Ascii).expect("encodes")).expect("ascii");
    assert_eq!(
        text,
        "ply\nformat ascii 1.0\ncomment written by surrogate-formats\nobj_info width 2\nobj_info height 1\n\
         element vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\n\
         property float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
         property uchar alpha\nend_header\n1.5 NaN -2 0 0 1 255 0 10 255\n0 1e-30 3 0 0 1 1 2 3 4\n"
    );
}

/// A binary file with `face` (list uchar int) before and after `vertex`,
/// an unknown and a list property inside `vertex`, double coordinates,
/// colours without alpha and a property-less element.
fn handwritten(big: bool) -> Vec<u8> {
    let format = if big { "binary_big_endian" } else { "binary_little_endian" };
    let mut b = format!(
        "ply\r\nformat {format} 1.0\r\ncomment made by hand\r\nobj_info is_mesh 0\r\n\
         element face 2\r\nproperty list uchar int vertex_indices\r\nproperty ushort flags\r\n\
         element empty 1000000000\r\n\
         element vertex 3\r\nproperty double x\r\nproperty double y\r\nproperty double z\r\n\
         property short confidence\r\nproperty list uint char tags\r\n\
         property uchar red\r\nproperty uchar green\r\nproperty uchar blue\r\n\
         element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n"
    )
    .into_bytes();
    let i32b = |v: i32| if big { v.to_be_bytes() } else { v.to_le_bytes() };
    let u16b = |v: u16| if big { v.to_be_bytes() } else { v.to_le_bytes() };
    let u32b = |v: u32| if big { v.to_be_bytes() } else { v.to_le_bytes() };
    let f64b = |v: f64| if big { v.to_be_bytes() } else { v.to_le_bytes() };
    // Faces before: a triangle and a quad.
    b.push(3);
    for i in [0, 1, 2] {
        b.extend(i32b(i));
    }
    b.extend(u16b(7));
    b.push(4);
    for i in [0, 1, 2, 0] {
        b.extend(i32b(i));
    }
    b.extend(u16b(9));
    for (i, p) in [[0.5, -1.25, 2.0], [f64::NAN, 0.0, 1e-3], [3.0, 4.0, 5.0]].iter().enumerate() {
        for v in p {
            b.extend(f64b(*v));
        }
        b.extend(u16b(0xbeef)); // confidence
        b.extend(u32b(i as u32)); // i tags
        b.extend(std::iter::repeat_n(b'#', i));
        b.extend([10 * i as u8, 20, 30]);
    }
    // Face after.
    b.push(3);
    for i in [2, 1, 0] {
        b.extend(i32b(i));
    }
    b
}

#[test]
fn handwritten_binary_with_faces_reads_vertices() {
    for big in [false, true] {
        let cloud = parse_ply(&handwritten(big)).expect("parses");
        assert_eq!(cloud.points.len(), 3);
        assert_eq!(cloud.points[0], [0.5, -1.25, 2.0]);
        assert!(cloud.points[1][0].is_nan());
        assert_eq!(cloud.points[1][1..], [0.0, 1e-3]);
        assert_eq!(cloud.points[2], [3.0, 4.0, 5.0]);
        assert_eq!(cloud.colors, Some(vec![[0, 20, 30, 255], [10, 20, 30, 255], [20, 20, 30, 255]]));
        assert_eq!((cloud.normals, cloud.grid), (None, None));
        // The trailing face must be complete too.
        let full = handwritten(big);
        let err = parse_ply(&full[..full.len() - 1]).expect_err("truncated face");
        assert!(err.to_string().contains("truncated"), "{err}");
    }
}

#[test]
fn handwritten_ascii_with_faces_reads_vertices() {
    let text = "ply\nformat ascii 1.0\nelement face 2\nproperty list uchar int vertex_indices\n\
                element vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                property list uchar float extra\nproperty float nx\nproperty float ny\nproperty float nz\n\
                element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                3 0 1 2\n4 0 1 1 0\n\n1 2 3 2 9 9 0 0 1\n  nan -inf 1e-40 0 0 1 0\n3 1 0 1";
    let cloud = parse_ply(text.as_bytes()).expect("parses");
    assert_eq!(cloud.points[0], [1.0, 2.0, 3.0]);
    assert!(cloud.points[1][0].is_nan());
    assert_eq!(cloud.points[1][1..], [f32::NEG_INFINITY, 1e-40]);
    assert_eq!(cloud.normals, Some(vec![[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]));
}

/// Reads a PCL cloud, converts it to PLY in every encoding and back.
fn pcd_round_trip(name: &str, want_grid: Option<(u32, u32)>, want_colors: bool, want_normals: bool) {
    let path = format!("{CLOUDS}{name}");
    let pcd = read_pcd(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let cloud = PlyCloud::from_pcd(&pcd).expect("converts");
    let xyz = pcd.xyz().expect("xyz");
    assert_eq!(bits(&cloud.points), bits(&xyz));
    assert_eq!(cloud.grid, want_grid);
    assert_eq!(cloud.colors.is_some(), want_colors);
    assert_eq!(cloud.normals.is_some(), want_normals);
    if let Some(colors) = &cloud.colors {
        let packed = pcd.rgba().expect("rgba");
        let repacked: Vec<u32> = colors.iter().map(|c| u32::from_be_bytes([c[3], c[0], c[1], c[2]])).collect();
        assert_eq!(repacked, packed);
    }
    let dir = std::env::temp_dir().join(format!("surrogate-formats-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    for encoding in ALL {
        let file = dir.join(format!("{name}-{encoding:?}.ply"));
        write_ply(&file, &cloud, encoding).expect("writes");
        let back = read_ply(&file).expect("reads");
        // These clouds hold only canonical NaNs, so even ascii is bit exact.
        assert_eq!(bits(&back.points), bits(&xyz), "{name} {encoding:?}");
        assert_eq!(back.grid, want_grid);
        assert_eq!(back.colors, cloud.colors);
        assert_eq!(back.normals.as_deref().map(bits), cloud.normals.as_deref().map(bits));
        std::fs::remove_file(&file).expect("cleanup");
    }
    let _ = std::fs::remove_dir(&dir);
}

#[test]
fn bun0_to_ply_and_back() {
    pcd_round_trip("bun0.pcd", None, false, true);
}

#[test]
fn organised_table_scene_to_ply_and_back() {
    pcd_round_trip("table_scene_mug_stereo_textured.pcd", Some((640, 480)), true, false);
}

#[test]
fn read_missing_file_names_the_path() {
    let err = read_ply("/nonexistent/cloud.ply").expect_err("missing");
    assert!(matches!(err, FormatError::File { .. }), "{err:?}");
    assert!(err.to_string().contains("/nonexistent/cloud.ply"), "{err}");
}

const XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

fn ascii(vertices: u64, extra_props: &str, body: &str) -> Vec<u8> {
    format!("ply\nformat ascii 1.0\nelement vertex {vertices}\n{XYZ}{extra_props}end_header\n{body}").into_bytes()
}

#[track_caller]
fn fails_with(bytes: &[u8], needle: &str) {
    match parse_ply(bytes) {
        Err(e) => assert!(e.to_string().contains(needle), "error `{e}` should mention `{needle}`"),
        Ok(c) => panic!("expected an error mentioning `{needle}`, parsed {c:?}"),
    }
}

#[test]
fn malformed_corpus() {
    let good = to_ply_bytes(
        &PlyCloud { points: vec![[1.0, 2.0, 3.0]; 4], colors: Some(vec![[9; 4]; 4]), ..PlyCloud::default() },
        PlyEncoding::BinaryLittleEndian,
    )
    .expect("encodes");
    assert!(parse_ply(&good).is_ok());
    fails_with(b"", "end_header");
    fails_with(b"plx\nformat ascii 1.0\nend_header\n", "`ply` magic");
    fails_with(b"PLY\n", "`ply` magic");
    fails_with(&good[1..], "`ply` magic");
    fails_with(b"ply\nformat binary 1.0\nelement vertex 0\nend_header\n", "bad format");
    fails_with(b"ply\nformat ascii 2.0\nend_header\n", "bad format version");
    fails_with(b"ply\nformat ascii\nend_header\n", "bad format");
    fails_with(b"ply\nelement vertex 0\nend_header\n", "no format");
    fails_with(b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "property before any element");
    fails_with(&ascii(1, "property float128 w\n", "1 2 3 4\n"), "unknown property type `float128`");
    fails_with(&ascii(1, "property list float int w\n", ""), "list count type `float` is not an integer");
    fails_with(&ascii(1, "property list uchar w\n", ""), "bad property line");
    fails_with(b"ply\nformat ascii 1.0\nelement vertex\nend_header\n", "bad element line");
    fails_with(b"ply\nformat ascii 1.0\nelement vertex -1\nend_header\n", "not a valid number");
    fails_with(b"ply\nformat ascii 1.0\nvertex 1\nend_header\n", "unknown header keyword `vertex`");
    fails_with(b"ply\nformat ascii 1.0\nelement face 0\nend_header\n", "no `vertex` element");
    fails_with(&ascii(0, "property float x\n", ""), "`x` given twice");
    fails_with(&ascii(0, "property list uchar float nx\n", ""), "must be a scalar");
    fails_with(&ascii(0, "property int red\n", ""), "must be uchar or float");
    fails_with(b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nend_header\n", "`z`");
    fails_with(&ascii(0, "property float nx\n", ""), "`ny`");
    fails_with(&ascii(0, "property uchar red\nproperty uchar blue\n", ""), "`green`");
    fails_with(&ascii(0, "property uchar alpha\n", ""), "`red`");
    // obj_info grid: both or none, and it must match the vertex count.
    fails_with(b"ply\nformat ascii 1.0\nobj_info width 2\nelement vertex 0\nend_header\n", "together");
    fails_with(b"ply\nformat ascii 1.0\nobj_info width x\nend_header\n", "obj_info width `x`");
    let grid = b"ply\nformat ascii 1.0\nobj_info width 2\nobj_info height 2\nelement vertex 3\n";
    fails_with(&[&grid[..], XYZ.as_bytes(), b"end_header\n1 2 3\n1 2 3\n1 2 3\n"].concat(), "does not match");
    // Truncated binary: every cut inside the data.
    let start = good.windows(11).position(|w| w == b"end_header\n").expect("end") + 11;
    for cut in start..good.len() {
        fails_with(&good[..cut], "truncated");
    }
    // Truncated ascii: a missing line, a short line, bad and out-of-range values.
    fails_with(&ascii(2, "", "1 2 3\n"), "truncated");
    fails_with(&ascii(2, "", "1 2 3\n4 5 6\n"[..9].as_ref()), "truncated");
    // (Blank lines pad the data past the up-front size check.)
    fails_with(&ascii(1, "", "1 2\n\n\n\n"), "line ends before property `z`");
    fails_with(&ascii(1, "", "1 2 3 4\n"), "extra values");
    fails_with(&ascii(1, "", "1 two 3\n"), "`two` is not a valid float");
    fails_with(
        &ascii(1, "property uchar red\nproperty uchar green\nproperty uchar blue\n", "1 2 3 256 0 0\n"),
        "`256`",
    );
    fails_with(&ascii(1, "", "1 \u{fffd} 3\n\u{fffd}"), "not a valid float");
    fails_with(&[&ascii(1, "", "1 2 ")[..], b"\xff\n"].concat(), "not valid UTF-8");
    // A list inside vertex whose count disagrees with its values.
    let list = "property list uchar float extra\n";
    fails_with(&ascii(1, list, "1 2 3 3 0.5 0.5\n"), "wrong list count");
    fails_with(&ascii(1, list, "1 2 3 1 0.5 0.5\n"), "wrong list count");
    fails_with(&ascii(1, list, "1 2 3 -1\n"), "`-1` is not a valid uchar");
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n".to_vec();
    bin.extend_from_slice(format!("{XYZ}property list uint float extra\nend_header\n").as_bytes());
    bin.extend_from_slice(&[0; 12]);
    bin.extend_from_slice(&u32::MAX.to_le_bytes());
    bin.extend_from_slice(&[0; 8]);
    fails_with(&bin, "truncated binary data in list `extra`");
    // Absurd element counts fail before any allocation or long loop.
    for (kind, count) in [("binary_big_endian", u64::MAX), ("ascii", u64::MAX), ("binary_little_endian", 1 << 40)] {
        let text = format!("ply\nformat {kind} 1.0\nelement vertex {count}\n{XYZ}end_header\n1 2 3\n");
        fails_with(text.as_bytes(), "absurd count");
        let text = format!(
            "ply\nformat {kind} 1.0\nelement face {count}\nproperty list uchar int v\nelement vertex 0\n{XYZ}end_header\n"
        );
        fails_with(text.as_bytes(), "absurd count");
    }
    fails_with(b"ply\nformat ascii 1.0\nelement vertex 99999999999999999999999\nend_header\n", "not a valid number");
}

#[test]
fn crlf_and_blank_lines_in_ascii() {
    let text = "ply\r\nformat ascii 1.0\r\n\r\nelement vertex 2\r\nproperty float x\r\nproperty float y\r\n\
                property float z\r\nend_header\r\n1 2 3\r\n\r\n4 5 6\r\n";
    let cloud = parse_ply(text.as_bytes()).expect("parses");
    assert_eq!(cloud.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
}

fn sample_files() -> Vec<Vec<u8>> {
    let cloud = PlyCloud {
        points: (0..12).map(|i| [i as f32, f32::NAN, 0.5]).collect(),
        normals: Some(vec![[0.0, 0.0, 1.0]; 12]),
        colors: Some(vec![[1, 2, 3, 4]; 12]),
        grid: Some((4, 3)),
    };
    let mut files: Vec<Vec<u8>> = ALL.iter().map(|&e| to_ply_bytes(&cloud, e).expect("encodes")).collect();
    files.push(handwritten(false));
    files.push(handwritten(true));
    files
}

proptest! {
    #![proptest_config(config(512, 0x5eed_f00d))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_ply(&bytes);
        let mut with_magic = b"ply\n".to_vec();
        with_magic.extend_from_slice(&bytes);
        let _ = parse_ply(&with_magic);
    }

    /// Random bytes after a valid header reach the data decoders.
    #[test]
    fn random_data_never_panics(kind in 0usize..3, body in proptest::collection::vec(any::<u8>(), 0..400)) {
        let format = ["ascii", "binary_little_endian", "binary_big_endian"][kind];
        let mut bytes = format!(
            "ply\nformat {format} 1.0\nelement face 2\nproperty list uchar int vertex_indices\n\
             element vertex 5\n{XYZ}property list ushort double extra\nproperty uchar red\n\
             property uchar green\nproperty uchar blue\nend_header\n"
        )
        .into_bytes();
        bytes.extend_from_slice(&body);
        let _ = parse_ply(&bytes);
    }

    /// Valid files with a few bytes flipped or cut short.
    #[test]
    fn mutated_files_never_panic(
        which in 0usize..5,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = sample_files().swap_remove(which);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let _ = parse_ply(&bytes);
        let end = cut.index(bytes.len() + 1);
        let _ = parse_ply(&bytes[..end]);
    }
}
