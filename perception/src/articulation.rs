//! Joint estimation from motion (docs/design.md, Joint from motion; Sturm, Stachniss & Burgard,
//! JAIR 2011).
//!
//! Input: the tracked 6-DoF poses of one moving part, `base_from_part` per frame (from ICP), or
//! only its centroid trace. Output: rigid / prismatic / revolute / unknown, with the axis in the
//! base frame, the travelled distance (m) or angle (rad) and a confidence.
//!
//! Method:
//! 1. Each model explains pose k as `motion(q_k) * base_from_part_ref`: rigid (no motion),
//!    prismatic (translation `q_k` along a direction) and revolute (rotation by `q_k` about a
//!    line). The reference pose is shared, `q_k` is one latent configuration per sample.
//! 2. Likelihood: Gaussian on the part origin's position error (`translation_sigma_m` per axis)
//!    and on the log map of the orientation error (`rotation_sigma_rad` per axis), truncated per
//!    sample at the 99.9% chi-square quantile: a gross outlier (a bad ICP pose) costs a constant
//!    instead of dragging the fit, which makes this an inlier/outlier mixture likelihood.
//! 3. Fit: MSAC consensus over seeded hypotheses (single poses for rigid, pose pairs for
//!    prismatic, the screw of a pose pair for revolute: axis from the relative rotation's log map,
//!    point from `(I - R) p = t` in least squares), then least squares on the consensus set
//!    (closed form for rigid and prismatic, Levenberg-Marquardt for revolute), repeated until the
//!    consensus settles.
//! 4. Selection by BIC = robust chi-square + k ln n, n the number of pose samples, k the free
//!    parameters beyond the reference pose that all models share: rigid 0, prismatic
//!    2 (direction) + n - 1 (configurations, less the offset absorbed by the reference),
//!    revolute 4 (direction 2, point across the axis 2) + n - 1.
//! 5. Confidence: the BIC posterior of the chosen model, `exp(-BIC/2)` normalised over the three
//!    (equal to the logistic of half the BIC margin when the third model is negligible).
//!    [`JointClass::Unknown`] when: fewer than `min_samples` poses; too few samples agree with the
//!    best model; its residuals exceed the noise model; a moving model's travel is below the
//!    noise floor; rigid wins but a time-block test sees a drift (a motion too small to classify,
//!    not evidence of rigidity); or the confidence is below `min_confidence`.
//!
//! The axis direction is oriented along the observed motion (right-hand rule for revolute), so
//! `travel` (first to last consensus sample) is non-negative; use [`JointEstimate::travel_about`]
//! for the travel about another orientation of the axis.

mod models;
mod stats;
pub mod synthetic;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use models::{Fit, Kind, Shape, Track};

/// One tracked pose of the moving part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub time_s: f64,
    /// The part's pose in the robot base frame (e.g. from ICP tracking).
    pub base_from_part: Isometry3<f64>,
}

/// Noise model and decision thresholds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArticulationParams {
    /// Per-axis standard deviation of the part origin's tracked position (m).
    pub translation_sigma_m: f64,
    /// Per-axis standard deviation of the tracked orientation (rad, log map).
    pub rotation_sigma_rad: f64,
    /// Fewer samples than this give [`JointClass::Unknown`]. At least 3.
    pub min_samples: usize,
    /// A class below this confidence is reported as [`JointClass::Unknown`]. In [0, 1].
    pub min_confidence: f64,
    /// The best model must explain at least this fraction of the samples. In (0, 1].
    pub min_inlier_fraction: f64,
    /// Per-axis RMS residual of the best model over its sigma above which no model fits. >= 1.
    pub max_residual_ratio: f64,
    /// Travel below this many sigmas (translation, or rotation and arc length) is noise. >= 0.
    pub noise_floor_sigmas: f64,
    /// Significance of the drift test that stops a small motion from being called rigid: the
    /// rigid confidence is multiplied by `min(1, p / drift_alpha)`. In (0, 1).
    pub drift_alpha: f64,
}

impl Default for ArticulationParams {
    fn default() -> Self {
        Self {
            // Twice the Kinect-range ICP noise we simulate (1 mm, ~0.3 deg): a pessimistic
            // model costs sensitivity, an optimistic one costs false motions.
            translation_sigma_m: 0.002,
            rotation_sigma_rad: 0.01,
            min_samples: 5,
            min_confidence: 0.8,
            min_inlier_fraction: 0.75,
            max_residual_ratio: 1.5,
            noise_floor_sigmas: 3.0,
            drift_alpha: 0.1,
        }
    }
}

/// The joint class of a moving part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum JointClass {
    Rigid,
    Prismatic,
    Revolute,
    /// The evidence does not support any class (see [`JointEstimate::reason`]).
    Unknown,
}

/// One candidate model's fit, for diagnostics and for showing the alternatives.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFit {
    /// Rigid, Prismatic or Revolute (for centroid traces: static point, line, circle).
    pub class: JointClass,
    /// Robust chi-square + `free_parameters * ln n`; lower is better.
    pub bic: f64,
    /// BIC posterior among the competing models, in [0, 1]. A revolute fit whose rotation and
    /// path curvature are both below the noise floor (an axis metres away) is a translation in
    /// disguise and does not compete: posterior 0.
    pub posterior: f64,
    /// Parameters beyond the shared reference pose (see the module documentation).
    pub free_parameters: usize,
    /// Per sample: whether it is in the consensus set (chi-square below the truncation).
    pub inliers: Vec<bool>,
    /// Per-axis RMS of the consensus set's position residuals (m).
    pub rms_translation_m: f64,
    /// Per-axis RMS of the consensus set's rotation residuals (rad); 0 for centroid traces.
    pub rms_rotation_rad: f64,
    /// Axis direction, oriented along the observed motion; `None` for rigid.
    pub axis_direction_in_base: Option<Unit<Vector3<f64>>>,
    /// Point on a revolute axis, the one closest to the mean tracked position; `None` otherwise.
    pub axis_point_in_base: Option<Point3<f64>>,
    /// Configuration change from the first to the last consensus sample (m or rad, >= 0).
    pub travel: f64,
    /// Span of the consensus samples' configurations (m or rad).
    pub travel_range: f64,
    /// Per-sample configuration relative to the first consensus sample (m or rad).
    pub configurations: Vec<f64>,
}

/// The answer of [`estimate_joint`] / [`estimate_joint_from_centroids`].
#[derive(Debug, Clone, PartialEq)]
pub struct JointEstimate {
    pub class: JointClass,
    /// The model with the lowest BIC, even when `class` is Unknown; Unknown if nothing was fitted.
    pub best_fit: JointClass,
    /// Direction of a prismatic or revolute axis in base, oriented along the observed motion.
    pub axis_direction_in_base: Option<Unit<Vector3<f64>>>,
    /// Revolute only: the point of the axis closest to the mean tracked position.
    pub axis_point_in_base: Option<Point3<f64>>,
    /// Travel along / about the axis from the first to the last consensus sample (m or rad,
    /// >= 0 by the axis orientation); 0 unless prismatic or revolute.
    pub travel: f64,
    /// Confidence in `best_fit`, in [0, 1]: its BIC posterior, reduced for rigid by the drift test
    /// and 0 when the fit itself failed a check. A non-Unknown class has at least `min_confidence`.
    pub confidence: f64,
    /// Every fitted model (rigid, prismatic, revolute order; a model without any hypothesis is
    /// missing); empty when there were too few samples.
    pub fits: Vec<ModelFit>,
    /// Samples in the best model's consensus set.
    pub samples_used: usize,
    /// Why the class is Unknown, or a short summary.
    pub reason: String,
}

impl JointEstimate {
    /// The fit of one class, if it was fitted.
    pub fn fit(&self, class: JointClass) -> Option<&ModelFit> {
        self.fits.iter().find(|f| f.class == class)
    }

    /// The travel measured about / along `direction` instead of the estimate's own orientation
    /// (negative when the part moved against it); `None` without an axis.
    pub fn travel_about(&self, direction: &Unit<Vector3<f64>>) -> Option<f64> {
        let own = self.axis_direction_in_base?;
        Some(if own.dot(direction) >= 0.0 { self.travel } else { -self.travel })
    }
}

/// Difference between an estimated axis and the supervisor's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisComparison {
    /// Angle between the directions, ignoring their sign, in [0, pi/2].
    pub direction_error_rad: f64,
    /// Distance from the estimate's axis point (the one nearest the part) to the supervisor's
    /// line: the axis offset where it matters. `None` unless both points exist.
    pub point_distance_m: Option<f64>,
}

/// Invalid input; each variant names the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArticulationError {
    #[error("sample {index}: `{field}` is not finite")]
    NonFinite { index: usize, field: &'static str },
    #[error("sample {index}: `base_from_part.rotation` is not a unit quaternion (norm {norm})")]
    NotUnit { index: usize, norm: f64 },
    #[error("sample {index}: `time_s` {time_s} does not come after the previous {previous_s}")]
    Unsorted { index: usize, time_s: f64, previous_s: f64 },
    #[error("parameter `{field}` = {value} is out of range: {expected}")]
    InvalidParameter { field: &'static str, value: f64, expected: &'static str },
}

/// Chi-square 99.9% quantiles, 6 and 3 degrees of freedom: the per-sample truncation.
const TRUNCATION_POSE: f64 = 22.458;
const TRUNCATION_POSITION: f64 = 16.266;

fn validate_params(p: &ArticulationParams) -> Result<(), ArticulationError> {
    let check = |field: &'static str, value: f64, ok: bool, expected: &'static str| {
        if ok && value.is_finite() {
            Ok(())
        } else {
            Err(ArticulationError::InvalidParameter { field, value, expected })
        }
    };
    let v = p.translation_sigma_m;
    check("translation_sigma_m", v, v > 0.0, "finite and > 0")?;
    let v = p.rotation_sigma_rad;
    check("rotation_sigma_rad", v, v > 0.0, "finite and > 0")?;
    check("min_samples", p.min_samples as f64, p.min_samples >= 3, ">= 3")?;
    let v = p.min_confidence;
    check("min_confidence", v, (0.0..=1.0).contains(&v), "in [0, 1]")?;
    let v = p.min_inlier_fraction;
    check("min_inlier_fraction", v, v > 0.0 && v <= 1.0, "in (0, 1]")?;
    let v = p.max_residual_ratio;
    check("max_residual_ratio", v, v >= 1.0, ">= 1")?;
    let v = p.noise_floor_sigmas;
    check("noise_floor_sigmas", v, v >= 0.0, ">= 0")?;
    let v = p.drift_alpha;
    check("drift_alpha", v, v > 0.0 && v < 1.0, "in (0, 1)")
}

fn validate_times(times: impl Iterator<Item = f64>) -> Result<(), ArticulationError> {
    let mut previous: Option<f64> = None;
    for (index, time_s) in times.enumerate() {
        if !time_s.is_finite() {
            return Err(ArticulationError::NonFinite { index, field: "time_s" });
        }
        if let Some(previous_s) = previous.filter(|&p| time_s <= p) {
            return Err(ArticulationError::Unsorted { index, time_s, previous_s });
        }
        previous = Some(time_s);
    }
    Ok(())
}

/// Keeps a growing track's work bounded: once `samples` holds twice `cap`, every other sample
/// goes (the last one stays), so the poses keep spanning the whole motion, whose travelled
/// angle is what separates the joint types, at half the density.
pub fn bound_samples(samples: &mut Vec<PoseSample>, cap: usize) {
    if samples.len() < 2 * cap {
        return;
    }
    let last = samples.len() - 1;
    let mut i = 0;
    samples.retain(|_| {
        let keep = i % 2 == 0 || i == last;
        i += 1;
        keep
    });
}

/// Classify the joint of a tracked part from its poses (sorted by strictly increasing time).
///
/// Errors only for invalid input: a non-finite time or pose, a non-unit rotation, unsorted
/// times, parameters out of range. Too few samples is not an error: it gives Unknown.
pub fn estimate_joint(samples: &[PoseSample], params: &ArticulationParams) -> Result<JointEstimate, ArticulationError> {
    validate_params(params)?;
    validate_times(samples.iter().map(|s| s.time_s))?;
    for (index, s) in samples.iter().enumerate() {
        if !s.base_from_part.translation.vector.iter().all(|v| v.is_finite()) {
            return Err(ArticulationError::NonFinite { index, field: "base_from_part.translation" });
        }
        let q = s.base_from_part.rotation.as_ref();
        if !q.coords.iter().all(|v| v.is_finite()) {
            return Err(ArticulationError::NonFinite { index, field: "base_from_part.rotation" });
        }
        if (q.norm() - 1.0).abs() > 1e-6 {
            return Err(ArticulationError::NotUnit { index, norm: q.norm() });
        }
    }
    let track = Track {
        times_s: samples.iter().map(|s| s.time_s).collect(),
        positions: samples.iter().map(|s| s.base_from_part.translation.vector).collect(),
        rotations: Some(samples.iter().map(|s| s.base_from_part.rotation.to_rotation_matrix()).collect()),
    };
    Ok(estimate(&track, params))
}

/// Fallback for a centroid trace without orientation: static point vs line vs circle, by the
/// same penalised likelihood with the position term only (`rotation_sigma_rad` unused).
///
/// Weaker than [`estimate_joint`]: without the rotation a short arc is nearly a line (a 30
/// degree arc of radius 5 cm has a 1.7 mm sagitta), so short revolute motions come out as
/// prismatic or Unknown, and a part translating on a circle (parallelogram linkage) looks revolute.
pub fn estimate_joint_from_centroids(
    centroids: &[(f64, Point3<f64>)],
    params: &ArticulationParams,
) -> Result<JointEstimate, ArticulationError> {
    validate_params(params)?;
    validate_times(centroids.iter().map(|c| c.0))?;
    for (index, (_, p)) in centroids.iter().enumerate() {
        if !p.coords.iter().all(|v| v.is_finite()) {
            return Err(ArticulationError::NonFinite { index, field: "centroid" });
        }
    }
    let track = Track {
        times_s: centroids.iter().map(|c| c.0).collect(),
        positions: centroids.iter().map(|c| c.1.coords).collect(),
        rotations: None,
    };
    Ok(estimate(&track, params))
}

/// Compare an estimate's axis with the supervisor's; `None` when the estimate has no axis.
pub fn compare_axis(
    estimate: &JointEstimate,
    supervisor_direction: &Unit<Vector3<f64>>,
    supervisor_point: Option<&Point3<f64>>,
) -> Option<AxisComparison> {
    let direction = estimate.axis_direction_in_base?;
    let direction_error_rad = direction.dot(supervisor_direction).abs().min(1.0).acos();
    let point_distance_m = match (estimate.axis_point_in_base, supervisor_point) {
        (Some(own), Some(theirs)) => {
            let offset = own - theirs;
            Some((offset - supervisor_direction.into_inner() * supervisor_direction.dot(&offset)).norm())
        }
        _ => None,
    };
    Some(AxisComparison { direction_error_rad, point_distance_m })
}

fn class_of(kind: Kind) -> JointClass {
    match kind {
        Kind::Rigid => JointClass::Rigid,
        Kind::Prismatic => JointClass::Prismatic,
        Kind::Revolute => JointClass::Revolute,
    }
}

fn wrap_angle(a: f64) -> f64 {
    a - std::f64::consts::TAU * ((a + std::f64::consts::PI) / std::f64::consts::TAU).floor()
}

/// Turn a raw fit into a [`ModelFit`]: unwrap angles, orient the axis along the motion.
/// `shared`: configurations saved by rest runs sharing one.
fn summarise(track: &Track, kind: Kind, fit: &Fit, truncation: f64, shared: usize) -> ModelFit {
    let n = track.len();
    let free_parameters = match kind {
        Kind::Rigid => 0,
        Kind::Prismatic => n + 1 - shared,
        Kind::Revolute => n + 3 - shared,
    };
    let members: Vec<usize> = (0..n).filter(|&k| fit.inliers[k]).collect();
    let count = members.len().max(1) as f64;
    let rms = |v: &[nalgebra::Vector3<f64>]| {
        (members.iter().map(|&k| v[k].norm_squared()).sum::<f64>() / (3.0 * count)).sqrt()
    };
    let mut configurations = fit.configurations.clone();
    if kind == Kind::Revolute {
        // Unwrap against the previous consensus sample, so wheels may turn past half a turn
        // (as long as consecutive frames differ by less than that).
        let mut reference = members.first().map_or(0.0, |&k| configurations[k]);
        for (q, &inlier) in configurations.iter_mut().zip(&fit.inliers) {
            *q = reference + wrap_angle(*q - reference);
            if inlier {
                reference = *q;
            }
        }
    }
    let (first, last) = match (members.first(), members.last()) {
        (Some(&f), Some(&l)) => (configurations[f], configurations[l]),
        _ => (0.0, 0.0),
    };
    let sign = if last >= first { 1.0 } else { -1.0 };
    for q in &mut configurations {
        *q = sign * (*q - first);
    }
    let (low, high) = members
        .iter()
        .map(|&k| configurations[k])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| (lo.min(q), hi.max(q)));
    let travel_range = if members.is_empty() { 0.0 } else { high - low };
    let mean_position = members.iter().map(|&k| track.positions[k]).sum::<Vector3<f64>>() / count;
    let (axis_direction_in_base, axis_point_in_base) = match fit.model.shape {
        Shape::Rigid => (None, None),
        Shape::Prismatic { direction } => (Some(Unit::new_unchecked(direction.into_inner() * sign)), None),
        Shape::Revolute { direction, point } => {
            let u = direction.into_inner();
            let nearest = point + u * u.dot(&(mean_position - point));
            (Some(Unit::new_unchecked(u * sign)), Some(Point3::from(nearest)))
        }
    };
    ModelFit {
        class: class_of(kind),
        bic: fit.robust_cost(truncation) + free_parameters as f64 * (n as f64).ln(),
        posterior: 0.0,
        free_parameters,
        inliers: fit.inliers.clone(),
        rms_translation_m: rms(&fit.translation_residuals),
        rms_rotation_rad: rms(&fit.rotation_residuals),
        axis_direction_in_base,
        axis_point_in_base,
        travel: if kind == Kind::Rigid { 0.0 } else { (last - first).abs() },
        travel_range,
        configurations,
    }
}

/// Mean distance of the consensus positions from a fit's axis (0 without an axis point).
fn mean_radius(track: &Track, fit: &ModelFit) -> f64 {
    let (Some(point), Some(direction)) = (fit.axis_point_in_base, fit.axis_direction_in_base) else {
        return 0.0;
    };
    let offsets: Vec<f64> = (0..track.len())
        .filter(|&k| fit.inliers[k])
        .map(|k| {
            let d = track.positions[k] - point.coords;
            (d - direction.into_inner() * direction.dot(&d)).norm()
        })
        .collect();
    offsets.iter().sum::<f64>() / offsets.len().max(1) as f64
}

fn unknown(
    best_fit: JointClass,
    confidence: f64,
    fits: Vec<ModelFit>,
    samples_used: usize,
    reason: String,
) -> JointEstimate {
    JointEstimate {
        class: JointClass::Unknown,
        best_fit,
        axis_direction_in_base: None,
        axis_point_in_base: None,
        travel: 0.0,
        confidence,
        fits,
        samples_used,
        reason,
    }
}

fn estimate(track: &Track, params: &ArticulationParams) -> JointEstimate {
    let n = track.len();
    if n < params.min_samples {
        return unknown(
            JointClass::Unknown,
            0.0,
            Vec::new(),
            0,
            format!("too few samples: {n} (min_samples {})", params.min_samples),
        );
    }
    let with_rotation = track.rotations.is_some();
    let truncation = if with_rotation { TRUNCATION_POSE } else { TRUNCATION_POSITION };
    let noise = models::Noise {
        inv_sigma_t: 1.0 / params.translation_sigma_m,
        inv_sigma_r: if with_rotation { 1.0 / params.rotation_sigma_rad } else { 0.0 },
        truncation,
    };
    let rests = models::rest_runs(track, &noise);
    let raw: Vec<(Kind, Fit, usize)> = [Kind::Rigid, Kind::Prismatic, Kind::Revolute]
        .into_iter()
        .filter_map(|kind| models::fit(track, &noise, kind, params.translation_sigma_m).map(|f| (kind, f)))
        .map(|(kind, mut fit)| {
            let saved = models::share_rest_configurations(track, &noise, &mut fit, &rests, (n as f64).ln());
            (kind, fit, saved)
        })
        .collect();
    let mut fits: Vec<ModelFit> =
        raw.iter().map(|(kind, fit, saved)| summarise(track, *kind, fit, truncation, *saved)).collect();
    // A revolute fit whose rotation and path curvature are both below the noise floor is a
    // translation in disguise (an axis metres away, a tiny angle): it nests the prismatic model
    // and would only split its evidence, so it does not compete.
    let floor = params.noise_floor_sigmas;
    let effective_bic: Vec<f64> = fits
        .iter()
        .map(|f| {
            if f.class != JointClass::Revolute {
                return f.bic;
            }
            let rotation_seen = with_rotation && f.travel_range >= floor * params.rotation_sigma_rad;
            let sagitta = mean_radius(track, f) * (1.0 - (0.5 * f.travel_range.min(std::f64::consts::PI)).cos());
            if !rotation_seen && sagitta < floor * params.translation_sigma_m { f64::INFINITY } else { f.bic }
        })
        .collect();
    let Some(best_index) = (0..fits.len()).min_by(|&a, &b| effective_bic[a].total_cmp(&effective_bic[b])) else {
        return unknown(JointClass::Unknown, 0.0, fits, 0, "no model could be fitted".to_owned());
    };
    let lowest = effective_bic[best_index];
    let total: f64 = effective_bic.iter().map(|b| (-(b - lowest) / 2.0).exp()).sum();
    for (f, b) in fits.iter_mut().zip(&effective_bic) {
        f.posterior = (-(b - lowest) / 2.0).exp() / total;
    }
    let best = fits[best_index].clone();
    let runner_up = fits
        .iter()
        .filter(|f| f.class != best.class && f.posterior > 0.0)
        .min_by(|a, b| a.bic.total_cmp(&b.bic))
        .map_or_else(|| "none".to_owned(), |f| format!("{:?} by delta BIC {:.1}", f.class, f.bic - best.bic));
    let used = best.inliers.iter().filter(|&&i| i).count();
    let sigma_t = params.translation_sigma_m;
    let sigma_r = params.rotation_sigma_rad;

    if (used as f64) < params.min_inlier_fraction * n as f64 {
        let reason = format!(
            "only {used} of {n} samples agree with the best model ({:?}): tracking unreliable or a motion none of the models describes",
            best.class
        );
        return unknown(best.class, 0.0, fits, used, reason);
    }
    let ratio = params.max_residual_ratio;
    if best.rms_translation_m > ratio * sigma_t || (with_rotation && best.rms_rotation_rad > ratio * sigma_r) {
        let reason = format!(
            "best model ({:?}) leaves {:.2} mm / {:.2} deg RMS residuals against sigmas {:.2} mm / {:.2} deg: the motion fits no model or the sigmas are too small",
            best.class,
            best.rms_translation_m * 1e3,
            best.rms_rotation_rad.to_degrees(),
            sigma_t * 1e3,
            sigma_r.to_degrees()
        );
        return unknown(best.class, 0.0, fits, used, reason);
    }
    let mut confidence = best.posterior;
    let mut drift_p_value = 1.0;
    match best.class {
        JointClass::Prismatic if best.travel_range < floor * sigma_t => {
            let reason = format!("prismatic travel {:.2} mm is below the noise floor", best.travel_range * 1e3);
            return unknown(best.class, 0.0, fits, used, reason);
        }
        JointClass::Revolute => {
            let radius = mean_radius(track, &best);
            let rotation_seen = with_rotation && best.travel_range >= floor * sigma_r;
            if !rotation_seen && best.travel_range * radius < floor * sigma_t {
                let reason = format!(
                    "revolute travel {:.2} deg (arc {:.2} mm) is below the noise floor",
                    best.travel_range.to_degrees(),
                    best.travel_range * radius * 1e3
                );
                return unknown(best.class, 0.0, fits, used, reason);
            }
        }
        JointClass::Rigid => {
            if let Some((_, rigid, _)) = raw.iter().find(|(k, _, _)| *k == Kind::Rigid) {
                let members: Vec<usize> = (0..n).filter(|&k| rigid.inliers[k]).collect();
                let times: Vec<f64> = members.iter().map(|&k| track.times_s[k]).collect();
                // A linear trend catches a slow monotone motion best, three time blocks an
                // out-and-back; Bonferroni over the tests and channels.
                let blocks = if members.len() >= 9 { 3 } else { 2 };
                let pick = |v: &[Vector3<f64>]| members.iter().map(|&k| v[k]).collect::<Vec<_>>();
                let mut channels = vec![pick(&rigid.translation_residuals)];
                if with_rotation {
                    channels.push(pick(&rigid.rotation_residuals));
                }
                let tests = 2 * channels.len();
                let smallest = channels
                    .iter()
                    .map(|r| stats::trend_p_value(&times, r).min(stats::block_drift_p_value(r, blocks)))
                    .fold(1.0, f64::min);
                let p = (tests as f64 * smallest).min(1.0);
                drift_p_value = p;
                confidence *= (p / params.drift_alpha).min(1.0);
                if confidence < params.min_confidence {
                    let reason = format!(
                        "no motion above the noise model, but the samples drift over time (p = {p:.2e}): a motion too small to classify"
                    );
                    return unknown(best.class, confidence, fits, used, reason);
                }
            }
        }
        _ => {}
    }
    if confidence < params.min_confidence {
        let reason = format!(
            "ambiguous: best {:?} at confidence {confidence:.2} (min {:.2}), next {runner_up}",
            best.class, params.min_confidence
        );
        return unknown(best.class, confidence, fits, used, reason);
    }
    let summary = match best.class {
        JointClass::Prismatic => format!("prismatic, travel {:.1} mm; next {runner_up}", best.travel * 1e3),
        JointClass::Revolute => format!("revolute, travel {:.1} deg; next {runner_up}", best.travel.to_degrees()),
        _ => format!("rigid: no motion above the noise model (drift test p = {drift_p_value:.2}); next {runner_up}"),
    };
    JointEstimate {
        class: best.class,
        best_fit: best.class,
        axis_direction_in_base: best.axis_direction_in_base,
        axis_point_in_base: best.axis_point_in_base,
        travel: best.travel,
        confidence,
        fits,
        samples_used: used,
        reason: summary,
    }
}

#[cfg(test)]
mod bound_samples_tests {
    use super::*;

    fn track(n: usize) -> Vec<PoseSample> {
        (0..n).map(|i| PoseSample { time_s: i as f64, base_from_part: Isometry3::identity() }).collect()
    }

    #[test]
    fn a_short_track_is_kept_whole() {
        let mut s = track(7);
        bound_samples(&mut s, 4);
        assert_eq!(s.len(), 7);
    }

    #[test]
    fn a_long_track_keeps_every_other_sample_and_its_end() {
        let mut s = track(8);
        bound_samples(&mut s, 4);
        let times: Vec<f64> = s.iter().map(|p| p.time_s).collect();
        assert_eq!(times, [0.0, 2.0, 4.0, 6.0, 7.0]);
        let mut s = track(9);
        bound_samples(&mut s, 4);
        let times: Vec<f64> = s.iter().map(|p| p.time_s).collect();
        assert_eq!(times, [0.0, 2.0, 4.0, 6.0, 8.0]);
    }
}
