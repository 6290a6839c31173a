//! Conversions between wire messages and the compute engine's types.
//!
//! Everything that comes off the wire is validated here, once, and a bad
//! message becomes a [`ConversionError`] naming the offending field (e.g.
//! `cloud.point_step`), so the service can answer INVALID_ARGUMENT without
//! the kernels ever seeing malformed data. The field paths use the request's
//! field names (`source`, `target`, `cloud`, ...), passed in as `name`.

use bytes::Bytes;
use nalgebra::{Isometry3, Quaternion as NQuaternion, Translation3, UnitQuaternion, Vector3 as NVector3};
use surrogate_compute::types::{MAX_COORD_M, is_finite};
use surrogate_compute::{Cloud, CloudPoint, DepthImage, Intrinsics};

use crate::v1::{CameraInfo, Image, PointCloud2, PointField, PointFieldDatatype, Quaternion, Transform, Vector3};

/// A wire message that cannot be used, with the path of the field at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid {field}: {reason}")]
pub struct ConversionError {
    /// Dotted path of the field in the request, e.g. `source.fields`.
    pub field: String,
    pub reason: String,
}

impl ConversionError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { field: field.into(), reason: reason.into() }
    }
}

type Result<T> = std::result::Result<T, ConversionError>;

/// Largest cloud accepted, in points: 16 Mi points (~200 MB of xyz float32),
/// far above any depth camera and below what would exhaust the server.
pub const MAX_POINTS: u64 = 16 * 1024 * 1024;

/// Largest image side accepted, in pixels (matches the compute engine).
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Largest quaternion norm error accepted before normalising.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Bytes per point of the clouds the service sends: x, y, z float32, no
/// padding (the smallest layout every PointCloud2 reader understands).
pub const OUTPUT_POINT_STEP: u32 = 12;

/// A decoded cloud and, if the message had normal_x/y/z fields, one unit
/// normal per point (NaN where unknown).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedCloud {
    pub cloud: Cloud,
    pub normals: Option<Vec<CloudPoint>>,
}

impl TryFrom<&PointCloud2> for DecodedCloud {
    type Error = ConversionError;
    fn try_from(msg: &PointCloud2) -> Result<Self> {
        decode_cloud(msg, "cloud")
    }
}

impl TryFrom<&PointCloud2> for Cloud {
    type Error = ConversionError;
    fn try_from(msg: &PointCloud2) -> Result<Self> {
        Ok(decode_cloud(msg, "cloud")?.cloud)
    }
}

/// Float layout of one accepted field.
#[derive(Debug, Clone, Copy)]
struct FloatField {
    offset: usize,
    f64: bool,
}

impl FloatField {
    fn size(self) -> usize {
        if self.f64 { 8 } else { 4 }
    }
}

fn find_field<'a>(msg: &'a PointCloud2, field: &str) -> Option<(usize, &'a PointField)> {
    msg.fields.iter().enumerate().find(|(_, f)| f.name == field)
}

/// Check one coordinate field: float32/float64, count 1, inside point_step.
fn float_field(msg: &PointCloud2, name: &str, idx: usize, f: &PointField) -> Result<FloatField> {
    let path = format!("{name}.fields[{idx}]");
    let is_f64 = match PointFieldDatatype::try_from(f.datatype) {
        Ok(PointFieldDatatype::Float32) => false,
        Ok(PointFieldDatatype::Float64) => true,
        Ok(other) => {
            return Err(ConversionError::new(
                format!("{path}.datatype"),
                format!("field `{}` is {}, expected FLOAT32 or FLOAT64", f.name, other.as_str_name()),
            ));
        }
        Err(_) => {
            return Err(ConversionError::new(
                format!("{path}.datatype"),
                format!("field `{}` has unknown datatype {}", f.name, f.datatype),
            ));
        }
    };
    if f.count != 1 {
        return Err(ConversionError::new(
            format!("{path}.count"),
            format!("field `{}` has count {}, expected 1", f.name, f.count),
        ));
    }
    let ff = FloatField { offset: f.offset as usize, f64: is_f64 };
    if f.offset as u64 + ff.size() as u64 > msg.point_step as u64 {
        return Err(ConversionError::new(
            format!("{name}.point_step"),
            format!(
                "field `{}` at offset {} with {} bytes does not fit in point_step {}",
                f.name,
                f.offset,
                ff.size(),
                msg.point_step
            ),
        ));
    }
    Ok(ff)
}

fn read_float(data: &[u8], at: usize, f: FloatField, big_endian: bool) -> Option<f64> {
    let start = at.checked_add(f.offset)?;
    if f.f64 {
        let b: [u8; 8] = data.get(start..start.checked_add(8)?)?.try_into().ok()?;
        Some(if big_endian { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) })
    } else {
        let b: [u8; 4] = data.get(start..start.checked_add(4)?)?.try_into().ok()?;
        Some(if big_endian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) } as f64)
    }
}

/// Decode and validate a `PointCloud2`. `name` is the request field holding
/// it, used in error paths. Checks: size limits, point_step/row_step/data
/// length consistency, float32/float64 x, y, z with count 1 inside the point,
/// and coordinates that are finite or all three NaN (an invalid pixel).
/// Big-endian data is byte-swapped.
pub fn decode_cloud(msg: &PointCloud2, name: &str) -> Result<DecodedCloud> {
    let (w, h) = (msg.width as u64, msg.height as u64);
    let n = w * h;
    if n == 0 {
        return Err(ConversionError::new(
            format!("{name}.width"),
            format!("cloud is empty (width {} x height {})", msg.width, msg.height),
        ));
    }
    if n > MAX_POINTS {
        return Err(ConversionError::new(
            format!("{name}.width"),
            format!("{} x {} = {n} points exceeds the limit of {MAX_POINTS}", msg.width, msg.height),
        ));
    }
    if msg.point_step == 0 {
        return Err(ConversionError::new(format!("{name}.point_step"), "must be > 0"));
    }
    let mut xyz = [FloatField { offset: 0, f64: false }; 3];
    for (slot, axis) in xyz.iter_mut().zip(["x", "y", "z"]) {
        let Some((idx, f)) = find_field(msg, axis) else {
            return Err(ConversionError::new(
                format!("{name}.fields"),
                format!("no `{axis}` field (fields: {})", field_names(msg)),
            ));
        };
        *slot = float_field(msg, name, idx, f)?;
    }
    let normal_fields: Vec<_> = ["normal_x", "normal_y", "normal_z"].iter().map(|a| find_field(msg, a)).collect();
    let normal_layout = match normal_fields.iter().filter(|f| f.is_some()).count() {
        0 => None,
        3 => {
            let mut l = [FloatField { offset: 0, f64: false }; 3];
            for (slot, f) in l.iter_mut().zip(&normal_fields) {
                if let Some((idx, f)) = f {
                    *slot = float_field(msg, name, *idx, f)?;
                }
            }
            Some(l)
        }
        _ => {
            return Err(ConversionError::new(
                format!("{name}.fields"),
                "normal_x, normal_y and normal_z must be given together",
            ));
        }
    };
    let min_row = w * msg.point_step as u64;
    if (msg.row_step as u64) < min_row {
        return Err(ConversionError::new(
            format!("{name}.row_step"),
            format!("{} is less than width {} x point_step {}", msg.row_step, msg.width, msg.point_step),
        ));
    }
    let expected = msg.row_step as u64 * h;
    if msg.data.len() as u64 != expected {
        return Err(ConversionError::new(
            format!("{name}.data"),
            format!(
                "{} bytes, expected row_step {} x height {} = {expected}",
                msg.data.len(),
                msg.row_step,
                msg.height
            ),
        ));
    }

    let data: &[u8] = &msg.data;
    let be = msg.is_bigendian;
    let (row_step, point_step) = (msg.row_step as usize, msg.point_step as usize);
    let mut points = Vec::with_capacity(n as usize);
    let mut normals = normal_layout.map(|_| Vec::with_capacity(n as usize));
    for v in 0..msg.height as usize {
        for u in 0..msg.width as usize {
            let at = v * row_step + u * point_step;
            let i = points.len();
            let read = |f: FloatField| {
                read_float(data, at, f, be).ok_or_else(|| {
                    ConversionError::new(format!("{name}.data"), format!("point {i} lies outside the data"))
                })
            };
            let p = [read(xyz[0])?, read(xyz[1])?, read(xyz[2])?];
            points.push(checked_point(p, name, i, u, v)?);
            if let (Some(layout), Some(out)) = (normal_layout, normals.as_mut()) {
                let nrm = [read(layout[0])?, read(layout[1])?, read(layout[2])?];
                out.push(checked_normal(nrm, name, i)?);
            }
        }
    }
    Ok(DecodedCloud { cloud: Cloud { width: msg.width, height: msg.height, points }, normals })
}

fn field_names(msg: &PointCloud2) -> String {
    if msg.fields.is_empty() {
        return "none".into();
    }
    msg.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>().join(", ")
}

/// A point is finite and within `MAX_COORD_M`, or all NaN (invalid pixel).
fn checked_point(p: [f64; 3], name: &str, i: usize, u: usize, v: usize) -> Result<CloudPoint> {
    if p.iter().all(|c| c.is_nan()) {
        return Ok([f32::NAN; 3]);
    }
    let q = [p[0] as f32, p[1] as f32, p[2] as f32];
    if !is_finite(&q) {
        return Err(ConversionError::new(
            format!("{name}.data"),
            format!(
                "point {i} (row {v}, column {u}) has a non-finite coordinate ({}, {}, {}); \
                 only an all-NaN point marks an invalid pixel",
                p[0], p[1], p[2]
            ),
        ));
    }
    if q.iter().any(|c| c.abs() > MAX_COORD_M) {
        return Err(ConversionError::new(
            format!("{name}.data"),
            format!("point {i} (row {v}, column {u}) ({}, {}, {}) lies beyond {MAX_COORD_M} m", p[0], p[1], p[2]),
        ));
    }
    Ok(q)
}

/// Normals are normalised; NaN (in any component) or zero length means
/// "unknown" and becomes all NaN; infinities are corrupt data.
fn checked_normal(n: [f64; 3], name: &str, i: usize) -> Result<CloudPoint> {
    if n.iter().any(|c| c.is_infinite()) {
        return Err(ConversionError::new(
            format!("{name}.data"),
            format!("normal of point {i} has an infinite component ({}, {}, {})", n[0], n[1], n[2]),
        ));
    }
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if !(len.is_finite() && len > 1e-12) {
        return Ok([f32::NAN; 3]);
    }
    Ok([(n[0] / len) as f32, (n[1] / len) as f32, (n[2] / len) as f32])
}

/// Encode points as an xyz float32 little-endian `PointCloud2` (point_step
/// 12). `width` x `height` must equal the number of points; organised clouds
/// keep their grid with NaN invalid points, and `is_dense` is false if any
/// point is NaN.
pub fn encode_points(
    width: u32,
    height: u32,
    points: &[CloudPoint],
    frame_id: &str,
    timestamp: Option<prost_types::Timestamp>,
) -> PointCloud2 {
    let mut data = Vec::with_capacity(points.len() * OUTPUT_POINT_STEP as usize);
    let mut dense = true;
    for p in points {
        dense &= is_finite(p);
        for c in p {
            data.extend_from_slice(&c.to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| PointField {
        name: name.into(),
        offset,
        datatype: PointFieldDatatype::Float32 as i32,
        count: 1,
    };
    PointCloud2 {
        timestamp,
        frame_id: frame_id.into(),
        height,
        width,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        is_bigendian: false,
        point_step: OUTPUT_POINT_STEP,
        row_step: OUTPUT_POINT_STEP * width,
        data: Bytes::from(data),
        is_dense: dense,
    }
}

/// Encode a compute cloud (organised or not) as xyz float32.
pub fn encode_cloud(cloud: &Cloud, frame_id: &str, timestamp: Option<prost_types::Timestamp>) -> PointCloud2 {
    encode_points(cloud.width, cloud.height, &cloud.points, frame_id, timestamp)
}

/// Encode an unorganised list of points (height 1).
pub fn encode_unorganized(
    points: &[CloudPoint],
    frame_id: &str,
    timestamp: Option<prost_types::Timestamp>,
) -> PointCloud2 {
    encode_points(points.len() as u32, 1, points, frame_id, timestamp)
}

/// Encode points with unit normals as x, y, z, normal_x, normal_y, normal_z
/// float32 (point_step 24): for clients that send target normals.
pub fn encode_points_with_normals(
    width: u32,
    height: u32,
    points: &[CloudPoint],
    normals: &[CloudPoint],
    frame_id: &str,
) -> PointCloud2 {
    let mut data = Vec::with_capacity(points.len() * 24);
    let mut dense = true;
    for (p, n) in points.iter().zip(normals) {
        dense &= is_finite(p);
        for c in p.iter().chain(n) {
            data.extend_from_slice(&c.to_le_bytes());
        }
    }
    let fields = ["x", "y", "z", "normal_x", "normal_y", "normal_z"]
        .iter()
        .enumerate()
        .map(|(i, name)| PointField {
            name: (*name).into(),
            offset: 4 * i as u32,
            datatype: PointFieldDatatype::Float32 as i32,
            count: 1,
        })
        .collect();
    PointCloud2 {
        timestamp: None,
        frame_id: frame_id.into(),
        height,
        width,
        fields,
        is_bigendian: false,
        point_step: 24,
        row_step: 24 * width,
        data: Bytes::from(data),
        is_dense: dense,
    }
}

/// Decode a depth image: "16UC1" (millimetres, 0 = no depth) or "32FC1"
/// (metres), either endianness, rows `step` bytes apart.
pub fn decode_depth(img: &Image, name: &str) -> Result<DepthImage> {
    let bpp: u64 = match img.encoding.as_str() {
        "16UC1" => 2,
        "32FC1" => 4,
        other => {
            return Err(ConversionError::new(
                format!("{name}.encoding"),
                format!("{other:?} is not a depth encoding; expected \"16UC1\" (mm) or \"32FC1\" (m)"),
            ));
        }
    };
    if img.width == 0 || img.height == 0 || img.width > MAX_IMAGE_SIDE || img.height > MAX_IMAGE_SIDE {
        return Err(ConversionError::new(
            format!("{name}.width"),
            format!("image size {}x{} must be within 1..={MAX_IMAGE_SIDE}", img.width, img.height),
        ));
    }
    let min_step = img.width as u64 * bpp;
    if (img.step as u64) < min_step {
        return Err(ConversionError::new(
            format!("{name}.step"),
            format!("{} is less than width {} x {bpp} bytes", img.step, img.width),
        ));
    }
    let expected = img.step as u64 * img.height as u64;
    if img.data.len() as u64 != expected {
        return Err(ConversionError::new(
            format!("{name}.data"),
            format!("{} bytes, expected step {} x height {} = {expected}", img.data.len(), img.step, img.height),
        ));
    }
    let (w, step, be) = (img.width as usize, img.step as usize, img.is_bigendian);
    let bpp = bpp as usize;
    let mut depth_m = Vec::with_capacity(w * img.height as usize);
    for row in img.data.chunks_exact(step) {
        for px in row[..w * bpp].chunks_exact(bpp) {
            let z = match *px {
                [a, b] => {
                    let mm = if be { u16::from_be_bytes([a, b]) } else { u16::from_le_bytes([a, b]) };
                    surrogate_compute::types::metres_from_raw_depth(mm, 1000.0)
                }
                [a, b, c, d] => {
                    if be {
                        f32::from_be_bytes([a, b, c, d])
                    } else {
                        f32::from_le_bytes([a, b, c, d])
                    }
                }
                _ => f32::NAN,
            };
            depth_m.push(z);
        }
    }
    Ok(DepthImage { width: img.width, height: img.height, depth_m })
}

/// Intrinsics of a rectified camera from `CameraInfo.k`. Rejects an
/// uncalibrated camera (k[0] == 0) and any distortion: the kernels assume a
/// pinhole, so distorted images must be rectified first. Binning scales the
/// intrinsics and the image size as ROS `image_geometry` does.
pub fn decode_intrinsics(info: &CameraInfo, name: &str) -> Result<Intrinsics> {
    if info.k.len() != 9 {
        return Err(ConversionError::new(
            format!("{name}.k"),
            format!("{} values, expected 9 (row-major 3x3)", info.k.len()),
        ));
    }
    if info.k[0] == 0.0 {
        return Err(ConversionError::new(format!("{name}.k"), "k[0] (fx) is 0: the camera is uncalibrated"));
    }
    let model_ok = matches!(info.distortion_model.as_str(), "" | "plumb_bob");
    if !model_ok || info.d.iter().any(|&c| c != 0.0) {
        return Err(ConversionError::new(
            format!("{name}.d"),
            format!(
                "distortion model {:?} with coefficients {:?}: only rectified images (no distortion) are accepted; rectify first",
                info.distortion_model, info.d
            ),
        ));
    }
    let (fx, cx, fy, cy) = (info.k[0], info.k[2], info.k[4], info.k[5]);
    for (what, v) in [("k[0] (fx)", fx), ("k[4] (fy)", fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(ConversionError::new(format!("{name}.k"), format!("{what} = {v} must be finite and > 0")));
        }
    }
    for (what, v) in [("k[2] (cx)", cx), ("k[5] (cy)", cy)] {
        if !v.is_finite() {
            return Err(ConversionError::new(format!("{name}.k"), format!("{what} = {v} must be finite")));
        }
    }
    let bx = info.binning_x.max(1);
    let by = info.binning_y.max(1);
    let (width, height) = (info.width / bx, info.height / by);
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(ConversionError::new(
            format!("{name}.width"),
            format!(
                "image size {}x{} (binning {bx}x{by}) must be within 1..={MAX_IMAGE_SIDE}",
                info.width, info.height
            ),
        ));
    }
    let k =
        Intrinsics { width, height, fx: fx / bx as f64, fy: fy / by as f64, cx: cx / bx as f64, cy: cy / by as f64 };
    surrogate_compute::check_intrinsics(&k).map_err(|e| ConversionError::new(format!("{name}.k"), e.to_string()))?;
    Ok(k)
}

/// An `Image` of `width` x `height` pixels of `bytes_per_pixel` each, rows packed
/// (`step = width * bytes_per_pixel`), little-endian, in `encoding` (`16UC1`, `rgb8`, ...).
pub fn encode_image(
    frame_id: &str,
    timestamp: Option<prost_types::Timestamp>,
    width: u32,
    height: u32,
    encoding: &str,
    bytes_per_pixel: u32,
    data: Vec<u8>,
) -> Image {
    Image {
        timestamp,
        frame_id: frame_id.into(),
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: false,
        step: width * bytes_per_pixel,
        data: Bytes::from(data),
    }
}

/// `CameraInfo` of an ideal pinhole (no distortion, identity R).
pub fn encode_intrinsics(k: &Intrinsics, frame_id: &str) -> CameraInfo {
    CameraInfo {
        timestamp: None,
        frame_id: frame_id.into(),
        height: k.height,
        width: k.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
    }
}

/// A `Transform` as an isometry. An absent translation is zero and an absent
/// rotation the identity; a present rotation must be finite and unit within
/// [`QUATERNION_NORM_TOLERANCE`], and is then normalised.
pub fn decode_transform(t: &Transform, name: &str) -> Result<Isometry3<f64>> {
    let tr = t.translation.unwrap_or_default();
    let v = NVector3::new(tr.x, tr.y, tr.z);
    if !v.iter().all(|c| c.is_finite()) {
        return Err(ConversionError::new(
            format!("{name}.translation"),
            format!("({}, {}, {}) is not finite", tr.x, tr.y, tr.z),
        ));
    }
    let rotation = match t.rotation {
        None => UnitQuaternion::identity(),
        Some(q) => {
            let nq = NQuaternion::new(q.w, q.x, q.y, q.z);
            let norm = nq.norm();
            if !nq.coords.iter().all(|c| c.is_finite()) {
                return Err(ConversionError::new(
                    format!("{name}.rotation"),
                    format!("quaternion ({}, {}, {}, {}) is not finite", q.x, q.y, q.z, q.w),
                ));
            }
            if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                return Err(ConversionError::new(
                    format!("{name}.rotation"),
                    format!(
                        "quaternion (x {}, y {}, z {}, w {}) has norm {norm}, expected 1 within {QUATERNION_NORM_TOLERANCE}",
                        q.x, q.y, q.z, q.w
                    ),
                ));
            }
            UnitQuaternion::from_quaternion(nq)
        }
    };
    Ok(Isometry3::from_parts(Translation3::from(v), rotation))
}

/// An isometry as a `Transform` (quaternion with w >= 0).
pub fn encode_transform(iso: &Isometry3<f64>) -> Transform {
    let t = iso.translation.vector;
    let mut q = *iso.rotation.quaternion();
    if q.w < 0.0 {
        q = -q;
    }
    Transform {
        translation: Some(Vector3 { x: t.x, y: t.y, z: t.z }),
        rotation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
    }
}

/// The 4x4 homogeneous matrix of an isometry, row-major (16 values).
pub fn matrix_row_major(iso: &Isometry3<f64>) -> Vec<f64> {
    let m = iso.to_homogeneous();
    (0..4).flat_map(|r| (0..4).map(move |c| m[(r, c)])).collect()
}

#[cfg(test)]
#[expect(clippy::unwrap_used, reason = "tests")]
mod tests {
    use super::*;

    fn cloud(points: &[CloudPoint]) -> PointCloud2 {
        encode_unorganized(points, "cam", None)
    }

    #[test]
    fn round_trip_keeps_grid_and_nan() {
        let pts = [[1.0, 2.0, 3.0], [f32::NAN; 3], [0.5, -0.5, 2.0], [0.0, 0.0, 1.0]];
        let msg = encode_points(2, 2, &pts, "cam", None);
        assert!(!msg.is_dense);
        assert_eq!(msg.row_step, 24);
        let back = decode_cloud(&msg, "cloud").unwrap();
        assert_eq!((back.cloud.width, back.cloud.height), (2, 2));
        assert_eq!(back.cloud.points[0], pts[0]);
        assert!(back.cloud.points[1].iter().all(|c| c.is_nan()));
        assert!(back.normals.is_none());
    }

    #[test]
    fn rejects_partial_nan_and_inf_with_index() {
        for bad in [[f32::NAN, 1.0, 1.0], [1.0, f32::INFINITY, 1.0]] {
            let e = decode_cloud(&cloud(&[[0.0; 3], bad]), "cloud").unwrap_err();
            assert_eq!(e.field, "cloud.data");
            assert!(e.reason.contains("point 1"), "{e}");
        }
    }

    #[test]
    fn layout_errors_name_the_field() {
        let mut m = cloud(&[[0.0; 3]; 4]);
        m.data = m.data.slice(..40);
        assert_eq!(decode_cloud(&m, "source").unwrap_err().field, "source.data");

        let mut m = cloud(&[[0.0; 3]; 4]);
        m.point_step = 8;
        m.row_step = 32;
        assert_eq!(decode_cloud(&m, "cloud").unwrap_err().field, "cloud.point_step");

        let mut m = cloud(&[[0.0; 3]; 4]);
        m.fields.pop();
        let e = decode_cloud(&m, "cloud").unwrap_err();
        assert_eq!(e.field, "cloud.fields");
        assert!(e.reason.contains("`z`"));

        let mut m = cloud(&[[0.0; 3]; 4]);
        m.fields[1].datatype = PointFieldDatatype::Uint16 as i32;
        assert_eq!(decode_cloud(&m, "cloud").unwrap_err().field, "cloud.fields[1].datatype");

        let mut m = cloud(&[[0.0; 3]; 4]);
        m.row_step = 12;
        assert_eq!(decode_cloud(&m, "cloud").unwrap_err().field, "cloud.row_step");

        let m = cloud(&[]);
        assert_eq!(decode_cloud(&m, "cloud").unwrap_err().field, "cloud.width");
    }

    #[test]
    fn float64_big_endian_and_padding() {
        // x, y, z as big-endian f64 with 8 bytes of padding per point.
        let pts = [[1.5f64, -2.0, 3.25], [0.0, 0.0, 1.0]];
        let mut data = Vec::new();
        for p in &pts {
            for c in p {
                data.extend_from_slice(&c.to_be_bytes());
            }
            data.extend_from_slice(&[0; 8]);
        }
        let f = |n: &str, o| PointField {
            name: n.into(),
            offset: o,
            datatype: PointFieldDatatype::Float64 as i32,
            count: 1,
        };
        let msg = PointCloud2 {
            width: 2,
            height: 1,
            fields: vec![f("x", 0), f("y", 8), f("z", 16)],
            is_bigendian: true,
            point_step: 32,
            row_step: 64,
            data: Bytes::from(data),
            ..Default::default()
        };
        let c = decode_cloud(&msg, "cloud").unwrap().cloud;
        assert_eq!(c.points, vec![[1.5, -2.0, 3.25], [0.0, 0.0, 1.0]]);
    }

    #[test]
    fn normals_are_read_and_normalised() {
        let msg = encode_points_with_normals(1, 1, &[[0.0, 0.0, 1.0]], &[[0.0, 0.0, -2.0]], "cam");
        let d = decode_cloud(&msg, "target").unwrap();
        assert_eq!(d.normals.unwrap(), vec![[0.0, 0.0, -1.0]]);
    }

    #[test]
    fn depth_16uc1_and_32fc1() {
        let img = Image {
            width: 2,
            height: 1,
            encoding: "16UC1".into(),
            step: 6, // 2 bytes of row padding
            data: Bytes::from(vec![0xe8, 0x03, 0, 0, 0xff, 0xff]),
            ..Default::default()
        };
        let d = decode_depth(&img, "depth").unwrap();
        assert_eq!(d.depth_m[0], 1.0);
        assert!(d.depth_m[1].is_nan());
        let img = Image {
            width: 1,
            height: 1,
            encoding: "32FC1".into(),
            step: 4,
            data: Bytes::from(2.5f32.to_le_bytes().to_vec()),
            ..Default::default()
        };
        assert_eq!(decode_depth(&img, "depth").unwrap().depth_m, vec![2.5]);
        let bad = Image { encoding: "rgb8".into(), ..img };
        assert_eq!(decode_depth(&bad, "depth").unwrap_err().field, "depth.encoding");
    }

    #[test]
    fn camera_info_checks() {
        let ok = encode_intrinsics(&Intrinsics::KINECT_640X480, "cam");
        assert_eq!(decode_intrinsics(&ok, "camera_info").unwrap(), Intrinsics::KINECT_640X480);
        let mut unc = ok.clone();
        unc.k[0] = 0.0;
        let e = decode_intrinsics(&unc, "camera_info").unwrap_err();
        assert_eq!(e.field, "camera_info.k");
        assert!(e.reason.contains("uncalibrated"));
        let mut dist = ok.clone();
        dist.d[0] = 0.1;
        assert!(decode_intrinsics(&dist, "camera_info").unwrap_err().reason.contains("rectify"));
        let mut binned = ok;
        binned.binning_x = 2;
        binned.binning_y = 2;
        let k = decode_intrinsics(&binned, "camera_info").unwrap();
        assert_eq!((k.width, k.height, k.fx), (320, 240, 262.5));
    }

    #[test]
    fn transform_round_trip_and_checks() {
        let iso = Isometry3::new(NVector3::new(0.1, -0.2, 0.3), NVector3::new(0.0, 0.0, 0.5));
        let back = decode_transform(&encode_transform(&iso), "t").unwrap();
        assert!((back.to_homogeneous() - iso.to_homogeneous()).norm() < 1e-12);
        let m = matrix_row_major(&iso);
        assert_eq!(m.len(), 16);
        assert!((m[3] - 0.1).abs() < 1e-12 && (m[7] + 0.2).abs() < 1e-12);

        let bad = Transform { translation: None, rotation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.1 }) };
        assert_eq!(decode_transform(&bad, "t").unwrap_err().field, "t.rotation");
        let nan = Transform { translation: Some(Vector3 { x: f64::NAN, y: 0.0, z: 0.0 }), rotation: None };
        assert_eq!(decode_transform(&nan, "t").unwrap_err().field, "t.translation");
        // Slightly off unit is normalised.
        let near = Transform { translation: None, rotation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0005 }) };
        assert!((decode_transform(&near, "t").unwrap().rotation.quaternion().norm() - 1.0).abs() < 1e-12);
    }
}
