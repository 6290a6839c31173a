//! The image the supervisor looks at, and where on it he finds the part.

use nalgebra::{Isometry3, Point3, Vector3};
use surrogate_proto::v1 as pb;

/// The image the supervisor looks at: labels, depth, camera.
pub(super) struct View {
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) labels: Vec<u16>,
    pub(super) depth_m: Vec<f32>,
    pub(super) k: [f64; 4],
    pub(super) base_from_camera: Isometry3<f64>,
}

impl View {
    pub(super) fn point_in_base(&self, u: u32, v: u32) -> Option<Point3<f64>> {
        let z = f64::from(*self.depth_m.get((v * self.width + u) as usize)?);
        if !(z.is_finite() && z > 0.0) {
            return None;
        }
        let [fx, fy, cx, cy] = self.k;
        let p = Point3::new((f64::from(u) - cx) * z / fx, (f64::from(v) - cy) * z / fy, z);
        Some(self.base_from_camera * p)
    }

    pub(super) fn pixel_of(&self, p_in_base: &Point3<f64>) -> Option<(u32, u32)> {
        let p = self.base_from_camera.inverse() * p_in_base;
        if p.z <= 0.0 {
            return None;
        }
        let [fx, fy, cx, cy] = self.k;
        let (u, v) = (fx * p.x / p.z + cx, fy * p.y / p.z + cy);
        (u >= 0.0 && v >= 0.0 && u < f64::from(self.width) && v < f64::from(self.height))
            .then(|| (u.round() as u32, v.round() as u32))
    }

    pub(super) fn label(&self, u: u32, v: u32) -> u16 {
        self.labels.get((v * self.width + u) as usize).copied().unwrap_or(0)
    }
}

pub(super) fn decode_mono16(img: &pb::Image) -> Vec<u16> {
    img.data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect()
}

pub(super) fn decode_depth(img: &pb::Image) -> Vec<f32> {
    match img.encoding.as_str() {
        "16UC1" => img.data.chunks_exact(2).map(|b| f32::from(u16::from_le_bytes([b[0], b[1]])) * 1e-3).collect(),
        _ => img.data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
    }
}

/// The part's visible point nearest `p` (where the supervisor clicks).
pub(super) fn nearest_part_point(view: &View, labels: &[u16], p: &Point3<f64>) -> Option<Point3<f64>> {
    let mut best: Option<(f64, Point3<f64>)> = None;
    for v in 0..view.height {
        for u in 0..view.width {
            if labels.contains(&view.label(u, v))
                && let Some(q) = view.point_in_base(u, v)
            {
                let d = (q - p).norm();
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, q));
                }
            }
        }
    }
    best.map(|b| b.1)
}

/// The 3D point at the middle of the part's pixels (the pixel nearest their mean).
pub(super) fn part_centre(view: &View, labels: &[u16]) -> Option<Point3<f64>> {
    let mut pts = Vec::new();
    for v in 0..view.height {
        for u in 0..view.width {
            if labels.contains(&view.label(u, v))
                && let Some(p) = view.point_in_base(u, v)
            {
                pts.push(p);
            }
        }
    }
    if pts.is_empty() {
        return None;
    }
    let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64;
    pts.into_iter().min_by(|a, b| (a.coords - mean).norm().total_cmp(&(b.coords - mean).norm()))
}
