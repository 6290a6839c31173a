//! Circle fits on plane coordinates (metres).
//!
//! Four algebraic fits and one geometric refinement:
//! - [`fit_circle_mls`]: the thesis's "modified least squares" (Umbach & Jones 2003), closed form.
//!   Its centre is exactly Kasa's; its radius is the mean distance to that centre.
//! - [`fit_circle_kasa`]: Kasa (1976), minimises the algebraic distance `|p - c|^2 - r^2`.
//! - [`fit_circle_taubin`]: Taubin (1991), gradient-weighted algebraic fit, SVD form (Chernov).
//! - [`fit_circle_hyper`]: Al-Sharadqah & Chernov (2009), "Hyper": algebraic fit without
//!   essential (second-order) bias, SVD form.
//! - [`refine_circle_lm`]: geometric Levenberg-Marquardt on `sum (|p - c| - r)^2`.
//!
//! Kasa and MLS are biased towards small circles on short arcs (about 13 mm on a 60 degree arc
//! of R = 0.15 m with 2 mm noise: docs/design.md, Circle fits); Hyper or Taubin followed by LM
//! is the default.
//!
//! Every fit reports the geometric RMS residual and standard errors from the geometric Jacobian
//! at its own solution, `cov = sigma^2 (J^T J)^-1` with `sigma^2 = SSR / (n - 3)`, so that fits
//! are comparable whatever method produced them.

use nalgebra::{DMatrix, Matrix3, Matrix4, SymmetricEigen, Vector2, Vector3, Vector4};

use super::FitError;

/// Fewest points a circle fit accepts (three define a circle).
pub const MIN_CIRCLE_POINTS: usize = 3;

/// Which circle fit to run on the projected points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CircleMethod {
    /// The thesis's modified least squares (Umbach & Jones 2003), no refinement.
    ModifiedLeastSquares,
    /// Kasa's algebraic fit, no refinement.
    Kasa,
    /// Taubin's fit, no refinement.
    Taubin,
    /// Hyper fit, no refinement.
    Hyper,
    /// Taubin's fit refined by geometric Levenberg-Marquardt.
    TaubinLm,
    /// Hyper fit refined by geometric Levenberg-Marquardt (the default: best on short arcs).
    #[default]
    HyperLm,
}

impl CircleMethod {
    /// All methods, in declaration order (for reports and tests).
    pub const ALL: [CircleMethod; 6] = [
        CircleMethod::ModifiedLeastSquares,
        CircleMethod::Kasa,
        CircleMethod::Taubin,
        CircleMethod::Hyper,
        CircleMethod::TaubinLm,
        CircleMethod::HyperLm,
    ];

    /// A short stable name for logs and evidence.
    pub fn name(self) -> &'static str {
        match self {
            CircleMethod::ModifiedLeastSquares => "mls",
            CircleMethod::Kasa => "kasa",
            CircleMethod::Taubin => "taubin",
            CircleMethod::Hyper => "hyper",
            CircleMethod::TaubinLm => "taubin+lm",
            CircleMethod::HyperLm => "hyper+lm",
        }
    }
}

/// Standard errors of a circle's parameters (one sigma, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleStdError {
    pub center_x_m: f64,
    pub center_y_m: f64,
    pub radius_m: f64,
}

/// A circle fitted in 2D plane coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle2Fit {
    pub center_m: Vector2<f64>,
    pub radius_m: f64,
    /// RMS of the geometric residuals `|p - c| - r`.
    pub rms_m: f64,
    /// From the geometric Jacobian; infinite with exactly three points (no redundancy).
    pub std_error: CircleStdError,
    /// Covariance of (centre x, centre y, radius), m^2.
    pub covariance_m2: Matrix3<f64>,
    pub n_points: usize,
    /// Levenberg-Marquardt iterations taken (0 for the algebraic fits).
    pub iterations: usize,
}

/// Runs `method` on `points`; `lm_max_iterations` bounds the refinement of the `*Lm` methods.
pub fn fit_circle(
    points: &[Vector2<f64>],
    method: CircleMethod,
    lm_max_iterations: usize,
) -> Result<Circle2Fit, FitError> {
    match method {
        CircleMethod::ModifiedLeastSquares => fit_circle_mls(points),
        CircleMethod::Kasa => fit_circle_kasa(points),
        CircleMethod::Taubin => fit_circle_taubin(points),
        CircleMethod::Hyper => fit_circle_hyper(points),
        CircleMethod::TaubinLm => {
            let initial = fit_circle_taubin(points)?;
            refine_circle_lm(points, initial.center_m, initial.radius_m, lm_max_iterations)
        }
        CircleMethod::HyperLm => {
            let initial = fit_circle_hyper(points)?;
            refine_circle_lm(points, initial.center_m, initial.radius_m, lm_max_iterations)
        }
    }
}

/// Points shifted to their centroid and scaled to unit RMS distance, so that the algebraic
/// design matrices are well conditioned whatever the circle's size and position.
struct Normalized {
    mean: Vector2<f64>,
    scale: f64,
    points: Vec<Vector2<f64>>,
}

impl Normalized {
    fn new(points: &[Vector2<f64>]) -> Result<Self, FitError> {
        if points.len() < MIN_CIRCLE_POINTS {
            return Err(FitError::TooFewPoints { name: "points", needed: MIN_CIRCLE_POINTS, got: points.len() });
        }
        if let Some(i) = points.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(FitError::invalid("points", format!("points[{i}] is not finite")));
        }
        let mean = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
        let scale = (points.iter().map(|p| (p - mean).norm_squared()).sum::<f64>() / points.len() as f64).sqrt();
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(FitError::degenerate("points", "all points coincide"));
        }
        let normalized = points.iter().map(|p| (p - mean) / scale).collect();
        Ok(Self { mean, scale, points: normalized })
    }

    fn finish(&self, original: &[Vector2<f64>], center: Vector2<f64>, radius: f64) -> Result<Circle2Fit, FitError> {
        let center_m = self.mean + center * self.scale;
        let radius_m = radius * self.scale;
        if !(radius_m.is_finite() && radius_m > 0.0 && center_m.x.is_finite() && center_m.y.is_finite()) {
            return Err(FitError::degenerate("points", "no finite circle (points are collinear)"));
        }
        Ok(geometric_statistics(original, center_m, radius_m, 0))
    }
}

/// RMS residual and Jacobian-based covariance of a circle against `points`.
pub fn geometric_statistics(
    points: &[Vector2<f64>],
    center_m: Vector2<f64>,
    radius_m: f64,
    iterations: usize,
) -> Circle2Fit {
    let n = points.len();
    let mut jtj = Matrix3::zeros();
    let mut ssr = 0.0;
    for p in points {
        let d = p - center_m;
        let rho = d.norm();
        let residual = rho - radius_m;
        ssr += residual * residual;
        // d(residual)/d(cx, cy, r); a point exactly at the centre has no defined direction and
        // contributes only to the radius.
        let j = if rho > 0.0 { Vector3::new(-d.x / rho, -d.y / rho, -1.0) } else { Vector3::new(0.0, 0.0, -1.0) };
        jtj += j * j.transpose();
    }
    let rms_m = (ssr / n as f64).sqrt();
    let covariance_m2 = if n > MIN_CIRCLE_POINTS {
        let sigma2 = ssr / (n - MIN_CIRCLE_POINTS) as f64;
        jtj.try_inverse().map(|inv| inv * sigma2).unwrap_or_else(|| Matrix3::from_element(f64::INFINITY))
    } else {
        Matrix3::from_element(f64::INFINITY)
    };
    let std_error = CircleStdError {
        center_x_m: covariance_m2[(0, 0)].max(0.0).sqrt(),
        center_y_m: covariance_m2[(1, 1)].max(0.0).sqrt(),
        radius_m: covariance_m2[(2, 2)].max(0.0).sqrt(),
    };
    Circle2Fit { center_m, radius_m, rms_m, std_error, covariance_m2, n_points: n, iterations }
}

/// Centre of Kasa's fit on centred points: the 2x2 normal equations
/// `[Sxx Sxy; Sxy Syy] c = 1/2 [Sxz; Syz]` with `z = x^2 + y^2`.
fn kasa_center(points: &[Vector2<f64>]) -> Result<Vector2<f64>, FitError> {
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let z = p.norm_squared();
        sxx += p.x * p.x;
        sxy += p.x * p.y;
        syy += p.y * p.y;
        sxz += p.x * z;
        syz += p.y * z;
    }
    let det = sxx * syy - sxy * sxy;
    // Relative test: the points are normalised, so sxx + syy = n.
    if det.abs() <= 1e-12 * (sxx + syy) * (sxx + syy) {
        return Err(FitError::degenerate("points", "points are collinear"));
    }
    Ok(Vector2::new(0.5 * (sxz * syy - syz * sxy) / det, 0.5 * (syz * sxx - sxz * sxy) / det))
}

/// Kasa's algebraic fit: `r^2 = |c|^2 + mean(|p|^2)` in centred coordinates.
pub fn fit_circle_kasa(points: &[Vector2<f64>]) -> Result<Circle2Fit, FitError> {
    let norm = Normalized::new(points)?;
    let center = kasa_center(&norm.points)?;
    let mean_z = norm.points.iter().map(|p| p.norm_squared()).sum::<f64>() / norm.points.len() as f64;
    norm.finish(points, center, (center.norm_squared() + mean_z).sqrt())
}

/// The thesis's modified least squares (Umbach & Jones 2003), the paper's closed form:
/// `A = n Sxx - Sx^2`, `B = n Sxy - Sx Sy`, `C = n Syy - Sy^2`,
/// `D = (n Sxy2 - Sx Syy + n Sxxx - Sx Sxx) / 2`, `E = (n Sxxy - Sy Sxx + n Syyy - Sy Syy) / 2`,
/// centre `((DC - BE) / (AC - B^2), (AE - BD) / (AC - B^2))`, radius = mean distance to it.
/// Sums run over centred, scaled points for conditioning; the result does not depend on that.
pub fn fit_circle_mls(points: &[Vector2<f64>]) -> Result<Circle2Fit, FitError> {
    let norm = Normalized::new(points)?;
    let n = norm.points.len() as f64;
    let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sxxx, mut syyy, mut sxyy, mut sxxy) = (0.0, 0.0, 0.0, 0.0);
    for p in &norm.points {
        let (x, y) = (p.x, p.y);
        sx += x;
        sy += y;
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
        sxxx += x * x * x;
        syyy += y * y * y;
        sxyy += x * y * y;
        sxxy += x * x * y;
    }
    let a = n * sxx - sx * sx;
    let b = n * sxy - sx * sy;
    let c = n * syy - sy * sy;
    let d = 0.5 * (n * sxyy - sx * syy + n * sxxx - sx * sxx);
    let e = 0.5 * (n * sxxy - sy * sxx + n * syyy - sy * syy);
    let det = a * c - b * b;
    if det.abs() <= 1e-12 * (a + c) * (a + c) {
        return Err(FitError::degenerate("points", "points are collinear"));
    }
    let center = Vector2::new((d * c - b * e) / det, (a * e - b * d) / det);
    let radius = norm.points.iter().map(|p| (p - center).norm()).sum::<f64>() / n;
    norm.finish(points, center, radius)
}

/// Circle from algebraic parameters `A (x^2 + y^2) + B x + C y + D = 0`.
fn circle_from_algebraic(a: &Vector4<f64>) -> Result<(Vector2<f64>, f64), FitError> {
    // |A| near zero is the straight-line limit of the algebraic family.
    if a[0].abs() <= 1e-12 * a.norm() {
        return Err(FitError::degenerate("points", "no finite circle (points are collinear)"));
    }
    let center = Vector2::new(-a[1] / (2.0 * a[0]), -a[2] / (2.0 * a[0]));
    let disc = a[1] * a[1] + a[2] * a[2] - 4.0 * a[0] * a[3];
    if disc <= 0.0 {
        return Err(FitError::degenerate("points", "algebraic fit has no real circle"));
    }
    Ok((center, disc.sqrt() / (2.0 * a[0].abs())))
}

/// Index of the smallest entry (singular values are not guaranteed to be sorted).
fn argmin(values: impl Iterator<Item = f64>) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, v) in values.enumerate() {
        if v < best.1 {
            best = (i, v);
        }
    }
    best.0
}

/// Taubin's fit, Chernov's SVD form: the smallest right singular vector of `[Z0 X Y]` with
/// `Z0 = (z - mean z) / (2 sqrt(mean z))`.
pub fn fit_circle_taubin(points: &[Vector2<f64>]) -> Result<Circle2Fit, FitError> {
    let norm = Normalized::new(points)?;
    let n = norm.points.len();
    let mean_z = norm.points.iter().map(|p| p.norm_squared()).sum::<f64>() / n as f64;
    let two_sqrt_z = 2.0 * mean_z.sqrt();
    let m = DMatrix::from_fn(n, 3, |i, j| {
        let p = norm.points[i];
        match j {
            0 => (p.norm_squared() - mean_z) / two_sqrt_z,
            1 => p.x,
            _ => p.y,
        }
    });
    let svd = m.svd(false, true);
    let v_t = svd.v_t.ok_or_else(|| FitError::degenerate("points", "SVD failed"))?;
    let k = argmin(svd.singular_values.iter().copied());
    let a0 = v_t[(k, 0)] / two_sqrt_z;
    let a = Vector4::new(a0, v_t[(k, 1)], v_t[(k, 2)], -mean_z * a0);
    let (center, radius) = circle_from_algebraic(&a)?;
    norm.finish(points, center, radius)
}

/// Hyper fit (Al-Sharadqah & Chernov 2009), Chernov's SVD form: minimise `A^T M A` subject to
/// `A^T N A = 1` with the Hyper constraint `N = 2 N_Taubin - N_Pratt`; the solution is the
/// eigenvector of `W N^-1 W` (`W = sqrt(M)`) with the smallest positive eigenvalue.
pub fn fit_circle_hyper(points: &[Vector2<f64>]) -> Result<Circle2Fit, FitError> {
    let norm = Normalized::new(points)?;
    let n = norm.points.len();
    let m = DMatrix::from_fn(n, 4, |i, j| {
        let p = norm.points[i];
        match j {
            0 => p.norm_squared(),
            1 => p.x,
            2 => p.y,
            _ => 1.0,
        }
    });
    let mean = |j: usize| m.column(j).sum() / n as f64;
    let (rz, rx, ry) = (mean(0), mean(1), mean(2));
    let svd = m.svd(false, true);
    let v_t = svd.v_t.ok_or_else(|| FitError::degenerate("points", "SVD failed"))?;
    let s = &svd.singular_values;
    let k = argmin(s.iter().copied());
    let s_max = s.iter().copied().fold(0.0_f64, f64::max);
    let a = if s[k] <= 1e-12 * s_max {
        // Exact fit: the null vector is the circle, whatever the constraint.
        Vector4::new(v_t[(k, 0)], v_t[(k, 1)], v_t[(k, 2)], v_t[(k, 3)])
    } else {
        #[rustfmt::skip]
        let constraint = Matrix4::new(
            8.0 * rz, 4.0 * rx, 4.0 * ry, 2.0,
            4.0 * rx, 1.0, 0.0, 0.0,
            4.0 * ry, 0.0, 1.0, 0.0,
            2.0, 0.0, 0.0, 0.0,
        );
        let v = Matrix4::from_fn(|i, j| v_t[(j, i)]);
        let w = v * Matrix4::from_diagonal(&Vector4::new(s[0], s[1], s[2], s[3])) * v.transpose();
        let n_inv = constraint.try_inverse().ok_or_else(|| FitError::degenerate("points", "singular constraint"))?;
        let q = w * n_inv * w;
        let eigen = SymmetricEigen::new((q + q.transpose()) * 0.5);
        let mut order = [0usize, 1, 2, 3];
        order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
        // N has one negative eigenvalue, so exactly one eigenvalue here is negative; the
        // second smallest is the smallest positive one.
        let a_star: Vector4<f64> = eigen.eigenvectors.column(order[1]).into_owned();
        w.lu().solve(&a_star).ok_or_else(|| FitError::degenerate("points", "singular design matrix"))?
    };
    let (center, radius) = circle_from_algebraic(&a)?;
    norm.finish(points, center, radius)
}

/// Geometric Levenberg-Marquardt refinement of `sum (|p - c| - r)^2` from an initial circle,
/// with the analytic Jacobian `d r_i / d(cx, cy, r) = (-(x - cx) / rho, -(y - cy) / rho, -1)`.
/// Only steps that lower the cost are taken, so the result is never worse than the start.
pub fn refine_circle_lm(
    points: &[Vector2<f64>],
    initial_center_m: Vector2<f64>,
    initial_radius_m: f64,
    max_iterations: usize,
) -> Result<Circle2Fit, FitError> {
    let norm = Normalized::new(points)?;
    if !(initial_radius_m.is_finite() && initial_radius_m > 0.0) {
        return Err(FitError::invalid("initial_radius_m", format!("{initial_radius_m} must be finite and > 0")));
    }
    if !(initial_center_m.x.is_finite() && initial_center_m.y.is_finite()) {
        return Err(FitError::invalid("initial_center_m", "must be finite"));
    }
    if max_iterations == 0 {
        return Err(FitError::invalid("max_iterations", "must be at least 1"));
    }
    let pts = &norm.points;
    let cost_of = |c: &Vector3<f64>| pts.iter().map(|p| ((p - c.xy()).norm() - c.z).powi(2)).sum::<f64>();
    let mut x = Vector3::new(
        (initial_center_m.x - norm.mean.x) / norm.scale,
        (initial_center_m.y - norm.mean.y) / norm.scale,
        initial_radius_m / norm.scale,
    );
    let mut cost = cost_of(&x);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for p in pts {
            let d = p - x.xy();
            let rho = d.norm();
            let r = rho - x.z;
            let j = if rho > 0.0 { Vector3::new(-d.x / rho, -d.y / rho, -1.0) } else { Vector3::new(0.0, 0.0, -1.0) };
            jtj += j * j.transpose();
            jtr += j * r;
        }
        let mut improved = false;
        let mut step_norm = 0.0;
        while lambda < 1e12 {
            let mut damped = jtj;
            for i in 0..3 {
                damped[(i, i)] *= 1.0 + lambda;
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = x + step;
            let candidate_cost = cost_of(&candidate);
            if candidate.z > 0.0 && candidate_cost < cost {
                step_norm = step.norm();
                let decrease = cost - candidate_cost;
                x = candidate;
                cost = candidate_cost;
                lambda = (lambda * 0.1).max(1e-12);
                improved = decrease > 1e-15 * (1.0 + cost);
                break;
            }
            lambda *= 10.0;
        }
        // Converged: no cost-lowering step exists, or the step / decrease is negligible
        // (normalised units, so these thresholds are scale free).
        if !improved || step_norm < 1e-12 {
            break;
        }
    }
    let center_m = norm.mean + x.xy() * norm.scale;
    let radius_m = x.z * norm.scale;
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(FitError::degenerate("points", "refinement produced no finite circle"));
    }
    Ok(geometric_statistics(points, center_m, radius_m, iterations))
}
