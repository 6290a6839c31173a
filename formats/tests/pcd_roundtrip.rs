//! Write/read round trips of synthetic clouds in all three encodings.

use surrogate_formats::{FormatError, PcdData, parse_pcd, read_pcd, to_pcd_bytes, write_pcd_xyz};

const ALL: [PcdData; 3] = [PcdData::Ascii, PcdData::Binary, PcdData::BinaryCompressed];

/// A 7x5 organised grid with NaN holes and awkward values.
fn grid() -> (u32, u32, Vec<[f32; 3]>) {
    let (w, h) = (7, 5);
    let points = (0..w * h)
        .map(|i| {
            let f = i as f32;
            match i % 6 {
                0 => [f32::NAN; 3],
                1 => [f * 0.1, -f * 1e-7, 1.0 / 3.0],
                2 => [f32::MAX, f32::MIN_POSITIVE, -0.0],
                3 => [1e-40, -123456.79, f32::EPSILON],
                4 => [f32::INFINITY, f32::NEG_INFINITY, 2.5],
                _ => [f, f * f, -f],
            }
        })
        .collect();
    (w, h, points)
}

/// Compares values exactly, NaN matching NaN (payloads may differ in ascii).
fn same(a: &[[f32; 3]], b: &[[f32; 3]]) -> bool {
    a.len() == b.len()
        && a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits())
}

#[test]
fn organised_grid_round_trips_in_every_encoding() {
    let (w, h, points) = grid();
    for data in ALL {
        let bytes = to_pcd_bytes(w, h, &points, data).expect("encodes");
        let cloud = parse_pcd(&bytes).expect("parses");
        assert_eq!(cloud.header.data, data);
        assert_eq!((cloud.width(), cloud.height(), cloud.len()), (w, h, 35));
        assert!(cloud.is_organized());
        let back = cloud.xyz().expect("xyz");
        assert!(same(&back, &points), "{data:?}");
        // NaN positions exactly where they were.
        let nan_at = |v: &[[f32; 3]]| v.iter().map(|p| p[0].is_nan()).collect::<Vec<_>>();
        assert_eq!(nan_at(&back), nan_at(&points));
    }
}

#[test]
fn binary_encodings_are_bit_exact_and_stable() {
    let (w, h, mut points) = grid();
    points[6] = [f32::from_bits(0x7fc0_1234), 0.0, 0.0]; // NaN with a payload
    for data in [PcdData::Binary, PcdData::BinaryCompressed] {
        let bytes = to_pcd_bytes(w, h, &points, data).expect("encodes");
        let cloud = parse_pcd(&bytes).expect("parses");
        let back = cloud.xyz().expect("xyz");
        let bits = |v: &[[f32; 3]]| v.iter().map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&points), "{data:?}");
        // Writing what was read gives the same file.
        assert_eq!(cloud.to_bytes(data).expect("encodes"), bytes);
    }
}

#[test]
fn large_nan_heavy_cloud_compresses() {
    // Organised-scan-like: long NaN runs between valid rows.
    let (w, h) = (640u32, 48u32);
    let points: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            if (i / w) % 3 == 0 || i % w < 100 {
                [f32::NAN; 3]
            } else {
                [i as f32 * 1e-3, 0.5, 1.0 + (i % w) as f32 * 1e-3]
            }
        })
        .collect();
    let binary = to_pcd_bytes(w, h, &points, PcdData::Binary).expect("encodes");
    let packed = to_pcd_bytes(w, h, &points, PcdData::BinaryCompressed).expect("encodes");
    assert!(packed.len() < binary.len() / 2, "{} vs {}", packed.len(), binary.len());
    let back = parse_pcd(&packed).expect("parses").xyz().expect("xyz");
    assert!(same(&back, &points));
}

#[test]
fn empty_cloud_round_trips() {
    for data in ALL {
        let bytes = to_pcd_bytes(0, 1, &[], data).expect("encodes");
        let cloud = parse_pcd(&bytes).expect("parses");
        assert!(cloud.is_empty());
        assert_eq!(cloud.xyz().expect("xyz"), Vec::<[f32; 3]>::new());
    }
}

#[test]
fn writes_and_reads_files() {
    let dir = std::env::temp_dir().join(format!("surrogate-formats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (w, h, points) = grid();
    for data in ALL {
        let path = dir.join(format!("grid-{data:?}.pcd"));
        write_pcd_xyz(&path, w, h, &points, data).expect("writes");
        let cloud = read_pcd(&path).expect("reads");
        assert!(same(&cloud.xyz().expect("xyz"), &points));
    }
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn writer_rejects_wrong_point_count() {
    let err = to_pcd_bytes(3, 2, &[[0.0; 3]; 5], PcdData::Binary);
    assert!(matches!(err, Err(FormatError::Data { .. })), "{err:?}");
}

#[test]
fn ascii_header_is_pcl_style() {
    let bytes = to_pcd_bytes(2, 1, &[[1.5, f32::NAN, -2.0], [0.0, 1e-30, 3.0]], PcdData::Ascii).expect("encodes");
    let text = String::from_utf8(bytes).expect("ascii");
    assert_eq!(
        text,
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n\
         TYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n\
         DATA ascii\n1.5 nan -2\n0 1e-30 3\n"
    );
}

#[test]
fn mixed_types_round_trip() {
    // Every supported TYPE/SIZE, a COUNT > 1 field and padding.
    let header = "VERSION 0.7\nFIELDS x y z i8 i16 i32 i64 u8 u16 u32 u64 f64 _ hist\n\
                  SIZE 4 4 4 1 2 4 8 1 2 4 8 8 2 4\nTYPE F F F I I I I U U U U F U F\n\
                  COUNT 1 1 1 1 1 1 1 1 1 1 1 1 3 2\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n";
    let text = format!(
        "{header}1 2 3 -128 -32768 -2147483648 -9223372036854775808 255 65535 4294967295 18446744073709551615 0.1 0 0 0 1.5 2.5\n\
         nan nan nan 127 32767 2147483647 9223372036854775807 0 0 0 0 -1e300 9 9 9 -0 nan\n"
    );
    let cloud = parse_pcd(text.as_bytes()).expect("parses");
    assert_eq!(cloud.field_f64("i8"), Some(vec![-128.0, 127.0]));
    assert_eq!(cloud.field_f64("u32"), Some(vec![4_294_967_295.0, 0.0]));
    assert_eq!(cloud.field_f64("f64"), Some(vec![0.1, -1e300]));
    assert_eq!(cloud.field_f64("hist"), Some(vec![1.5, -0.0]));
    assert_eq!(cloud.field_f64("_"), None);
    for data in ALL {
        let back = parse_pcd(&cloud.to_bytes(data).expect("encodes")).expect("reparses");
        assert_eq!(back.header.fields, cloud.header.fields);
        for f in ["i8", "i16", "i32", "u8", "u16", "u32", "f64", "x"] {
            let (a, b) = (back.field_f64(f), cloud.field_f64(f));
            let a: Vec<u64> = a.unwrap_or_default().iter().map(|v| v.to_bits()).collect();
            let b: Vec<u64> = b.unwrap_or_default().iter().map(|v| v.to_bits()).collect();
            assert_eq!(a, b, "{f} {data:?}");
        }
        // 64-bit integers are exact through the text encoding too.
        let ascii = String::from_utf8(back.to_bytes(PcdData::Ascii).expect("encodes")).expect("ascii");
        assert!(ascii.contains("-9223372036854775808 255 65535 4294967295 18446744073709551615"));
    }
}
