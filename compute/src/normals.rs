//! Surface normals: the per-pixel window kernel for organised clouds (with a
//! WGSL twin) and k-nearest-neighbour PCA for unorganised clouds (CPU, k-d tree).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::error::{ComputeError, Result};
use crate::types::{Cloud, CloudPoint, is_finite};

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

pub const NAN3: CloudPoint = [f32::NAN; 3];

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix given
/// as `[xx, xy, xz, yy, yz, zz]`, by the closed form (trigonometric
/// eigenvalues, then the largest cross product of two rows of A - λI). Written
/// in `f32` with the same operation order as `shaders/normals.wgsl`.
pub fn smallest_eigenvector(c: [f32; 6]) -> Option<CloudPoint> {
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
pub fn window_normal(cloud: &Cloud, u: u32, v: u32, params: &NormalParams) -> CloudPoint {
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
    normal_from_sums(n, s, ss, p, params)
}

/// The normal from a window's sums (count, sum and sum of products of the offsets from the
/// centre `p`): shared by the per-pixel and the row kernels, so both give the same bits.
#[inline]
fn normal_from_sums(n: u32, s: [f32; 3], ss: [f32; 6], p: CloudPoint, params: &NormalParams) -> CloudPoint {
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

/// Pixels one row kernel call handles side by side.
const LANES: usize = 8;

/// An organised cloud's coordinates as three planes (x, y, z), for [`window_normals_row`].
#[derive(Debug)]
pub struct CloudPlanes {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

impl CloudPlanes {
    pub fn new(cloud: &Cloud) -> Self {
        Self {
            x: cloud.points.iter().map(|p| p[0]).collect(),
            y: cloud.points.iter().map(|p| p[1]).collect(),
            z: cloud.points.iter().map(|p| p[2]).collect(),
        }
    }
}

/// The window normals of row `v` of `cloud` into `out` (`cloud.width` of them), equal bit
/// for bit to [`window_normal`] at each pixel. Where the whole window lies inside the image,
/// [`LANES`] neighbouring pixels are summed side by side over `planes` (the compiler turns
/// those lanes into vector instructions); each lane adds the same offsets in the same order
/// as the per-pixel loop, skipping by selection instead of a branch. The image's border
/// pixels take the per-pixel loop.
pub fn window_normals_row(cloud: &Cloud, planes: &CloudPlanes, v: u32, params: &NormalParams, out: &mut [CloudPoint]) {
    let (w, h) = (cloud.width as usize, cloud.height as usize);
    let r = params.window_radius_px as usize;
    let v = v as usize;
    let (lo, hi) = if v >= r && v + r < h && w > 2 * r { (r, w - r) } else { (0, 0) };
    for u in (0..lo).chain(hi..w) {
        out[u] = window_normal(cloud, u as u32, v as u32, params);
    }
    let max_d2 = params.max_distance_m * params.max_distance_m;
    let mut u = lo;
    while u < hi {
        if u + LANES > hi {
            out[u] = window_normal(cloud, u as u32, v as u32, params);
            u += 1;
            continue;
        }
        let centre = v * w + u;
        let px: [f32; LANES] = std::array::from_fn(|l| planes.x[centre + l]);
        let py: [f32; LANES] = std::array::from_fn(|l| planes.y[centre + l]);
        let pz: [f32; LANES] = std::array::from_fn(|l| planes.z[centre + l]);
        let mut n = [0u32; LANES];
        let mut s = [[0f32; LANES]; 3];
        let mut ss = [[0f32; LANES]; 6];
        for vv in v - r..=v + r {
            for uu in u - r..=u + r {
                let at = vv * w + uu;
                let (qx, qy, qz) = (&planes.x[at..at + LANES], &planes.y[at..at + LANES], &planes.z[at..at + LANES]);
                for l in 0..LANES {
                    let d = [qx[l] - px[l], qy[l] - py[l], qz[l] - pz[l]];
                    let finite = qx[l].is_finite() & qy[l].is_finite() & qz[l].is_finite();
                    let take = finite & !(dot(d, d) > max_d2);
                    // A skipped offset becomes +0.0 (a NaN times 0 would not): adding it
                    // leaves every sum's bits as they were, since no sum is ever -0.0.
                    let keep = (take as u32).wrapping_neg();
                    let d = d.map(|x| f32::from_bits(x.to_bits() & keep));
                    n[l] += take as u32;
                    s[0][l] += d[0];
                    s[1][l] += d[1];
                    s[2][l] += d[2];
                    ss[0][l] += d[0] * d[0];
                    ss[1][l] += d[0] * d[1];
                    ss[2][l] += d[0] * d[2];
                    ss[3][l] += d[1] * d[1];
                    ss[4][l] += d[1] * d[2];
                    ss[5][l] += d[2] * d[2];
                }
            }
        }
        for l in 0..LANES {
            let p = [px[l], py[l], pz[l]];
            out[u + l] = if is_finite(&p) {
                let sums = [s[0][l], s[1][l], s[2][l]];
                let prods = [ss[0][l], ss[1][l], ss[2][l], ss[3][l], ss[4][l], ss[5][l]];
                normal_from_sums(n[l], sums, prods, p, params)
            } else {
                NAN3
            };
        }
        u += LANES;
    }
}

/// Flip `n` so it faces the sensor at the origin of the cloud's frame.
#[inline]
pub fn orient_towards_origin(n: CloudPoint, p: CloudPoint) -> CloudPoint {
    if dot(n, p) > 0.0 { [-n[0], -n[1], -n[2]] } else { n }
}

/// Normals of an unorganised cloud by PCA of the `k` nearest neighbours,
/// oriented towards `viewpoint`. Runs on the CPU for both backends: it needs
/// a spatial index, not a pixel grid.
pub fn normals_knn(points: &[CloudPoint], k: usize, viewpoint: CloudPoint) -> Result<Vec<CloudPoint>> {
    crate::types::validate_points(points, "points", true)?;
    if !(3..=256).contains(&k) {
        return Err(ComputeError::invalid("normal_k", format!("{k} is outside 3..=256")));
    }
    let idx: Vec<u32> = (0..points.len() as u32).filter(|&i| is_finite(&points[i as usize])).collect();
    let finite: Vec<CloudPoint> = idx.iter().map(|&i| points[i as usize]).collect();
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A noisy organised surface with a depth step, holes and a far background: the cases
    /// where the lanes' selections stand in for the per-pixel loop's branches.
    fn cloud(width: u32, height: u32, seed: u64) -> Cloud {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut points = Vec::new();
        for v in 0..height {
            for u in 0..width {
                let (x, y) = ((u as f32 - width as f32 / 2.0) * 0.002, (v as f32 - height as f32 / 2.0) * 0.002);
                let step = if u > width / 2 { 0.02 + 0.04 * (v % 3) as f32 } else { 0.0 };
                let z = 1.0 + 0.1 * x + 0.05 * y + step + 0.002 * next();
                let r = next();
                points.push(if r < 0.1 {
                    NAN3
                } else if r < 0.12 {
                    [x * 3.0, y * 3.0, 3.0]
                } else {
                    [x, y, z]
                });
            }
        }
        Cloud { width, height, points }
    }

    #[test]
    fn the_row_kernel_equals_the_per_pixel_loop_bit_for_bit() {
        for (width, height, radius, seed) in
            [(64, 40, 3, 1), (37, 23, 2, 2), (9, 9, 3, 3), (5, 12, 3, 4), (50, 31, 5, 5)]
        {
            let c = cloud(width, height, seed);
            let planes = CloudPlanes::new(&c);
            let params = NormalParams { window_radius_px: radius, max_distance_m: 0.03, min_neighbors: 6 };
            let mut row = vec![NAN3; width as usize];
            let (mut compared, mut finite) = (0, 0);
            for v in 0..height {
                window_normals_row(&c, &planes, v, &params, &mut row);
                for u in 0..width {
                    let want = window_normal(&c, u, v, &params);
                    let got = row[u as usize];
                    assert_eq!(
                        want.map(f32::to_bits),
                        got.map(f32::to_bits),
                        "{width}x{height} r {radius}: ({u}, {v})"
                    );
                    compared += 1;
                    finite += is_finite(&got) as usize;
                }
            }
            // Both kinds of result are compared, not only the holes.
            assert!(finite * 4 > compared, "{finite} of {compared} normals known");
        }
    }
}
