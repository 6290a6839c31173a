//! Circle hypotheses (wheels, valves): the filters, one rim's pieces merged, the rim's centre
//! and axis from the segment's points, and the grasp on the rim.

use std::f64::consts::{PI, TAU};

use nalgebra::Vector3;

use super::Context;
use super::types::{Evidence, EvidenceKind, JointHypothesis, JointKind, RejectReason, StandardError};
use crate::fitting::chains::EdgeChain;
use crate::fitting::geometry::{
    Circle3Fit, PlaneSource, TorusFit, angle_between_lines, fit_circle_3d_with, fit_rim_torus,
};

pub(super) struct CircleCandidate {
    pub(super) chains: Vec<usize>,
    pub(super) fit: Circle3Fit,
    pub(super) score: f64,
}

impl Context<'_> {
    pub(super) fn fit_circle(&self, points: &[Vector3<f64>]) -> Result<Circle3Fit, RejectReason> {
        let p = self.params;
        let fit = fit_circle_3d_with(points, &self.plane, p.circle_method, p.lm_max_iterations)
            .map_err(RejectReason::CircleFitFailed)?;
        if fit.rms_m > p.max_circle_rms_m {
            return Err(RejectReason::CircleRmsTooLarge { rms_m: fit.rms_m, max_m: p.max_circle_rms_m });
        }
        if fit.arc_span_rad < p.min_arc_span_rad {
            return Err(RejectReason::ArcTooShort { arc_span_rad: fit.arc_span_rad, min_rad: p.min_arc_span_rad });
        }
        let diameter_m = 2.0 * fit.radius_m;
        let (min_m, max_m) =
            (p.min_diameter_fraction * self.segment.diameter_m, p.max_diameter_fraction * self.segment.diameter_m);
        if diameter_m < min_m {
            return Err(RejectReason::DiameterTooSmall { diameter_m, min_m });
        }
        if diameter_m > max_m {
            return Err(RejectReason::DiameterTooLarge { diameter_m, max_m });
        }
        let angle_rad = angle_between_lines(&fit.normal, &self.normal);
        if angle_rad > p.max_axis_to_normal_rad {
            return Err(RejectReason::AxisFarFromNormal { angle_rad, max_rad: p.max_axis_to_normal_rad });
        }
        Ok(fit)
    }

    /// Axis preference (the thesis's tie-break made a score), arc coverage and fit quality.
    pub(super) fn circle_score(&self, fit: &Circle3Fit) -> f64 {
        let p = self.params;
        let angle = angle_between_lines(&fit.normal, &self.normal);
        let alignment = (-(angle / p.axis_score_scale_rad).powi(2)).exp();
        let coverage = 0.5 + 0.5 * (fit.arc_span_rad / PI).min(1.0);
        let quality = (-(fit.rms_m / p.max_circle_rms_m).powi(2)).exp();
        alignment * coverage * quality
    }
}

fn union_points(chains: &[EdgeChain], indices: &[usize]) -> Vec<Vector3<f64>> {
    indices.iter().flat_map(|&i| chains[i].points_m.iter().copied()).collect()
}

/// Greedy clustering, best score first: circles with the same axis line, centre and radius are
/// one rim broken into several chains; their union is refitted and kept when it still passes
/// the filters (a longer arc fits better), else the members stay separate.
pub(super) fn merge_circles(
    ctx: &Context,
    chains: &[EdgeChain],
    mut circles: Vec<CircleCandidate>,
) -> Vec<CircleCandidate> {
    let p = ctx.params;
    circles.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.chains.cmp(&b.chains)));
    let mut used = vec![false; circles.len()];
    let mut out = Vec::new();
    for i in 0..circles.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let seed = &circles[i].fit;
        let members: Vec<usize> = (i + 1..circles.len())
            .filter(|&j| {
                let f = &circles[j].fit;
                let d = f.center_m - seed.center_m;
                !used[j]
                    && angle_between_lines(&f.normal, &seed.normal) <= p.merge_angle_rad
                    && d.norm() <= p.merge_distance_m.max(0.1 * seed.radius_m)
                    && (f.radius_m - seed.radius_m).abs() <= p.merge_radius_fraction * seed.radius_m
            })
            .collect();
        if members.is_empty() {
            out.push(CircleCandidate { chains: circles[i].chains.clone(), fit: *seed, score: circles[i].score });
            continue;
        }
        let mut indices: Vec<usize> = circles[i].chains.clone();
        for &j in &members {
            indices.extend(circles[j].chains.iter().copied());
        }
        indices.sort_unstable();
        match ctx.fit_circle(&union_points(chains, &indices)) {
            Ok(fit) if fit.rms_m <= 1.5 * members.iter().map(|&j| circles[j].fit.rms_m).fold(seed.rms_m, f64::max) => {
                for &j in &members {
                    used[j] = true;
                }
                out.push(CircleCandidate { chains: indices, score: ctx.circle_score(&fit), fit });
            }
            _ => out.push(CircleCandidate { chains: circles[i].chains.clone(), fit: *seed, score: circles[i].score }),
        }
    }
    out
}

/// Which of `bins` equal sectors of the full turn `angle_rad` falls in.
fn angle_bin(angle_rad: f64, bins: usize) -> usize {
    ((angle_rad.rem_euclid(TAU) / TAU * bins as f64) as usize).min(bins - 1)
}

/// In-plane coordinates of `p` about `centre` (on the fitted circle's axes) when it lies
/// within `band_m` of a circle of the fit's radius there, radially and out of its plane.
fn on_ring(fit: &Circle3Fit, centre: &Vector3<f64>, p: &Vector3<f64>, band_m: f64) -> Option<(f64, f64)> {
    let d = p - centre;
    let (x, y) = (d.dot(&fit.in_plane_axes[0]), d.dot(&fit.in_plane_axes[1]));
    let near = ((x * x + y * y).sqrt() - fit.radius_m).abs() <= band_m && d.dot(&fit.normal).abs() <= band_m;
    near.then_some((x, y))
}

/// Angular bins of the rim-support test in [`rim_grasp_angle`].
const RIM_BINS: usize = 128;
/// Segment points this close to the circle (radially and out of its plane) show the rim there.
const RIM_SUPPORT_M: f64 = 0.015;
/// Points a bin needs to count as rim (one could be noise).
const RIM_MIN_POINTS: usize = 2;

/// The grasp on a wheel: the rim point nearest the camera (the camera is at the origin).
/// The rim is taken where the segment's points show it, all the way round, not only along
/// the edge chains the circle was fitted to: a rim whose edges broke up leaves a short arc
/// (a stretch of the far side, say) while the segment holds the whole ring. Without segment
/// points, or where none lie on the circle, the fitted arc stands in.
fn rim_grasp_angle(ctx: &Context, fit: &Circle3Fit) -> f64 {
    let mut support = [0usize; RIM_BINS];
    for p in ctx.segment.points_m.as_deref().unwrap_or_default() {
        if let Some((x, y)) = on_ring(fit, &fit.center_m, p, RIM_SUPPORT_M) {
            support[angle_bin(y.atan2(x), RIM_BINS)] += 1;
        }
    }
    let nearest = |angles: &mut dyn Iterator<Item = f64>| {
        angles.map(|a| (a, fit.point_at(a).norm())).min_by(|a, b| a.1.total_cmp(&b.1)).map(|(a, _)| a)
    };
    let on_rim = nearest(
        &mut (0..RIM_BINS).filter(|&k| support[k] >= RIM_MIN_POINTS).map(|k| (k as f64 + 0.5) / RIM_BINS as f64 * TAU),
    );
    const SAMPLES: usize = 64;
    on_rim
        .or_else(|| {
            nearest(&mut (0..=SAMPLES).map(|k| fit.arc_start_rad + fit.arc_span_rad * k as f64 / SAMPLES as f64))
        })
        .unwrap_or(fit.arc_start_rad)
}

/// Half width of the band about the fitted circle whose segment points locate the rim's centre.
const RIM_CENTRE_BAND_M: f64 = 0.025;
/// Angular sectors the band's points must cover (three quarters of them) to locate the centre.
const RIM_CENTRE_SECTORS: usize = 32;

/// The rim's centre from the segment's points about the fitted circle, when they go nearly
/// all round it, and the axis when a tube fits them. An outline's points sit where the view
/// grazes the rim's tube, higher on one side than the other when seen from above, which moves
/// a circle fitted to them by several millimetres (and a wheel turned about a wrong centre
/// falls short of its goal). The seen surface all round is no better as a ring: it is the
/// tube's near, upper side everywhere, so a ring through it is off the axis too. A torus fitted
/// to it has its centre and axis where the wheel's are; where the points are no tube, the
/// ring's centre stands in and the outline's axis stays. The radius stays the edge's.
pub(super) fn rim_centre(ctx: &Context, fit: &Circle3Fit) -> Option<Rim> {
    let points = ctx.segment.points_m.as_deref()?;
    let [e0, e1] = fit.in_plane_axes;
    let (mut centre, mut tube) = (fit.center_m, None);
    // Twice: the band follows the centre it moved.
    for _ in 0..2 {
        let mut sectors = [false; RIM_CENTRE_SECTORS];
        let (mut band, mut surface) = (Vec::new(), Vec::new());
        for p in points {
            if let Some((x, y)) = on_ring(fit, &centre, p, RIM_CENTRE_BAND_M) {
                sectors[angle_bin(y.atan2(x), RIM_CENTRE_SECTORS)] = true;
                band.push(nalgebra::Vector2::new(x, y));
                surface.push(*p);
            }
        }
        if sectors.iter().filter(|s| **s).count() * 4 < RIM_CENTRE_SECTORS * 3 {
            return None;
        }
        (centre, tube) = match fit_rim_torus(&surface, centre, fit.normal, fit.radius_m) {
            Some(torus) => (torus.center_m, Some(torus)),
            None => {
                let ring =
                    crate::fitting::circle2d::fit_circle(&band, ctx.params.circle_method, ctx.params.lm_max_iterations)
                        .ok()?;
                (centre + ring.center_m.x * e0 + ring.center_m.y * e1, None)
            }
        };
    }
    // A large move means the band held something else (a hub, a face): keep the edge's.
    ((centre - fit.center_m).norm() <= 0.2 * fit.radius_m).then_some(Rim { centre, tube })
}

/// Where [`rim_centre`] put a circle's axis: the centre, and the tube when one fitted.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rim {
    centre: Vector3<f64>,
    tube: Option<TorusFit>,
}

/// Circles of one wheel from different outlines (outer, inner, a spoke's end) fit tubes of
/// differing quality: a circle whose band holds more spoke than rim settles on a looser tube
/// off the axis (and the wheel turned about it falls short), where the rim's own fits
/// tightly. Each circle takes the best-fitting tube that lies about its own axis.
pub(super) fn best_rims(circles: &[CircleCandidate], rims: &[Option<Rim>]) -> Vec<Option<Rim>> {
    circles
        .iter()
        .zip(rims)
        .map(|(c, own)| {
            // A circle whose own band found no rim (a short arc of the inner outline, whose
            // centre is unreliable, and a wheel turned about it falls short) still takes the
            // tube of another circle of the same wheel.
            let reference = own.map_or(c.fit.center_m, |r| r.centre);
            let near = |t: &TorusFit| {
                (t.center_m - reference).norm() <= 0.25 * c.fit.radius_m
                    && angle_between_lines(&t.axis, &c.fit.normal) <= SAME_RIM_MAX_TILT_RAD
            };
            let best =
                rims.iter().flatten().filter_map(|r| r.tube).filter(near).min_by(|a, b| a.rms_m.total_cmp(&b.rms_m));
            best.map(|t| Rim { centre: t.center_m, tube: Some(t) }).or(*own)
        })
        .collect()
}

/// Two circles' tubes belong to one rim when their axes are this close (and their centres
/// within a quarter of the radius).
const SAME_RIM_MAX_TILT_RAD: f64 = 0.2;

pub(super) fn circle_hypothesis(ctx: &Context, c: &CircleCandidate, rim: Option<Rim>) -> JointHypothesis {
    // Where the centre came from, for the supervisor (and for a wheel turned about a wrong one).
    let centre_from = match rim {
        Some(Rim { tube: Some(_), .. }) => "centre and axis of a torus fitted to the rim's seen surface",
        Some(Rim { tube: None, .. }) => "centre of the rim's seen surface",
        None => "centre of the outline",
    };
    let mut refined = c.fit;
    if let Some(Rim { centre, tube }) = rim {
        refined.center_m = centre;
        if let Some(n) = tube.map(|t| t.axis) {
            let e0 = refined.in_plane_axes[0];
            let e0 = (e0 - n * e0.dot(&n)).normalize();
            refined.normal = n;
            refined.in_plane_axes = [e0, n.cross(&e0)];
        }
    }
    let fit = &refined;
    let grasp_angle = rim_grasp_angle(ctx, fit);
    let grasp = fit.point_at(grasp_angle);
    let angle_to_normal = angle_between_lines(&fit.normal, &ctx.normal);
    let plane = match fit.plane_source {
        PlaneSource::Own => "own plane",
        PlaneSource::Given => "segment plane",
    };
    JointHypothesis {
        kind: JointKind::Revolute { axis_point_m: fit.center_m, axis_direction: fit.normal },
        grasp_point_m: grasp,
        force_direction: fit.tangent_at(grasp_angle),
        standard_error: StandardError {
            direction_rad: fit.std_error.axis_rad,
            position_m: fit.std_error.center_m,
            radius_m: Some(fit.std_error.radius_m),
        },
        score: c.score,
        evidence: Evidence {
            kind: EvidenceKind::Circle { method: fit.method, plane_source: fit.plane_source },
            chain_indices: c.chains.clone(),
            n_points: fit.n_points,
            rms_m: fit.rms_m,
            arc_span_rad: Some(fit.arc_span_rad),
            radius_m: Some(fit.radius_m),
            line_length_m: None,
            axis_to_segment_normal_rad: angle_to_normal,
        },
        description: format!(
            "revolute (wheel/valve): circle r = {:.3} m over {:.0} deg, axis {:.1} deg from segment normal ({}, {}); {}",
            fit.radius_m,
            fit.arc_span_rad.to_degrees(),
            angle_to_normal.to_degrees(),
            fit.method.name(),
            plane,
            centre_from
        ),
    }
}
