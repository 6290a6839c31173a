//! Plain data types shared by both backends. Units are SI (metres, radians);
//! points are in the frame of the sensor that produced them unless a name
//! says otherwise.

use crate::error::{ComputeError, Result};

/// A 3D point of a cloud, metres. `f32` like the sensor data and the GPU buffers (named apart
/// from nalgebra's `Point3`, which the geometry code uses in `f64`).
pub type CloudPoint = [f32; 3];

pub use surrogate_types::Intrinsics;

/// Rejects intrinsics the kernels cannot use: an empty or huge image, a non-finite or
/// non-positive focal length, a non-finite principal point. Field names are `CameraInfo`'s.
pub fn check_intrinsics(k: &Intrinsics) -> Result<()> {
    if k.width == 0 || k.height == 0 {
        return Err(ComputeError::invalid("camera_info.width", "image size is zero"));
    }
    if k.width > 16384 || k.height > 16384 {
        return Err(ComputeError::invalid(
            "camera_info.width",
            format!("image size {}x{} exceeds 16384", k.width, k.height),
        ));
    }
    for (field, v) in [("camera_info.k[0] (fx)", k.fx), ("camera_info.k[4] (fy)", k.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(ComputeError::invalid(field, format!("focal length {v} must be finite and > 0")));
        }
    }
    for (field, v) in [("camera_info.k[2] (cx)", k.cx), ("camera_info.k[5] (cy)", k.cy)] {
        if !v.is_finite() {
            return Err(ComputeError::invalid(field, "principal point must be finite"));
        }
    }
    Ok(())
}

/// The one conversion of raw integer depth (e.g. millimetres, or TUM's
/// 1/5000 m) to metres: 0 means no depth (NaN). Dividing in f64 and rounding
/// once makes it exact to the f32, so the same depth read as millimetres or
/// as TUM units, or re-encoded, gives the same bits (recordings replay
/// bit-identically).
pub fn metres_from_raw_depth(raw: u16, units_per_metre: f64) -> f32 {
    if raw == 0 { f32::NAN } else { (raw as f64 / units_per_metre) as f32 }
}

/// A depth image in metres along the optical axis (REP 118 `32FC1`).
/// Zero, negative and non-finite values mean "no depth".
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub depth_m: Vec<f32>,
}

impl DepthImage {
    /// From raw `16UC1` millimetres (0 = invalid).
    pub fn from_millimetres(width: u32, height: u32, depth_mm: &[u16]) -> Self {
        let depth_m = depth_mm.iter().map(|&d| metres_from_raw_depth(d, 1000.0)).collect();
        Self { width, height, depth_m }
    }

    pub fn validate_against(&self, k: &Intrinsics) -> Result<()> {
        check_intrinsics(k)?;
        if self.width != k.width || self.height != k.height {
            return Err(ComputeError::invalid(
                "depth.width",
                format!("depth image is {}x{} but camera_info is {}x{}", self.width, self.height, k.width, k.height),
            ));
        }
        if self.depth_m.len() != k.pixel_count() {
            return Err(ComputeError::invalid(
                "depth.data",
                format!("{} depth values for {} pixels", self.depth_m.len(), k.pixel_count()),
            ));
        }
        Ok(())
    }
}

/// A binary edge mask (non-zero = edge pixel), e.g. the output of Canny.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeMask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// An edge pixel lifted into 3D, with the pixel it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgePoint {
    pub point: CloudPoint,
    pub u: u32,
    pub v: u32,
}

/// A point cloud. `height > 1` means organised: `points[v * width + u]`
/// belongs to pixel (u, v) and invalid pixels hold NaN, so the grid survives.
/// `height == 1` means unorganised.
#[derive(Debug, Clone, PartialEq)]
pub struct Cloud {
    pub width: u32,
    pub height: u32,
    pub points: Vec<CloudPoint>,
}

impl Cloud {
    pub fn unorganized(points: Vec<CloudPoint>) -> Self {
        Self { width: points.len() as u32, height: 1, points }
    }

    pub fn is_organized(&self) -> bool {
        self.height > 1
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Points with all three coordinates finite.
    pub fn finite_points(&self) -> Vec<CloudPoint> {
        self.points.iter().copied().filter(is_finite).collect()
    }

    pub fn validate(&self, field: &'static str) -> Result<()> {
        if self.width as usize * self.height as usize != self.points.len() {
            return Err(ComputeError::invalid(
                field,
                format!("width {} x height {} != {} points", self.width, self.height, self.points.len()),
            ));
        }
        Ok(())
    }
}

pub fn is_finite(p: &CloudPoint) -> bool {
    p[0].is_finite() && p[1].is_finite() && p[2].is_finite()
}

/// A circle in 3D: centre, unit normal of its plane, radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle3 {
    pub center: CloudPoint,
    pub normal: CloudPoint,
    pub radius_m: f32,
}

/// A plane `n . p + d = 0` with unit `n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: [f64; 3],
    pub d: f64,
}

impl Plane {
    pub fn distance(&self, p: &CloudPoint) -> f64 {
        self.normal[0] * p[0] as f64 + self.normal[1] * p[1] as f64 + self.normal[2] * p[2] as f64 + self.d
    }

    pub fn as_f32(&self) -> [f32; 4] {
        [self.normal[0] as f32, self.normal[1] as f32, self.normal[2] as f32, self.d as f32]
    }
}

/// Reject points with a NaN in one or two coordinates (only all-NaN marks an
/// invalid pixel) and coordinates too large to be a real measurement.
pub fn validate_points(points: &[CloudPoint], field: &'static str, allow_invalid: bool) -> Result<()> {
    for (i, p) in points.iter().enumerate() {
        let finite = is_finite(p);
        if !finite {
            let all_nan = p.iter().all(|c| c.is_nan());
            if !(allow_invalid && all_nan) {
                return Err(ComputeError::invalid(field, format!("point {i} has a non-finite coordinate {p:?}")));
            }
        } else if p.iter().any(|c| c.abs() > MAX_COORD_M) {
            return Err(ComputeError::invalid(field, format!("point {i} {p:?} lies beyond {MAX_COORD_M} m")));
        }
    }
    Ok(())
}

/// No sensor we serve measures beyond this; larger values are corrupt data.
pub const MAX_COORD_M: f32 = 1.0e4;
