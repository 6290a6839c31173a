//! 3D fits of edge chains: PCA planes, circles in a plane, straight line segments.
//!
//! Directions are unit vectors in the camera frame. Circle axes are oriented towards the camera
//! (`axis . centroid < 0`, the camera sits at the origin) so that the sign is reproducible and the
//! right-hand sense of rotation about the axis is counter-clockwise as the camera sees it.

use std::f64::consts::TAU;

use nalgebra::{Matrix3, SymmetricEigen, Vector2, Vector3};

use super::circle2d::{CircleMethod, MIN_CIRCLE_POINTS, fit_circle};
use super::{FitError, check_point, unit_direction};

/// Default bound on Levenberg-Marquardt iterations (converges in a handful from Hyper).
pub const DEFAULT_LM_MAX_ITERATIONS: usize = 50;

/// A PCA plane of a point set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    pub centroid_m: Vector3<f64>,
    /// Principal axes, largest variance first; `axes[2]` is the plane normal.
    pub axes: [Vector3<f64>; 3],
    /// Variances along `axes`, m^2, descending.
    pub variances_m2: [f64; 3],
    /// RMS distance of the points from the plane.
    pub rms_m: f64,
    /// One-sigma tilt of the normal about the major axis (the weakest direction):
    /// `sqrt(var_out / (n var_mid))`, the least-squares slope error of out-of-plane offsets
    /// against the middle coordinate. Large for nearly straight chains.
    pub normal_std_rad: f64,
    pub n_points: usize,
}

impl PlaneFit {
    pub fn normal(&self) -> Vector3<f64> {
        self.axes[2]
    }
}

fn check_points(name: &'static str, points: &[Vector3<f64>], needed: usize) -> Result<(), FitError> {
    if points.len() < needed {
        return Err(FitError::TooFewPoints { name, needed, got: points.len() });
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(FitError::invalid(name, format!("{name}[{i}] is not finite")));
    }
    Ok(())
}

fn centroid_and_covariance(points: &[Vector3<f64>]) -> (Vector3<f64>, Matrix3<f64>) {
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    (centroid, cov / n)
}

/// PCA plane: normal = eigenvector of the smallest covariance eigenvalue.
pub fn fit_plane_pca(points: &[Vector3<f64>]) -> Result<PlaneFit, FitError> {
    check_points("points", points, 3)?;
    let (centroid_m, cov) = centroid_and_covariance(points);
    let eigen = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eigen.eigenvalues[j].total_cmp(&eigen.eigenvalues[i]));
    let axis = |k: usize| -> Vector3<f64> { eigen.eigenvectors.column(order[k]).into_owned() };
    let variances_m2 = [0, 1, 2].map(|k| eigen.eigenvalues[order[k]].max(0.0));
    if variances_m2[0] <= 0.0 {
        return Err(FitError::degenerate("points", "all points coincide"));
    }
    let (a0, a1) = (axis(0), axis(1));
    // Right-handed frame, so that the normal is a function of the two in-plane axes.
    let a2 = a0.cross(&a1).normalize();
    let n = points.len();
    let normal_std_rad = if variances_m2[1] > 0.0 {
        (variances_m2[2] / (n as f64 * variances_m2[1])).sqrt().atan()
    } else {
        std::f64::consts::FRAC_PI_2
    };
    Ok(PlaneFit {
        centroid_m,
        axes: [a0, a1, a2],
        variances_m2,
        rms_m: variances_m2[2].sqrt(),
        normal_std_rad,
        n_points: n,
    })
}

/// A plane supplied by the caller, normally the selected segment's RANSAC plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GivenPlane {
    pub normal: Vector3<f64>,
    pub point_m: Vector3<f64>,
    /// One-sigma uncertainty of `normal`, reported as the axis error of circles fitted in it.
    pub normal_std_rad: f64,
    /// How much worse than its own PCA plane (RMS, metres) a chain may fit a plane with this
    /// normal and still count as lying in it (used by [`PlaneChoice::Best`]).
    pub tolerance_m: f64,
    /// A chain whose own plane is within this angle of the given one counts as lying in it
    /// too (used by [`PlaneChoice::Best`]). An edge traced along a round rim's outline leans
    /// out of the rim's plane: seen from above, the outline runs over the tube's far side at
    /// the top and its near side at the bottom, a tilt of a few degrees that its RMS alone
    /// would call another plane.
    pub tilt_tolerance_rad: f64,
}

impl GivenPlane {
    /// A plane with default uncertainty (0.5 degree) and tolerances (2 mm, 6 degrees).
    pub fn new(normal: Vector3<f64>, point_m: Vector3<f64>) -> Self {
        Self {
            normal,
            point_m,
            normal_std_rad: 0.5_f64.to_radians(),
            tolerance_m: 0.002,
            tilt_tolerance_rad: 6_f64.to_radians(),
        }
    }

    fn validated(&self) -> Result<Self, FitError> {
        let normal = unit_direction("plane.normal", self.normal)?;
        check_point("plane.point_m", &self.point_m)?;
        if !(self.normal_std_rad.is_finite() && self.normal_std_rad >= 0.0) {
            return Err(FitError::invalid(
                "plane.normal_std_rad",
                format!("{} must be finite and >= 0", self.normal_std_rad),
            ));
        }
        if !(self.tolerance_m.is_finite() && self.tolerance_m >= 0.0) {
            return Err(FitError::invalid(
                "plane.tolerance_m",
                format!("{} must be finite and >= 0", self.tolerance_m),
            ));
        }
        if !(self.tilt_tolerance_rad.is_finite() && self.tilt_tolerance_rad >= 0.0) {
            return Err(FitError::invalid(
                "plane.tilt_tolerance_rad",
                format!("{} must be finite and >= 0", self.tilt_tolerance_rad),
            ));
        }
        Ok(Self { normal, ..*self })
    }
}

/// Which plane a chain is projected onto before the 2D circle fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlaneChoice {
    /// The chain's own PCA plane (the thesis).
    Own,
    /// The given plane's normal, whatever the chain says.
    Given(GivenPlane),
    /// The better supported of the two. Rule: the given normal is used when the chain is
    /// consistent with it (its RMS about a plane with that normal through the chain's centroid
    /// is at most its own PCA RMS + `tolerance_m`, or its own normal is within
    /// `tilt_tolerance_rad` of the given one) and the given normal is more certain than the
    /// chain's own (`normal_std_rad` below [`PlaneFit::normal_std_rad`], which is large on
    /// short, nearly straight arcs). Otherwise the chain's own plane: a long arc defines its
    /// plane better than a segment fit, and a chain that does not lie in the segment's plane
    /// (an edge on another face) must not be forced into it.
    Best(GivenPlane),
}

/// The plane a circle was fitted in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PlaneSource {
    Own,
    Given,
}

/// Standard errors of a 3D circle (one sigma).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle3StdError {
    /// In-plane position of the centre, `sqrt(var_x + var_y)`, metres.
    pub center_m: f64,
    pub radius_m: f64,
    /// Axis direction, radians: the plane normal's uncertainty.
    pub axis_rad: f64,
}

/// A circle in 3D fitted to an edge chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle3Fit {
    pub center_m: Vector3<f64>,
    /// Unit axis (plane normal), oriented towards the camera.
    pub normal: Vector3<f64>,
    /// In-plane unit axes, `(in_plane_axes[0], in_plane_axes[1], normal)` right-handed; angles
    /// about the centre are measured from `in_plane_axes[0]` towards `in_plane_axes[1]`.
    pub in_plane_axes: [Vector3<f64>; 2],
    pub radius_m: f64,
    /// RMS of the in-plane geometric residuals.
    pub rms_m: f64,
    /// RMS distance of the points from the projection plane.
    pub out_of_plane_rms_m: f64,
    /// Angular coverage of the points about the centre (2 pi minus the largest gap).
    pub arc_span_rad: f64,
    /// Angle where the covered arc starts (it runs counter-clockwise over `arc_span_rad`).
    pub arc_start_rad: f64,
    pub std_error: Circle3StdError,
    pub n_points: usize,
    pub plane_source: PlaneSource,
    pub method: CircleMethod,
}

impl Circle3Fit {
    /// The point of the fitted circle at `angle_rad`.
    pub fn point_at(&self, angle_rad: f64) -> Vector3<f64> {
        self.center_m
            + self.radius_m * (angle_rad.cos() * self.in_plane_axes[0] + angle_rad.sin() * self.in_plane_axes[1])
    }

    /// Unit tangent at `angle_rad`, in the right-hand sense about `normal`.
    pub fn tangent_at(&self, angle_rad: f64) -> Vector3<f64> {
        -angle_rad.sin() * self.in_plane_axes[0] + angle_rad.cos() * self.in_plane_axes[1]
    }
}

/// [`fit_circle_3d_with`] with [`DEFAULT_LM_MAX_ITERATIONS`].
pub fn fit_circle_3d(
    points: &[Vector3<f64>],
    plane: &PlaneChoice,
    method: CircleMethod,
) -> Result<Circle3Fit, FitError> {
    fit_circle_3d_with(points, plane, method, DEFAULT_LM_MAX_ITERATIONS)
}

/// A unit vector perpendicular to `n`, chosen deterministically.
fn any_perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    // Cross with the coordinate axis least aligned with n: never near-parallel.
    let i = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
        0
    } else if n.y.abs() <= n.z.abs() {
        1
    } else {
        2
    };
    let mut e = Vector3::zeros();
    e[i] = 1.0;
    n.cross(&e).normalize()
}

/// Angle between two lines (directions of either sign), radians.
pub(super) fn angle_between_lines(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b).abs().min(1.0).acos()
}

/// Fits a circle to 3D points: choose the plane, project, fit in 2D, lift the centre back.
pub fn fit_circle_3d_with(
    points: &[Vector3<f64>],
    plane: &PlaneChoice,
    method: CircleMethod,
    lm_max_iterations: usize,
) -> Result<Circle3Fit, FitError> {
    check_points("points", points, MIN_CIRCLE_POINTS)?;
    let own = fit_plane_pca(points)?;
    let (_, cov) = centroid_and_covariance(points);
    let rms_about = |n: &Vector3<f64>| (n.dot(&(cov * n))).max(0.0).sqrt();
    let (source, normal, normal_std_rad, in_plane) = match plane {
        PlaneChoice::Own => (PlaneSource::Own, own.normal(), own.normal_std_rad, Some(own.axes[0])),
        PlaneChoice::Given(given) => {
            let g = given.validated()?;
            (PlaneSource::Given, g.normal, g.normal_std_rad, None)
        }
        PlaneChoice::Best(given) => {
            let g = given.validated()?;
            let tilt = angle_between_lines(&own.normal(), &g.normal);
            let consistent = rms_about(&g.normal) <= own.rms_m + g.tolerance_m || tilt <= g.tilt_tolerance_rad;
            if consistent && g.normal_std_rad < own.normal_std_rad {
                (PlaneSource::Given, g.normal, g.normal_std_rad, None)
            } else {
                (PlaneSource::Own, own.normal(), own.normal_std_rad, Some(own.axes[0]))
            }
        }
    };
    // Orient towards the camera (origin); the in-plane frame follows so angles stay right-handed.
    let normal = if normal.dot(&own.centroid_m) > 0.0 { -normal } else { normal };
    let e0 = in_plane.map(|a| (a - normal * normal.dot(&a)).normalize()).unwrap_or_else(|| any_perpendicular(&normal));
    let e1 = normal.cross(&e0);
    // Project onto the plane with this normal through the chain's own centroid: a rim edge may
    // lie on a face in front of the segment plane, and the axis line is the same either way.
    let origin = own.centroid_m;
    let projected: Vec<Vector2<f64>> =
        points.iter().map(|p| Vector2::new((p - origin).dot(&e0), (p - origin).dot(&e1))).collect();
    let fit = fit_circle(&projected, method, lm_max_iterations)?;
    let center_m = origin + fit.center_m.x * e0 + fit.center_m.y * e1;
    let (arc_start_rad, arc_span_rad) = arc_coverage(&projected, fit.center_m);
    Ok(Circle3Fit {
        center_m,
        normal,
        in_plane_axes: [e0, e1],
        radius_m: fit.radius_m,
        rms_m: fit.rms_m,
        out_of_plane_rms_m: rms_about(&normal),
        arc_span_rad,
        arc_start_rad,
        std_error: Circle3StdError {
            center_m: (fit.covariance_m2[(0, 0)] + fit.covariance_m2[(1, 1)]).max(0.0).sqrt(),
            radius_m: fit.std_error.radius_m,
            axis_rad: normal_std_rad,
        },
        n_points: points.len(),
        plane_source: source,
        method,
    })
}

/// (start angle, span) of the arc covered by `points` about `center`: 2 pi minus the largest
/// angular gap, which stays correct for arcs that straddle the +-pi cut.
fn arc_coverage(points: &[Vector2<f64>], center: Vector2<f64>) -> (f64, f64) {
    let mut angles: Vec<f64> = points.iter().map(|p| (p.y - center.y).atan2(p.x - center.x)).collect();
    angles.sort_by(f64::total_cmp);
    let Some((&first, &last)) = angles.first().zip(angles.last()) else {
        return (0.0, 0.0);
    };
    // The wrap-around gap from the last angle to the first.
    let mut best_gap = first + TAU - last;
    let mut start = first;
    for w in angles.windows(2) {
        let gap = w[1] - w[0];
        if gap > best_gap {
            best_gap = gap;
            start = w[1];
        }
    }
    (start, TAU - best_gap)
}

/// A straight 3D line segment fitted to points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// Centroid of the points (on the line).
    pub point_m: Vector3<f64>,
    /// Unit direction, from the chain's first point towards its last.
    pub direction: Vector3<f64>,
    /// Extreme projections of the points onto the line.
    pub start_m: Vector3<f64>,
    pub end_m: Vector3<f64>,
    pub length_m: f64,
    /// RMS perpendicular distance of the points from the line.
    pub rms_m: f64,
    /// Largest perpendicular distance.
    pub max_deviation_m: f64,
    /// One-sigma direction error, `rms / sqrt(n var_along)`.
    pub direction_std_rad: f64,
    pub n_points: usize,
}

impl LineFit {
    /// Straightness test: RMS off the line within `max_rms_m`. A circular arc of sagitta `s`
    /// has an RMS of about `0.3 s` about its chord line, so this also bounds the curvature.
    pub fn is_straight(&self, max_rms_m: f64) -> bool {
        self.rms_m <= max_rms_m
    }

    /// Distance of `p` from the infinite line.
    pub fn distance_to(&self, p: &Vector3<f64>) -> f64 {
        let d = p - self.point_m;
        (d - self.direction * d.dot(&self.direction)).norm()
    }
}

/// PCA line: direction = principal axis, endpoints = extreme projections.
pub fn fit_line_3d(points: &[Vector3<f64>]) -> Result<LineFit, FitError> {
    check_points("points", points, 2)?;
    let (centroid, cov) = centroid_and_covariance(points);
    let eigen = SymmetricEigen::new(cov);
    let k = (0..3).max_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j])).unwrap_or(0);
    let var_along = eigen.eigenvalues[k];
    if var_along.is_nan() || var_along <= 0.0 {
        return Err(FitError::degenerate("points", "all points coincide"));
    }
    let mut direction: Vector3<f64> = eigen.eigenvectors.column(k).into_owned().normalize();
    if let (Some(first), Some(last)) = (points.first(), points.last())
        && direction.dot(&(last - first)) < 0.0
    {
        direction = -direction;
    }
    let (mut t_min, mut t_max, mut ssr, mut max_dev) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0_f64);
    for p in points {
        let d = p - centroid;
        let t = d.dot(&direction);
        let perp = (d - direction * t).norm();
        t_min = t_min.min(t);
        t_max = t_max.max(t);
        ssr += perp * perp;
        max_dev = max_dev.max(perp);
    }
    let n = points.len();
    let rms_m = (ssr / n as f64).sqrt();
    Ok(LineFit {
        point_m: centroid,
        direction,
        start_m: centroid + direction * t_min,
        end_m: centroid + direction * t_max,
        length_m: t_max - t_min,
        rms_m,
        max_deviation_m: max_dev,
        direction_std_rad: (rms_m / (n as f64 * var_along).sqrt()).atan(),
        n_points: n,
    })
}

/// A torus fitted to a rim's tube.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorusFit {
    /// The centre of the tube's core circle.
    pub center_m: Vector3<f64>,
    /// Unit axis, on the side of the outline circle's normal.
    pub axis: Vector3<f64>,
    /// Core (major) radius and tube (minor) radius.
    pub radius_m: f64,
    pub tube_radius_m: f64,
    /// Weighted RMS distance of the points from the tube's surface.
    pub rms_m: f64,
}

/// Tube radii a fit may end with; outside them the points are no tube (a flat ring, a face).
const TORUS_TUBE_RADIUS_M: std::ops::RangeInclusive<f64> = 0.003..=0.05;
/// Residuals beyond this are down-weighted (Huber): a spoke's or hub's points near the rim.
const TORUS_HUBER_M: f64 = 0.003;
/// The torus's axis may turn this far from the outline circle's (whose plane an outline
/// leaning out of the rim's tilts by several degrees); beyond, the two are not one rim.
const TORUS_MAX_TILT_RAD: f64 = 0.35;

/// Fits a torus to surface points of a rim's tube, from a circle fitted to its outline
/// (`center_m`, unit `normal`, `radius_m`): Gauss-Newton with Huber weights over the centre
/// (three coordinates), the axis's tilt (two angles), the core radius and the tube radius.
/// What a camera sees of a tube lies on one side of its core circle (the near and upper
/// side, from above), so a circle fitted to those points, or to the tube's outlines, sits off
/// the wheel's axis by a good part of the tube radius; the tube's surface itself has its
/// axis where the wheel's is. None when it does not converge to a tube whose axis is within
/// [`TORUS_MAX_TILT_RAD`] of `normal`.
pub fn fit_rim_torus(
    points: &[Vector3<f64>],
    center_m: Vector3<f64>,
    normal: Vector3<f64>,
    radius_m: f64,
) -> Option<TorusFit> {
    if points.len() < 20 || !(radius_m > 0.0) || !(normal.norm() > 0.5) {
        return None;
    }
    let n0 = normal.normalize();
    // Gauss-Newton from a core radius to where it ends (its RMS is the fit's).
    let descend = |core_m: f64| -> Option<TorusFit> {
        let (mut c, mut n) = (center_m - 0.01 * n0, n0);
        let mut e0 = any_perpendicular(&n);
        let mut e1 = n.cross(&e0);
        let (mut major, mut minor, mut rms) = (core_m, 0.01, f64::INFINITY);
        for iteration in 0..40 {
            // Wide first, so a start some millimetres off is not held by a spoke's root.
            let huber_m = TORUS_HUBER_M * [4.0, 2.0, 1.0][(iteration / 8).min(2)];
            let mut jtj = nalgebra::SMatrix::<f64, 7, 7>::zeros();
            let mut jtr = nalgebra::SVector::<f64, 7>::zeros();
            let (mut sum_w, mut sum_wr2) = (0.0, 0.0);
            for p in points {
                let q = p - c;
                let (x, y, h) = (q.dot(&e0), q.dot(&e1), q.dot(&n));
                let rho = (x * x + y * y).sqrt();
                let dist = ((rho - major).powi(2) + h * h).sqrt();
                if rho < 1e-9 || dist < 1e-9 {
                    continue;
                }
                let r = dist - minor;
                let w = if r.abs() <= huber_m { 1.0 } else { huber_m / r.abs() };
                let radial = (rho - major) / dist;
                let (dx, dy, dh) = (radial * x / rho, radial * y / rho, h / dist);
                // Centre moves along e0, e1, n; the points turn about e0 and e1 through the
                // centre (e0 x q = y n - h e1, e1 x q = h e0 - x n); core and tube radius.
                let j = nalgebra::SVector::<f64, 7>::from_column_slice(&[
                    -dx,
                    -dy,
                    -dh,
                    -dy * h + dh * y,
                    dx * h - dh * x,
                    -radial,
                    -1.0,
                ]);
                jtj += w * j * j.transpose();
                jtr += w * r * j;
                sum_w += w;
                sum_wr2 += w * r * r;
            }
            rms = (sum_wr2 / sum_w.max(1e-12)).sqrt();
            let step = -(jtj.try_inverse()? * jtr);
            // Steps of at most 1 cm (or 0.01 rad): a start far off does not run away.
            let step = step * (0.01 / step.norm()).min(1.0);
            if !step.iter().all(|v| v.is_finite()) {
                return None;
            }
            c += step[0] * e0 + step[1] * e1 + step[2] * n;
            // Turning the points by (w0, w1) is turning the tube's frame by the opposite.
            let turn = nalgebra::Rotation3::new(-(step[3] * e0 + step[4] * e1));
            n = (turn * n).normalize();
            e0 = (turn * e0 - n * (turn * e0).dot(&n)).normalize();
            e1 = n.cross(&e0);
            major += step[5];
            minor += step[6];
            if step.norm() < 1e-7 && iteration >= 16 {
                break;
            }
        }
        let axis = if n.dot(&n0) < 0.0 { -n } else { n };
        Some(TorusFit { center_m: c, axis, radius_m: major, tube_radius_m: minor, rms_m: rms })
    };
    // The core circle lies inside an outer outline's circle or outside an inner one's: from
    // each, the best end.
    let fit = [-0.012, 0.0, 0.012]
        .iter()
        .filter_map(|dr| descend(radius_m + dr))
        .filter(|t| t.rms_m.is_finite())
        .min_by(|a, b| a.rms_m.total_cmp(&b.rms_m))?;
    let tube = TORUS_TUBE_RADIUS_M.contains(&fit.tube_radius_m) && fit.radius_m > fit.tube_radius_m;
    let tilt = angle_between_lines(&fit.axis, &n0);
    (tube && fit.rms_m <= TORUS_HUBER_M && tilt <= TORUS_MAX_TILT_RAD).then_some(fit)
}

#[cfg(test)]
mod torus_tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The seen surface of a wheel's tube from a camera above and in front of it, with noise.
    fn seen_tube(centre: Vector3<f64>, axis: Vector3<f64>, major: f64, minor: f64, seed: u64) -> Vec<Vector3<f64>> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let n = axis.normalize();
        let e0 = any_perpendicular(&n);
        let e1 = n.cross(&e0);
        let mut out = Vec::new();
        for i in 0..180 {
            for k in 0..24 {
                let u = i as f64 / 180.0 * TAU;
                let v = k as f64 / 24.0 * TAU;
                let radial = u.cos() * e0 + u.sin() * e1;
                let surface_normal = v.cos() * radial + v.sin() * n;
                let p = centre + major * radial + minor * surface_normal;
                // The camera at the origin sees the side of the tube that faces it.
                if surface_normal.dot(&(-p)) > 0.0 {
                    let noise = Vector3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>());
                    out.push(p + (noise - Vector3::repeat(0.5)) * 0.003);
                }
            }
        }
        out
    }

    #[test]
    fn a_tube_seen_from_above_has_its_centre_on_the_axis() {
        // A valve 1 m ahead and 0.6 m below the camera, its axis pointing back at the camera
        // level: seen 30 degrees from above.
        let centre = Vector3::new(0.05, 0.6, 1.0);
        let axis = Vector3::new(0.0, 0.0, -1.0);
        let points = seen_tube(centre, axis, 0.12, 0.013, 3);
        let off_axis = |c: &Vector3<f64>| {
            let d = c - centre;
            (d - axis * d.dot(&axis)).norm()
        };
        // A circle through the seen surface sits off the axis (what the torus fit corrects)...
        let circle = fit_circle_3d(&points, &PlaneChoice::Own, CircleMethod::Hyper).expect("circle");
        assert!(off_axis(&circle.center_m) > 0.004, "the circle is {:.1} mm off", off_axis(&circle.center_m) * 1e3);
        // ... the torus does not.
        let torus = fit_rim_torus(&points, circle.center_m, circle.normal, circle.radius_m).expect("torus");
        assert!(off_axis(&torus.center_m) < 0.001, "the torus is {:.1} mm off", off_axis(&torus.center_m) * 1e3);
        assert!((torus.radius_m - 0.12).abs() < 0.002 && (torus.tube_radius_m - 0.013).abs() < 0.002, "{torus:?}");
    }

    #[test]
    fn a_flat_ring_is_no_tube() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let points: Vec<Vector3<f64>> = (0..2000)
            .map(|_| {
                let (u, r) = (rng.random::<f64>() * TAU, 0.1 + 0.04 * rng.random::<f64>());
                Vector3::new(r * u.cos(), r * u.sin(), 1.0 + 0.0005 * rng.random::<f64>())
            })
            .collect();
        let fit = fit_rim_torus(&points, Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, -1.0), 0.12);
        assert!(fit.is_none(), "{fit:?}");
    }
}
