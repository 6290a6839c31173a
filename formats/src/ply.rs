//! PLY (Stanford polygon file format) point clouds.
//!
//! A PLY file is a text header (`ply`, `format`, `element`/`property`
//! declarations, `end_header`) followed by the elements in declaration
//! order, as `ascii` text or little/big-endian binary. Only the `vertex`
//! element is kept: `x y z`, optional `nx ny nz` and optional
//! `red green blue [alpha]`; other vertex properties and other elements
//! (`face`, ...) are skipped, list properties included.
//!
//! Reading conventions:
//! - coordinates and normals may have any scalar type (float, double or
//!   integer); `float` values are copied bit for bit, so NaN points (holes
//!   of an organised cloud) stay NaN;
//! - colours are `uchar` (0..255) or `float`/`double` in 0..1 (scaled by
//!   255, rounded, clamped); alpha is 255 when the file has none;
//! - `ascii` data must hold one element item per line (every writer we know
//!   does this); a line with too few or too many values is an error, which
//!   catches list counts that disagree with their values;
//! - `obj_info width W` and `obj_info height H` (both, `W * H` = vertex
//!   count) mark an organised row-major grid; this is our convention, PCL
//!   writes organised clouds differently and such files read unorganised.

use std::fmt;
use std::path::Path;

use crate::FormatError;
use crate::pcd::PcdCloud;

/// A point cloud read from (or to be written as) PLY.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlyCloud {
    /// `x y z` in metres, one per vertex, in file order; NaN = invalid point.
    pub points: Vec<[f32; 3]>,
    /// Unit normals `nx ny nz`, one per point, when the file has them.
    pub normals: Option<Vec<[f32; 3]>>,
    /// `red green blue alpha`, one per point; alpha 255 when the file has no
    /// alpha.
    pub colors: Option<Vec<[u8; 4]>>,
    /// Organised grid if the file says so (we write `obj_info width W` /
    /// `obj_info height H` lines, PCL-compatible in spirit); None =
    /// unorganised. `points.len() == w * h` when Some.
    pub grid: Option<(u32, u32)>,
}

/// The `format` of a PLY file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyEncoding {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

impl PlyEncoding {
    fn keyword(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::BinaryLittleEndian => "binary_little_endian",
            Self::BinaryBigEndian => "binary_big_endian",
        }
    }
}

impl PlyCloud {
    /// Converts a PCD cloud: `x y z`, normals and the packed `rgb`/`rgba`
    /// colour (`0xAARRGGBB`) when present; organised clouds keep their grid.
    pub fn from_pcd(pcd: &PcdCloud) -> Result<Self, FormatError> {
        let colors = pcd.rgba().map(|packed| {
            packed.into_iter().map(|v| [(v >> 16) as u8, (v >> 8) as u8, v as u8, (v >> 24) as u8]).collect()
        });
        Ok(Self {
            points: pcd.xyz()?,
            normals: pcd.normals()?,
            colors,
            grid: pcd.is_organized().then(|| (pcd.width(), pcd.height())),
        })
    }

    /// Number of points, invalid (NaN) ones included.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks that normals, colours and grid agree with the point count.
    fn validate(&self) -> Result<(), FormatError> {
        let n = self.points.len();
        if let Some(normals) = &self.normals
            && normals.len() != n
        {
            return Err(FormatError::data(format!("{} normals for {n} points", normals.len())));
        }
        if let Some(colors) = &self.colors
            && colors.len() != n
        {
            return Err(FormatError::data(format!("{} colours for {n} points", colors.len())));
        }
        if let Some((w, h)) = self.grid
            && u64::from(w) * u64::from(h) != n as u64
        {
            return Err(FormatError::data(format!("{n} points do not fill a {w}x{h} grid")));
        }
        Ok(())
    }
}

/// Reads and parses a PLY file.
pub fn read_ply(path: impl AsRef<Path>) -> Result<PlyCloud, FormatError> {
    let path = path.as_ref();
    parse_ply(&std::fs::read(path).map_err(|e| FormatError::file(path, e))?)
}

/// Writes `cloud` to `path` as a PLY file; see [`to_ply_bytes`].
pub fn write_ply(path: impl AsRef<Path>, cloud: &PlyCloud, encoding: PlyEncoding) -> Result<(), FormatError> {
    let path = path.as_ref();
    std::fs::write(path, to_ply_bytes(cloud, encoding)?).map_err(|e| FormatError::file(path, e))
}

/// Encodes `cloud` as PLY: `x y z` float, `nx ny nz` float and
/// `red green blue alpha` uchar when present, `obj_info width/height` for
/// organised grids. Errors when normals, colours or grid disagree with the
/// point count.
pub fn to_ply_bytes(cloud: &PlyCloud, encoding: PlyEncoding) -> Result<Vec<u8>, FormatError> {
    use std::fmt::Write as _;
    cloud.validate()?;
    let mut header = String::new();
    // Writing to a String cannot fail.
    let _ = write!(header, "ply\nformat {} 1.0\ncomment written by surrogate-formats\n", encoding.keyword());
    if let Some((w, h)) = cloud.grid {
        let _ = write!(header, "obj_info width {w}\nobj_info height {h}\n");
    }
    let _ = writeln!(header, "element vertex {}", cloud.points.len());
    header.push_str("property float x\nproperty float y\nproperty float z\n");
    if cloud.normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if cloud.colors.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n");
    }
    header.push_str("end_header\n");

    let n = cloud.points.len();
    let normal = |i: usize| cloud.normals.as_ref().and_then(|v| v.get(i));
    let color = |i: usize| cloud.colors.as_ref().and_then(|v| v.get(i));
    let mut out = header.into_bytes();
    if encoding == PlyEncoding::Ascii {
        let mut line = String::new();
        for (i, p) in cloud.points.iter().enumerate() {
            line.clear();
            for v in p.iter().chain(normal(i).into_iter().flatten()) {
                if !line.is_empty() {
                    line.push(' ');
                }
                let _ = write_float(&mut line, *v);
            }
            for c in color(i).into_iter().flatten() {
                let _ = write!(line, " {c}");
            }
            line.push('\n');
            out.extend_from_slice(line.as_bytes());
        }
    } else {
        let big = encoding == PlyEncoding::BinaryBigEndian;
        let per_point = 12 + if cloud.normals.is_some() { 12 } else { 0 } + if cloud.colors.is_some() { 4 } else { 0 };
        out.reserve(n.saturating_mul(per_point));
        for (i, p) in cloud.points.iter().enumerate() {
            for v in p.iter().chain(normal(i).into_iter().flatten()) {
                out.extend_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
            }
            out.extend_from_slice(color(i).map_or(&[][..], |c| &c[..]));
        }
    }
    Ok(out)
}

/// Shortest round-trip text; exponent notation outside everyday magnitudes
/// (plain `1e-38` would be 40 characters long). Rust prints NaN as `NaN`
/// and infinity as `inf`, both of which it parses back.
fn write_float(line: &mut String, v: f32) -> fmt::Result {
    use std::fmt::Write as _;
    if !v.is_finite() || v == 0.0 || (1e-5..1e16).contains(&v.abs()) {
        write!(line, "{v}")
    } else {
        write!(line, "{v:e}")
    }
}

/// Scalar property types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// The PLY spelling, for messages.
    fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    /// Decodes one element from exactly `self.size()` bytes.
    fn decode(self, b: &[u8], big: bool) -> Value {
        // Copy into little-endian order once, then decode as little-endian.
        let mut raw = [0u8; 8];
        let n = self.size().min(b.len());
        raw[..n].copy_from_slice(&b[..n]);
        if big {
            raw[..n].reverse();
        }
        let [b0, b1, b2, b3, ..] = raw;
        let (two, four) = ([b0, b1], [b0, b1, b2, b3]);
        match self {
            Self::I8 => Value::Int(i64::from(b0 as i8)),
            Self::U8 => Value::Int(i64::from(b0)),
            Self::I16 => Value::Int(i64::from(i16::from_le_bytes(two))),
            Self::U16 => Value::Int(i64::from(u16::from_le_bytes(two))),
            Self::I32 => Value::Int(i64::from(i32::from_le_bytes(four))),
            Self::U32 => Value::Int(i64::from(u32::from_le_bytes(four))),
            Self::F32 => Value::F32(f32::from_le_bytes(four)),
            Self::F64 => Value::F64(f64::from_le_bytes(raw)),
        }
    }

    /// Parses one ascii value, integers range-checked against the type.
    fn parse_value(self, word: &str) -> Option<Value> {
        fn int<T: std::str::FromStr + Into<i64>>(w: &str) -> Option<Value> {
            w.parse::<T>().ok().map(|v| Value::Int(v.into()))
        }
        match self {
            Self::I8 => int::<i8>(word),
            Self::U8 => int::<u8>(word),
            Self::I16 => int::<i16>(word),
            Self::U16 => int::<u16>(word),
            Self::I32 => int::<i32>(word),
            Self::U32 => int::<u32>(word),
            Self::F32 => word.parse().ok().map(Value::F32),
            Self::F64 => word.parse().ok().map(Value::F64),
        }
    }
}

/// One decoded scalar. `F32` is kept apart so float coordinates are copied
/// bit for bit (a trip through f64 would quieten signalling NaNs).
#[derive(Debug, Clone, Copy)]
enum Value {
    Int(i64),
    F32(f32),
    F64(f64),
}

impl Value {
    fn to_f32(self) -> f32 {
        match self {
            Self::Int(v) => v as f32,
            Self::F32(v) => v,
            Self::F64(v) => v as f32,
        }
    }

    /// A colour channel: integers as they are (the header check allows only
    /// `uchar`), floats scaled from 0..1.
    fn to_channel(self) -> u8 {
        let scaled = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        match self {
            Self::Int(v) => v.clamp(0, 255) as u8,
            Self::F32(v) => scaled(f64::from(v)),
            Self::F64(v) => scaled(v),
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum PropKind {
    Scalar(Scalar),
    /// `property list COUNT_TYPE ITEM_TYPE name`.
    List(Scalar, Scalar),
}

#[derive(Debug)]
struct Property {
    name: String,
    kind: PropKind,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
    /// Header line of the `element` declaration, for error messages.
    line: usize,
}

impl Element {
    /// Bytes (binary) or characters (ascii) one item takes at the least;
    /// bounds the item count by the data size before anything is allocated.
    fn min_item_len(&self, ascii: bool) -> usize {
        self.properties
            .iter()
            .map(|p| match (ascii, p.kind) {
                // A value and its separator or newline.
                (true, _) => 2,
                (false, PropKind::Scalar(s)) => s.size(),
                (false, PropKind::List(c, _)) => c.size(),
            })
            .sum()
    }

    /// Bytes per item when the element has no lists (binary only).
    fn fixed_size(&self) -> Option<usize> {
        self.properties
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(s) => Some(s.size()),
                PropKind::List(..) => None,
            })
            .sum()
    }
}

struct Header {
    encoding: PlyEncoding,
    /// Line number of `end_header`.
    end_line: usize,
    elements: Vec<Element>,
    grid: Option<(u32, u32)>,
    data_start: usize,
}

/// What a vertex property is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Index into `x y z nx ny nz`.
    Coord(usize),
    /// Index into `red green blue alpha`.
    Channel(usize),
    Skip,
}

const COORDS: [&str; 6] = ["x", "y", "z", "nx", "ny", "nz"];
const CHANNELS: [&str; 4] = ["red", "green", "blue", "alpha"];

/// Parses the bytes of a PLY file (header and data).
pub fn parse_ply(bytes: &[u8]) -> Result<PlyCloud, FormatError> {
    let header = parse_header(bytes)?;
    let vertex_at = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| FormatError::header(header.end_line, "no `vertex` element"))?;
    let vertex = &header.elements[vertex_at];
    let roles = vertex_roles(vertex)?;
    let has = |role: Role| roles.contains(&role);
    let has_normals = (3..6).all(|i| has(Role::Coord(i)));
    let has_colors = (0..3).all(|i| has(Role::Channel(i)));
    if let Some(i) = (0..3).find(|&i| !has(Role::Coord(i))) {
        return Err(FormatError::MissingField(COORDS[i].to_owned()));
    }
    // Partial normals or colours are an error, as in `PcdCloud::normals`.
    if (3..6).any(|i| has(Role::Coord(i)))
        && let Some(i) = (3..6).find(|&i| !has(Role::Coord(i)))
    {
        return Err(FormatError::MissingField(COORDS[i].to_owned()));
    }
    if (0..4).any(|i| has(Role::Channel(i)))
        && let Some(i) = (0..3).find(|&i| !has(Role::Channel(i)))
    {
        return Err(FormatError::MissingField(CHANNELS[i].to_owned()));
    }
    if let Some((w, h)) = header.grid
        && u64::from(w) * u64::from(h) != vertex.count
    {
        return Err(FormatError::header(
            header.end_line,
            format!("obj_info grid {w}x{h} does not match {} vertices", vertex.count),
        ));
    }

    let body = bytes.get(header.data_start..).unwrap_or_default();
    let ascii = header.encoding == PlyEncoding::Ascii;
    let mut source = match header.encoding {
        PlyEncoding::Ascii => Source::Ascii(AsciiSource { body, pos: 0, words: "".split_ascii_whitespace() }),
        PlyEncoding::BinaryLittleEndian => Source::Binary { body, pos: 0, big: false },
        PlyEncoding::BinaryBigEndian => Source::Binary { body, pos: 0, big: true },
    };
    let mut cloud = PlyCloud::default();
    for (index, element) in header.elements.iter().enumerate() {
        // Refuse counts the remaining data cannot hold, so a header claiming
        // 10^18 items fails here instead of allocating or looping.
        let min = element.min_item_len(ascii) as u128;
        let need = u128::from(element.count) * min;
        // The last ascii value may lack its newline.
        let left = source.remaining() as u128 + u128::from(ascii);
        if need > left {
            return Err(FormatError::data(format!(
                "element `{}` declares {} items, which need at least {need} bytes; {left} remain (truncated file or absurd count)",
                element.name, element.count
            )));
        }
        if index != vertex_at {
            skip_element(&mut source, element)?;
            continue;
        }
        // Checked above: count * min <= file size, with min >= 3 as x y z exist.
        let n = usize::try_from(element.count)
            .map_err(|_| FormatError::data(format!("{} vertices do not fit in memory", element.count)))?;
        cloud.points.reserve_exact(n);
        let mut normals = Vec::with_capacity(if has_normals { n } else { 0 });
        let mut colors = Vec::with_capacity(if has_colors { n } else { 0 });
        for item in 0..n {
            source.begin_item(element, item)?;
            let mut coord = [0f32; 6];
            let mut rgba = [0u8, 0, 0, 255];
            for (prop, role) in element.properties.iter().zip(&roles) {
                match prop.kind {
                    PropKind::Scalar(s) => {
                        let v = source.scalar(s, element, item, &prop.name)?;
                        match *role {
                            Role::Coord(i) => coord[i] = v.to_f32(),
                            Role::Channel(i) => rgba[i] = v.to_channel(),
                            Role::Skip => {}
                        }
                    }
                    PropKind::List(c, s) => source.skip_list(c, s, element, item, &prop.name)?,
                }
            }
            source.end_item(element, item)?;
            cloud.points.push([coord[0], coord[1], coord[2]]);
            if has_normals {
                normals.push([coord[3], coord[4], coord[5]]);
            }
            if has_colors {
                colors.push(rgba);
            }
        }
        cloud.normals = has_normals.then_some(normals);
        cloud.colors = has_colors.then_some(colors);
    }
    cloud.grid = header.grid;
    Ok(cloud)
}

fn vertex_roles(vertex: &Element) -> Result<Vec<Role>, FormatError> {
    let mut roles = Vec::with_capacity(vertex.properties.len());
    for p in &vertex.properties {
        let role = if let Some(i) = COORDS.iter().position(|c| *c == p.name) {
            Role::Coord(i)
        } else if let Some(i) = CHANNELS.iter().position(|c| *c == p.name) {
            Role::Channel(i)
        } else {
            Role::Skip
        };
        if role != Role::Skip && roles.contains(&role) {
            return Err(FormatError::header(vertex.line, format!("vertex property `{}` given twice", p.name)));
        }
        match (role, p.kind) {
            (Role::Skip, _) => {}
            (_, PropKind::List(..)) => {
                return Err(FormatError::header(
                    vertex.line,
                    format!("vertex property `{}` must be a scalar, not a list", p.name),
                ));
            }
            (Role::Channel(_), PropKind::Scalar(s)) if s != Scalar::U8 && !s.is_float() => {
                return Err(FormatError::header(
                    vertex.line,
                    format!("colour property `{}` must be uchar or float (0..1)", p.name),
                ));
            }
            _ => {}
        }
        roles.push(role);
    }
    Ok(roles)
}

fn skip_element(source: &mut Source<'_>, element: &Element) -> Result<(), FormatError> {
    if element.properties.is_empty() {
        // Nothing to read (and an ascii writer would have written nothing).
        return Ok(());
    }
    if let (Source::Binary { pos, .. }, Some(size)) = (&mut *source, element.fixed_size()) {
        // The count check in `parse_ply` guarantees this fits in the body.
        *pos += size * element.count as usize;
        return Ok(());
    }
    for item in 0..element.count {
        let item = item as usize;
        source.begin_item(element, item)?;
        for prop in &element.properties {
            match prop.kind {
                PropKind::Scalar(s) => {
                    source.scalar(s, element, item, &prop.name)?;
                }
                PropKind::List(c, s) => source.skip_list(c, s, element, item, &prop.name)?,
            }
        }
        source.end_item(element, item)?;
    }
    Ok(())
}

/// The data section, read item by item.
enum Source<'a> {
    Binary { body: &'a [u8], pos: usize, big: bool },
    Ascii(AsciiSource<'a>),
}

struct AsciiSource<'a> {
    body: &'a [u8],
    /// Start of the next line in `body`.
    pos: usize,
    /// Values of the current line not yet read.
    words: std::str::SplitAsciiWhitespace<'a>,
}

fn item_err(element: &Element, item: usize, reason: impl fmt::Display) -> FormatError {
    FormatError::data(format!("element `{}` item {item}: {reason}", element.name))
}

impl Source<'_> {
    fn remaining(&self) -> usize {
        match self {
            Self::Binary { body, pos, .. } => body.len().saturating_sub(*pos),
            Self::Ascii(a) => a.body.len().saturating_sub(a.pos),
        }
    }

    fn begin_item(&mut self, element: &Element, item: usize) -> Result<(), FormatError> {
        let Self::Ascii(a) = self else { return Ok(()) };
        // Blank lines are skipped; every other line is one item.
        loop {
            let body = a.body;
            if a.pos >= body.len() {
                return Err(item_err(element, item, "truncated ascii data: line missing"));
            }
            let end = body[a.pos..].iter().position(|&b| b == b'\n').map_or(body.len(), |k| a.pos + k);
            let raw = &body[a.pos..end];
            a.pos = end + 1;
            let text = std::str::from_utf8(raw).map_err(|_| item_err(element, item, "line is not valid UTF-8"))?;
            a.words = text.split_ascii_whitespace();
            if a.words.clone().next().is_some() {
                return Ok(());
            }
        }
    }

    fn end_item(&mut self, element: &Element, item: usize) -> Result<(), FormatError> {
        match self {
            Self::Ascii(a) if a.words.clone().next().is_some() => Err(item_err(
                element,
                item,
                format!("{} extra values on its line (wrong list count?)", a.words.clone().count()),
            )),
            _ => Ok(()),
        }
    }

    fn scalar(&mut self, s: Scalar, element: &Element, item: usize, name: &str) -> Result<Value, FormatError> {
        match self {
            Self::Binary { body, pos, big } => {
                let bytes = body
                    .get(*pos..*pos + s.size())
                    .ok_or_else(|| item_err(element, item, format!("truncated binary data at property `{name}`")))?;
                *pos += s.size();
                Ok(s.decode(bytes, *big))
            }
            Self::Ascii(a) => {
                let word = a.words.next().ok_or_else(|| {
                    item_err(
                        element,
                        item,
                        format!("line ends before property `{name}` (truncated or wrong list count)"),
                    )
                })?;
                s.parse_value(word).ok_or_else(|| {
                    item_err(element, item, format!("`{word}` is not a valid {} for `{name}`", s.name()))
                })
            }
        }
    }

    fn skip_list(
        &mut self,
        c: Scalar,
        s: Scalar,
        element: &Element,
        item: usize,
        name: &str,
    ) -> Result<(), FormatError> {
        let count = match self.scalar(c, element, item, name)? {
            Value::Int(n) if n >= 0 => n as u64,
            v => return Err(item_err(element, item, format!("list `{name}` has invalid count {v:?}"))),
        };
        match self {
            Self::Binary { body, pos, .. } => {
                let len = (count as u128) * s.size() as u128;
                if len > body.len().saturating_sub(*pos) as u128 {
                    return Err(item_err(
                        element,
                        item,
                        format!("truncated binary data in list `{name}` ({count} items)"),
                    ));
                }
                *pos += len as usize;
                Ok(())
            }
            Self::Ascii(_) => {
                for _ in 0..count {
                    self.scalar(s, element, item, name)?;
                }
                Ok(())
            }
        }
    }
}

/// Parses the header up to and including `end_header`.
fn parse_header(bytes: &[u8]) -> Result<Header, FormatError> {
    let mut pos = 0;
    let mut line = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let (mut width, mut height) = (None, None);
    loop {
        if pos >= bytes.len() {
            return Err(FormatError::header(line.max(1), "header ends without an `end_header` line"));
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |k| pos + k);
        let raw = &bytes[pos..end];
        pos = end + 1;
        line += 1;
        // CRLF headers: the `\r` belongs to the line ending.
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        if line == 1 {
            if raw != b"ply" {
                return Err(FormatError::header(1, "missing `ply` magic on the first line: not a PLY file"));
            }
            continue;
        }
        let text = std::str::from_utf8(raw).map_err(|_| FormatError::header(line, "header line is not valid UTF-8"))?;
        let words: Vec<&str> = text.split_ascii_whitespace().collect();
        match words.as_slice() {
            [] => {}
            ["end_header"] => break,
            ["comment", ..] => {}
            ["obj_info", key @ ("width" | "height"), value] => {
                let v: u32 = value.parse().map_err(|_| {
                    FormatError::header(line, format!("obj_info {key} `{value}` is not a valid number"))
                })?;
                let slot = if *key == "width" { &mut width } else { &mut height };
                if slot.replace(v).is_some() {
                    return Err(FormatError::header(line, format!("obj_info {key} given twice")));
                }
            }
            ["obj_info", ..] => {}
            ["format", kind, version] => {
                if encoding.is_some() {
                    return Err(FormatError::header(line, "format given twice"));
                }
                encoding = Some(match *kind {
                    "ascii" => PlyEncoding::Ascii,
                    "binary_little_endian" => PlyEncoding::BinaryLittleEndian,
                    "binary_big_endian" => PlyEncoding::BinaryBigEndian,
                    other => {
                        return Err(FormatError::header(
                            line,
                            format!("bad format `{other}`: must be ascii, binary_little_endian or binary_big_endian"),
                        ));
                    }
                });
                if !matches!(*version, "1.0" | "1") {
                    return Err(FormatError::header(line, format!("bad format version `{version}`: only 1.0 exists")));
                }
            }
            ["format", ..] => return Err(FormatError::header(line, "bad format line: `format TYPE 1.0` expected")),
            ["element", name, count] => {
                let count: u64 = count.parse().map_err(|_| {
                    FormatError::header(line, format!("element `{name}` count `{count}` is not a valid number"))
                })?;
                // Repeated names are harmless except for the one we read.
                if *name == "vertex" && elements.iter().any(|e| e.name == *name) {
                    return Err(FormatError::header(line, "element `vertex` declared twice"));
                }
                elements.push(Element { name: (*name).to_owned(), count, properties: Vec::new(), line });
            }
            ["element", ..] => {
                return Err(FormatError::header(line, "bad element line: `element NAME COUNT` expected"));
            }
            ["property", rest @ ..] => {
                let element =
                    elements.last_mut().ok_or_else(|| FormatError::header(line, "property before any element"))?;
                let scalar = |t: &str| {
                    Scalar::parse(t).ok_or_else(|| FormatError::header(line, format!("unknown property type `{t}`")))
                };
                let (kind, name) = match rest {
                    ["list", count, item, name] => {
                        let count = scalar(count)?;
                        if count.is_float() {
                            return Err(FormatError::header(
                                line,
                                format!("list count type `{}` is not an integer", count.name()),
                            ));
                        }
                        (PropKind::List(count, scalar(item)?), name)
                    }
                    [ty, name] if *ty != "list" => (PropKind::Scalar(scalar(ty)?), name),
                    _ => {
                        return Err(FormatError::header(
                            line,
                            "bad property line: `property TYPE NAME` or `property list COUNT_TYPE TYPE NAME` expected",
                        ));
                    }
                };
                element.properties.push(Property { name: (*name).to_owned(), kind });
            }
            [key, ..] => return Err(FormatError::header(line, format!("unknown header keyword `{key}`"))),
        }
    }
    let encoding = encoding.ok_or_else(|| FormatError::header(line, "no format line"))?;
    let grid = match (width, height) {
        (Some(w), Some(h)) => Some((w, h)),
        (None, None) => None,
        _ => return Err(FormatError::header(line, "obj_info width and height must be given together")),
    };
    Ok(Header { encoding, end_line: line, elements, grid, data_start: pos.min(bytes.len()) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn big_endian_decoding() {
        assert!(matches!(Scalar::I16.decode(&[0xff, 0xfe], true), Value::Int(-2)));
        assert!(matches!(Scalar::U32.decode(&[0, 0, 1, 2], true), Value::Int(258)));
        assert!(matches!(Scalar::F64.decode(&1.5f64.to_be_bytes(), true), Value::F64(v) if v == 1.5));
        assert!(matches!(Scalar::F32.decode(&1.5f32.to_le_bytes(), false), Value::F32(v) if v == 1.5));
    }

    #[test]
    fn float_colours_are_scaled() {
        let text = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty double x\nproperty double y\n\
                     property double z\nproperty float red\nproperty float green\nproperty float blue\n\
                     end_header\n1 2 3 0 0.5 1.5\n";
        let cloud = parse_ply(text).expect("parses");
        assert_eq!(cloud.colors, Some(vec![[0, 128, 255, 255]]));
        assert_eq!(cloud.points, vec![[1.0, 2.0, 3.0]]);
    }
}
