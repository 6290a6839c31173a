//! TUM RGB-D sequences (the layout of the TUM RGB-D benchmark).
//!
//! A sequence directory holds `rgb/` and `depth/` PNGs and the index files
//! `rgb.txt` and `depth.txt`: three `#` comment lines, then one
//! `timestamp filename` line per image, timestamps in seconds with 6
//! decimals, file names relative to the directory. Depth images are 16-bit
//! greyscale, `depth_units_per_metre` units per metre (5000 in TUM's data,
//! 0 = no measurement). `groundtruth.txt` holds `timestamp tx ty tz qx qy qz
//! qw` poses.
//!
//! The PNG helpers here are public because other 16-bit images (ground-truth
//! labels) use them too.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use crate::FormatError;

/// How to read a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct TumOptions {
    /// Depth PNG units per metre: 5000 (TUM's factor) by default, 1000 for
    /// millimetres.
    pub depth_units_per_metre: f64,
    /// Largest depth-to-rgb time difference, in seconds, for an rgb image to
    /// be associated with a depth image; 0.02 as in TUM's `associate.py`.
    pub max_time_difference_s: f64,
}

impl Default for TumOptions {
    fn default() -> Self {
        Self { depth_units_per_metre: 5000.0, max_time_difference_s: 0.02 }
    }
}

/// One depth image of a sequence and the rgb image associated with it.
#[derive(Debug, Clone, PartialEq)]
pub struct TumFrameRef {
    /// Depth image timestamp, seconds.
    pub timestamp_s: f64,
    /// `root` joined with the file name from `depth.txt`.
    pub depth_path: PathBuf,
    pub rgb_timestamp_s: Option<f64>,
    /// `root` joined with the file name from `rgb.txt`.
    pub rgb_path: Option<PathBuf>,
}

/// An opened sequence: index files read and associated, images not loaded.
#[derive(Debug, Clone)]
pub struct TumSequence {
    pub root: PathBuf,
    /// Sorted by depth timestamp.
    pub frames: Vec<TumFrameRef>,
    pub options: TumOptions,
}

/// One loaded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TumFrame {
    /// Depth image timestamp, seconds.
    pub timestamp_s: f64,
    pub width: u32,
    pub height: u32,
    /// Row-major depth PNG values; 0 = no measurement.
    pub depth_raw: Vec<u16>,
    pub depth_units_per_metre: f64,
    /// Row-major rgb8 (`width * height * 3` bytes), when the frame has an
    /// associated rgb image; rgba and grey PNGs are converted (see
    /// [`read_png_rgb8`]).
    pub rgb: Option<Vec<u8>>,
}

impl TumFrame {
    /// Depth in metres, row-major; NaN where there is no measurement.
    ///
    /// This is the canonical conversion, relied on for bit-identical replay:
    /// raw 0 -> NaN, else `(raw as f64 / depth_units_per_metre) as f32`.
    pub fn depth_m(&self) -> Vec<f32> {
        self.depth_raw
            .iter()
            .map(|&raw| if raw == 0 { f32::NAN } else { (f64::from(raw) / self.depth_units_per_metre) as f32 })
            .collect()
    }
}

/// Converts depths in metres to PNG units: non-finite or `<= 0` -> 0 (no
/// measurement), else `(z as f64 * depth_units_per_metre).round()`. A depth
/// that rounds to 0 units also reads back as no measurement. Depths beyond
/// 65535 units are an error naming the value; they are never clipped.
pub fn depth_m_to_raw(depth_m: &[f32], depth_units_per_metre: f64) -> Result<Vec<u16>, FormatError> {
    check_units(depth_units_per_metre)?;
    depth_m
        .iter()
        .enumerate()
        .map(|(i, &z)| {
            if !z.is_finite() || z <= 0.0 {
                return Ok(0);
            }
            let units = (f64::from(z) * depth_units_per_metre).round();
            if units > f64::from(u16::MAX) {
                return Err(FormatError::data(format!(
                    "depth {z} m at pixel {i} is {units} units at {depth_units_per_metre} units/m, \
                     above the 16-bit maximum 65535"
                )));
            }
            Ok(units as u16)
        })
        .collect()
}

fn check_units(depth_units_per_metre: f64) -> Result<(), FormatError> {
    if depth_units_per_metre.is_finite() && depth_units_per_metre > 0.0 {
        Ok(())
    } else {
        Err(FormatError::data(format!(
            "depth_units_per_metre must be finite and positive, not {depth_units_per_metre}"
        )))
    }
}

impl TumSequence {
    /// Reads `depth.txt` and, when present, `rgb.txt` under `dir`, and
    /// associates each depth image with the nearest-in-time rgb image less
    /// than `max_time_difference_s` away. Like TUM's `associate.py`, the
    /// candidate pairs are taken greedily by smallest time difference and
    /// each rgb image is used at most once.
    pub fn open(dir: impl AsRef<Path>, options: TumOptions) -> Result<Self, FormatError> {
        let root = dir.as_ref().to_owned();
        check_units(options.depth_units_per_metre)?;
        let max_dt = options.max_time_difference_s;
        if !(max_dt.is_finite() && max_dt >= 0.0) {
            return Err(FormatError::data(format!("max_time_difference_s must be finite and >= 0, not {max_dt}")));
        }
        let mut depth = read_index(&root.join("depth.txt"))?;
        let rgb_index = root.join("rgb.txt");
        let mut rgb = match std::fs::metadata(&rgb_index) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            _ => read_index(&rgb_index)?,
        };
        depth.sort_by(|a, b| a.0.total_cmp(&b.0));
        rgb.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(pair) = depth.windows(2).find(|p| p[0].0 == p[1].0) {
            return Err(FormatError::data(format!(
                "{}: timestamp {:.6} appears twice",
                root.join("depth.txt").display(),
                pair[0].0
            )));
        }

        // Candidate pairs closer than max_dt; rgb is sorted, so each depth
        // stamp only looks at its window instead of every rgb stamp.
        let mut candidates = Vec::new();
        for (d, (t, _)) in depth.iter().enumerate() {
            // `t - s` is monotonic in `s`, so the window edges use the very
            // difference that decides below (no rounding disagreement).
            let start = rgb.partition_point(|(s, _)| t - s >= max_dt);
            for (r, (s, _)) in rgb.iter().enumerate().skip(start) {
                if s - t >= max_dt {
                    break;
                }
                let diff = (t - s).abs();
                if diff < max_dt {
                    candidates.push((diff, d, r));
                }
            }
        }
        // Ties broken by depth then rgb time, as Python sorts the tuples.
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut rgb_of = vec![None; depth.len()];
        let mut rgb_used = vec![false; rgb.len()];
        for (_, d, r) in candidates {
            if rgb_of[d].is_none() && !rgb_used[r] {
                rgb_of[d] = Some(r);
                rgb_used[r] = true;
            }
        }

        let frames = depth
            .into_iter()
            .zip(rgb_of)
            .map(|((timestamp_s, name), r)| TumFrameRef {
                timestamp_s,
                depth_path: root.join(name),
                rgb_timestamp_s: r.map(|r| rgb[r].0),
                rgb_path: r.map(|r| root.join(&rgb[r].1)),
            })
            .collect();
        Ok(Self { root, frames, options })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Loads frame `index`: its depth PNG and, if associated, its rgb PNG
    /// (which must have the same size).
    pub fn read(&self, index: usize) -> Result<TumFrame, FormatError> {
        let frame = self
            .frames
            .get(index)
            .ok_or_else(|| FormatError::data(format!("frame {index} requested, the sequence has {}", self.len())))?;
        let (width, height, depth_raw) = read_png_u16(&frame.depth_path)?;
        let rgb = match &frame.rgb_path {
            None => None,
            Some(path) => {
                let (w, h, rgb) = read_png_rgb8(path)?;
                if (w, h) != (width, height) {
                    return Err(FormatError::data(format!(
                        "{}: rgb image is {w}x{h}, its depth image {width}x{height}",
                        path.display()
                    )));
                }
                Some(rgb)
            }
        };
        Ok(TumFrame {
            timestamp_s: frame.timestamp_s,
            width,
            height,
            depth_raw,
            depth_units_per_metre: self.options.depth_units_per_metre,
            rgb,
        })
    }
}

/// Reads a text file whole, naming the path on failure.
fn read_text(path: &Path) -> Result<String, FormatError> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::file(path, e))?;
    String::from_utf8(bytes).map_err(|_| FormatError::data(format!("{}: not valid UTF-8 text", path.display())))
}

/// The data lines of a TUM text file (`#` comments and blank lines
/// skipped), with 1-based line numbers.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, line)| {
        let line = line.trim();
        (!line.is_empty() && !line.starts_with('#')).then(|| (i + 1, line.split_ascii_whitespace().collect()))
    })
}

fn line_err(path: &Path, line: usize, reason: impl std::fmt::Display) -> FormatError {
    FormatError::data(format!("{} line {line}: {reason}", path.display()))
}

fn parse_stamp(path: &Path, line: usize, word: &str) -> Result<f64, FormatError> {
    word.parse::<f64>()
        .ok()
        .filter(|t| t.is_finite())
        .ok_or_else(|| line_err(path, line, format!("`{word}` is not a valid timestamp")))
}

/// `timestamp filename` lines of `rgb.txt` / `depth.txt`.
fn read_index(path: &Path) -> Result<Vec<(f64, String)>, FormatError> {
    let text = read_text(path)?;
    data_lines(&text)
        .map(|(line, words)| match words.as_slice() {
            [stamp, name] => Ok((parse_stamp(path, line, stamp)?, (*name).to_owned())),
            _ => Err(line_err(path, line, format!("`timestamp filename` expected, found {} values", words.len()))),
        })
        .collect()
}

/// Writes a TUM RGB-D sequence: PNGs as frames arrive, index files on
/// [`TumWriter::finish`] (a writer dropped without `finish` leaves a
/// directory without `rgb.txt` / `depth.txt`).
#[derive(Debug)]
pub struct TumWriter {
    root: PathBuf,
    depth_units_per_metre: f64,
    /// Last timestamp as written in file names (6 decimals).
    last: Option<f64>,
    rgb_lines: String,
    depth_lines: String,
}

impl TumWriter {
    /// Creates `dir` with `rgb/` and `depth/` inside; an error if `dir`
    /// exists and is not an empty directory.
    pub fn create(dir: impl AsRef<Path>, depth_units_per_metre: f64) -> Result<Self, FormatError> {
        let root = dir.as_ref().to_owned();
        check_units(depth_units_per_metre)?;
        match std::fs::read_dir(&root) {
            Ok(mut entries) => {
                if entries.next().is_some() {
                    return Err(FormatError::data(format!("{}: directory exists and is not empty", root.display())));
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(FormatError::file(&root, e)),
        }
        for sub in ["rgb", "depth"] {
            let path = root.join(sub);
            std::fs::create_dir_all(&path).map_err(|e| FormatError::file(&path, e))?;
        }
        Ok(Self { root, depth_units_per_metre, last: None, rgb_lines: String::new(), depth_lines: String::new() })
    }

    /// Writes one frame: depth in metres (row-major, NaN or `<= 0` = no
    /// measurement, converted with [`depth_m_to_raw`]) and optional rgb8.
    /// Timestamps must strictly increase at the 6 decimals TUM file names
    /// keep (`{timestamp:.6}.png`).
    pub fn write(
        &mut self,
        timestamp_s: f64,
        width: u32,
        height: u32,
        depth_m: &[f32],
        rgb: Option<&[u8]>,
    ) -> Result<(), FormatError> {
        let raw = depth_m_to_raw(depth_m, self.depth_units_per_metre)?;
        self.write_raw(timestamp_s, width, height, &raw, rgb)
    }

    /// Like [`TumWriter::write`], with depth already in PNG units.
    pub fn write_raw(
        &mut self,
        timestamp_s: f64,
        width: u32,
        height: u32,
        depth_raw: &[u16],
        rgb: Option<&[u8]>,
    ) -> Result<(), FormatError> {
        if !timestamp_s.is_finite() {
            return Err(FormatError::data(format!("timestamp {timestamp_s} is not finite")));
        }
        let name = format!("{timestamp_s:.6}");
        // Compare what the files will say, so two stamps closer than 1 µs
        // cannot collide on one file name.
        let stamp: f64 =
            name.parse().map_err(|_| FormatError::data(format!("timestamp {timestamp_s} not printable")))?;
        if let Some(last) = self.last
            && stamp <= last
        {
            return Err(FormatError::data(format!(
                "timestamp {name} s does not increase past {last:.6} s (timestamps must strictly increase)"
            )));
        }
        let pixels = u64::from(width) * u64::from(height);
        if depth_raw.len() as u64 != pixels {
            return Err(FormatError::data(format!("{} depth values for a {width}x{height} image", depth_raw.len())));
        }
        if let Some(rgb) = rgb
            && rgb.len() as u64 != pixels * 3
        {
            return Err(FormatError::data(format!("{} rgb bytes for a {width}x{height} rgb8 image", rgb.len())));
        }
        let depth_name = format!("depth/{name}.png");
        write_png_u16(self.root.join(&depth_name), width, height, depth_raw)?;
        if let Some(rgb) = rgb {
            let rgb_name = format!("rgb/{name}.png");
            write_png_rgb8(self.root.join(&rgb_name), width, height, rgb)?;
            let _ = writeln!(self.rgb_lines, "{name} {rgb_name}");
        }
        let _ = writeln!(self.depth_lines, "{name} {depth_name}");
        self.last = Some(stamp);
        Ok(())
    }

    /// Writes `rgb.txt` and `depth.txt` with TUM's three header lines.
    pub fn finish(self) -> Result<(), FormatError> {
        // TUM names the source bag here; we name the directory.
        let source = self.root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        for (file, what, lines) in
            [("rgb.txt", "color images", &self.rgb_lines), ("depth.txt", "depth maps", &self.depth_lines)]
        {
            let path = self.root.join(file);
            let text = format!("# {what}\n# file: '{source}'\n# timestamp filename\n{lines}");
            std::fs::write(&path, text).map_err(|e| FormatError::file(&path, e))?;
        }
        Ok(())
    }
}

/// One ground-truth pose: camera position in metres and orientation as a
/// unit quaternion, in TUM's `tx ty tz qx qy qz qw` order.
#[derive(Debug, Clone, PartialEq)]
pub struct TumPose {
    pub timestamp_s: f64,
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

/// Reads a TUM trajectory (`groundtruth.txt`): `timestamp tx ty tz qx qy qz
/// qw` lines, `#` comments. Poses are returned in file order.
pub fn read_groundtruth(path: impl AsRef<Path>) -> Result<Vec<TumPose>, FormatError> {
    let path = path.as_ref();
    let text = read_text(path)?;
    data_lines(&text)
        .map(|(line, words)| {
            if words.len() != 8 {
                return Err(line_err(path, line, format!("8 values expected, found {}", words.len())));
            }
            let mut v = [0f64; 8];
            for (dst, word) in v.iter_mut().zip(&words) {
                *dst = parse_stamp(path, line, word)
                    .map_err(|_| line_err(path, line, format!("`{word}` is not a finite number")))?;
            }
            let [t, tx, ty, tz, qx, qy, qz, qw] = v;
            Ok(TumPose { timestamp_s: t, translation: [tx, ty, tz], rotation_xyzw: [qx, qy, qz, qw] })
        })
        .collect()
}

/// Writes a TUM trajectory with TUM's three header lines. Values are
/// written in shortest round-trip form, so reading gives them back exactly.
pub fn write_groundtruth(path: impl AsRef<Path>, poses: &[TumPose]) -> Result<(), FormatError> {
    let path = path.as_ref();
    // TUM names the source bag in the second line; we name the directory.
    let source = path.parent().and_then(Path::file_name).map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut text = format!("# ground truth trajectory\n# file: '{source}'\n# timestamp tx ty tz qx qy qz qw\n");
    for (i, p) in poses.iter().enumerate() {
        let values = std::iter::once(p.timestamp_s).chain(p.translation).chain(p.rotation_xyzw);
        if values.clone().any(|v| !v.is_finite()) {
            return Err(FormatError::data(format!("pose {i}: non-finite value")));
        }
        let line: Vec<String> = values.map(|v| v.to_string()).collect();
        text.push_str(&line.join(" "));
        text.push('\n');
    }
    std::fs::write(path, text).map_err(|e| FormatError::file(path, e))
}

/// Reads a 16-bit greyscale PNG (TUM depth, label images) as row-major
/// values. Other PNG kinds are an error rather than silently rescaled.
pub fn read_png_u16(path: impl AsRef<Path>) -> Result<(u32, u32, Vec<u16>), FormatError> {
    let path = path.as_ref();
    let (info, bytes) = decode_png(path, png::Transformations::IDENTITY)?;
    if (info.color_type, info.bit_depth) != (png::ColorType::Grayscale, png::BitDepth::Sixteen) {
        return Err(FormatError::data(format!(
            "{}: {:?} {:?}-bit PNG, 16-bit greyscale expected",
            path.display(),
            info.color_type,
            info.bit_depth as u8
        )));
    }
    // PNG stores 16-bit samples big-endian.
    let data = bytes.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
    Ok((info.width, info.height, data))
}

/// Reads any 8-bit-convertible PNG as row-major rgb8: palette and low-bit
/// images are expanded, 16-bit samples keep their high byte, grey is
/// replicated to r = g = b, and alpha is dropped (not composited).
pub fn read_png_rgb8(path: impl AsRef<Path>) -> Result<(u32, u32, Vec<u8>), FormatError> {
    let path = path.as_ref();
    let (info, bytes) = decode_png(path, png::Transformations::EXPAND | png::Transformations::STRIP_16)?;
    let rgb = match info.color_type {
        png::ColorType::Rgb => bytes,
        png::ColorType::Rgba => bytes.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => bytes.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => bytes.chunks_exact(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        png::ColorType::Indexed => {
            return Err(FormatError::data(format!("{}: palette PNG could not be expanded", path.display())));
        }
    };
    Ok((info.width, info.height, rgb))
}

/// Writes row-major 16-bit values as a greyscale PNG.
pub fn write_png_u16(path: impl AsRef<Path>, width: u32, height: u32, data: &[u16]) -> Result<(), FormatError> {
    let path = path.as_ref();
    check_image(path, width, height, data.len(), 1)?;
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_be_bytes()).collect();
    encode_png(path, width, height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &bytes)
}

/// Writes row-major rgb8 (`width * height * 3` bytes) as a PNG.
pub fn write_png_rgb8(path: impl AsRef<Path>, width: u32, height: u32, data: &[u8]) -> Result<(), FormatError> {
    let path = path.as_ref();
    check_image(path, width, height, data.len(), 3)?;
    encode_png(path, width, height, png::ColorType::Rgb, png::BitDepth::Eight, data)
}

fn check_image(path: &Path, width: u32, height: u32, len: usize, channels: u64) -> Result<(), FormatError> {
    if width == 0 || height == 0 {
        return Err(FormatError::data(format!("{}: PNG images cannot be {width}x{height}", path.display())));
    }
    if len as u64 != u64::from(width) * u64::from(height) * channels {
        return Err(FormatError::data(format!(
            "{}: {len} values for a {width}x{height} image with {channels} channel(s)",
            path.display()
        )));
    }
    Ok(())
}

fn encode_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), FormatError> {
    let io = |e| FormatError::file(path, e);
    let encoding = |e: png::EncodingError| match e {
        png::EncodingError::IoError(e) => FormatError::file(path, e),
        e => FormatError::data(format!("{}: PNG encoding: {e}", path.display())),
    };
    let file = File::create(path).map_err(io)?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    // fdeflate with adaptive filtering: several times faster than the
    // default zlib level for a modest size cost; recordings write hundreds
    // of frames.
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header().map_err(encoding)?;
    writer.write_image_data(data).map_err(encoding)?;
    writer.finish().map_err(encoding)
}

/// Decodes a PNG's first frame with the given transformations.
fn decode_png(path: &Path, transform: png::Transformations) -> Result<(png::OutputInfo, Vec<u8>), FormatError> {
    let decoding = |e: png::DecodingError| match e {
        png::DecodingError::IoError(e) => FormatError::file(path, e),
        e => FormatError::data(format!("{}: PNG decoding: {e}", path.display())),
    };
    let file = File::open(path).map_err(|e| FormatError::file(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(transform);
    // The decoder's default limits (64 MiB) bound what a hostile header can
    // make us allocate.
    let mut reader = decoder.read_info().map_err(decoding)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| FormatError::data(format!("{}: PNG image too large", path.display())))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(decoding)?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}
