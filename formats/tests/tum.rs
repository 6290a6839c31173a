//! TUM RGB-D: writer/reader round trips, association, TUM's own index and
//! trajectory layouts, depth conversion, PNG helpers and error paths.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use surrogate_formats::{
    FormatError, TumFrame, TumOptions, TumPose, TumSequence, TumWriter, depth_m_to_raw, read_groundtruth,
    read_png_rgb8, read_png_u16, write_groundtruth, write_png_rgb8, write_png_u16,
};

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        // Tests run in parallel threads: a counter keeps their names apart.
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("surrogate-formats-tum-{}-{n}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("temp dir");
        Self(path)
    }

    fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const W: u32 = 64;
const H: u32 = 48;

/// Deterministic depth in metres with holes (NaN, 0, negative) and rgb.
fn frame(i: usize) -> (Vec<f32>, Vec<u8>) {
    let depth = (0..W * H)
        .map(|p| {
            let (x, y) = (p % W, p / W);
            match (x + y + i as u32) % 17 {
                0 => f32::NAN,
                1 => 0.0,
                2 => -1.0,
                k => 0.4 + 0.37 * k as f32 + 0.001 * x as f32,
            }
        })
        .collect();
    let rgb = (0..W * H * 3).map(|b| (b as usize * 7 + i * 31) as u8).collect();
    (depth, rgb)
}

fn t(i: usize) -> f64 {
    1_305_031_102.175_304 + 0.033_333 * i as f64
}

#[track_caller]
fn assert_canonical(frame: &TumFrame) {
    let depth = frame.depth_m();
    assert_eq!(depth.len(), frame.depth_raw.len());
    for (&z, &raw) in depth.iter().zip(&frame.depth_raw) {
        let want = if raw == 0 { f32::NAN } else { (f64::from(raw) / frame.depth_units_per_metre) as f32 };
        assert_eq!(z.to_bits(), want.to_bits());
    }
}

fn write_sequence(dir: &Path, units: f64, frames: usize) {
    let mut writer = TumWriter::create(dir, units).expect("creates");
    for i in 0..frames {
        let (depth, rgb) = frame(i);
        // Frame 3 has no rgb image.
        writer.write(t(i), W, H, &depth, (i != 3).then_some(&rgb[..])).expect("writes");
    }
    writer.finish().expect("finishes");
}

#[test]
fn synthetic_sequence_round_trips_at_both_factors() {
    for units in [5000.0, 1000.0] {
        let tmp = TempDir::new(&format!("seq{units}"));
        let dir = tmp.join("seq");
        write_sequence(&dir, units, 5);
        let options = TumOptions { depth_units_per_metre: units, ..TumOptions::default() };
        let seq = TumSequence::open(&dir, options).expect("opens");
        assert_eq!((seq.len(), seq.is_empty()), (5, false));
        for i in 0..5 {
            let (depth, rgb) = frame(i);
            let f = seq.read(i).expect("reads");
            assert_eq!((f.width, f.height, f.timestamp_s), (W, H, format!("{:.6}", t(i)).parse().expect("f64")));
            assert_eq!(f.depth_raw, depth_m_to_raw(&depth, units).expect("converts"));
            assert_eq!(f.depth_units_per_metre, units);
            assert_eq!(f.rgb, (i != 3).then_some(rgb));
            assert_eq!(seq.frames[i].depth_path, dir.join(format!("depth/{:.6}.png", t(i))));
            assert_canonical(&f);
            // Holes read back as NaN, measurements within half a unit.
            for (back, z) in f.depth_m().iter().zip(&depth) {
                if z.is_finite() && *z > 0.0 {
                    assert!((f64::from(*back) - f64::from(*z)).abs() <= 0.5 / units + 1e-6, "{back} vs {z}");
                } else {
                    assert!(back.is_nan());
                }
            }
        }
        // 1 m is 5000 or 1000 units.
        assert_eq!(depth_m_to_raw(&[1.0], units).expect("converts"), vec![units as u16]);
        assert!(seq.read(5).is_err());
    }
}

#[test]
fn writer_index_files_use_tum_layout() {
    let tmp = TempDir::new("layout");
    let dir = tmp.join("rec");
    write_sequence(&dir, 5000.0, 2);
    let depth = std::fs::read_to_string(dir.join("depth.txt")).expect("depth.txt");
    let rgb = std::fs::read_to_string(dir.join("rgb.txt")).expect("rgb.txt");
    assert_eq!(
        depth,
        format!(
            "# depth maps\n# file: 'rec'\n# timestamp filename\n{a:.6} depth/{a:.6}.png\n{b:.6} depth/{b:.6}.png\n",
            a = t(0),
            b = t(1)
        )
    );
    assert!(rgb.starts_with("# color images\n# file: 'rec'\n# timestamp filename\n1305031102.175304 rgb/"), "{rgb}");
}

/// Index fixtures in TUM's exact layout (fr1/xyz's first stamps).
#[test]
fn reads_tum_index_files() {
    let tmp = TempDir::new("fixture");
    let dir = &tmp.0;
    std::fs::write(
        dir.join("depth.txt"),
        "# depth maps\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp filename\n\
         1305031102.160407 depth/1305031102.160407.png\n1305031102.194330 depth/1305031102.194330.png\n",
    )
    .expect("writes");
    std::fs::write(
        dir.join("rgb.txt"),
        "# color images\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp filename\n\
         1305031102.175304 rgb/1305031102.175304.png\n1305031102.211214 rgb/1305031102.211214.png\n",
    )
    .expect("writes");
    let seq = TumSequence::open(dir, TumOptions::default()).expect("opens");
    assert_eq!(seq.len(), 2);
    assert_eq!(seq.frames[0].timestamp_s, 1_305_031_102.160_407);
    assert_eq!(seq.frames[0].depth_path, dir.join("depth/1305031102.160407.png"));
    assert_eq!(seq.frames[0].rgb_timestamp_s, Some(1_305_031_102.175_304));
    assert_eq!(seq.frames[1].rgb_path, Some(dir.join("rgb/1305031102.211214.png")));
    // The PNGs are not there: reading names the missing file.
    let err = seq.read(0).expect_err("no png");
    assert!(matches!(err, FormatError::File { .. }), "{err:?}");
    assert!(err.to_string().contains("depth/1305031102.160407.png"), "{err}");
}

fn index(stamps: &[f64], kind: &str) -> String {
    let mut text = String::from("# header\n# file: 'x.bag'\n# timestamp filename\n");
    for s in stamps {
        text.push_str(&format!("{s:.6} {kind}/{s:.6}.png\n"));
    }
    text
}

fn associate(depth: &[f64], rgb: &[f64], max: f64) -> Vec<Option<f64>> {
    let tmp = TempDir::new("assoc");
    std::fs::write(tmp.join("depth.txt"), index(depth, "depth")).expect("writes");
    std::fs::write(tmp.join("rgb.txt"), index(rgb, "rgb")).expect("writes");
    let seq =
        TumSequence::open(&tmp.0, TumOptions { max_time_difference_s: max, ..TumOptions::default() }).expect("opens");
    seq.frames.iter().map(|f| f.rgb_timestamp_s).collect()
}

#[test]
fn association_is_greedy_and_unique() {
    // Unsorted depth file; rgb jittered; depth 2 has no rgb image near it,
    // rgb 3.5 is too far from depth 3; depths 4.000 and 4.010 compete for
    // rgb 4.008, which goes to the nearer one.
    let depth = [2.0, 1.0, 3.0, 4.0, 4.01, 5.0];
    let rgb = [0.99, 1.004, 3.5, 4.008, 5.0199, 7.0];
    let got = associate(&depth, &rgb, 0.02);
    assert_eq!(got, vec![Some(1.004), None, None, None, Some(4.008), Some(5.0199)]);
    // No rgb.txt at all: depth only.
    let tmp = TempDir::new("depth-only");
    std::fs::write(tmp.join("depth.txt"), index(&[1.0, 2.0], "depth")).expect("writes");
    let seq = TumSequence::open(&tmp.0, TumOptions::default()).expect("opens");
    assert!(seq.frames.iter().all(|f| f.rgb_path.is_none() && f.rgb_timestamp_s.is_none()));
}

/// TUM's associate.py, transcribed: every pair below the limit, sorted,
/// taken greedily.
fn associate_py(depth: &[f64], rgb: &[f64], max: f64) -> Vec<Option<f64>> {
    let mut pairs = Vec::new();
    for (d, a) in depth.iter().enumerate() {
        for (r, b) in rgb.iter().enumerate() {
            if (a - b).abs() < max {
                pairs.push(((a - b).abs(), d, r));
            }
        }
    }
    pairs.sort_by(|x, y| {
        x.0.total_cmp(&y.0).then(depth[x.1].total_cmp(&depth[y.1])).then(rgb[x.2].total_cmp(&rgb[y.2]))
    });
    let (mut out, mut used) = (vec![None; depth.len()], vec![false; rgb.len()]);
    for (_, d, r) in pairs {
        if out[d].is_none() && !used[r] {
            out[d] = Some(rgb[r]);
            used[r] = true;
        }
    }
    let mut order: Vec<usize> = (0..depth.len()).collect();
    order.sort_by(|&a, &b| depth[a].total_cmp(&depth[b]));
    order.into_iter().map(|d| out[d]).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, rng_seed: RngSeed::Fixed(0x7075_6d21), ..ProptestConfig::default() })]

    #[test]
    fn association_matches_associate_py(
        depth_jitter in proptest::collection::vec(-15i32..15, 1..25),
        rgb in proptest::collection::btree_set(0u32..800, 0..25),
    ) {
        // 33 ms frames, jittered in ms; rgb at whole ms; stamps on 6 decimals.
        let mut depth: Vec<f64> = depth_jitter.iter().enumerate().map(|(i, j)| f64::from(i as i32 * 33 + j) * 1e-3 + 10.0).collect();
        depth.sort_by(f64::total_cmp);
        depth.dedup();
        let depth: Vec<f64> = depth.iter().map(|s| format!("{s:.6}").parse().expect("f64")).collect();
        let rgb: Vec<f64> = rgb.iter().map(|ms| format!("{:.6}", 10.0 + f64::from(*ms) * 1e-3).parse().expect("f64")).collect();
        prop_assert_eq!(associate(&depth, &rgb, 0.02), associate_py(&depth, &rgb, 0.02));
    }
}

#[test]
fn depth_conversion_rules() {
    assert_eq!(
        depth_m_to_raw(&[f32::NAN, f32::INFINITY, -0.5, 0.0, -0.0, 0.00005, 0.0002, 1.0001], 5000.0).expect("ok"),
        vec![0, 0, 0, 0, 0, 0, 1, 5001]
    );
    assert_eq!(depth_m_to_raw(&[13.107], 5000.0).expect("ok"), vec![65535]);
    assert_eq!(depth_m_to_raw(&[65.535], 1000.0).expect("ok"), vec![65535]);
    for (z, units) in [(13.2f32, 5000.0), (65.536, 1000.0), (f32::MAX, 1000.0)] {
        let err = depth_m_to_raw(&[1.0, z], units).expect_err("overflows");
        let text = err.to_string();
        assert!(text.contains(&z.to_string()) && text.contains("65535"), "{text}");
    }
    for units in [0.0, -5000.0, f64::NAN] {
        assert!(depth_m_to_raw(&[1.0], units).is_err());
    }
}

#[test]
fn writer_rejects_bad_frames() {
    let tmp = TempDir::new("bad");
    let (depth, rgb) = frame(0);
    let mut w = TumWriter::create(tmp.join("seq"), 5000.0).expect("creates");
    w.write(1.0, W, H, &depth, Some(&rgb)).expect("first");
    for stamp in [1.0, 0.5, 1.000_000_1, f64::NAN] {
        let err = w.write(stamp, W, H, &depth, None).expect_err("not increasing");
        assert!(matches!(err, FormatError::Data { .. }), "{err:?}");
    }
    assert!(w.write(1.000_001, W, H, &depth, None).is_ok());
    // Wrong sizes, overflowing depth.
    assert!(w.write(2.0, W, H, &depth[1..], None).is_err());
    assert!(w.write(2.0, W, H, &depth, Some(&rgb[1..])).is_err());
    assert!(w.write(2.0, 0, 0, &[], None).is_err());
    let err = w.write(2.0, 1, 1, &[20.0], None).expect_err("overflow");
    assert!(err.to_string().contains("20 m"), "{err}");
    w.finish().expect("finishes");
    let seq = TumSequence::open(tmp.join("seq"), TumOptions::default()).expect("opens");
    assert_eq!(seq.len(), 2);
    // A non-empty directory is refused.
    let err = TumWriter::create(tmp.join("seq"), 5000.0).expect_err("not empty");
    assert!(err.to_string().contains("not empty"), "{err}");
    // An empty existing one is fine.
    std::fs::create_dir(tmp.join("empty")).expect("mkdir");
    assert!(TumWriter::create(tmp.join("empty"), 1000.0).is_ok());
}

#[test]
fn groundtruth_round_trip_and_tum_fixture() {
    let tmp = TempDir::new("gt");
    let poses: Vec<TumPose> = (0..20)
        .map(|i| {
            let f = f64::from(i);
            TumPose {
                timestamp_s: 1_305_031_098.665_9 + f * 0.01,
                translation: [1.3563 + f / 3.0, -0.6305e-7 * f, 1e300],
                rotation_xyzw: [0.6132, 0.5962, -0.3311, -(f / 7.0)],
            }
        })
        .collect();
    let path = tmp.join("groundtruth.txt");
    write_groundtruth(&path, &poses).expect("writes");
    assert_eq!(read_groundtruth(&path).expect("reads"), poses);

    std::fs::write(
        &path,
        "# ground truth trajectory\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp tx ty tz qx qy qz qw\n\
         1305031098.6659 1.3563 0.6305 1.6380 0.6132 0.5962 -0.3311 -0.3986\n",
    )
    .expect("writes");
    let read = read_groundtruth(&path).expect("reads");
    assert_eq!(
        read,
        vec![TumPose {
            timestamp_s: 1305031098.6659,
            translation: [1.3563, 0.6305, 1.638],
            rotation_xyzw: [0.6132, 0.5962, -0.3311, -0.3986]
        }]
    );
    std::fs::write(&path, "# c\n1 2 3\n").expect("writes");
    let err = read_groundtruth(&path).expect_err("short line");
    assert!(err.to_string().contains("line 2"), "{err}");
    std::fs::write(&path, "1 2 3 4 5 6 7 x\n").expect("writes");
    assert!(read_groundtruth(&path).expect_err("bad number").to_string().contains("`x`"));
    let bad = [TumPose { timestamp_s: f64::NAN, translation: [0.0; 3], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] }];
    assert!(write_groundtruth(&path, &bad).is_err());
}

#[test]
fn missing_and_malformed_files_name_the_path() {
    let tmp = TempDir::new("missing");
    let err = TumSequence::open(&tmp.0, TumOptions::default()).expect_err("no depth.txt");
    assert!(matches!(&err, FormatError::File { path, .. } if path.ends_with("depth.txt")), "{err:?}");
    assert!(err.to_string().contains("depth.txt"));
    for path in ["nope.png", "groundtruth.txt"] {
        let p = tmp.join(path);
        let text = [read_png_u16(&p).map(|_| ()), read_png_rgb8(&p).map(|_| ()), read_groundtruth(&p).map(|_| ())]
            .map(|r| r.expect_err("missing").to_string());
        assert!(text.iter().all(|t| t.contains(path)), "{text:?}");
    }
    // Malformed index lines say which file and line.
    std::fs::write(tmp.join("depth.txt"), "# a\n# b\n# c\n1.0 depth/1.png\n2.0\n").expect("writes");
    let err = TumSequence::open(&tmp.0, TumOptions::default()).expect_err("short line");
    assert!(err.to_string().contains("depth.txt line 5"), "{err}");
    std::fs::write(tmp.join("depth.txt"), "abc depth/1.png\n").expect("writes");
    assert!(TumSequence::open(&tmp.0, TumOptions::default()).is_err());
    std::fs::write(tmp.join("depth.txt"), "1.0 a.png\n1.0 b.png\n").expect("writes");
    assert!(TumSequence::open(&tmp.0, TumOptions::default()).expect_err("dup").to_string().contains("twice"));
    std::fs::write(tmp.join("depth.txt"), "1.0 a.png\n").expect("writes");
    std::fs::write(tmp.join("rgb.txt"), "1.0 a.png extra\n").expect("writes");
    assert!(TumSequence::open(&tmp.0, TumOptions::default()).expect_err("rgb").to_string().contains("rgb.txt line 1"));
    let bad = TumOptions { max_time_difference_s: f64::NAN, ..TumOptions::default() };
    assert!(TumSequence::open(&tmp.0, bad).is_err());
    // Not a PNG at all.
    std::fs::write(tmp.join("junk.png"), b"\x89PNG\r\n\x1a\nnot really").expect("writes");
    let err = read_png_u16(tmp.join("junk.png")).expect_err("junk");
    assert!(err.to_string().contains("junk.png"), "{err}");
}

#[test]
fn png_helpers_round_trip_and_convert() {
    let tmp = TempDir::new("png");
    let labels: Vec<u16> = (0..37 * 5).map(|i| (i * 977 % 65536) as u16).chain([0, 65535]).collect();
    write_png_u16(tmp.join("l.png"), 17, 11, &labels).expect("writes");
    assert_eq!(read_png_u16(tmp.join("l.png")).expect("reads"), (17, 11, labels.clone()));
    assert!(write_png_u16(tmp.join("x.png"), 17, 10, &labels).is_err());
    let rgb: Vec<u8> = (0..6 * 4 * 3).map(|i| i as u8 * 3).collect();
    write_png_rgb8(tmp.join("c.png"), 6, 4, &rgb).expect("writes");
    assert_eq!(read_png_rgb8(tmp.join("c.png")).expect("reads"), (6, 4, rgb.clone()));
    // An rgb PNG is not a 16-bit one.
    let err = read_png_u16(tmp.join("c.png")).expect_err("rgb8");
    assert!(err.to_string().contains("16-bit greyscale expected"), "{err}");
    // rgba, grey8 and grey16 PNGs (written with the png crate) convert to rgb8.
    let raw = |name: &str, color, depth, data: &[u8]| {
        let file = std::fs::File::create(tmp.join(name)).expect("create");
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), 2, 1);
        enc.set_color(color);
        enc.set_depth(depth);
        let mut w = enc.write_header().expect("header");
        w.write_image_data(data).expect("data");
        w.finish().expect("finish");
        read_png_rgb8(tmp.join(name)).expect("reads")
    };
    use png::{BitDepth, ColorType};
    assert_eq!(
        raw("a.png", ColorType::Rgba, BitDepth::Eight, &[1, 2, 3, 4, 5, 6, 7, 8]),
        (2, 1, vec![1, 2, 3, 5, 6, 7])
    );
    assert_eq!(raw("g.png", ColorType::Grayscale, BitDepth::Eight, &[9, 200]), (2, 1, vec![9, 9, 9, 200, 200, 200]));
    assert_eq!(
        raw("h.png", ColorType::Grayscale, BitDepth::Sixteen, &[0x12, 0x34, 0xab, 0xcd]),
        (2, 1, vec![0x12, 0x12, 0x12, 0xab, 0xab, 0xab])
    );
    assert_eq!(
        raw("ga.png", ColorType::GrayscaleAlpha, BitDepth::Eight, &[7, 0, 8, 255]),
        (2, 1, vec![7, 7, 7, 8, 8, 8])
    );
}
