//! Ranked joint hypotheses from fitted edge chains (thesis section 3.4, steps 5 and 6).
//!
//! Circles (wheels, valves): the thesis's filter keeps circles whose diameter is at least
//! `min_diameter_fraction` (50%) of the selection diameter; circles larger than
//! `max_diameter_fraction` of it are rejected too (they cannot belong to the selection). Among
//! the survivors the axis closest to the segment's plane normal is preferred through a score
//! term. Chains that agree on one circle (a rim broken into pieces) are refitted together.
//!
//! Straight edges (flaps, levers, drawers) are a chain's straight runs (a lid's outline walked
//! round as one chain is cut at its corners), collinear pieces joined (an edge broken where
//! the sensor lost it). A long straight edge lying in the segment's plane
//! along its boundary suggests a hinge there, or on the segment's far side from it (the edge
//! seen is often the free edge: a hinge where lid and box meet in one colour shows none); the
//! farther of the two from the camera ranks first, as for a flap opened towards the viewer.
//! A straight edge across the segment with a minority of it beyond (a lid opened flush with
//! the wall behind it, taken in with it) is a hinge too, and a far side near and parallel to
//! such an edge moves onto it. Where the edges leave the hinge open (a closed lid shows four),
//! two priors rank it: a hinge across the line of sight over one along it, and, with gravity
//! known, the level line of a panel tilted from level. A segment seen nearly edge-on, or a
//! strip of points that a plane through the camera fits as well as its own, gets no model.
//! Along an elongated segment a straight edge suggests a lever bar
//! rotating about the segment normal at one end; any such edge also supports a drawer pull
//! along the segment normal. A single frame cannot tell these apart, so all are offered, ranked,
//! for the supervisor to toggle through (thesis 3.5).

mod circles;
mod lines;
mod params;
mod types;

pub use params::{ModelFitParams, PlaneStrategy};
pub use types::{
    Evidence, EvidenceKind, JointHypothesis, JointKind, ModelFitResult, NoModelReason, RejectReason, Rejection,
    SegmentInfo, StandardError,
};

use nalgebra::Vector3;

use super::FitError;
use super::chains::EdgeChain;
use super::geometry::{GivenPlane, PlaneChoice};
use circles::{CircleCandidate, Rim, best_rims, circle_hypothesis, merge_circles, rim_centre};
use lines::{CORNER_SPLIT_M, LineCandidate, bowed, line_hypotheses, merge_lines, straight_runs};

struct Context<'a> {
    params: &'a ModelFitParams,
    segment: &'a SegmentInfo,
    normal: Vector3<f64>,
    plane: PlaneChoice,
}

/// Fits ranked joint hypotheses to edge chains of the selected segment.
///
/// The chains are those of edges inside the supervisor's selection. See the module
/// documentation for the rules; grasp points and force directions:
/// - circle: the grasp point is the point of the observed arc (on the fitted circle) nearest
///   the camera, the most reachable and least occluded rim point; the force is the rim tangent
///   there, right-handed about the axis (the supervisor flips the sense);
/// - hinge: the grasp point is the segment point farthest from the hinge line (middle of the far
///   edge); without segment points, the centroid mirrored away from the hinge. The force is
///   the tangent of the opening arc there, pointing towards the camera (pulling the flap open);
/// - lever: the pivot is one end of the bar (the end lower in the image ranks first: levers
///   rise from their pivot), the grasp the other end, the force the tangent about the normal;
/// - drawer: pull along the segment normal towards the camera, grasped at the centroid.
pub fn fit_joint_models(
    chains: &[EdgeChain],
    segment: &SegmentInfo,
    params: &ModelFitParams,
) -> Result<ModelFitResult, FitError> {
    params.validate()?;
    let normal = segment.validate()?;
    let no_model = |reason, rejections| ModelFitResult { hypotheses: Vec::new(), no_model: Some(reason), rejections };
    if chains.is_empty() {
        return Ok(no_model(NoModelReason::NoChains, Vec::new()));
    }
    if segment.incidence_rad(normal) > params.max_incidence_rad
        || segment.edge_on_rms_ratio().is_some_and(|r| r < params.min_edge_on_rms_ratio)
    {
        return Ok(no_model(NoModelReason::SeenEdgeOn, Vec::new()));
    }
    let given = GivenPlane {
        normal,
        point_m: segment.plane_point_m,
        normal_std_rad: segment.plane_normal_std_rad,
        tolerance_m: params.plane_tolerance_m,
        tilt_tolerance_rad: params.plane_tilt_tolerance_rad,
    };
    let plane = match params.plane {
        PlaneStrategy::Own => PlaneChoice::Own,
        PlaneStrategy::Segment => PlaneChoice::Given(given),
        PlaneStrategy::Best => PlaneChoice::Best(given),
    };
    let ctx = Context { params, segment, normal, plane };

    let mut circles = Vec::new();
    let mut lines = Vec::new();
    let mut rejections = Vec::new();
    let mut any_long = false;
    for (i, chain) in chains.iter().enumerate() {
        if chain.len() < params.min_chain_points {
            let reason = RejectReason::TooShort { n_points: chain.len(), min_points: params.min_chain_points };
            rejections.push(Rejection { chain_index: i, reasons: vec![reason] });
            continue;
        }
        any_long = true;
        let circle = ctx.fit_circle(&chain.points_m);
        let line = ctx.fit_line_piece(&chain.points_m);
        let mut reasons = Vec::new();
        match circle {
            Ok(fit) => circles.push(CircleCandidate { chains: vec![i], score: ctx.circle_score(&fit), fit }),
            Err(r) => reasons.push(r),
        }
        // Straight pieces: the whole chain, or, where it turns a corner of a rectangular part
        // (a lid's outline walked round as one chain), its straight runs.
        let mut pieces = Vec::new();
        match line {
            Ok(fit) => pieces.push((chain.points_m.clone(), fit)),
            Err(r) => {
                if matches!(r, RejectReason::NotStraight { .. }) {
                    for run in straight_runs(&chain.points_m, chain.closed, CORNER_SPLIT_M) {
                        if run.len() >= params.min_chain_points
                            && let Ok(fit) = ctx.fit_line_piece(&run)
                            && !bowed(&run, &fit)
                        {
                            pieces.push((run, fit));
                        }
                    }
                }
                if pieces.is_empty() {
                    reasons.push(r);
                }
            }
        }
        // Too short alone, a piece may still be part of an edge broken into several (merged
        // below); the chain is reported rejected when no piece is long enough by itself.
        let longest = pieces.iter().map(|(_, fit)| *fit).max_by(|a, b| a.length_m.total_cmp(&b.length_m));
        if let Some(fit) = longest
            && let Err(r) = ctx.long_enough(&fit)
        {
            reasons.push(r);
        }
        lines.extend(pieces.into_iter().map(|(points, fit)| LineCandidate { chains: vec![i], points, fit }));
        if reasons.len() == 2 {
            rejections.push(Rejection { chain_index: i, reasons });
        }
    }
    if !any_long {
        return Ok(no_model(NoModelReason::AllChainsTooShort, rejections));
    }
    // Pieces too short alone may join into an edge long enough.
    let lines = merge_lines(&ctx, lines);
    if circles.is_empty() && lines.is_empty() {
        return Ok(no_model(NoModelReason::AllRejected, rejections));
    }

    let circles = merge_circles(&ctx, chains, circles);
    let rims: Vec<Option<Rim>> = circles.iter().map(|c| rim_centre(&ctx, &c.fit)).collect();
    let rims = best_rims(&circles, &rims);
    let mut hypotheses: Vec<JointHypothesis> =
        circles.iter().zip(rims).map(|(c, rim)| circle_hypothesis(&ctx, c, rim)).collect();
    hypotheses.extend(line_hypotheses(&ctx, &lines));
    if hypotheses.is_empty() {
        return Ok(no_model(NoModelReason::NoBoundaryLine, rejections));
    }
    // Best first; ties broken by evidence kind, then by the first chain, so runs are reproducible.
    let kind_rank = |h: &JointHypothesis| match h.evidence.kind {
        EvidenceKind::Circle { .. } => 0,
        EvidenceKind::HingeLine => 1,
        EvidenceKind::HingeOppositeEdge => 2,
        EvidenceKind::HingeAcross => 3,
        EvidenceKind::LeverLine => 4,
        EvidenceKind::FrontFace => 5,
    };
    hypotheses.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(kind_rank(a).cmp(&kind_rank(b)))
            .then(a.evidence.chain_indices.cmp(&b.evidence.chain_indices))
    });
    hypotheses.truncate(params.max_hypotheses);
    Ok(ModelFitResult { hypotheses, no_model: None, rejections })
}
