//! Seeded synthetic edges for tests and benchmarks: circle arcs and straight edges in 3D,
//! rasterised through a pinhole camera into edge pixels, as the Canny + edge-projection path
//! would deliver them (one pixel per image location, its 3D point on the pixel's ray).

use std::f64::consts::TAU;

use nalgebra::{Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

use super::chains::EdgePixel;

/// A seeded generator: the same seed gives the same data on every platform.
pub fn rng(seed: u64) -> Pcg64 {
    use rand::SeedableRng;
    Pcg64::seed_from_u64(seed)
}

/// An ideal pinhole camera, optical frame (x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Default for PinholeCamera {
    /// The Kinect's nominal 640x480 intrinsics.
    fn default() -> Self {
        Self { fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480 }
    }
}

impl PinholeCamera {
    /// Pixel coordinates of a point in front of the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p.z > 1e-6).then(|| Vector2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The 3D point at depth `z_m` on the ray through pixel (u, v).
    pub fn unproject(&self, u: f64, v: f64, z_m: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx * z_m, (v - self.cy) / self.fy * z_m, z_m)
    }
}

/// A circle arc in 3D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcSpec {
    pub center_m: Vector3<f64>,
    /// Unit axis (normal of the circle's plane).
    pub axis: Vector3<f64>,
    pub radius_m: f64,
    pub start_rad: f64,
    pub span_rad: f64,
}

impl ArcSpec {
    /// Orthonormal in-plane axes, right-handed with `axis`.
    pub fn basis(&self) -> [Vector3<f64>; 2] {
        let a = self.axis.normalize();
        let helper = if a.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let e0 = a.cross(&helper).normalize();
        [e0, a.cross(&e0)]
    }

    /// The point at parameter `t` in [0, 1] along the arc.
    pub fn point_at(&self, t: f64) -> Vector3<f64> {
        let [e0, e1] = self.basis();
        let angle = self.start_rad + self.span_rad * t;
        self.center_m + self.radius_m * (angle.cos() * e0 + angle.sin() * e1)
    }
}

/// Isotropic Gaussian noise of standard deviation `std_m`.
fn jitter(rng: &mut impl Rng, std_m: f64) -> Vector3<f64> {
    if std_m <= 0.0 {
        return Vector3::zeros();
    }
    let mut draw = || -> f64 { StandardNormal.sample(rng) };
    Vector3::new(draw(), draw(), draw()) * std_m
}

/// `n` points evenly spaced along the arc, each with isotropic noise.
pub fn arc_points(spec: &ArcSpec, n: usize, noise_std_m: f64, rng: &mut impl Rng) -> Vec<Vector3<f64>> {
    let denominator = if spec.span_rad >= TAU - 1e-12 { n } else { n.saturating_sub(1).max(1) };
    (0..n).map(|i| spec.point_at(i as f64 / denominator as f64) + jitter(rng, noise_std_m)).collect()
}

/// 2D points on a circle arc with isotropic noise (for the 2D fit tests).
pub fn arc_points_2d(
    center_m: Vector2<f64>,
    radius_m: f64,
    start_rad: f64,
    span_rad: f64,
    n: usize,
    noise_std_m: f64,
    rng: &mut impl Rng,
) -> Vec<Vector2<f64>> {
    let denominator = if span_rad >= TAU - 1e-12 { n } else { n.saturating_sub(1).max(1) };
    (0..n)
        .map(|i| {
            let angle = start_rad + span_rad * i as f64 / denominator as f64;
            let noise = if noise_std_m > 0.0 {
                let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
                Vector2::new(a, b) * noise_std_m
            } else {
                Vector2::zeros()
            };
            center_m + radius_m * Vector2::new(angle.cos(), angle.sin()) + noise
        })
        .collect()
}

/// Rasterises a 3D curve `curve(t)`, t in [0, 1], into edge pixels: the curve is sampled finely
/// (several samples per pixel), each newly entered pixel becomes one edge pixel whose 3D point
/// lies on the pixel centre's ray at the curve's depth (so pixel quantisation is included, as
/// in the real projection kernel), plus isotropic noise. Pixels outside the image are skipped.
pub fn curve_edge_pixels(
    camera: &PinholeCamera,
    curve: impl Fn(f64) -> Vector3<f64>,
    noise_std_m: f64,
    rng: &mut impl Rng,
) -> Vec<EdgePixel> {
    // Estimate the curve's image length to choose the sampling density.
    const COARSE: usize = 256;
    let mut length_px = 0.0;
    let mut previous: Option<Vector2<f64>> = None;
    for i in 0..=COARSE {
        let q = camera.project(&curve(i as f64 / COARSE as f64));
        if let (Some(a), Some(b)) = (previous, q) {
            length_px += (b - a).norm();
        }
        previous = q;
    }
    let samples = ((length_px * 8.0).ceil() as usize).max(2);
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for i in 0..=samples {
        let p = curve(i as f64 / samples as f64);
        let Some(q) = camera.project(&p) else { continue };
        let (u, v) = (q.x.round(), q.y.round());
        if u < 0.0 || v < 0.0 || u >= camera.width as f64 || v >= camera.height as f64 {
            continue;
        }
        let (u, v) = (u as u32, v as u32);
        if !seen.insert((u, v)) {
            continue;
        }
        let point = camera.unproject(u as f64, v as f64, p.z) + jitter(rng, noise_std_m);
        out.push(EdgePixel { u, v, point_in_camera_m: [point.x as f32, point.y as f32, point.z as f32] });
    }
    out
}

/// Edge pixels of a circle arc.
pub fn arc_edge_pixels(camera: &PinholeCamera, spec: &ArcSpec, noise_std_m: f64, rng: &mut impl Rng) -> Vec<EdgePixel> {
    curve_edge_pixels(camera, |t| spec.point_at(t), noise_std_m, rng)
}

/// Edge pixels of a straight 3D edge from `start_m` to `end_m`.
pub fn line_edge_pixels(
    camera: &PinholeCamera,
    start_m: Vector3<f64>,
    end_m: Vector3<f64>,
    noise_std_m: f64,
    rng: &mut impl Rng,
) -> Vec<EdgePixel> {
    curve_edge_pixels(camera, |t| start_m + (end_m - start_m) * t, noise_std_m, rng)
}

/// Noisy points on a straight 3D edge (no camera), evenly spaced.
pub fn line_points(
    start_m: Vector3<f64>,
    end_m: Vector3<f64>,
    n: usize,
    noise_std_m: f64,
    rng: &mut impl Rng,
) -> Vec<Vector3<f64>> {
    let denominator = n.saturating_sub(1).max(1) as f64;
    (0..n).map(|i| start_m + (end_m - start_m) * (i as f64 / denominator) + jitter(rng, noise_std_m)).collect()
}

/// A planar rectangle sampled on a grid of `spacing_m`: `center_m + a axis_u + b axis_v` with
/// |a| <= half_u_m, |b| <= half_v_m, plus noise (a segment's points).
pub fn rectangle_points(
    center_m: Vector3<f64>,
    axis_u: Vector3<f64>,
    axis_v: Vector3<f64>,
    half_extents_m: [f64; 2],
    spacing_m: f64,
    noise_std_m: f64,
    rng: &mut impl Rng,
) -> Vec<Vector3<f64>> {
    let (u, v) = (axis_u.normalize(), axis_v.normalize());
    let steps = |half: f64| (2.0 * half / spacing_m).floor().max(1.0) as usize;
    let (nu, nv) = (steps(half_extents_m[0]), steps(half_extents_m[1]));
    let mut out = Vec::with_capacity((nu + 1) * (nv + 1));
    for i in 0..=nu {
        for j in 0..=nv {
            let a = -half_extents_m[0] + 2.0 * half_extents_m[0] * i as f64 / nu as f64;
            let b = -half_extents_m[1] + 2.0 * half_extents_m[1] * j as f64 / nv as f64;
            out.push(center_m + a * u + b * v + jitter(rng, noise_std_m));
        }
    }
    out
}

/// A uniformly random unit vector within `max_angle_rad` of `mean` (uniform on the cap).
pub fn random_direction_near(mean: &Vector3<f64>, max_angle_rad: f64, rng: &mut impl Rng) -> Vector3<f64> {
    let m = mean.normalize();
    let helper = if m.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e0 = m.cross(&helper).normalize();
    let e1 = m.cross(&e0);
    let cos_min = max_angle_rad.cos();
    let cos_t: f64 = rng.random_range(cos_min..=1.0);
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi: f64 = rng.random_range(0.0..TAU);
    (m * cos_t + sin_t * (phi.cos() * e0 + phi.sin() * e1)).normalize()
}
