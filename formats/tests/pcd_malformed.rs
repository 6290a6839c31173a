//! Malformed input must give `Err`, never a panic or a huge allocation.

use proptest::prelude::*;
use surrogate_formats::{FormatError, PcdData, parse_pcd, to_pcd_bytes};

const XYZ: &str = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

fn header(width: u32, height: u32, points: u64, data: &str) -> String {
    format!("{XYZ}WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n")
}

fn sample(data: PcdData) -> Vec<u8> {
    let points: Vec<[f32; 3]> =
        (0..40).map(|i| if i % 7 == 0 { [f32::NAN; 3] } else { [i as f32, 0.5, -1.0] }).collect();
    to_pcd_bytes(8, 5, &points, data).expect("encodes")
}

fn header_len(bytes: &[u8]) -> usize {
    let data = bytes.windows(5).position(|w| w == b"DATA ").expect("DATA line");
    data + bytes[data..].iter().position(|&b| b == b'\n').expect("newline") + 1
}

#[track_caller]
fn header_err(bytes: &[u8], want_line: usize) {
    match parse_pcd(bytes) {
        Err(FormatError::Header { line, .. }) => assert_eq!(line, want_line),
        other => panic!("expected a header error on line {want_line}, got {other:?}"),
    }
}

#[track_caller]
fn data_err(bytes: &[u8]) {
    match parse_pcd(bytes) {
        Err(FormatError::Data { .. }) => {}
        other => panic!("expected a data error, got {other:?}"),
    }
}

#[test]
fn truncated_header() {
    let full = sample(PcdData::Binary);
    let end = header_len(&full);
    for cut in [0, 1, 20, end - 3] {
        assert!(parse_pcd(&full[..cut]).is_err(), "cut at {cut}");
    }
    header_err(XYZ.as_bytes(), 5);
}

#[test]
fn points_must_equal_width_times_height() {
    header_err(header(8, 5, 41, "binary").as_bytes(), 9);
    header_err(header(8, 5, 39, "ascii").as_bytes(), 9);
    // An overflowing width x height is caught too.
    header_err(header(u32::MAX, u32::MAX, 7, "binary").as_bytes(), 9);
}

#[test]
fn bad_header_values() {
    let cases: &[(&str, usize)] = &[
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 3),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 3),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 2\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 3),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 4),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 0 1\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 5),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 -4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 3),
        ("VERSION 0.7\nFIELDS\nSIZE\nTYPE\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 2),
        ("VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nWIDTH 1\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 6),
        ("VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nWIDTH one\nPOINTS 1\nDATA ascii\n", 5),
        ("VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nWIDTH 1\nVIEWPOINT 0 0 0 1\nPOINTS 1\nDATA ascii\n", 6),
        ("VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nWIDTH 1\nPOINTS 1\nDATA gzip\n", 7),
        ("VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nWIDTH 1\nPOINTS 1\nBOGUS 3\nDATA ascii\n", 7),
        ("VERSION 0.7\nFIELDS x\nTYPE F\nWIDTH 1\nPOINTS 1\nDATA ascii\n", 6),
        ("# only a comment\n", 1),
    ];
    for (text, line) in cases {
        header_err(text.as_bytes(), *line);
    }
    // Non-UTF-8 header bytes.
    header_err(b"VERSION 0.7\nFIELDS \xff\xfe\n", 2);
}

#[test]
fn truncated_or_bad_data() {
    // ascii: missing points, short line, long line, bad number.
    data_err(format!("{}1 2 3\n", header(2, 1, 2, "ascii")).as_bytes());
    data_err(format!("{}1 2 3\n4 5\n", header(2, 1, 2, "ascii")).as_bytes());
    data_err(format!("{}1 2 3\n4 5 6 7\n", header(2, 1, 2, "ascii")).as_bytes());
    data_err(format!("{}1 2 3\n4 five 6\n", header(2, 1, 2, "ascii")).as_bytes());
    let int = "VERSION 0.7\nFIELDS i\nSIZE 1\nTYPE U\nWIDTH 1\nPOINTS 1\nDATA ascii\n";
    data_err(format!("{int}256\n").as_bytes());
    data_err(format!("{int}-1\n").as_bytes());
    // binary: one byte short.
    let bin = sample(PcdData::Binary);
    data_err(&bin[..bin.len() - 1]);
    // A huge POINTS with no data behind it fails cleanly.
    data_err(header(u32::MAX, 2, 2 * u64::from(u32::MAX), "binary").as_bytes());
    data_err(header(u32::MAX, 2, 2 * u64::from(u32::MAX), "ascii").as_bytes());
}

#[test]
fn truncated_or_bad_compressed_data() {
    let good = sample(PcdData::BinaryCompressed);
    let start = header_len(&good);
    assert!(parse_pcd(&good).is_ok());
    // Cut anywhere inside the size words or the stream.
    for cut in start..good.len() {
        data_err(&good[..cut]);
    }
    let with_sizes = |compressed: u32, uncompressed: u32| {
        let mut b = good.clone();
        b[start..start + 4].copy_from_slice(&compressed.to_le_bytes());
        b[start + 4..start + 8].copy_from_slice(&uncompressed.to_le_bytes());
        b
    };
    let packed = u32::from_le_bytes(good[start..start + 4].try_into().expect("4 bytes"));
    // Wrong uncompressed size, both directions; compressed size past the end
    // or short of the stream.
    data_err(&with_sizes(packed, 40 * 12 - 1));
    data_err(&with_sizes(packed, 40 * 12 + 1));
    data_err(&with_sizes(packed, u32::MAX));
    data_err(&with_sizes(packed + 1, 40 * 12));
    data_err(&with_sizes(u32::MAX, 40 * 12));
    data_err(&with_sizes(packed - 1, 40 * 12));
    data_err(&with_sizes(0, 40 * 12));
    // A huge declared cloud (4 GiB, sizes consistent) with a tiny stream must
    // fail without allocating the 4 GiB first.
    let n = u32::MAX / 12;
    let mut huge = header(n, 1, u64::from(n), "binary_compressed").into_bytes();
    huge.extend_from_slice(&3u32.to_le_bytes());
    huge.extend_from_slice(&(n * 12).to_le_bytes());
    huge.extend_from_slice(&[0, 1, 2]);
    data_err(&huge);
}

#[test]
fn garbage_lzf_stream() {
    let mut text = header(2, 1, 2, "binary_compressed").into_bytes();
    let streams: &[&[u8]] = &[
        &[0xe0, 0x00, 0x00],    // back-reference before any output
        &[0x1f, 1, 2, 3],       // literal run longer than the stream
        &[0x02, 1, 2, 3, 0x20], // back-reference cut short
        &[0x17; 24],            // decodes to more than 24 bytes
        &[0x00, 9],             // decodes to fewer than 24 bytes
        &[0xff; 24],            // all back-references
    ];
    let keep = text.len();
    for stream in streams {
        text.truncate(keep);
        text.extend_from_slice(&(stream.len() as u32).to_le_bytes());
        text.extend_from_slice(&24u32.to_le_bytes());
        text.extend_from_slice(stream);
        data_err(&text);
    }
}

#[test]
fn missing_fields() {
    let text = "VERSION 0.7\nFIELDS x y normal_x\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
    let cloud = parse_pcd(text.as_bytes()).expect("parses");
    assert!(matches!(cloud.xyz(), Err(FormatError::MissingField(f)) if f == "z"));
    assert!(matches!(cloud.normals(), Err(FormatError::MissingField(f)) if f == "normal_y"));
    assert_eq!(cloud.rgba(), None);
    assert_eq!(cloud.field_f64("intensity"), None);
}

fn valid_files() -> Vec<Vec<u8>> {
    vec![sample(PcdData::Ascii), sample(PcdData::Binary), sample(PcdData::BinaryCompressed)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_pcd(&bytes);
    }

    /// Random bytes after a valid header reach the data decoders.
    #[test]
    fn random_data_never_panics(
        kind in 0usize..3,
        body in proptest::collection::vec(any::<u8>(), 0..600),
    ) {
        let data = ["ascii", "binary", "binary_compressed"][kind];
        let mut bytes = header(8, 5, 40, data).into_bytes();
        bytes.extend_from_slice(&body);
        let _ = parse_pcd(&bytes);
    }

    /// Valid files with a few bytes flipped or cut short.
    #[test]
    fn mutated_files_never_panic(
        which in 0usize..3,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = valid_files().swap_remove(which);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let _ = parse_pcd(&bytes);
        let end = cut.index(bytes.len() + 1);
        let _ = parse_pcd(&bytes[..end]);
    }
}
