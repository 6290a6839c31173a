//! The three motion models, their robust fits (MSAC consensus, then least squares on the
//! consensus set) and their per-sample residuals.
//!
//! Every model explains pose k as `motion(q_k) * base_from_part_ref`, with a reference pose
//! `(rotation_ref, position_ref)` shared by all models and one latent configuration `q_k` per
//! sample: rigid `motion = I`; prismatic a translation `q_k d`; revolute a rotation by `q_k` about
//! the line `(point, direction)`. Residuals are the part origin's position error over the
//! translation sigma and the rotation error's log map (base frame) over the rotation sigma. With
//! no orientations (centroid traces) only the position term is used: the same models are then
//! "static point", "line" and "circle".

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// Fixed seed for the consensus sampling, so that an estimate is a pure function of its input.
const CONSENSUS_SEED: u64 = 0x5eed_a271_c0de;
/// Hypotheses drawn per model; 64 pairs hit an outlier-free pair with probability
/// 1 - (1 - 0.8^2)^64 ~ 1 even at 20% outliers.
const HYPOTHESES: usize = 64;
/// Step for the numeric Jacobian (metres and radians are both O(0.01-1) here).
const JACOBIAN_STEP: f64 = 1e-6;

/// The observations, positions and (unless centroid-only) orientations, in base.
#[derive(Debug)]
pub(crate) struct Track {
    pub times_s: Vec<f64>,
    pub positions: Vec<Vector3<f64>>,
    pub rotations: Option<Vec<Rotation3<f64>>>,
}

impl Track {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    fn rotation(&self, k: usize) -> Rotation3<f64> {
        self.rotations.as_ref().map_or_else(Rotation3::identity, |r| r[k])
    }
}

/// The noise model: inverse sigmas and the truncation of the per-sample chi-square.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Noise {
    pub inv_sigma_t: f64,
    pub inv_sigma_r: f64,
    /// A sample whose chi-square exceeds this is an outlier and costs exactly this much (a
    /// truncated quadratic: Gaussian inliers plus a uniform outlier floor).
    pub truncation: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Shape {
    Rigid,
    Prismatic { direction: Unit<Vector3<f64>> },
    Revolute { direction: Unit<Vector3<f64>>, point: Vector3<f64> },
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Model {
    pub rotation_ref: Rotation3<f64>,
    pub position_ref: Vector3<f64>,
    pub shape: Shape,
}

/// A robust fit: the model, each sample's configuration and chi-square, and the consensus set.
#[derive(Debug, Clone)]
pub(crate) struct Fit {
    pub model: Model,
    pub configurations: Vec<f64>,
    pub chi2: Vec<f64>,
    pub inliers: Vec<bool>,
    /// Unscaled residuals (translation in m, rotation log map in rad) per sample.
    pub translation_residuals: Vec<Vector3<f64>>,
    pub rotation_residuals: Vec<Vector3<f64>>,
}

impl Fit {
    pub fn robust_cost(&self, truncation: f64) -> f64 {
        self.chi2.iter().map(|c| c.min(truncation)).sum()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Rigid,
    Prismatic,
    Revolute,
}

/// Unscaled residuals of sample k under `model` at configuration `q`.
fn residuals(track: &Track, model: &Model, k: usize, q: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (motion, predicted) = match model.shape {
        Shape::Rigid => (Rotation3::identity(), model.position_ref),
        Shape::Prismatic { direction } => (Rotation3::identity(), model.position_ref + direction.into_inner() * q),
        Shape::Revolute { direction, point } => {
            let motion = Rotation3::from_axis_angle(&direction, q);
            (motion, point + motion * (model.position_ref - point))
        }
    };
    let translation = track.positions[k] - predicted;
    let rotation = match &track.rotations {
        Some(r) => (r[k] * (motion * model.rotation_ref).inverse()).scaled_axis(),
        None => Vector3::zeros(),
    };
    (translation, rotation)
}

fn scaled(track: &Track, noise: &Noise, model: &Model, k: usize, q: f64) -> SVector<f64, 6> {
    let (t, r) = residuals(track, model, k, q);
    let t = t * noise.inv_sigma_t;
    let r = r * noise.inv_sigma_r;
    SVector::<f64, 6>::new(t.x, t.y, t.z, r.x, r.y, r.z)
}

fn chi2(track: &Track, noise: &Noise, model: &Model, k: usize, q: f64) -> f64 {
    scaled(track, noise, model, k, q).norm_squared()
}

fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor()
}

/// The best configuration of sample k under `model` (and its chi-square). Prismatic is closed
/// form; revolute starts from the rotation's twist about the axis, the position's angle about it
/// and `warm`, then takes a few Newton steps, since the two channels weigh differently.
fn best_configuration(
    track: &Track,
    noise: &Noise,
    model: &Model,
    k: usize,
    warm: Option<f64>,
    polish: bool,
) -> (f64, f64) {
    match model.shape {
        Shape::Rigid => (0.0, chi2(track, noise, model, k, 0.0)),
        Shape::Prismatic { direction } => {
            let q = direction.dot(&(track.positions[k] - model.position_ref));
            (q, chi2(track, noise, model, k, q))
        }
        Shape::Revolute { direction, point } => {
            let u = direction.into_inner();
            let mut candidates = Vec::with_capacity(3);
            if track.rotations.is_some() {
                let relative =
                    UnitQuaternion::from_rotation_matrix(&(track.rotation(k) * model.rotation_ref.inverse()));
                candidates.push(wrap_angle(2.0 * relative.imag().dot(&u).atan2(relative.w)));
            }
            let from = model.position_ref - point;
            let to = track.positions[k] - point;
            let from_perp = from - u * u.dot(&from);
            let to_perp = to - u * u.dot(&to);
            if from_perp.norm() > 1e-9 && to_perp.norm() > 1e-9 {
                candidates.push(u.dot(&from_perp.cross(&to_perp)).atan2(from_perp.dot(&to_perp)));
            }
            if let Some(w) = warm {
                candidates.push(w);
            }
            let (mut q, mut best) = candidates
                .iter()
                .map(|&q| (q, chi2(track, noise, model, k, q)))
                .fold((0.0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            if !best.is_finite() {
                return (0.0, chi2(track, noise, model, k, 0.0));
            }
            if polish {
                let h = 1e-5;
                for _ in 0..4 {
                    let plus = chi2(track, noise, model, k, q + h);
                    let minus = chi2(track, noise, model, k, q - h);
                    let curvature = (plus - 2.0 * best + minus) / (h * h);
                    if curvature <= 0.0 {
                        break;
                    }
                    let trial = q - (plus - minus) / (2.0 * h) / curvature;
                    let value = chi2(track, noise, model, k, trial);
                    if value >= best {
                        break;
                    }
                    q = trial;
                    best = value;
                }
            }
            (q, best)
        }
    }
}

fn evaluate(track: &Track, noise: &Noise, model: Model, warm: Option<&[f64]>) -> Fit {
    let n = track.len();
    let mut fit = Fit {
        model,
        configurations: Vec::with_capacity(n),
        chi2: Vec::with_capacity(n),
        inliers: Vec::with_capacity(n),
        translation_residuals: Vec::with_capacity(n),
        rotation_residuals: Vec::with_capacity(n),
    };
    for k in 0..n {
        let (q, c) = best_configuration(track, noise, &model, k, warm.map(|w| w[k]), true);
        let (t, r) = residuals(track, &model, k, q);
        fit.configurations.push(q);
        fit.chi2.push(c);
        fit.inliers.push(c <= noise.truncation);
        fit.translation_residuals.push(t);
        fit.rotation_residuals.push(r);
    }
    fit
}

/// Consecutive samples at rest, this many or more, may share one configuration.
const MIN_REST_SAMPLES: usize = 10;

/// Runs of at least [`MIN_REST_SAMPLES`] consecutive samples that stay within the noise model
/// of the run's first (the robust cost's chi-square bound, on the difference of two samples).
/// A part at rest has one configuration however long it rests: giving each sample its own
/// costs the moving models `ln n` apiece, so a long rest around a short motion would make the
/// motion cheaper as outliers of "rigid" (a supervisor watching a part for seconds before the
/// robot moves it). Each model then shares a run's configuration where that is the cheaper
/// description ([`share_rest_configurations`]).
pub(crate) fn rest_runs(track: &Track, noise: &Noise) -> Vec<std::ops::Range<usize>> {
    let n = track.len();
    // Each sample carries the noise once, so their difference twice.
    let apart = |a: usize, b: usize| {
        let translation = ((track.positions[b] - track.positions[a]) * noise.inv_sigma_t).norm_squared();
        let rotation = (track.rotation(a).transpose() * track.rotation(b)).scaled_axis() * noise.inv_sigma_r;
        0.5 * (translation + rotation.norm_squared())
    };
    let mut runs = Vec::new();
    let mut start = 0;
    while start < n {
        let mut end = start + 1;
        while end < n && apart(start, end) <= noise.truncation {
            end += 1;
        }
        if end - start >= MIN_REST_SAMPLES {
            runs.push(start..end);
            start = end;
        } else {
            start += 1;
        }
    }
    runs
}

/// Gives the samples of each run in `runs` one shared configuration (the mean of their own:
/// each one's chi-square is nearly the same quadratic in it) where that describes the run
/// more cheaply than a configuration each: where its robust cost grows by less than
/// `cost_per_configuration` times the configurations saved. Returns how many were saved.
/// A rigid fit has no configurations to share.
pub(crate) fn share_rest_configurations(
    track: &Track,
    noise: &Noise,
    fit: &mut Fit,
    runs: &[std::ops::Range<usize>],
    cost_per_configuration: f64,
) -> usize {
    if matches!(fit.model.shape, Shape::Rigid) {
        return 0;
    }
    let revolute = matches!(fit.model.shape, Shape::Revolute { .. });
    let mut saved = 0;
    for run in runs {
        let first = fit.configurations[run.start];
        // Angles about the first, so that a run at +-pi does not average to zero.
        let offset = |q: f64| if revolute { wrap_angle(q - first) } else { q - first };
        let shared = first + run.clone().map(|k| offset(fit.configurations[k])).sum::<f64>() / run.len() as f64;
        let chi2_shared: Vec<f64> = run.clone().map(|k| chi2(track, noise, &fit.model, k, shared)).collect();
        let own: f64 = run.clone().map(|k| fit.chi2[k].min(noise.truncation)).sum();
        let common: f64 = chi2_shared.iter().map(|c| c.min(noise.truncation)).sum();
        if common - own < (run.len() - 1) as f64 * cost_per_configuration {
            for (k, c) in run.clone().zip(chi2_shared) {
                let (t, r) = residuals(track, &fit.model, k, shared);
                fit.configurations[k] = shared;
                fit.chi2[k] = c;
                fit.inliers[k] = c <= noise.truncation;
                fit.translation_residuals[k] = t;
                fit.rotation_residuals[k] = r;
            }
            saved += run.len() - 1;
        }
    }
    saved
}

fn msac_cost(track: &Track, noise: &Noise, model: &Model) -> f64 {
    (0..track.len()).map(|k| best_configuration(track, noise, model, k, None, false).1.min(noise.truncation)).sum()
}

fn rotation_mean(track: &Track, inliers: &[bool]) -> Rotation3<f64> {
    let Some(rotations) = &track.rotations else {
        return Rotation3::identity();
    };
    let members: Vec<&Rotation3<f64>> = rotations.iter().zip(inliers).filter(|(_, i)| **i).map(|(r, _)| r).collect();
    let Some(first) = members.first() else {
        return Rotation3::identity();
    };
    // Karcher mean: a few fixed-point steps from a member converge for rotations within ~1 rad.
    let mut mean = **first;
    for _ in 0..8 {
        let step =
            members.iter().map(|r| (*r * mean.inverse()).scaled_axis()).sum::<Vector3<f64>>() / members.len() as f64;
        mean = Rotation3::new(step) * mean;
        if step.norm() < 1e-12 {
            break;
        }
    }
    mean
}

fn position_mean(track: &Track, inliers: &[bool]) -> Option<Vector3<f64>> {
    let (sum, count) = track
        .positions
        .iter()
        .zip(inliers)
        .filter(|(_, i)| **i)
        .fold((Vector3::zeros(), 0usize), |(s, c), (p, _)| (s + p, c + 1));
    (count > 0).then(|| sum / count as f64)
}

/// Least squares rigid fit: the Karcher mean orientation and the mean position are the ML pose.
fn refit_rigid(track: &Track, inliers: &[bool], previous: &Model) -> Model {
    let Some(position_ref) = position_mean(track, inliers) else {
        return *previous;
    };
    Model { rotation_ref: rotation_mean(track, inliers), position_ref, shape: Shape::Rigid }
}

/// Least squares prismatic fit: rotation and translation decouple, so the ML line is the
/// principal axis of the positions and the ML orientation their Karcher mean.
fn refit_prismatic(track: &Track, inliers: &[bool], previous: &Model) -> Model {
    let Some(mean) = position_mean(track, inliers) else {
        return *previous;
    };
    let scatter = track
        .positions
        .iter()
        .zip(inliers)
        .filter(|(_, i)| **i)
        .fold(Matrix3::zeros(), |s, (p, _)| s + (p - mean) * (p - mean).transpose());
    let eigen = scatter.symmetric_eigen();
    let largest = eigen.eigenvalues.imax();
    let direction = Unit::new_normalize(eigen.eigenvectors.column(largest).into_owned());
    Model { rotation_ref: rotation_mean(track, inliers), position_ref: mean, shape: Shape::Prismatic { direction } }
}

fn tangent_basis(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if u.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let b1 = u.cross(&helper).normalize();
    (b1, u.cross(&b1))
}

/// Revolute globals perturbed in the local chart: direction (2), point across the axis (2),
/// reference orientation (3, base frame), reference position (3).
fn perturb_revolute(model: &Model, delta: &SVector<f64, 10>) -> Model {
    let Shape::Revolute { direction, point } = model.shape else {
        return *model;
    };
    let (b1, b2) = tangent_basis(&direction);
    Model {
        rotation_ref: Rotation3::new(Vector3::new(delta[4], delta[5], delta[6])) * model.rotation_ref,
        position_ref: model.position_ref + Vector3::new(delta[7], delta[8], delta[9]),
        shape: Shape::Revolute {
            direction: Unit::new_normalize(direction.into_inner() + b1 * delta[0] + b2 * delta[1]),
            point: point + b1 * delta[2] + b2 * delta[3],
        },
    }
}

/// Levenberg-Marquardt over the revolute globals and every consensus sample's angle. The
/// angles enter one sample each, so they are eliminated by a Schur complement and each step
/// solves a 10x10 system; the gauge (angle offset against reference pose) is held by damping.
fn refit_revolute(
    track: &Track,
    noise: &Noise,
    inliers: &[bool],
    model: &Model,
    configurations: &[f64],
) -> (Model, Vec<f64>) {
    let members: Vec<usize> = (0..track.len()).filter(|&k| inliers[k]).collect();
    let mut model = *model;
    let mut angles: Vec<f64> = members.iter().map(|&k| configurations[k]).collect();
    let cost_of =
        |m: &Model, a: &[f64]| -> f64 { members.iter().zip(a).map(|(&k, &q)| chi2(track, noise, m, k, q)).sum() };
    let mut cost = cost_of(&model, &angles);
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let perturbed: Vec<(Model, Model)> = (0..10)
            .map(|p| {
                let mut delta = SVector::<f64, 10>::zeros();
                delta[p] = JACOBIAN_STEP;
                (perturb_revolute(&model, &delta), perturb_revolute(&model, &(-delta)))
            })
            .collect();
        let mut a = SMatrix::<f64, 10, 10>::zeros();
        let mut g = SVector::<f64, 10>::zeros();
        let mut couplings = Vec::with_capacity(members.len());
        for (&k, &q) in members.iter().zip(&angles) {
            let r = scaled(track, noise, &model, k, q);
            let mut jg = SMatrix::<f64, 6, 10>::zeros();
            for (p, (plus, minus)) in perturbed.iter().enumerate() {
                let column =
                    (scaled(track, noise, plus, k, q) - scaled(track, noise, minus, k, q)) / (2.0 * JACOBIAN_STEP);
                jg.set_column(p, &column);
            }
            let jq = (scaled(track, noise, &model, k, q + JACOBIAN_STEP)
                - scaled(track, noise, &model, k, q - JACOBIAN_STEP))
                / (2.0 * JACOBIAN_STEP);
            a += jg.transpose() * jg;
            g += jg.transpose() * r;
            couplings.push((jg.transpose() * jq, jq.norm_squared(), jq.dot(&r)));
        }
        let mut improved = false;
        while lambda < 1e10 {
            let mut s = a;
            let mut rhs = g;
            for p in 0..10 {
                s[(p, p)] += lambda * a[(p, p)].max(1e-9);
            }
            let damped: Vec<f64> = couplings.iter().map(|(_, d, _)| d * (1.0 + lambda) + 1e-12).collect();
            for ((b, _, e), d) in couplings.iter().zip(&damped) {
                s -= b * b.transpose() / *d;
                rhs -= b * (*e / *d);
            }
            let Some(cholesky) = s.cholesky() else {
                lambda *= 4.0;
                continue;
            };
            let step = -cholesky.solve(&rhs);
            let trial_model = perturb_revolute(&model, &step);
            let trial_angles: Vec<f64> = angles
                .iter()
                .zip(couplings.iter().zip(&damped))
                .map(|(q, ((b, _, e), d))| q - (e + b.dot(&step)) / d)
                .collect();
            let trial_cost = cost_of(&trial_model, &trial_angles);
            if trial_cost.is_finite() && trial_cost < cost {
                let relative_gain = (cost - trial_cost) / cost.max(1e-300);
                model = trial_model;
                angles = trial_angles;
                cost = trial_cost;
                lambda = (lambda / 3.0).max(1e-7);
                improved = relative_gain > 1e-10;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let mut out = configurations.to_vec();
    for (&k, &q) in members.iter().zip(&angles) {
        out[k] = q;
    }
    (model, out)
}

fn hypotheses(track: &Track, kind: Kind, sigma_t: f64) -> Vec<Model> {
    let n = track.len();
    let mut rng = Pcg64::seed_from_u64(CONSENSUS_SEED);
    let mut out = Vec::new();
    match kind {
        Kind::Rigid => {
            for _ in 0..HYPOTHESES.min(n) {
                let i = if n <= HYPOTHESES { out.len() } else { rng.random_range(0..n) };
                out.push(Model {
                    rotation_ref: track.rotation(i),
                    position_ref: track.positions[i],
                    shape: Shape::Rigid,
                });
            }
        }
        Kind::Prismatic => {
            for _ in 0..HYPOTHESES {
                let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
                let chord = track.positions[j] - track.positions[i];
                // Below the noise the chord's direction is noise, not a hypothesis.
                if chord.norm() > 2.0 * sigma_t {
                    out.push(Model {
                        rotation_ref: track.rotation(i),
                        position_ref: track.positions[i],
                        shape: Shape::Prismatic { direction: Unit::new_normalize(chord) },
                    });
                }
            }
            if out.is_empty() {
                out.push(refit_prismatic(
                    track,
                    &vec![true; n],
                    &Model { rotation_ref: track.rotation(0), position_ref: track.positions[0], shape: Shape::Rigid },
                ));
            }
        }
        Kind::Revolute if track.rotations.is_some() => {
            for _ in 0..HYPOTHESES {
                let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
                let relative = track.rotation(j) * track.rotation(i).inverse();
                let axis_angle = relative.scaled_axis();
                if axis_angle.norm() < 1e-6 {
                    continue;
                }
                // Points p on the axis satisfy (I - R) p = t; the min-norm solution lies across it.
                let translation = track.positions[j] - relative * track.positions[i];
                let Ok(point) = (Matrix3::identity() - relative.matrix()).svd(true, true).solve(&translation, 1e-9)
                else {
                    continue;
                };
                out.push(Model {
                    rotation_ref: track.rotation(i),
                    position_ref: track.positions[i],
                    shape: Shape::Revolute { direction: Unit::new_normalize(axis_angle), point },
                });
            }
        }
        Kind::Revolute => {
            // Centroid traces: the circle through three samples.
            for _ in 0..HYPOTHESES {
                let (i, j, l) = (rng.random_range(0..n), rng.random_range(0..n), rng.random_range(0..n));
                let a = track.positions[i];
                let ab = track.positions[j] - a;
                let ac = track.positions[l] - a;
                let w = ab.cross(&ac);
                if w.norm_squared() < 1e-18 || ab.norm() < 2.0 * sigma_t || ac.norm() < 2.0 * sigma_t {
                    continue;
                }
                let centre = a
                    + (w.cross(&ab) * ac.norm_squared() + ac.cross(&w) * ab.norm_squared()) / (2.0 * w.norm_squared());
                out.push(Model {
                    rotation_ref: Rotation3::identity(),
                    position_ref: a,
                    shape: Shape::Revolute { direction: Unit::new_normalize(w), point: centre },
                });
            }
        }
    }
    out
}

/// Robust fit of one model: the best MSAC hypothesis, then least squares on its consensus set,
/// re-deciding the consensus until it settles. `None` when no hypothesis exists (for instance
/// no rotation at all for revolute, or collinear centroids for a circle).
pub(crate) fn fit(track: &Track, noise: &Noise, kind: Kind, sigma_t: f64) -> Option<Fit> {
    let start = hypotheses(track, kind, sigma_t)
        .into_iter()
        .map(|m| (msac_cost(track, noise, &m), m))
        .filter(|(c, _)| c.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0))?
        .1;
    let mut current = evaluate(track, noise, start, None);
    for _ in 0..6 {
        let needed = match kind {
            Kind::Rigid => 1,
            Kind::Prismatic => 2,
            Kind::Revolute => 3,
        };
        if current.inliers.iter().filter(|&&i| i).count() < needed {
            break;
        }
        let (model, warm) = match kind {
            Kind::Rigid => (refit_rigid(track, &current.inliers, &current.model), None),
            Kind::Prismatic => (refit_prismatic(track, &current.inliers, &current.model), None),
            Kind::Revolute => {
                let (m, q) = refit_revolute(track, noise, &current.inliers, &current.model, &current.configurations);
                (m, Some(q))
            }
        };
        let next = evaluate(track, noise, model, warm.as_deref());
        let settled = next.inliers == current.inliers;
        if next.robust_cost(noise.truncation) > current.robust_cost(noise.truncation) + 1e-9 {
            // A refit that scores worse under the robust cost is a consensus oscillation; stop.
            break;
        }
        current = next;
        if settled {
            break;
        }
    }
    Some(current)
}
