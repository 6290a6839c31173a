//! RANSAC for planes and 3D circles. Hypotheses are drawn here from a seeded
//! generator, so both backends score exactly the same set; the backend scores
//! all of them against all points in one pass; the winner is refit by least
//! squares here.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::backend::Kernels;
use crate::error::{ComputeError, Result};
use crate::types::{Circle3, CloudPoint, Plane, is_finite};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    pub distance_threshold_m: f32,
    /// Hypotheses scored (all of them: no early exit, so runs are comparable).
    pub hypotheses: u32,
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self { distance_threshold_m: 0.01, hypotheses: 1000, seed: 0 }
    }
}

/// Upper bound on hypotheses per call: keeps one request's work bounded.
pub const MAX_HYPOTHESES: u32 = 100_000;

/// Upper bound on point-hypothesis tests per call (seconds of work on the
/// CPU backend): a kernel cannot be cancelled once started, so absurd
/// requests are refused up front.
pub const MAX_SCORING_WORK: u64 = 20_000_000_000;

fn validate_work(hypotheses: u32, points: usize) -> Result<()> {
    let work = hypotheses as u64 * points as u64;
    if work > MAX_SCORING_WORK {
        return Err(ComputeError::invalid(
            "hypotheses",
            format!("{hypotheses} hypotheses x {points} points exceeds {MAX_SCORING_WORK} point tests"),
        ));
    }
    Ok(())
}

impl RansacParams {
    pub fn validate(&self) -> Result<()> {
        let t = self.distance_threshold_m;
        if !(t.is_finite() && t > 0.0 && t <= 1.0) {
            return Err(ComputeError::invalid("distance_threshold_m", format!("{t} must be in (0, 1] m")));
        }
        if !(1..=MAX_HYPOTHESES).contains(&self.hypotheses) {
            return Err(ComputeError::invalid(
                "hypotheses",
                format!("{} is outside 1..={MAX_HYPOTHESES}", self.hypotheses),
            ));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// Least-squares plane of the winning hypothesis' inliers, normal facing
    /// the origin (the sensor) so `d >= 0`.
    pub plane: Plane,
    /// Indices (into the input) of the points within the threshold of `plane`.
    pub inliers: Vec<u32>,
    /// Inliers of the winning hypothesis before the refit.
    pub hypothesis_inliers: u32,
    pub hypotheses_scored: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CircleFit {
    pub circle: Circle3,
    pub inliers: Vec<u32>,
    pub hypothesis_inliers: u32,
    pub hypotheses_scored: u32,
}

fn finite_indices(points: &[CloudPoint]) -> Vec<u32> {
    (0..points.len() as u32).filter(|&i| is_finite(&points[i as usize])).collect()
}

fn v3(p: &CloudPoint) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Three distinct finite points, not collinear; `None` when the cloud cannot
/// give one in a bounded number of draws.
fn draw_triple(rng: &mut Pcg64, points: &[CloudPoint], finite: &[u32]) -> Option<[Vector3<f64>; 3]> {
    for _ in 0..100 {
        let i = finite[rng.random_range(0..finite.len())];
        let j = finite[rng.random_range(0..finite.len())];
        let k = finite[rng.random_range(0..finite.len())];
        if i == j || j == k || i == k {
            continue;
        }
        let (a, b, c) = (v3(&points[i as usize]), v3(&points[j as usize]), v3(&points[k as usize]));
        let area2 = (b - a).cross(&(c - a)).norm();
        let scale = (b - a).norm().max((c - a).norm());
        if area2 > 1e-9 * scale * scale && area2 > 1e-15 {
            return Some([a, b, c]);
        }
    }
    None
}

/// The plane hypotheses a seed gives for a cloud (shared by both backends).
pub fn plane_hypotheses(points: &[CloudPoint], params: &RansacParams) -> Vec<[f32; 4]> {
    let finite = finite_indices(points);
    if finite.len() < 3 {
        return Vec::new();
    }
    let mut rng = Pcg64::seed_from_u64(params.seed);
    let mut out = Vec::with_capacity(params.hypotheses as usize);
    for _ in 0..params.hypotheses {
        let Some([a, b, c]) = draw_triple(&mut rng, points, &finite) else {
            break;
        };
        let n = (b - a).cross(&(c - a)).normalize();
        let d = -n.dot(&a);
        out.push([n.x as f32, n.y as f32, n.z as f32, d as f32]);
    }
    out
}

/// Least-squares plane through points (PCA), normal facing the origin.
pub fn refit_plane(points: &[CloudPoint], idx: &[u32]) -> Option<Plane> {
    if idx.len() < 3 {
        return None;
    }
    let mut mean = Vector3::zeros();
    for &i in idx {
        mean += v3(&points[i as usize]);
    }
    mean /= idx.len() as f64;
    let mut cov = Matrix3::zeros();
    for &i in idx {
        let d = v3(&points[i as usize]) - mean;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let mut n: Vector3<f64> = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
    let mut d = -n.dot(&mean);
    if d < 0.0 {
        n = -n;
        d = -d;
    }
    Some(Plane { normal: [n.x, n.y, n.z], d })
}

/// One dominant plane. `Ok(None)` when the cloud has fewer than three usable
/// points.
pub fn fit_plane(k: &dyn Kernels, points: &[CloudPoint], params: &RansacParams) -> Result<Option<PlaneFit>> {
    params.validate()?;
    crate::types::validate_points(points, "points", true)?;
    validate_work(params.hypotheses, points.len())?;
    let hyps = plane_hypotheses(points, params);
    if hyps.is_empty() {
        return Ok(None);
    }
    let counts = k.score_planes(points, &hyps, params.distance_threshold_m)?;
    let (best, &best_count) = counts
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0)))
        .ok_or_else(|| ComputeError::Gpu("no plane scores returned".into()))?;
    let h = hyps[best];
    let thr = params.distance_threshold_m as f64;
    let hyp_plane = Plane { normal: [h[0] as f64, h[1] as f64, h[2] as f64], d: h[3] as f64 };
    let hyp_inliers: Vec<u32> = inliers_of(points, |p| hyp_plane.distance(p).abs() <= thr);
    let Some(plane) = refit_plane(points, &hyp_inliers) else {
        return Ok(None);
    };
    let inliers = inliers_of(points, |p| plane.distance(p).abs() <= thr);
    Ok(Some(PlaneFit { plane, inliers, hypothesis_inliers: best_count, hypotheses_scored: hyps.len() as u32 }))
}

fn inliers_of(points: &[CloudPoint], keep: impl Fn(&CloudPoint) -> bool + Sync) -> Vec<u32> {
    use rayon::prelude::*;
    (0..points.len() as u32)
        .into_par_iter()
        .filter(|&i| {
            let p = &points[i as usize];
            is_finite(p) && keep(p)
        })
        .collect()
}

/// Extract up to `max_planes` planes one after another, removing each one's
/// inliers, stopping when the best plane has fewer than `min_inliers`.
/// Plane `i` uses seed `seed + i`.
pub fn fit_planes(
    k: &dyn Kernels,
    points: &[CloudPoint],
    params: &RansacParams,
    max_planes: u32,
    min_inliers: u32,
) -> Result<Vec<PlaneFit>> {
    params.validate()?;
    if !(1..=64).contains(&max_planes) {
        return Err(ComputeError::invalid("max_planes", format!("{max_planes} is outside 1..=64")));
    }
    crate::types::validate_points(points, "points", true)?;
    let mut remaining: Vec<u32> = finite_indices(points);
    let mut out = Vec::new();
    for i in 0..max_planes {
        if remaining.len() < 3 || remaining.len() < min_inliers as usize {
            break;
        }
        let subset: Vec<CloudPoint> = remaining.iter().map(|&j| points[j as usize]).collect();
        let p = RansacParams { seed: params.seed.wrapping_add(i as u64), ..*params };
        let Some(mut fit) = fit_plane(k, &subset, &p)? else {
            break;
        };
        if (fit.inliers.len() as u32) < min_inliers.max(3) {
            break;
        }
        let mut taken = vec![false; subset.len()];
        for &j in &fit.inliers {
            taken[j as usize] = true;
        }
        fit.inliers = fit.inliers.iter().map(|&j| remaining[j as usize]).collect();
        remaining = remaining.iter().zip(&taken).filter(|(_, t)| !**t).map(|(&j, _)| j).collect();
        out.push(fit);
    }
    Ok(out)
}

/// Radius limits and RANSAC settings for circles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleParams {
    pub ransac: RansacParams,
    pub min_radius_m: f32,
    pub max_radius_m: f32,
}

/// The circle through three points, if they are not collinear.
pub fn circle_through(a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let u = b - a;
    let v = c - a;
    let w = u.cross(&v);
    let w2 = w.norm_squared();
    if w2 < 1e-24 {
        return None;
    }
    let (uu, vv, uv) = (u.dot(&u), v.dot(&v), u.dot(&v));
    let alpha = vv * (uu - uv) / (2.0 * w2);
    let beta = uu * (vv - uv) / (2.0 * w2);
    let centre = a + u * alpha + v * beta;
    Some((centre, w / w2.sqrt(), (a - centre).norm()))
}

/// Distance from a point to a circle curve in 3D (the CPU twin of
/// `ransac_circles.wgsl`).
#[inline]
pub fn circle_distance(p: &CloudPoint, c: &Circle3) -> f32 {
    let d = [p[0] - c.center[0], p[1] - c.center[1], p[2] - c.center[2]];
    let h = d[0] * c.normal[0] + d[1] * c.normal[1] + d[2] * c.normal[2];
    let r = [d[0] - h * c.normal[0], d[1] - h * c.normal[1], d[2] - h * c.normal[2]];
    let rho = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let e = rho - c.radius_m;
    (e * e + h * h).sqrt()
}

pub fn circle_hypotheses(points: &[CloudPoint], params: &CircleParams) -> Vec<Circle3> {
    let finite = finite_indices(points);
    if finite.len() < 3 {
        return Vec::new();
    }
    let mut rng = Pcg64::seed_from_u64(params.ransac.seed);
    let mut out = Vec::with_capacity(params.ransac.hypotheses as usize);
    let mut draws = 0u64;
    // Draws outside the radius limits are retried, within a bound.
    while out.len() < params.ransac.hypotheses as usize && draws < params.ransac.hypotheses as u64 * 20 {
        draws += 1;
        let Some([a, b, c]) = draw_triple(&mut rng, points, &finite) else {
            break;
        };
        let Some((centre, normal, r)) = circle_through(a, b, c) else {
            continue;
        };
        if r < params.min_radius_m as f64 || r > params.max_radius_m as f64 {
            continue;
        }
        out.push(Circle3 {
            center: [centre.x as f32, centre.y as f32, centre.z as f32],
            normal: [normal.x as f32, normal.y as f32, normal.z as f32],
            radius_m: r as f32,
        });
    }
    out
}

/// Least-squares circle through inliers: the PCA plane, then an algebraic
/// (Kasa) fit in that plane refined by Gauss-Newton on the geometric distance.
pub fn refit_circle(points: &[CloudPoint], idx: &[u32]) -> Option<Circle3> {
    let plane = refit_plane(points, idx)?;
    let n = Vector3::from(plane.normal);
    let mut mean = Vector3::zeros();
    for &i in idx {
        mean += v3(&points[i as usize]);
    }
    mean /= idx.len() as f64;
    let e1 = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = (e1 - n * n.dot(&e1)).normalize();
    let e2 = n.cross(&e1);
    let pts: Vec<(f64, f64)> = idx
        .iter()
        .map(|&i| {
            let d = v3(&points[i as usize]) - mean;
            (d.dot(&e1), d.dot(&e2))
        })
        .collect();
    // Kasa: x² + y² + D x + E y + F = 0, linear least squares.
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    for &(x, y) in &pts {
        let row = Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb -= row * (x * x + y * y);
    }
    let sol = ata.lu().solve(&atb)?;
    let (mut a, mut b) = (-sol.x / 2.0, -sol.y / 2.0);
    let mut r = (a * a + b * b - sol.z).max(0.0).sqrt();
    for _ in 0..10 {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jtr = Vector3::<f64>::zeros();
        for &(x, y) in &pts {
            let dx = x - a;
            let dy = y - b;
            let rho = (dx * dx + dy * dy).sqrt().max(1e-12);
            let res = rho - r;
            let j = Vector3::new(-dx / rho, -dy / rho, -1.0);
            jtj += j * j.transpose();
            jtr += j * res;
        }
        let Some(step) = jtj.lu().solve(&(-jtr)) else {
            break;
        };
        a += step.x;
        b += step.y;
        r += step.z;
        if step.norm() < 1e-12 {
            break;
        }
    }
    if !(r.is_finite() && r > 0.0) {
        return None;
    }
    let c = mean + e1 * a + e2 * b;
    Some(Circle3 {
        center: [c.x as f32, c.y as f32, c.z as f32],
        normal: [n.x as f32, n.y as f32, n.z as f32],
        radius_m: r as f32,
    })
}

pub fn fit_circle(k: &dyn Kernels, points: &[CloudPoint], params: &CircleParams) -> Result<Option<CircleFit>> {
    params.ransac.validate()?;
    let (lo, hi) = (params.min_radius_m, params.max_radius_m);
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo && hi <= 10.0) {
        return Err(ComputeError::invalid(
            "max_radius_m",
            format!("radius limits [{lo}, {hi}] must satisfy 0 <= min < max <= 10 m"),
        ));
    }
    crate::types::validate_points(points, "points", true)?;
    validate_work(params.ransac.hypotheses, points.len())?;
    let hyps = circle_hypotheses(points, params);
    if hyps.is_empty() {
        return Ok(None);
    }
    let thr = params.ransac.distance_threshold_m;
    let counts = k.score_circles(points, &hyps, thr)?;
    let Some((best, &best_count)) = counts.iter().enumerate().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0))) else {
        return Ok(None);
    };
    let h = hyps[best];
    let hyp_inliers = inliers_of(points, |p| circle_distance(p, &h) <= thr);
    let circle = refit_circle(points, &hyp_inliers).unwrap_or(h);
    let inliers = inliers_of(points, |p| circle_distance(p, &circle) <= thr);
    Ok(Some(CircleFit { circle, inliers, hypothesis_inliers: best_count, hypotheses_scored: hyps.len() as u32 }))
}
