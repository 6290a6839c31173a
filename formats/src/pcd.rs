//! PCD, the Point Cloud Library's file format (versions .5 and 0.7).
//!
//! A PCD file is a short text header followed by the points in one of three
//! encodings: `ascii` (one point per line), `binary` (little-endian,
//! point-major, no padding beyond explicit `_` fields) and
//! `binary_compressed` (`u32` compressed size, `u32` uncompressed size, then
//! an LZF stream whose decoded bytes are laid out field by field).
//!
//! Clouds are kept in memory as the binary encoding (point-major,
//! little-endian bytes), whatever the file used: that is compact, makes
//! `binary` reads a plain copy and keeps invalid (NaN) points in place, so an
//! organised `width x height` grid stays a grid.

use std::fmt;
use std::path::Path;

use crate::FormatError;
use crate::lzf_codec;

/// Identity viewpoint: origin, quaternion w = 1.
const DEFAULT_VIEWPOINT: [f64; 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// Name PCL gives to padding fields; their bytes carry no values.
const PADDING: &str = "_";

/// The `TYPE` of a PCD field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PcdType {
    /// `I`: two's-complement signed integer.
    Signed,
    /// `U`: unsigned integer.
    Unsigned,
    /// `F`: IEEE-754 float.
    Float,
}

impl PcdType {
    fn letter(self) -> char {
        match self {
            Self::Signed => 'I',
            Self::Unsigned => 'U',
            Self::Float => 'F',
        }
    }
}

/// One field (column) of a PCD cloud: `FIELDS` name, `SIZE` in bytes of
/// one element, `TYPE` and `COUNT` elements per point.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PcdField {
    pub name: String,
    pub size: u8,
    pub kind: PcdType,
    pub count: u32,
}

/// The `DATA` encoding of a PCD file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PcdData {
    Ascii,
    Binary,
    BinaryCompressed,
}

impl PcdData {
    fn keyword(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::Binary => "binary",
            Self::BinaryCompressed => "binary_compressed",
        }
    }
}

/// A parsed PCD header.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// As written after `VERSION` (`0.7`, `.5`); empty if the line is absent.
    pub version: String,
    pub fields: Vec<PcdField>,
    pub width: u32,
    /// 1 for unorganised clouds.
    pub height: u32,
    /// Sensor pose: translation `tx ty tz`, then quaternion `qw qx qy qz`.
    /// Identity when the file has no `VIEWPOINT` line (PCD .5).
    pub viewpoint: [f64; 7],
    /// Always `width * height` (checked when parsing).
    pub points: u64,
    /// The encoding the file used; [`PcdData::Binary`] for clouds built in
    /// memory.
    pub data: PcdData,
}

/// A point cloud read from (or to be written as) PCD.
///
/// `header` describes the file the cloud came from and is kept for
/// reference. The accessors read the point data through a private layout
/// fixed when the cloud was built, so editing `header` cannot make them
/// read out of bounds; the writers take only `viewpoint` from it.
#[derive(Clone, PartialEq)]
pub struct PcdCloud {
    pub header: PcdHeader,
    layout: Layout,
    /// Point-major little-endian values, `layout.step` bytes per point.
    data: Vec<u8>,
}

/// Where each field lives inside one point's bytes.
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    slots: Vec<Slot>,
    /// Bytes per point.
    step: usize,
    width: u32,
    height: u32,
    len: usize,
}

#[derive(Debug, Clone, PartialEq)]
struct Slot {
    name: String,
    scalar: Scalar,
    count: usize,
    /// Byte offset of the first element inside a point.
    offset: usize,
}

impl Slot {
    fn bytes(&self) -> usize {
        self.scalar.size() * self.count
    }

    fn is_padding(&self) -> bool {
        matches!(self.scalar, Scalar::Padding(_))
    }
}

/// The element types PCD can store. Padding keeps its declared size only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    I16,
    I32,
    I64,
    U8,
    U16,
    U32,
    U64,
    F32,
    F64,
    Padding(u8),
}

impl Scalar {
    fn new(kind: PcdType, size: u8) -> Option<Self> {
        Some(match (kind, size) {
            (PcdType::Signed, 1) => Self::I8,
            (PcdType::Signed, 2) => Self::I16,
            (PcdType::Signed, 4) => Self::I32,
            (PcdType::Signed, 8) => Self::I64,
            (PcdType::Unsigned, 1) => Self::U8,
            (PcdType::Unsigned, 2) => Self::U16,
            (PcdType::Unsigned, 4) => Self::U32,
            (PcdType::Unsigned, 8) => Self::U64,
            (PcdType::Float, 4) => Self::F32,
            (PcdType::Float, 8) => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
            Self::Padding(n) => usize::from(n),
        }
    }

    fn kind(self) -> PcdType {
        match self {
            Self::I8 | Self::I16 | Self::I32 | Self::I64 => PcdType::Signed,
            // Padding has no meaningful type; PCL writes it as U.
            Self::U8 | Self::U16 | Self::U32 | Self::U64 | Self::Padding(_) => PcdType::Unsigned,
            Self::F32 | Self::F64 => PcdType::Float,
        }
    }

    /// Decodes one little-endian element; `b` holds exactly `self.size()` bytes.
    fn to_f64(self, b: &[u8]) -> f64 {
        let mut raw = [0u8; 8];
        raw[..b.len().min(8)].copy_from_slice(&b[..b.len().min(8)]);
        let [b0, b1, b2, b3, ..] = raw;
        match self {
            Self::I8 => f64::from(b0 as i8),
            Self::I16 => f64::from(i16::from_le_bytes([b0, b1])),
            Self::I32 => f64::from(i32::from_le_bytes([b0, b1, b2, b3])),
            Self::I64 => i64::from_le_bytes(raw) as f64,
            Self::U8 => f64::from(b0),
            Self::U16 => f64::from(u16::from_le_bytes([b0, b1])),
            Self::U32 => f64::from(u32::from_le_bytes([b0, b1, b2, b3])),
            Self::U64 => u64::from_le_bytes(raw) as f64,
            Self::F32 => f64::from(f32::from_le_bytes([b0, b1, b2, b3])),
            Self::F64 => f64::from_le_bytes(raw),
            Self::Padding(_) => 0.0,
        }
    }
}

impl fmt::Debug for PcdCloud {
    // The point bytes can be megabytes: show their size, not their contents.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PcdCloud")
            .field("header", &self.header)
            .field("len", &self.layout.len)
            .field("data_bytes", &self.data.len())
            .finish_non_exhaustive()
    }
}

impl PcdCloud {
    /// Builds an `x y z` (`F4`) cloud from points in row-major grid order;
    /// `points.len()` must equal `width * height`. NaN marks invalid points.
    pub fn from_xyz(width: u32, height: u32, points: &[[f32; 3]]) -> Result<Self, FormatError> {
        let n = u64::from(width) * u64::from(height);
        if u64::try_from(points.len()).ok() != Some(n) {
            return Err(FormatError::data(format!("{} points given for a {width}x{height} cloud", points.len())));
        }
        let fields = ["x", "y", "z"]
            .map(|name| PcdField { name: name.to_owned(), size: 4, kind: PcdType::Float, count: 1 })
            .to_vec();
        let header = PcdHeader {
            version: "0.7".to_owned(),
            fields,
            width,
            height,
            viewpoint: DEFAULT_VIEWPOINT,
            points: n,
            data: PcdData::Binary,
        };
        let layout = Layout::new(&header).map_err(|(_, reason)| FormatError::data(reason))?;
        let data = points.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect();
        Ok(Self { header, layout, data })
    }

    pub fn width(&self) -> u32 {
        self.layout.width
    }

    pub fn height(&self) -> u32 {
        self.layout.height
    }

    /// True for image-like clouds (`height > 1`), whose points are a
    /// row-major `width x height` grid.
    pub fn is_organized(&self) -> bool {
        self.layout.height > 1
    }

    /// Number of points, invalid (NaN) ones included.
    pub fn len(&self) -> usize {
        self.layout.len
    }

    pub fn is_empty(&self) -> bool {
        self.layout.len == 0
    }

    /// Whether the cloud has a field called `name` (padding `_` excluded).
    pub fn has_field(&self, name: &str) -> bool {
        self.slot(name).is_some()
    }

    /// `x y z` as `f32` triples, one per point, in file order; NaN points
    /// are kept so an organised grid is preserved.
    pub fn xyz(&self) -> Result<Vec<[f32; 3]>, FormatError> {
        self.triples(["x", "y", "z"])?.ok_or_else(|| FormatError::MissingField(self.first_missing(["x", "y", "z"])))
    }

    /// `normal_x normal_y normal_z` when the cloud has them, `None` when it
    /// has none of them; an error when only some are present.
    pub fn normals(&self) -> Result<Option<Vec<[f32; 3]>>, FormatError> {
        self.triples(["normal_x", "normal_y", "normal_z"])
    }

    /// Packed colour from the `rgba` or `rgb` field as `u32` (`0xAARRGGBB`
    /// in PCL). Older files store `rgb` as an `F4`; its bits are returned
    /// unchanged. `None` if there is no 4-byte colour field.
    pub fn rgba(&self) -> Option<Vec<u32>> {
        let slot = self.slot("rgba").or_else(|| self.slot("rgb"))?;
        if slot.scalar.size() != 4 {
            return None;
        }
        Some(self.elements(slot).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
    }

    /// Any field as `f64`, one value per point (the first element when
    /// `COUNT > 1`). `None` if there is no such field.
    pub fn field_f64(&self, name: &str) -> Option<Vec<f64>> {
        let slot = self.slot(name)?;
        Some(self.elements(slot).map(|b| slot.scalar.to_f64(b)).collect())
    }

    /// Encodes the cloud as a PCD 0.7 file with the given `DATA` encoding.
    pub fn to_bytes(&self, data: PcdData) -> Result<Vec<u8>, FormatError> {
        let mut out = self.header_text(data).into_bytes();
        match data {
            PcdData::Ascii => self.write_ascii(&mut out),
            PcdData::Binary => out.extend_from_slice(&self.data),
            PcdData::BinaryCompressed => {
                let planar = self.field_major();
                let packed = lzf_codec::compress(&planar);
                let too_big = || FormatError::data("binary_compressed data exceeds 4 GiB");
                let packed_len = u32::try_from(packed.len()).map_err(|_| too_big())?;
                let planar_len = u32::try_from(planar.len()).map_err(|_| too_big())?;
                out.extend_from_slice(&packed_len.to_le_bytes());
                out.extend_from_slice(&planar_len.to_le_bytes());
                out.extend_from_slice(&packed);
            }
        }
        Ok(out)
    }

    /// Writes the cloud to `path` as a PCD 0.7 file.
    pub fn write(&self, path: impl AsRef<Path>, data: PcdData) -> Result<(), FormatError> {
        std::fs::write(path, self.to_bytes(data)?)?;
        Ok(())
    }

    fn slot(&self, name: &str) -> Option<&Slot> {
        self.layout.slots.iter().find(|s| s.name == name && !s.is_padding())
    }

    /// The bytes of `slot`'s first element, point by point.
    fn elements<'a>(&'a self, slot: &'a Slot) -> impl Iterator<Item = &'a [u8]> + 'a {
        let range = slot.offset..slot.offset + slot.scalar.size();
        self.data.chunks_exact(self.layout.step).map(move |p| &p[range.clone()])
    }

    fn column_f32(&self, slot: &Slot) -> Vec<f32> {
        match slot.scalar {
            Scalar::F32 => self.elements(slot).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
            scalar => self.elements(slot).map(|b| scalar.to_f64(b) as f32).collect(),
        }
    }

    /// Three fields zipped: `Ok(None)` if none exists, an error if some do.
    fn triples(&self, names: [&str; 3]) -> Result<Option<Vec<[f32; 3]>>, FormatError> {
        let [a, b, c] = names.map(|n| self.slot(n));
        match (a, b, c) {
            (Some(a), Some(b), Some(c)) => {
                let (a, b, c) = (self.column_f32(a), self.column_f32(b), self.column_f32(c));
                Ok(Some(a.into_iter().zip(b).zip(c).map(|((a, b), c)| [a, b, c]).collect()))
            }
            (None, None, None) => Ok(None),
            _ => Err(FormatError::MissingField(self.first_missing(names))),
        }
    }

    fn first_missing(&self, names: [&str; 3]) -> String {
        names.into_iter().find(|n| !self.has_field(n)).unwrap_or_default().to_owned()
    }

    fn header_text(&self, data: PcdData) -> String {
        let slots = &self.layout.slots;
        let join = |f: &dyn Fn(&Slot) -> String| slots.iter().map(f).collect::<Vec<_>>().join(" ");
        let viewpoint = self.header.viewpoint.map(|v| v.to_string()).join(" ");
        format!(
            "# .PCD v0.7 - Point Cloud Data file format\n\
             VERSION 0.7\n\
             FIELDS {}\n\
             SIZE {}\n\
             TYPE {}\n\
             COUNT {}\n\
             WIDTH {}\n\
             HEIGHT {}\n\
             VIEWPOINT {viewpoint}\n\
             POINTS {}\n\
             DATA {}\n",
            join(&|s| s.name.clone()),
            join(&|s| s.scalar.size().to_string()),
            join(&|s| s.scalar.kind().letter().to_string()),
            join(&|s| s.count.to_string()),
            self.layout.width,
            self.layout.height,
            self.layout.len,
            data.keyword(),
        )
    }

    fn write_ascii(&self, out: &mut Vec<u8>) {
        let mut line = String::new();
        for point in self.data.chunks_exact(self.layout.step) {
            line.clear();
            for slot in &self.layout.slots {
                let bytes = &point[slot.offset..slot.offset + slot.bytes()];
                for b in bytes.chunks_exact(slot.scalar.size().max(1)) {
                    if !line.is_empty() {
                        line.push(' ');
                    }
                    // Writing to a String cannot fail.
                    let _ = write_ascii_value(&mut line, slot, b);
                }
            }
            line.push('\n');
            out.extend_from_slice(line.as_bytes());
        }
    }

    /// The point-major data regrouped field by field, as
    /// `binary_compressed` stores it.
    fn field_major(&self) -> Vec<u8> {
        let mut planar = Vec::with_capacity(self.data.len());
        for slot in &self.layout.slots {
            let range = slot.offset..slot.offset + slot.bytes();
            for point in self.data.chunks_exact(self.layout.step) {
                planar.extend_from_slice(&point[range.clone()]);
            }
        }
        planar
    }
}

/// Formats one element so that parsing it back gives the same value.
fn write_ascii_value(line: &mut String, slot: &Slot, b: &[u8]) -> fmt::Result {
    use std::fmt::Write as _;
    match slot.scalar {
        // Like PCL, a float colour is written as its u32 bits: many packed
        // colours are NaN or denormal as floats and would not survive.
        Scalar::F32 if is_colour(&slot.name) => {
            write!(line, "{}", u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        }
        Scalar::F32 => write_float(line, f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])), true),
        Scalar::F64 => write_float(line, slot.scalar.to_f64(b), false),
        Scalar::Padding(_) => line.write_str("0"),
        Scalar::I64 => {
            let mut raw = [0u8; 8];
            raw.copy_from_slice(b);
            write!(line, "{}", i64::from_le_bytes(raw))
        }
        Scalar::U64 => {
            let mut raw = [0u8; 8];
            raw.copy_from_slice(b);
            write!(line, "{}", u64::from_le_bytes(raw))
        }
        // Smaller integers are exact in f64.
        scalar => write!(line, "{}", scalar.to_f64(b) as i64),
    }
}

/// Shortest round-trip text, `nan`/`inf` spelled the way PCL writes them.
fn write_float(line: &mut String, v: f64, single: bool) -> fmt::Result {
    use std::fmt::Write as _;
    if v.is_nan() {
        return line.write_str("nan");
    }
    if v.is_infinite() {
        return line.write_str(if v > 0.0 { "inf" } else { "-inf" });
    }
    // Plain notation for everyday magnitudes, exponent notation otherwise
    // (plain `1e-38` would be 40 characters long).
    let plain = v == 0.0 || (1e-5..1e16).contains(&v.abs());
    match (single, plain) {
        (true, true) => write!(line, "{}", v as f32),
        (true, false) => write!(line, "{:e}", v as f32),
        (false, true) => write!(line, "{v}"),
        (false, false) => write!(line, "{v:e}"),
    }
}

fn is_colour(name: &str) -> bool {
    name == "rgb" || name == "rgba"
}

impl Layout {
    /// Validates `(TYPE, SIZE)` pairs and sizes. Errors carry the index of
    /// the offending field (or `None`) for the caller to attach a line to.
    fn new(header: &PcdHeader) -> Result<Self, (Option<usize>, String)> {
        let mut slots = Vec::with_capacity(header.fields.len());
        let mut step = 0usize;
        for (i, f) in header.fields.iter().enumerate() {
            let scalar = if f.name == PADDING {
                Scalar::Padding(f.size)
            } else {
                Scalar::new(f.kind, f.size).ok_or_else(|| {
                    (
                        Some(i),
                        format!("field `{}`: TYPE {} with SIZE {} is not supported", f.name, f.kind.letter(), f.size),
                    )
                })?
            };
            let count = usize::try_from(f.count).map_err(|_| (Some(i), "COUNT too large".into()))?;
            if f.size == 0 || count == 0 {
                return Err((Some(i), format!("field `{}` has zero SIZE or COUNT", f.name)));
            }
            let offset = step;
            step = scalar
                .size()
                .checked_mul(count)
                .and_then(|b| step.checked_add(b))
                .ok_or((Some(i), "point size overflows".to_owned()))?;
            slots.push(Slot { name: f.name.clone(), scalar, count, offset });
        }
        if slots.is_empty() {
            return Err((None, "no fields".into()));
        }
        let len = usize::try_from(header.points)
            .ok()
            .filter(|n| n.checked_mul(step).is_some())
            .ok_or((None, format!("{} points do not fit in memory", header.points)))?;
        Ok(Self { slots, step, width: header.width, height: header.height, len })
    }

    fn data_len(&self) -> usize {
        // Checked in `Layout::new`.
        self.len * self.step
    }
}

/// Reads and parses a PCD file.
pub fn read_pcd(path: impl AsRef<Path>) -> Result<PcdCloud, FormatError> {
    parse_pcd(&std::fs::read(path)?)
}

/// Parses the bytes of a PCD file (header and data).
pub fn parse_pcd(bytes: &[u8]) -> Result<PcdCloud, FormatError> {
    let (header, layout, data_start) = parse_header(bytes)?;
    let body = bytes.get(data_start..).unwrap_or_default();
    let data = match header.data {
        PcdData::Ascii => parse_ascii(body, &layout)?,
        PcdData::Binary => {
            body.get(..layout.data_len()).ok_or_else(|| truncated(layout.data_len(), body.len()))?.to_vec()
        }
        PcdData::BinaryCompressed => parse_compressed(body, &layout)?,
    };
    Ok(PcdCloud { header, layout, data })
}

/// Writes an `x y z` cloud (row-major grid, NaN = invalid) to `path`.
pub fn write_pcd_xyz(
    path: impl AsRef<Path>,
    width: u32,
    height: u32,
    points: &[[f32; 3]],
    data: PcdData,
) -> Result<(), FormatError> {
    std::fs::write(path, to_pcd_bytes(width, height, points, data)?)?;
    Ok(())
}

/// Encodes an `x y z` cloud as the bytes of a PCD file; see [`write_pcd_xyz`].
pub fn to_pcd_bytes(width: u32, height: u32, points: &[[f32; 3]], data: PcdData) -> Result<Vec<u8>, FormatError> {
    PcdCloud::from_xyz(width, height, points)?.to_bytes(data)
}

fn truncated(need: usize, have: usize) -> FormatError {
    FormatError::data(format!("truncated: {need} bytes of points expected, {have} present"))
}

/// One header keyword's values and the line they were on.
struct Entry<'a> {
    line: usize,
    values: Vec<&'a str>,
}

/// Parses the header; returns it, the validated layout and the offset of
/// the first data byte (just after the `DATA` line).
fn parse_header(bytes: &[u8]) -> Result<(PcdHeader, Layout, usize), FormatError> {
    let mut entries: [Option<Entry<'_>>; 9] = Default::default();
    const KEYS: [&str; 9] = ["VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS"];
    let mut pos = 0;
    let mut line = 0;
    let (data, data_line) = loop {
        if pos >= bytes.len() {
            return Err(FormatError::header(line, "header ends without a DATA line"));
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |k| pos + k);
        let raw = &bytes[pos..end];
        pos = end + 1;
        line += 1;
        let text =
            std::str::from_utf8(raw).map_err(|_| FormatError::header(line, "header line is not valid UTF-8"))?.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut words = text.split_ascii_whitespace();
        let key = words.next().unwrap_or_default();
        let values: Vec<&str> = words.collect();
        if key.eq_ignore_ascii_case("DATA") {
            let data = match values.as_slice() {
                [v] if v.eq_ignore_ascii_case("ascii") => PcdData::Ascii,
                [v] if v.eq_ignore_ascii_case("binary") => PcdData::Binary,
                [v] if v.eq_ignore_ascii_case("binary_compressed") => PcdData::BinaryCompressed,
                _ => {
                    return Err(FormatError::header(
                        line,
                        format!("DATA must be ascii, binary or binary_compressed, not `{}`", values.join(" ")),
                    ));
                }
            };
            break (data, line);
        }
        // `COLUMNS` is the pre-0.5 spelling of `FIELDS`.
        let key = if key.eq_ignore_ascii_case("COLUMNS") { "FIELDS" } else { key };
        let slot = KEYS
            .iter()
            .position(|k| k.eq_ignore_ascii_case(key))
            .ok_or_else(|| FormatError::header(line, format!("unknown keyword `{key}`")))?;
        if entries[slot].is_some() {
            return Err(FormatError::header(line, format!("{} given twice", KEYS[slot])));
        }
        entries[slot] = Some(Entry { line, values });
    };
    let data_start = pos.min(bytes.len());
    let [version, fields, size, kind, count, width, height, viewpoint, points] = entries;

    let fields = fields.ok_or_else(|| FormatError::header(data_line, "no FIELDS line"))?;
    let n = fields.values.len();
    if n == 0 {
        return Err(FormatError::header(fields.line, "FIELDS names no field"));
    }
    let size = per_field(size, n, "SIZE")?.ok_or_else(|| FormatError::header(data_line, "no SIZE line"))?;
    let kind = per_field(kind, n, "TYPE")?.ok_or_else(|| FormatError::header(data_line, "no TYPE line"))?;
    let count = per_field(count, n, "COUNT")?;

    let mut parsed = Vec::with_capacity(n);
    for i in 0..n {
        let name = fields.values[i].to_owned();
        let size_v = number::<u8>(&size, i, "SIZE")?;
        if size_v == 0 {
            return Err(FormatError::header(size.line, "SIZE must be at least 1"));
        }
        let kind_v = match kind.values[i] {
            "I" | "i" => PcdType::Signed,
            "U" | "u" => PcdType::Unsigned,
            "F" | "f" => PcdType::Float,
            other => {
                return Err(FormatError::header(kind.line, format!("TYPE must be I, U or F, not `{other}`")));
            }
        };
        // PCD .5 files may have no COUNT line: one element per field.
        let count_v = match &count {
            Some(c) => match number::<u32>(c, i, "COUNT")? {
                0 => return Err(FormatError::header(c.line, "COUNT must be at least 1")),
                v => v,
            },
            None => 1,
        };
        parsed.push(PcdField { name, size: size_v, kind: kind_v, count: count_v });
    }

    let single = |e: &Option<Entry<'_>>, key: &str| -> Result<Option<u64>, FormatError> {
        match e {
            None => Ok(None),
            Some(e) if e.values.len() == 1 => Ok(Some(number::<u64>(e, 0, key)?)),
            Some(e) => Err(FormatError::header(e.line, format!("{key} takes one value"))),
        }
    };
    let width_v = single(&width, "WIDTH")?;
    let height_v = single(&height, "HEIGHT")?;
    let points_v = single(&points, "POINTS")?;
    let dims_line = width.as_ref().map_or(data_line, |e| e.line);
    let to_u32 = |v: u64, line: usize, key: &str| {
        u32::try_from(v).map_err(|_| FormatError::header(line, format!("{key} {v} is too large")))
    };
    // Old files may give only POINTS (unorganised) or omit HEIGHT.
    let height_v = match height_v {
        Some(h) => to_u32(h, height.as_ref().map_or(data_line, |e| e.line), "HEIGHT")?,
        None => 1,
    };
    let width_v = match (width_v, points_v) {
        (Some(w), _) => to_u32(w, dims_line, "WIDTH")?,
        (None, Some(p)) if height_v == 1 => to_u32(p, data_line, "POINTS")?,
        (None, _) => return Err(FormatError::header(data_line, "no WIDTH line")),
    };
    let grid = u64::from(width_v) * u64::from(height_v);
    let points_v = points_v.unwrap_or(grid);
    if points_v != grid {
        let line = points.as_ref().map_or(data_line, |e| e.line);
        return Err(FormatError::header(
            line,
            format!("POINTS {points_v} is not WIDTH x HEIGHT = {width_v} x {height_v}"),
        ));
    }

    let viewpoint_v = match &viewpoint {
        None => DEFAULT_VIEWPOINT,
        Some(e) => {
            let bad = || FormatError::header(e.line, "VIEWPOINT takes 7 numbers: tx ty tz qw qx qy qz");
            if e.values.len() != 7 {
                return Err(bad());
            }
            let mut v = DEFAULT_VIEWPOINT;
            for (dst, s) in v.iter_mut().zip(&e.values) {
                *dst = s.parse().map_err(|_| bad())?;
            }
            v
        }
    };

    let header = PcdHeader {
        version: version.map(|e| e.values.join(" ")).unwrap_or_default(),
        fields: parsed,
        width: width_v,
        height: height_v,
        viewpoint: viewpoint_v,
        points: points_v,
        data,
    };
    let layout = Layout::new(&header).map_err(|(field, reason)| {
        let line = match field {
            Some(_) => size.line,
            None => points.as_ref().map_or(data_line, |e| e.line),
        };
        FormatError::header(line, reason)
    })?;
    Ok((header, layout, data_start))
}

/// Checks that a per-field keyword has one value per field.
fn per_field<'a>(e: Option<Entry<'a>>, n: usize, key: &str) -> Result<Option<Entry<'a>>, FormatError> {
    match e {
        Some(e) if e.values.len() != n => {
            Err(FormatError::header(e.line, format!("{key} has {} values for {n} fields", e.values.len())))
        }
        e => Ok(e),
    }
}

fn number<T: std::str::FromStr>(e: &Entry<'_>, i: usize, key: &str) -> Result<T, FormatError> {
    let s = e.values.get(i).copied().unwrap_or_default();
    s.parse().map_err(|_| FormatError::header(e.line, format!("{key} value `{s}` is not a valid number")))
}

/// `ascii` data: one point per line, values separated by whitespace.
/// Lines past `POINTS` are ignored, as PCL does.
fn parse_ascii(body: &[u8], layout: &Layout) -> Result<Vec<u8>, FormatError> {
    let values_per_point: usize = layout.slots.iter().map(|s| s.count).sum();
    // Cap the allocation by what the text could possibly hold, so a header
    // claiming billions of points cannot make us reserve gigabytes.
    let mut data = Vec::with_capacity(layout.data_len().min(body.len().saturating_mul(4)));
    let mut read = 0;
    for raw in body.split(|&b| b == b'\n') {
        if read == layout.len {
            break;
        }
        let text = std::str::from_utf8(raw)
            .map_err(|_| FormatError::data(format!("point {read}: line is not valid UTF-8")))?;
        let mut words = text.split_ascii_whitespace().peekable();
        if words.peek().is_none() {
            continue;
        }
        let wrong_count = |found: usize| {
            FormatError::data(format!("point {read}: {found} values on its line, {values_per_point} expected"))
        };
        let mut found = 0;
        for slot in &layout.slots {
            for _ in 0..slot.count {
                let word = words.next().ok_or_else(|| wrong_count(found))?;
                found += 1;
                push_ascii_value(&mut data, slot, word).map_err(|_| {
                    FormatError::data(format!("point {read}: `{word}` is not a valid value for field `{}`", slot.name))
                })?;
            }
        }
        if words.next().is_some() {
            return Err(wrong_count(found + 1 + words.count()));
        }
        read += 1;
    }
    if read < layout.len {
        return Err(FormatError::data(format!("truncated: {read} of {} points present", layout.len)));
    }
    Ok(data)
}

/// Parses one ascii value into its little-endian bytes.
fn push_ascii_value(data: &mut Vec<u8>, slot: &Slot, word: &str) -> Result<(), ()> {
    fn int<T: std::str::FromStr>(w: &str) -> Result<T, ()> {
        w.parse().map_err(|_| ())
    }
    match slot.scalar {
        Scalar::I8 => data.extend(int::<i8>(word)?.to_le_bytes()),
        Scalar::I16 => data.extend(int::<i16>(word)?.to_le_bytes()),
        Scalar::I32 => data.extend(int::<i32>(word)?.to_le_bytes()),
        Scalar::I64 => data.extend(int::<i64>(word)?.to_le_bytes()),
        Scalar::U8 => data.extend(int::<u8>(word)?.to_le_bytes()),
        Scalar::U16 => data.extend(int::<u16>(word)?.to_le_bytes()),
        Scalar::U32 => data.extend(int::<u32>(word)?.to_le_bytes()),
        Scalar::U64 => data.extend(int::<u64>(word)?.to_le_bytes()),
        // PCL writes float colours as their u32 bits (see `write_ascii_value`);
        // older writers printed them as floats, which always have a `.` or
        // exponent unless zero (where both readings agree).
        Scalar::F32 if is_colour(&slot.name) && word.bytes().all(|b| b.is_ascii_digit()) => {
            data.extend(int::<u32>(word)?.to_le_bytes());
        }
        Scalar::F32 => data.extend(int::<f32>(word)?.to_le_bytes()),
        Scalar::F64 => data.extend(int::<f64>(word)?.to_le_bytes()),
        // PCL skips the tokens of padding fields; keep their bytes zero.
        Scalar::Padding(n) => data.extend(std::iter::repeat_n(0, usize::from(n))),
    }
    Ok(())
}

/// `binary_compressed` data: sizes, then LZF of the field-major values.
fn parse_compressed(body: &[u8], layout: &Layout) -> Result<Vec<u8>, FormatError> {
    let need = layout.data_len();
    let (sizes, rest) = match body.split_first_chunk::<8>() {
        Some(split) => split,
        // PCL writes nothing at all after the header of an empty cloud.
        None if need == 0 => return Ok(Vec::new()),
        None => return Err(FormatError::data("binary_compressed: sizes missing")),
    };
    let [c0, c1, c2, c3, u0, u1, u2, u3] = *sizes;
    let packed_len = u32::from_le_bytes([c0, c1, c2, c3]) as usize;
    let planar_len = u32::from_le_bytes([u0, u1, u2, u3]) as usize;
    if planar_len != need {
        return Err(FormatError::data(format!(
            "binary_compressed: uncompressed size {planar_len}, header implies {need}"
        )));
    }
    let packed = rest.get(..packed_len).ok_or_else(|| {
        FormatError::data(format!("binary_compressed: {packed_len} compressed bytes declared, {} present", rest.len()))
    })?;
    let planar =
        lzf_codec::decompress(packed, planar_len).map_err(|e| FormatError::data(format!("binary_compressed: {e}")))?;

    // Regroup field-major into point-major.
    let mut data = vec![0u8; need];
    let mut base = 0;
    for slot in &layout.slots {
        let width = slot.bytes();
        let column = &planar[base..base + width * layout.len];
        for (point, value) in data.chunks_exact_mut(layout.step).zip(column.chunks_exact(width)) {
            point[slot.offset..slot.offset + width].copy_from_slice(value);
        }
        base += width * layout.len;
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn old_header_defaults() {
        let cloud =
            parse_pcd(b"VERSION .5\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 nan\n")
                .expect("parses");
        assert_eq!(cloud.header.version, ".5");
        assert_eq!((cloud.width(), cloud.height(), cloud.len()), (2, 1, 2));
        assert_eq!(cloud.header.viewpoint, DEFAULT_VIEWPOINT);
        assert!(cloud.header.fields.iter().all(|f| f.count == 1));
        let xyz = cloud.xyz().expect("xyz");
        assert_eq!(xyz[0], [1.0, 2.0, 3.0]);
        assert!(xyz[1][2].is_nan());
    }

    #[test]
    fn padding_and_counts() {
        let text = b"VERSION 0.7\nFIELDS x y z _ rgb hist\nSIZE 4 4 4 1 4 2\nTYPE F F F U F U\nCOUNT 1 1 1 4 1 3\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 9 9 9 9 4278190335 7 8 9\n";
        let cloud = parse_pcd(text).expect("parses");
        assert!(!cloud.has_field("_"));
        assert_eq!(cloud.rgba(), Some(vec![0xff00_00ff]));
        assert_eq!(cloud.field_f64("hist"), Some(vec![7.0]));
        // Binary round trip keeps the layout, padding included.
        let back = parse_pcd(&cloud.to_bytes(PcdData::Binary).expect("encodes")).expect("reparses");
        assert_eq!(back.layout, cloud.layout);
        assert_eq!(back.data, cloud.data);
    }
}
