//! Straight-edge hypotheses (flap hinges, lever bars, drawer pulls): a chain's straight runs,
//! collinear pieces joined, and where the segment lies about each edge.

use std::f64::consts::PI;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::Context;
use super::types::{Evidence, EvidenceKind, JointHypothesis, JointKind, RejectReason, StandardError};
use crate::fitting::geometry::{LineFit, angle_between_lines, fit_line_3d};

pub(super) struct LineCandidate {
    pub(super) chains: Vec<usize>,
    /// The points fitted: a whole chain, a straight run of one, or the union of merged ones.
    pub(super) points: Vec<Vector3<f64>>,
    pub(super) fit: LineFit,
}

impl Context<'_> {
    /// A straight edge in the segment's plane, of any length.
    pub(super) fn fit_line_piece(&self, points: &[Vector3<f64>]) -> Result<LineFit, RejectReason> {
        let p = self.params;
        let fit = fit_line_3d(points).map_err(RejectReason::LineFitFailed)?;
        if !fit.is_straight(p.line_max_rms_m) {
            return Err(RejectReason::NotStraight { rms_m: fit.rms_m, max_m: p.line_max_rms_m });
        }
        let angle_rad = (fit.direction.dot(&self.normal).abs().min(1.0)).asin();
        let distance_m = (fit.point_m - self.segment.plane_point_m).dot(&self.normal).abs();
        if angle_rad > p.max_line_out_of_plane_rad || distance_m > p.max_line_to_plane_distance_m {
            return Err(RejectReason::LineOutOfPlane { angle_rad, distance_m });
        }
        Ok(fit)
    }

    pub(super) fn long_enough(&self, fit: &LineFit) -> Result<(), RejectReason> {
        let min_m = self.params.min_line_length_fraction * self.segment.diameter_m;
        if fit.length_m < min_m {
            return Err(RejectReason::LineTooShort { length_m: fit.length_m, min_m });
        }
        Ok(())
    }

    /// The priors on where a hinge runs that no edge tells (`along_sight_hinge_factor`,
    /// `off_level_hinge_factor`), for a hinge along `direction`.
    fn hinge_direction_factor(&self, direction: &Vector3<f64>) -> f64 {
        let p = self.params;
        let direction = direction.normalize();
        let sight = self.segment.centroid_m.try_normalize(1e-12).unwrap_or_else(Vector3::z);
        // Its length is the sine of the incidence.
        let in_plane = sight - self.normal * sight.dot(&self.normal);
        let oblique = in_plane.norm() >= 30_f64.to_radians().sin();
        let along_sight = direction.dot(&in_plane.normalize()).abs() > 45_f64.to_radians().cos();
        let sight_factor = if oblique && along_sight { p.along_sight_hinge_factor } else { 1.0 };
        // A level or upright panel has no level line to go by.
        let tilted = |up: &Vector3<f64>| {
            let tilt_rad = angle_between_lines(up, &self.normal);
            tilt_rad >= p.min_hinge_tilt_rad && tilt_rad <= 0.5 * PI - p.min_hinge_tilt_rad
        };
        let level_factor = match self.segment.up_in_camera.map(|up| up.normalize()).filter(tilted) {
            Some(up) => {
                let level = up.cross(&self.normal).normalize();
                let off_level = direction.dot(&level).abs() < 45_f64.to_radians().cos();
                if off_level { p.off_level_hinge_factor } else { 1.0 }
            }
            None => 1.0,
        };
        sight_factor * level_factor
    }

    fn line_quality(&self, fit: &LineFit) -> f64 {
        let p = self.params;
        let length = (fit.length_m / (0.7 * self.segment.diameter_m)).min(1.0);
        let straightness = (-(fit.rms_m / p.line_max_rms_m).powi(2)).exp();
        let in_plane = 1.0 - fit.direction.dot(&self.normal).abs();
        length * straightness * in_plane
    }
}

/// A chain point farther than this from the chord of its run splits the run there.
pub(super) const CORNER_SPLIT_M: f64 = 0.008;

/// The runs of `points` that keep within `tol_m` of their chords (Ramer-Douglas-Peucker
/// splitting at the farthest point), in walking order; neighbouring runs share their corner
/// point. A loop is first opened at the point farthest from its centroid (a corner of a
/// rectangle, where a split belongs anyway) and closed again at its end.
pub(super) fn straight_runs(points: &[Vector3<f64>], closed: bool, tol_m: f64) -> Vec<Vec<Vector3<f64>>> {
    if points.len() < 3 {
        return vec![points.to_vec()];
    }
    let walk: Vec<Vector3<f64>> = if closed {
        let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        let start = (0..points.len())
            .max_by(|&a, &b| (points[a] - centroid).norm_squared().total_cmp(&(points[b] - centroid).norm_squared()))
            .unwrap_or(0);
        points[start..].iter().chain(&points[..=start]).copied().collect()
    } else {
        points.to_vec()
    };
    let mut runs = Vec::new();
    let mut stack = vec![(0, walk.len() - 1)];
    while let Some((a, b)) = stack.pop() {
        let chord = walk[b] - walk[a];
        let off_chord = |p: &Vector3<f64>| {
            let d = p - walk[a];
            match chord.try_normalize(1e-12) {
                Some(u) => (d - u * d.dot(&u)).norm(),
                None => d.norm(),
            }
        };
        let farthest = (a + 1..b).map(|k| (k, off_chord(&walk[k]))).max_by(|x, y| x.1.total_cmp(&y.1));
        match farthest {
            Some((k, d)) if d > tol_m => {
                // Second half pushed first, so runs come off the stack in walking order.
                stack.push((k, b));
                stack.push((a, k));
            }
            _ => runs.push(walk[a..=b].to_vec()),
        }
    }
    runs
}

/// A run bowing more than this (and more than twice the scatter about the bow) is an arc.
const MIN_BOW_M: f64 = 0.002;

/// Whether a run is a piece of a curve rather than a noisy straight edge: the sagitta of the
/// parabola fitted to its offsets from `fit` (along their main direction) against the
/// scatter about that parabola. The straightness test alone passes a circle cut into runs
/// of `CORNER_SPLIT_M` (an arc of that sagitta has a third of it as RMS).
pub(super) fn bowed(points: &[Vector3<f64>], fit: &LineFit) -> bool {
    let offsets: Vec<(f64, Vector3<f64>)> = points
        .iter()
        .map(|p| {
            let d = p - fit.point_m;
            let t = d.dot(&fit.direction);
            (t, d - fit.direction * t)
        })
        .collect();
    let spread: Matrix3<f64> = offsets.iter().map(|(_, r)| r * r.transpose()).sum();
    let eigen = SymmetricEigen::new(spread);
    let k = (0..3).max_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j])).unwrap_or(0);
    let across: Vector3<f64> = eigen.eigenvectors.column(k).into_owned();
    // y = a + b t + c t^2 by least squares.
    let (mut normal, mut rhs) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for (t, r) in &offsets {
        let basis = Vector3::new(1.0, *t, t * t);
        normal += basis * basis.transpose();
        rhs += basis * r.dot(&across);
    }
    let Some(coef) = normal.lu().solve(&rhs) else { return false };
    let scatter = (offsets
        .iter()
        .map(|(t, r)| (r.dot(&across) - (coef[0] + coef[1] * t + coef[2] * t * t)).powi(2))
        .sum::<f64>()
        / offsets.len() as f64)
        .sqrt();
    let bow = coef[2].abs() * (0.5 * fit.length_m).powi(2);
    bow > MIN_BOW_M.max(2.0 * scatter)
}

/// Largest angle between a piece and the line it joins: the direction of a piece a few
/// centimetres long wanders by several degrees where the sensor's depth steps along it, and
/// two pieces of one edge can differ by more; the union's straightness decides.
const MERGE_PIECE_ANGLE_RAD: f64 = 15.0 * PI / 180.0;
/// Farthest a piece's centroid may lie from the line it joins, before the union is tried.
const MERGE_PIECE_DISTANCE_M: f64 = 0.025;
/// A union's RMS about its line may exceed the grown line's by this factor (or this floor's:
/// a line much cleaner than the sensor's noise may still take in noisier pieces).
const MERGE_RMS_GROWTH: f64 = 1.3;
const MERGE_RMS_FLOOR_M: f64 = 0.001;

/// Collinear pieces (one edge broken into several chains, or into straight runs of them)
/// are joined, longest first: a piece joins the line grown so far when the union still fits
/// one straight edge and keeps its direction within `merge_angle_rad`. Pieces too short by
/// themselves that joined nothing are dropped.
pub(super) fn merge_lines(ctx: &Context, mut lines: Vec<LineCandidate>) -> Vec<LineCandidate> {
    let p = ctx.params;
    lines.sort_by(|a, b| b.fit.length_m.total_cmp(&a.fit.length_m).then(a.chains.cmp(&b.chains)));
    let mut used = vec![false; lines.len()];
    let mut out = Vec::new();
    for i in 0..lines.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let mut grown =
            LineCandidate { chains: lines[i].chains.clone(), points: lines[i].points.clone(), fit: lines[i].fit };
        for j in i + 1..lines.len() {
            let piece = &lines[j];
            if used[j]
                || angle_between_lines(&piece.fit.direction, &grown.fit.direction) > MERGE_PIECE_ANGLE_RAD
                || grown.fit.distance_to(&piece.fit.point_m) > MERGE_PIECE_DISTANCE_M.max(p.merge_distance_m)
            {
                continue;
            }
            let points: Vec<Vector3<f64>> = grown.points.iter().chain(&piece.points).copied().collect();
            let Ok(fit) = ctx.fit_line_piece(&points) else { continue };
            let along = angle_between_lines(&fit.direction, &grown.fit.direction) <= p.merge_angle_rad;
            // Nearly as straight as the line before: a piece of another edge a few millimetres
            // off, or at an angle, makes it worse.
            let straight = fit.rms_m <= MERGE_RMS_GROWTH * grown.fit.rms_m.max(MERGE_RMS_FLOOR_M);
            // Every point of the piece on the union's line, not only on average.
            let on_line = piece.points.iter().all(|q| fit.distance_to(q) <= p.merge_distance_m);
            if along && straight && on_line {
                used[j] = true;
                grown.chains.extend(piece.chains.iter().copied());
                grown.points = points;
                grown.fit = fit;
            }
        }
        grown.chains.sort_unstable();
        grown.chains.dedup();
        if ctx.long_enough(&grown.fit).is_ok() {
            out.push(grown);
        }
    }
    out
}

/// Where the segment lies relative to a line, in the segment plane.
struct Layout {
    /// Unit in-plane direction perpendicular to the line, towards the segment's bulk.
    side: Vector3<f64>,
    /// Boundary test passed.
    on_boundary: bool,
    /// Farthest extent of the segment from the line, towards `side`.
    far_offset_m: f64,
    /// Along-line coordinate of the middle of the segment and its extent, relative to the line's
    /// centroid.
    along_mid_m: f64,
    along_extent_m: f64,
    across_extent_m: f64,
    /// Across coordinate of the middle of the segment.
    across_mid_m: f64,
    /// Grasp point for a hinge: the middle of the far edge.
    hinge_grasp_m: Vector3<f64>,
    /// The middle of the near edge (along the line): the grasp when the far edge is the hinge.
    near_edge_m: Vector3<f64>,
    /// `Some` when segment points measured it.
    aspect: Option<f64>,
    /// Share of the segment's points beyond the line (on the smaller side), when measured.
    outside_fraction: Option<f64>,
}

fn layout(ctx: &Context, line: &LineFit) -> Layout {
    let p = ctx.params;
    let d = line.direction;
    let w0 = ctx.normal.cross(&d).normalize();
    let offset = |q: &Vector3<f64>| ((q - line.point_m).dot(&d), (q - line.point_m).dot(&w0));
    match &ctx.segment.points_m {
        Some(points) if !points.is_empty() => {
            let coords: Vec<(f64, f64)> = points.iter().map(offset).collect();
            let pos = coords.iter().filter(|c| c.1 > p.boundary_margin_m).count();
            let neg = coords.iter().filter(|c| c.1 < -p.boundary_margin_m).count();
            let sign = if pos >= neg { 1.0 } else { -1.0 };
            let outside = pos.min(neg) as f64 / coords.len() as f64;
            let (mut t_min, mut t_max, mut s_min, mut s_max) =
                (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
            for &(t, s) in &coords {
                t_min = t_min.min(t);
                t_max = t_max.max(t);
                s_min = s_min.min(s * sign);
                s_max = s_max.max(s * sign);
            }
            let along_mid_m = 0.5 * (t_min + t_max);
            // Middle of the far edge: among the points within a margin of the farthest extent,
            // the one nearest the middle along the line.
            let mut grasp = (line.point_m, f64::INFINITY);
            let mut near = (line.point_m, f64::INFINITY);
            for (q, &(t, s)) in points.iter().zip(&coords) {
                if s * sign >= s_max - p.boundary_margin_m && (t - along_mid_m).abs() < grasp.1 {
                    grasp = (*q, (t - along_mid_m).abs());
                }
                if s * sign <= s_min + p.boundary_margin_m && (t - along_mid_m).abs() < near.1 {
                    near = (*q, (t - along_mid_m).abs());
                }
            }
            let across = (s_max - s_min).max(1e-9);
            Layout {
                side: w0 * sign,
                on_boundary: outside <= p.max_boundary_outside_fraction && s_max > p.boundary_margin_m,
                far_offset_m: s_max,
                along_mid_m,
                along_extent_m: t_max - t_min,
                across_extent_m: across,
                across_mid_m: 0.5 * (s_min + s_max),
                hinge_grasp_m: grasp.0,
                near_edge_m: near.0,
                aspect: Some((t_max - t_min) / across),
                outside_fraction: Some(outside),
            }
        }
        _ => {
            let (t_c, s_c) = offset(&ctx.segment.centroid_m);
            let sign = if s_c >= 0.0 { 1.0 } else { -1.0 };
            let side = w0 * sign;
            Layout {
                side,
                on_boundary: s_c.abs() >= p.min_boundary_distance_fraction * ctx.segment.diameter_m,
                far_offset_m: 2.0 * s_c.abs(),
                along_mid_m: t_c,
                along_extent_m: line.length_m,
                across_extent_m: 2.0 * s_c.abs(),
                across_mid_m: s_c.abs(),
                // The centroid mirrored away from the hinge: the middle of the far edge of a
                // rectangle hinged along one side.
                hinge_grasp_m: ctx.segment.centroid_m + side * s_c.abs(),
                near_edge_m: line.point_m + line.direction * t_c,
                aspect: None,
                outside_fraction: None,
            }
        }
    }
}

pub(super) fn line_hypotheses(ctx: &Context, lines: &[LineCandidate]) -> Vec<JointHypothesis> {
    let p = ctx.params;
    let mut out = Vec::new();
    let mut front_chains = Vec::new();
    let mut front_best: Option<(f64, &LineCandidate)> = None;
    // Indices in `out` of far-side hinges with the segment's extent across their edge, and of
    // hinges across the segment.
    let mut far_sides: Vec<(HingeAt, f64)> = Vec::new();
    let mut acrosses: Vec<HingeAt> = Vec::new();
    for cand in lines {
        let line = &cand.fit;
        let quality = ctx.line_quality(line);
        let lay = layout(ctx, line);
        let hinge_quality = quality * ctx.hinge_direction_factor(&line.direction);
        let evidence = |kind, angle| Evidence {
            kind,
            chain_indices: cand.chains.clone(),
            n_points: line.n_points,
            rms_m: line.rms_m,
            arc_span_rad: None,
            radius_m: None,
            line_length_m: Some(line.length_m),
            axis_to_segment_normal_rad: angle,
        };
        // Lever: with points, an elongated segment along this line; without, an edge spanning
        // most of the selection diameter.
        let is_lever = match lay.aspect {
            Some(aspect) => aspect >= p.lever_min_aspect,
            None => line.length_m >= 0.8 * ctx.segment.diameter_m,
        };
        let mut supports_front = false;
        let hinge = |axis_point: Vector3<f64>, grasp: Vector3<f64>| {
            let force = line.direction.cross(&(grasp - axis_point)).try_normalize(1e-12).unwrap_or(ctx.normal);
            // Towards the camera: the flap is opened towards the viewer.
            if force.dot(&grasp) > 0.0 { -force } else { force }
        };
        let axis_point = 0.5 * (line.start_m + line.end_m);
        let far_side = lay.hinge_grasp_m;
        // A hinge on the edge seen, grasped at the segment's far side from it.
        let on_the_edge = |kind, score, description| JointHypothesis {
            kind: JointKind::Revolute { axis_point_m: axis_point, axis_direction: line.direction },
            grasp_point_m: far_side,
            force_direction: hinge(axis_point, far_side),
            standard_error: StandardError {
                direction_rad: line.direction_std_rad,
                position_m: line.rms_m / (line.n_points as f64).sqrt(),
                radius_m: None,
            },
            score,
            evidence: evidence(kind, angle_between_lines(&line.direction, &ctx.normal)),
            description,
        };
        if lay.on_boundary && lay.aspect.is_none_or(|a| a < p.lever_min_aspect) {
            supports_front = true;
            // The edge seen and the segment's far side are the two places for the hinge.
            let (near_factor, far_factor) = match axis_point.norm() - far_side.norm() {
                d if d < -p.boundary_margin_m => (p.near_hinge_factor, 1.0),
                d if d > p.boundary_margin_m => (1.0, p.near_hinge_factor),
                _ => (1.0, 1.0),
            };
            out.push(on_the_edge(
                EvidenceKind::HingeLine,
                hinge_quality * p.hinge_prior * near_factor,
                format!(
                    "revolute (flap hinge): straight boundary edge {:.3} m long, grasp {:.3} m from the hinge",
                    line.length_m, lay.far_offset_m
                ),
            ));
            far_sides.push((
                HingeAt { index: out.len(), point_m: far_side, direction: line.direction },
                lay.across_extent_m,
            ));
            out.push(JointHypothesis {
                kind: JointKind::Revolute { axis_point_m: far_side, axis_direction: line.direction },
                grasp_point_m: lay.near_edge_m,
                force_direction: hinge(far_side, lay.near_edge_m),
                standard_error: StandardError {
                    direction_rad: line.direction_std_rad,
                    // Where the segment ends, within the boundary margin.
                    position_m: p.boundary_margin_m,
                    radius_m: None,
                },
                score: hinge_quality * p.hinge_prior * p.opposite_edge_prior * far_factor,
                evidence: evidence(
                    EvidenceKind::HingeOppositeEdge,
                    angle_between_lines(&line.direction, &ctx.normal),
                ),
                description: format!(
                    "revolute (flap hinge): the segment's far side from a straight edge {:.3} m long (the free edge), grasp {:.3} m from the hinge",
                    line.length_m, lay.far_offset_m
                ),
            });
        }
        let across = !lay.on_boundary
            && !is_lever
            && lay.outside_fraction.is_some_and(|f| f <= p.max_across_outside_fraction)
            && line.length_m >= p.min_across_span_fraction * lay.along_extent_m;
        if across {
            acrosses.push(HingeAt { index: out.len(), point_m: axis_point, direction: line.direction });
            out.push(on_the_edge(
                EvidenceKind::HingeAcross,
                hinge_quality * p.hinge_prior * p.across_prior,
                format!(
                    "revolute (flap hinge): straight edge {:.3} m long across the segment, {:.0}% of it beyond (a coplanar neighbour), grasp {:.3} m from the hinge",
                    line.length_m,
                    lay.outside_fraction.unwrap_or(0.0) * 100.0,
                    lay.far_offset_m
                ),
            ));
        }
        if is_lever {
            supports_front = true;
            let mid = line.point_m + lay.side * lay.across_mid_m;
            let ends = [
                mid + line.direction * (lay.along_mid_m - 0.5 * lay.along_extent_m),
                mid + line.direction * (lay.along_mid_m + 0.5 * lay.along_extent_m),
            ];
            // Camera y points down the image: the lower end is the likelier pivot.
            let lower = if ends[0].y >= ends[1].y { 0 } else { 1 };
            for (k, factor) in [(lower, 1.0), (1 - lower, 0.8)] {
                let (pivot, grasp) = (ends[k], ends[1 - k]);
                let force = ctx.normal.cross(&(grasp - pivot)).try_normalize(1e-12).unwrap_or(line.direction);
                out.push(JointHypothesis {
                    kind: JointKind::Revolute { axis_point_m: pivot, axis_direction: ctx.normal },
                    grasp_point_m: grasp,
                    force_direction: force,
                    standard_error: StandardError {
                        direction_rad: ctx.segment.plane_normal_std_rad,
                        // The pivot is placed at the bar's end; across the bar it is unknown
                        // within half the bar's width.
                        position_m: 0.5 * lay.across_extent_m,
                        radius_m: None,
                    },
                    score: quality * p.lever_prior * factor,
                    evidence: evidence(EvidenceKind::LeverLine, 0.0),
                    description: format!(
                        "revolute (lever): bar {:.3} m long about the segment normal at its {} end",
                        lay.along_extent_m,
                        if k == lower { "lower" } else { "upper" }
                    ),
                });
            }
        }
        if supports_front {
            front_chains.extend(cand.chains.iter().copied());
            if front_best.is_none_or(|(q, _)| quality > q) {
                front_best = Some((quality, cand));
            }
        }
    }
    if let Some((quality, best)) = front_best {
        front_chains.sort_unstable();
        front_chains.dedup();
        out.push(JointHypothesis {
            kind: JointKind::Prismatic { direction: ctx.normal },
            grasp_point_m: ctx.segment.centroid_m,
            force_direction: ctx.normal,
            standard_error: StandardError {
                direction_rad: ctx.segment.plane_normal_std_rad,
                position_m: 0.0,
                radius_m: None,
            },
            score: quality * p.prismatic_prior,
            evidence: Evidence {
                kind: EvidenceKind::FrontFace,
                chain_indices: front_chains,
                n_points: best.fit.n_points,
                rms_m: best.fit.rms_m,
                arc_span_rad: None,
                radius_m: None,
                line_length_m: Some(best.fit.length_m),
                axis_to_segment_normal_rad: 0.0,
            },
            description: "prismatic (drawer): pull along the segment normal, grasped at the centroid".into(),
        });
    }
    snap_far_sides_to_edges_across(ctx, &mut out, &far_sides, &acrosses);
    out
}

/// A hinge hypothesis pushed to the list, with its axis, for the pass that moves far sides.
#[derive(Debug, Clone, Copy)]
struct HingeAt {
    index: usize,
    point_m: Vector3<f64>,
    direction: Vector3<f64>,
}

/// A far-side hinge lies where the segment ends. When the segment took in a coplanar
/// neighbour beyond the hinge (a lid opened flush with the wall behind it), that is the
/// neighbour's far end, and a straight edge across the segment, parallel and near it, is the
/// hinge itself: the far-side hypothesis moves onto that edge, which then goes as a hypothesis
/// of its own (it would repeat the moved one).
fn snap_far_sides_to_edges_across(
    ctx: &Context,
    out: &mut Vec<JointHypothesis>,
    far_sides: &[(HingeAt, f64)],
    acrosses: &[HingeAt],
) {
    let p = ctx.params;
    let mut used = Vec::new();
    for (far, across_extent_m) in far_sides {
        let nearest = acrosses
            .iter()
            .filter(|a| angle_between_lines(&a.direction, &far.direction) <= p.merge_angle_rad)
            .map(|a| {
                let r = a.point_m - far.point_m;
                (a, (r - far.direction * r.dot(&far.direction)).norm())
            })
            .filter(|&(_, d)| d <= p.max_across_outside_fraction * across_extent_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((a, d)) = nearest else { continue };
        let position_m = out[a.index].standard_error.position_m;
        let h = &mut out[far.index];
        h.kind = JointKind::Revolute { axis_point_m: a.point_m, axis_direction: a.direction };
        h.standard_error.position_m = position_m;
        h.description.push_str(&format!(
            "; at the straight edge across the segment {d:.3} m inside its far side (a coplanar neighbour beyond)"
        ));
        used.push(a.index);
    }
    used.sort_unstable();
    used.dedup();
    for j in used.into_iter().rev() {
        out.remove(j);
    }
}
