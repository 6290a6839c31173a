//! Frames on the wire: validation of pushed `RgbdFrame`s at the edge, and
//! the views sent to clients. Field paths in errors are the request's
//! (`frame[3].depth.step`).

use std::sync::Arc;

use bytes::Bytes;
use surrogate_compute::CloudPoint;
use surrogate_proto::convert::{self, ConversionError};
use surrogate_proto::v1::{
    self as pb, Image, JointKind as PbJointKind, MechanismKind as PbMechanismKind, PointCloud2, PointField,
    PointFieldDatatype, RgbdFrame,
};

use crate::frames::{Frame, Payload};

type Result<T> = std::result::Result<T, ConversionError>;

/// The optical frame name put on images and clouds the service sends.
pub const CAMERA_FRAME_ID: &str = "camera_optical";

/// Now as a protobuf timestamp.
pub fn now_timestamp() -> prost_types::Timestamp {
    prost_types::Timestamp::from(std::time::SystemTime::now())
}

/// Validate one pushed frame. `name` is its path, e.g. `frame[3]`.
pub fn decode_pushed(msg: &RgbdFrame, name: &str, source: Arc<str>) -> Result<Frame> {
    let timestamp = match msg.timestamp {
        None => now_timestamp(),
        Some(t) => {
            if !(0..1_000_000_000).contains(&t.nanos) || t.seconds < 0 {
                return Err(ConversionError::new(
                    format!("{name}.timestamp"),
                    format!("seconds {} nanos {} is not a valid time after 1970", t.seconds, t.nanos),
                ));
            }
            t
        }
    };
    let base_from_camera = msg
        .base_from_camera
        .as_ref()
        .map(|t| convert::decode_transform(t, &format!("{name}.base_from_camera")))
        .transpose()?;
    let payload = match (&msg.depth, &msg.cloud) {
        (Some(depth), _) => {
            let info = msg
                .camera_info
                .as_ref()
                .ok_or_else(|| ConversionError::new(format!("{name}.camera_info"), "is required with a depth image"))?;
            let intrinsics = convert::decode_intrinsics(info, &format!("{name}.camera_info"))?;
            let depth_img = convert::decode_depth(depth, &format!("{name}.depth"))?;
            if depth_img.width != intrinsics.width || depth_img.height != intrinsics.height {
                return Err(ConversionError::new(
                    format!("{name}.depth.width"),
                    format!(
                        "depth is {}x{} but camera_info is {}x{}",
                        depth_img.width, depth_img.height, intrinsics.width, intrinsics.height
                    ),
                ));
            }
            let rgb = msg
                .color
                .as_ref()
                .map(|c| decode_color(c, depth_img.width, depth_img.height, &format!("{name}.color")))
                .transpose()?;
            Payload::Rgbd { intrinsics, depth_is_mm: depth.encoding == "16UC1", depth: depth_img, rgb, labels: None }
        }
        (None, Some(cloud)) => {
            let decoded = convert::decode_cloud(cloud, &format!("{name}.cloud"))?;
            let rgb = decode_cloud_rgb(cloud, &format!("{name}.cloud"))?;
            Payload::Cloud { cloud: decoded.cloud, rgb }
        }
        (None, None) => {
            return Err(ConversionError::new(
                format!("{name}.depth"),
                "a frame needs a depth image (with camera_info) or a cloud",
            ));
        }
    };
    Ok(Frame { id: 0, timestamp, source, sequence: msg.sequence, payload, base_from_camera, truth: None })
}

/// Decode a colour image to rgb8 of exactly `width` x `height`.
fn decode_color(img: &Image, width: u32, height: u32, name: &str) -> Result<Vec<u8>> {
    // (bytes per pixel, index of r, g, b)
    let (bpp, order): (usize, [usize; 3]) = match img.encoding.as_str() {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        other => {
            return Err(ConversionError::new(
                format!("{name}.encoding"),
                format!("{other:?} is not supported; expected \"rgb8\", \"bgr8\", \"rgba8\" or \"bgra8\""),
            ));
        }
    };
    if img.width != width || img.height != height {
        return Err(ConversionError::new(
            format!("{name}.width"),
            format!("colour is {}x{} but depth is {width}x{height} (colour must be registered)", img.width, img.height),
        ));
    }
    let min_step = width as u64 * bpp as u64;
    if (img.step as u64) < min_step {
        return Err(ConversionError::new(
            format!("{name}.step"),
            format!("{} is less than width {width} x {bpp} bytes", img.step),
        ));
    }
    let expected = img.step as u64 * height as u64;
    if img.data.len() as u64 != expected {
        return Err(ConversionError::new(
            format!("{name}.data"),
            format!("{} bytes, expected step {} x height {height} = {expected}", img.data.len(), img.step),
        ));
    }
    let w = width as usize;
    let mut rgb = Vec::with_capacity(w * height as usize * 3);
    for row in img.data.chunks_exact(img.step as usize) {
        for px in row[..w * bpp].chunks_exact(bpp) {
            rgb.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
        }
    }
    Ok(rgb)
}

/// Per-point colour of a pushed cloud from an "rgb" or "rgba" field (PCL's
/// packed 0x00RRGGBB, as UINT32 or as the bits of a FLOAT32), if it has one.
fn decode_cloud_rgb(msg: &PointCloud2, name: &str) -> Result<Option<Vec<[u8; 3]>>> {
    let Some((i, field)) = msg.fields.iter().enumerate().find(|(_, f)| f.name == "rgb" || f.name == "rgba") else {
        return Ok(None);
    };
    let dt = field.datatype;
    if dt != PointFieldDatatype::Uint32 as i32 && dt != PointFieldDatatype::Float32 as i32 {
        return Err(ConversionError::new(
            format!("{name}.fields[{i}].datatype"),
            "a colour field must be UINT32 or FLOAT32 (packed 0x00RRGGBB)",
        ));
    }
    let off = field.offset as usize;
    if off + 4 > msg.point_step as usize {
        return Err(ConversionError::new(
            format!("{name}.fields[{i}].offset"),
            format!("offset {off} + 4 bytes lies outside point_step {}", msg.point_step),
        ));
    }
    // decode_cloud already checked the data length against the layout.
    let (w, step, row_step) = (msg.width as usize, msg.point_step as usize, msg.row_step as usize);
    let mut out = Vec::with_capacity(w * msg.height as usize);
    for row in msg.data.chunks_exact(row_step).take(msg.height as usize) {
        for p in 0..w {
            let b = &row[p * step + off..p * step + off + 4];
            let v = if msg.is_bigendian {
                u32::from_be_bytes([b[0], b[1], b[2], b[3]])
            } else {
                u32::from_le_bytes([b[0], b[1], b[2], b[3]])
            };
            out.push([(v >> 16) as u8, (v >> 8) as u8, v as u8]);
        }
    }
    Ok(Some(out))
}

/// Depth as an `Image`: 16UC1 millimetres when that is lossless, else 32FC1.
pub fn encode_depth(frame: &Frame, depth: &surrogate_compute::DepthImage, depth_is_mm: bool) -> Image {
    let (encoding, bpp, data): (&str, u32, Vec<u8>) = if depth_is_mm {
        let mut data = Vec::with_capacity(depth.depth_m.len() * 2);
        for &z in &depth.depth_m {
            let mm = if z.is_finite() && z > 0.0 { (z as f64 * 1000.0).round().min(65535.0) as u16 } else { 0 };
            data.extend_from_slice(&mm.to_le_bytes());
        }
        ("16UC1", 2, data)
    } else {
        ("32FC1", 4, depth.depth_m.iter().flat_map(|z| z.to_le_bytes()).collect())
    };
    encode_image(frame, depth.width, depth.height, encoding, bpp, data)
}

fn encode_image(frame: &Frame, width: u32, height: u32, encoding: &str, bpp: u32, data: Vec<u8>) -> Image {
    convert::encode_image(CAMERA_FRAME_ID, Some(frame.timestamp), width, height, encoding, bpp, data)
}

/// The frame's header fields (id, time, source, pose, truth if asked).
pub fn frame_header(frame: &Frame, include_truth: bool) -> RgbdFrame {
    RgbdFrame {
        frame_id: frame.id,
        timestamp: Some(frame.timestamp),
        source: frame.source.to_string(),
        sequence: frame.sequence,
        base_from_camera: frame.base_from_camera.as_ref().map(convert::encode_transform),
        truth: if include_truth { frame.truth.as_deref().map(encode_truth) } else { None },
        ..RgbdFrame::default()
    }
}

/// The IMAGES view: depth, colour and labels as stored (cloud frames: the
/// cloud).
pub fn encode_images(frame: &Frame, view: &pb::FrameView) -> RgbdFrame {
    let mut msg = frame_header(frame, view.include_truth);
    match &frame.payload {
        Payload::Rgbd { intrinsics, depth, depth_is_mm, rgb, labels } => {
            msg.camera_info = Some(convert::encode_intrinsics(intrinsics, CAMERA_FRAME_ID));
            msg.depth = Some(encode_depth(frame, depth, *depth_is_mm));
            if !view.omit_color {
                msg.color = rgb.as_ref().map(|c| encode_image(frame, depth.width, depth.height, "rgb8", 3, c.clone()));
            }
            if view.include_labels {
                msg.labels = labels.as_ref().map(|l| {
                    let data = l.iter().flat_map(|v| v.to_le_bytes()).collect();
                    encode_image(frame, depth.width, depth.height, "mono16", 2, data)
                });
            }
        }
        Payload::Cloud { cloud, rgb } => {
            let rgb = if view.omit_color { None } else { rgb.as_deref() };
            msg.cloud = Some(encode_cloud_rgb(cloud.width, cloud.height, &cloud.points, rgb, frame));
        }
    }
    msg
}

/// x, y, z float32 and, with colour, "rgb" uint32 0x00RRGGBB (point_step 16).
pub fn encode_cloud_rgb(
    width: u32,
    height: u32,
    points: &[CloudPoint],
    rgb: Option<&[[u8; 3]]>,
    frame: &Frame,
) -> PointCloud2 {
    let Some(rgb) = rgb else {
        return convert::encode_points(width, height, points, CAMERA_FRAME_ID, Some(frame.timestamp));
    };
    let mut data = Vec::with_capacity(points.len() * 16);
    let mut dense = true;
    for (p, c) in points.iter().zip(rgb) {
        dense &= p.iter().all(|v| v.is_finite());
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let packed = (c[0] as u32) << 16 | (c[1] as u32) << 8 | c[2] as u32;
        data.extend_from_slice(&packed.to_le_bytes());
    }
    let field = |name: &str, offset: u32, dt: PointFieldDatatype| PointField {
        name: name.into(),
        offset,
        datatype: dt as i32,
        count: 1,
    };
    PointCloud2 {
        timestamp: Some(frame.timestamp),
        frame_id: CAMERA_FRAME_ID.into(),
        height,
        width,
        fields: vec![
            field("x", 0, PointFieldDatatype::Float32),
            field("y", 4, PointFieldDatatype::Float32),
            field("z", 8, PointFieldDatatype::Float32),
            field("rgb", 12, PointFieldDatatype::Uint32),
        ],
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * width,
        data: Bytes::from(data),
        is_dense: dense,
    }
}

/// An rgb8 image's pixels as per-point colours.
pub fn rgb_pixels(rgb: &[u8]) -> Vec<[u8; 3]> {
    rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Mean colour of the points that fell into each voxel centroid's voxel
/// (PCL's voxel semantics, so the centroid lies in the voxel it averages).
pub fn rgb_per_voxel(points: &[CloudPoint], rgb: &[[u8; 3]], centroids: &[CloudPoint], leaf_m: f32) -> Vec<[u8; 3]> {
    use std::collections::HashMap;
    let inv = 1.0 / leaf_m;
    let mut sums: HashMap<[i32; 3], [u32; 4]> = HashMap::with_capacity(centroids.len());
    for (p, c) in points.iter().zip(rgb) {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let e = sums.entry(surrogate_compute::voxel::voxel_of(p, inv)).or_default();
        e[0] += c[0] as u32;
        e[1] += c[1] as u32;
        e[2] += c[2] as u32;
        e[3] += 1;
    }
    centroids
        .iter()
        .map(|c| match sums.get(&surrogate_compute::voxel::voxel_of(c, inv)) {
            Some(s) if s[3] > 0 => [(s[0] / s[3]) as u8, (s[1] / s[3]) as u8, (s[2] / s[3]) as u8],
            // A centroid rounded onto a voxel boundary: grey rather than a guess.
            _ => [128, 128, 128],
        })
        .collect()
}

pub fn mechanism_kind(kind: surrogate_sim::MechanismKind) -> PbMechanismKind {
    use surrogate_sim::MechanismKind as K;
    match kind {
        K::Lever => PbMechanismKind::Lever,
        K::ValveWheel => PbMechanismKind::ValveWheel,
        K::SteeringWheel => PbMechanismKind::SteeringWheel,
        K::BoxFlap => PbMechanismKind::BoxFlap,
        K::Drawer => PbMechanismKind::Drawer,
        K::SodaBox => PbMechanismKind::SodaBox,
        K::Faucet => PbMechanismKind::Faucet,
    }
}

pub fn joint_kind(kind: surrogate_sim::JointKind) -> PbJointKind {
    match kind {
        surrogate_sim::JointKind::Revolute => PbJointKind::Revolute,
        surrogate_sim::JointKind::Prismatic => PbJointKind::Prismatic,
    }
}

pub fn encode_mechanism(m: &surrogate_sim::MechanismTruth) -> pb::MechanismState {
    pb::MechanismState {
        name: m.name.clone(),
        kind: mechanism_kind(m.kind) as i32,
        joint_kind: joint_kind(m.joint_kind) as i32,
        joint_value: m.joint_value,
        lower: m.lower,
        upper: m.upper,
        base_from_moving: Some(convert::encode_transform(&m.base_from_moving.to_isometry())),
        axis_origin_in_base: Some(m.axis_origin_in_base.into()),
        axis_direction_in_base: Some(m.axis_direction_in_base.into()),
    }
}

pub fn encode_truth(t: &surrogate_sim::FrameTruth) -> pb::SimTruth {
    pb::SimTruth {
        frame_index: t.frame_index,
        time_s: t.time_s,
        mechanisms: t.mechanisms.iter().map(encode_mechanism).collect(),
    }
}

/// A point as the wire's float32 clouds carry it.
pub fn wire_point(p: &nalgebra::Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}
