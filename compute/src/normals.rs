//! Surface normals: the per-pixel window kernel for organised clouds (with a
//! WGSL twin) and k-nearest-neighbour PCA for unorganised clouds (CPU, k-d tree).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::error::{ComputeError, Result};
use crate::types::{Cloud, Point3, is_finite};

/// Window normal estimation on an organised cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    /// Half width of the pixel window (2 means 5x5).
    pub window_radius_px: u32,
    /// Neighbours farther than this from the centre point are ignored, so a
    /// normal never mixes two surfaces across a depth jump.
    pub max_distance_m: f32,
    /// Fewer supporting points (centre included) leaves the normal NaN.
    pub min_neighbors: u32,
}

impl Default for NormalParams {
    fn default() -> Self {
        Self { window_radius_px: 3, max_distance_m: 0.03, min_neighbors: 6 }
    }
}

impl NormalParams {
    pub fn validate(&self) -> Result<()> {
        if !(1..=15).contains(&self.window_radius_px) {
            return Err(ComputeError::invalid(
                "normal_window_radius_px",
                format!("{} is outside 1..=15", self.window_radius_px),
            ));
        }
        if !(self.max_distance_m.is_finite() && self.max_distance_m > 0.0) {
            return Err(ComputeError::invalid(
                "normal_max_distance_m",
                format!("{} must be finite and > 0", self.max_distance_m),
            ));
        }
        if self.min_neighbors < 3 {
            return Err(ComputeError::invalid("normal_min_neighbors", "needs at least 3"));
        }
        Ok(())
    }
}

pub const NAN3: Point3 = [f32::NAN; 3];

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix given
/// as `[xx, xy, xz, yy, yz, zz]`, by the closed form (trigonometric
/// eigenvalues, then the largest cross product of two rows of A - λI). Written
/// in `f32` with the same operation order as `shaders/normals.wgsl`.
pub fn smallest_eigenvector(c: [f32; 6]) -> Option<Point3> {
    let [a00, a01, a02, a11, a12, a22] = c;
    let scale = c.iter().fold(0f32, |m, v| m.max(v.abs()));
    if !(scale > 0.0) || !scale.is_finite() {
        return None;
    }
    let (a00, a01, a02, a11, a12, a22) = (a00 / scale, a01 / scale, a02 / scale, a11 / scale, a12 / scale, a22 / scale);
    let q = (a00 + a11 + a22) / 3.0;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let b00 = a00 - q;
    let b11 = a11 - q;
    let b22 = a22 - q;
    let p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if !(p > 1e-12) {
        return None; // isotropic: no preferred direction
    }
    let det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02);
    let r = (det / (p * p * p) / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f32::consts::FRAC_PI_3).cos();
    let r0 = [a00 - lambda, a01, a02];
    let r1 = [a01, a11 - lambda, a12];
    let r2 = [a02, a12, a22 - lambda];
    let cands = [cross(r0, r1), cross(r0, r2), cross(r1, r2)];
    let mut best = cands[0];
    let mut best_n = dot(best, best);
    for c in &cands[1..] {
        let n = dot(*c, *c);
        if n > best_n {
            best = *c;
            best_n = n;
        }
    }
    if !(best_n > 1e-30) {
        return None;
    }
    let inv = 1.0 / best_n.sqrt();
    Some([best[0] * inv, best[1] * inv, best[2] * inv])
}

#[inline]
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The window normal at one pixel: the CPU twin of `normals.wgsl`'s
/// per-invocation body.
pub fn window_normal(cloud: &Cloud, u: u32, v: u32, params: &NormalParams) -> Point3 {
    let w = cloud.width as i64;
    let h = cloud.height as i64;
    let p = cloud.points[(v as i64 * w + u as i64) as usize];
    if !is_finite(&p) {
        return NAN3;
    }
    let r = params.window_radius_px as i64;
    let max_d2 = params.max_distance_m * params.max_distance_m;
    let mut n = 0u32;
    let mut s = [0f32; 3];
    let mut ss = [0f32; 6];
    // The window clamped to the image once, then row slices: the same points in the same
    // order as the WGSL twin's loop, without a bounds test per point.
    let (u0, u1) = ((u as i64 - r).max(0) as usize, (u as i64 + r).min(w - 1) as usize);
    let (v0, v1) = ((v as i64 - r).max(0) as usize, (v as i64 + r).min(h - 1) as usize);
    for vv in v0..=v1 {
        let row = &cloud.points[vv * w as usize + u0..=vv * w as usize + u1];
        for q in row {
            if !is_finite(q) {
                continue;
            }
            // Relative to the centre point: small numbers keep f32 exact enough.
            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            if dot(d, d) > max_d2 {
                continue;
            }
            n += 1;
            s[0] += d[0];
            s[1] += d[1];
            s[2] += d[2];
            ss[0] += d[0] * d[0];
            ss[1] += d[0] * d[1];
            ss[2] += d[0] * d[2];
            ss[3] += d[1] * d[1];
            ss[4] += d[1] * d[2];
            ss[5] += d[2] * d[2];
        }
    }
    if n < params.min_neighbors {
        return NAN3;
    }
    let inv = 1.0 / n as f32;
    let m = [s[0] * inv, s[1] * inv, s[2] * inv];
    let cov = [
        ss[0] * inv - m[0] * m[0],
        ss[1] * inv - m[0] * m[1],
        ss[2] * inv - m[0] * m[2],
        ss[3] * inv - m[1] * m[1],
        ss[4] * inv - m[1] * m[2],
        ss[5] * inv - m[2] * m[2],
    ];
    match smallest_eigenvector(cov) {
        Some(nrm) => orient_towards_origin(nrm, p),
        None => NAN3,
    }
}

/// Flip `n` so it faces the sensor at the origin of the cloud's frame.
#[inline]
pub fn orient_towards_origin(n: Point3, p: Point3) -> Point3 {
    if dot(n, p) > 0.0 { [-n[0], -n[1], -n[2]] } else { n }
}

/// Normals of an unorganised cloud by PCA of the `k` nearest neighbours,
/// oriented towards `viewpoint`. Runs on the CPU for both backends: it needs
/// a spatial index, not a pixel grid.
pub fn normals_knn(points: &[Point3], k: usize, viewpoint: Point3) -> Result<Vec<Point3>> {
    crate::types::validate_points(points, "points", true)?;
    if !(3..=256).contains(&k) {
        return Err(ComputeError::invalid("normal_k", format!("{k} is outside 3..=256")));
    }
    let idx: Vec<u32> = (0..points.len() as u32).filter(|&i| is_finite(&points[i as usize])).collect();
    let finite: Vec<Point3> = idx.iter().map(|&i| points[i as usize]).collect();
    if finite.len() < 3 {
        return Err(ComputeError::invalid("points", "fewer than 3 finite points"));
    }
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&finite);
    let k = k.min(finite.len());
    use rayon::prelude::*;
    Ok(points
        .par_iter()
        .map(|p| {
            if !is_finite(p) {
                return NAN3;
            }
            let nn = tree.nearest_n::<SquaredEuclidean>(
                p,
                std::num::NonZeroUsize::new(k).unwrap_or(std::num::NonZeroUsize::MIN),
            );
            let mut mean = Vector3::<f64>::zeros();
            for m in &nn {
                let q = finite[m.item as usize];
                mean += Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
            }
            mean /= nn.len() as f64;
            let mut cov = Matrix3::<f64>::zeros();
            for m in &nn {
                let q = finite[m.item as usize];
                let d = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) - mean;
                cov += d * d.transpose();
            }
            let eig = SymmetricEigen::new(cov);
            let i = eig.eigenvalues.imin();
            let n = eig.eigenvectors.column(i);
            let n = [n[0] as f32, n[1] as f32, n[2] as f32];
            let to_view = [viewpoint[0] - p[0], viewpoint[1] - p[1], viewpoint[2] - p[2]];
            if dot(n, to_view) < 0.0 { [-n[0], -n[1], -n[2]] } else { n }
        })
        .collect())
}
