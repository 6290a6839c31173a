//! Tests of `surrogate_perception::fitting`: circle methods, 3D circles at Kinect range, lines,
//! hypotheses, edge linking, errors. Fixed seeds; accuracy figures are printed (`--nocapture`).

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Vector2, Vector3};
use rand::Rng;
use surrogate_perception::fitting::synthetic::{self, ArcSpec, PinholeCamera};
use surrogate_perception::fitting::*;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn angle_between_lines(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b).abs() / (a.norm() * b.norm())).min(1.0).acos()
}

fn all_2d_methods() -> [(CircleMethod, &'static str); 6] {
    CircleMethod::ALL.map(|m| (m, m.name()))
}

// ---------------------------------------------------------------- 2D circles

#[test]
fn every_2d_method_is_exact_on_a_noiseless_full_circle() {
    let mut rng = synthetic::rng(1);
    for (center, radius) in [(Vector2::new(0.3, -0.2), 0.15), (Vector2::new(12.0, 7.0), 0.05), (Vector2::zeros(), 2.0)]
    {
        let points = synthetic::arc_points_2d(center, radius, 0.3, TAU, 90, 0.0, &mut rng);
        for (method, name) in all_2d_methods() {
            let fit = fit_circle(&points, method, 50).expect("fit");
            assert!((fit.center_m - center).norm() < 1e-9, "{name}: centre {:?}", fit.center_m);
            assert!((fit.radius_m - radius).abs() < 1e-9, "{name}: radius {}", fit.radius_m);
            assert!(fit.rms_m < 1e-9, "{name}: rms {}", fit.rms_m);
            assert_eq!(fit.n_points, 90);
        }
    }
}

#[test]
fn mls_has_the_kasa_centre_and_the_mean_distance_radius() {
    let mut rng = synthetic::rng(2);
    let points = synthetic::arc_points_2d(Vector2::new(0.1, 0.2), 0.15, 0.0, 1.2, 80, 0.002, &mut rng);
    let kasa = fit_circle_kasa(&points).expect("kasa");
    let mls = fit_circle_mls(&points).expect("mls");
    assert!((kasa.center_m - mls.center_m).norm() < 1e-12);
    let mean_distance = points.iter().map(|p| (p - mls.center_m).norm()).sum::<f64>() / points.len() as f64;
    assert!((mls.radius_m - mean_distance).abs() < 1e-12);
}

#[test]
fn short_noisy_arcs_hyper_lm_beats_mls_and_kasa() {
    // docs/design.md, Circle fits: R = 0.15 m, 60 degree arc, 2 mm noise: MLS about 13 mm,
    // Hyper/Taubin 3-4x better.
    const SEEDS: u64 = 200;
    let (radius, span, noise) = (0.15, 60_f64.to_radians(), 0.002);
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); 6];
    for seed in 0..SEEDS {
        let mut rng = synthetic::rng(1000 + seed);
        let center = Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
        let start = rng.random_range(0.0..TAU);
        // About one point per 2 mm of arc, as edge pixels at 1 m.
        let points = synthetic::arc_points_2d(center, radius, start, span, 80, noise, &mut rng);
        for (k, (method, _)) in all_2d_methods().iter().enumerate() {
            let fit = fit_circle(&points, *method, 50).expect("fit");
            errors[k].push((fit.radius_m - radius).abs());
        }
    }
    let medians: Vec<f64> = errors.into_iter().map(median).collect();
    for ((_, name), m) in all_2d_methods().iter().zip(&medians) {
        println!("2D 60 deg arc, R 0.15 m, 2 mm noise, {SEEDS} seeds: {name:>10} median |dr| = {:.2} mm", m * 1e3);
    }
    let [mls, kasa, taubin, hyper, taubin_lm, hyper_lm] = [0, 1, 2, 3, 4, 5].map(|k| medians[k]);
    assert!(mls > 0.008, "MLS should show the design note's bias, got {mls}");
    assert!(kasa > 0.008, "Kasa should be biased too, got {kasa}");
    assert!(hyper_lm < mls / 2.5 && hyper_lm < kasa / 2.5, "hyper+lm {hyper_lm} vs mls {mls}");
    assert!(hyper_lm < 0.006, "hyper+lm median {hyper_lm}");
    assert!(taubin_lm < 0.006 && hyper < mls / 2.0 && taubin < mls / 2.0);
}

#[test]
fn lm_reports_plausible_standard_errors() {
    // The empirical spread of the radius over seeds should match the reported one-sigma error.
    let (radius, span, noise) = (0.15, 120_f64.to_radians(), 0.002);
    let mut radii = Vec::new();
    let mut reported = Vec::new();
    for seed in 0..200 {
        let mut rng = synthetic::rng(5000 + seed);
        let points = synthetic::arc_points_2d(Vector2::zeros(), radius, 0.0, span, 100, noise, &mut rng);
        let fit = fit_circle(&points, CircleMethod::HyperLm, 50).expect("fit");
        radii.push(fit.radius_m);
        reported.push(fit.std_error.radius_m);
    }
    let mean = radii.iter().sum::<f64>() / radii.len() as f64;
    let spread = (radii.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (radii.len() - 1) as f64).sqrt();
    let typical = median(reported);
    println!("radius std: empirical {:.2} mm, reported {:.2} mm", spread * 1e3, typical * 1e3);
    assert!(typical > 0.6 * spread && typical < 1.6 * spread);
}

#[test]
fn refine_never_worsens_a_poor_start() {
    let mut rng = synthetic::rng(3);
    let points = synthetic::arc_points_2d(Vector2::new(1.0, 1.0), 0.2, 0.0, 2.0, 60, 0.001, &mut rng);
    let fit = refine_circle_lm(&points, Vector2::new(1.05, 0.9), 0.3, 100).expect("refine");
    assert!((fit.radius_m - 0.2).abs() < 0.005, "radius {}", fit.radius_m);
    assert!(fit.iterations > 1);
}

#[test]
fn collinear_points_are_degenerate() {
    let points: Vec<Vector2<f64>> = (0..20).map(|i| Vector2::new(i as f64 * 0.01, 0.5)).collect();
    for (method, name) in all_2d_methods() {
        let err = fit_circle(&points, method, 50).expect_err(name);
        assert_eq!(err.parameter(), "points", "{name}: {err}");
    }
}

// ---------------------------------------------------------------- 3D circles at ~1 m

struct WheelCase {
    spec: ArcSpec,
    points: Vec<Vector3<f64>>,
}

/// A wheel-like arc at about 1 m facing the camera within 50 degrees, rasterised to edge pixels
/// and linked, so that the points are what the pipeline would see. Returns the longest chain.
fn wheel_case(seed: u64, span_deg: (f64, f64)) -> Option<WheelCase> {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(seed);
    let center = Vector3::new(rng.random_range(-0.2..0.2), rng.random_range(-0.15..0.15), rng.random_range(0.9..1.1));
    let axis = synthetic::random_direction_near(&-center, 50_f64.to_radians(), &mut rng);
    let spec = ArcSpec {
        center_m: center,
        axis,
        radius_m: rng.random_range(0.10..0.20),
        start_rad: rng.random_range(0.0..TAU),
        span_rad: rng.random_range(span_deg.0.to_radians()..=span_deg.1.to_radians()),
    };
    let edges = synthetic::arc_edge_pixels(&camera, &spec, 0.0015, &mut rng);
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    let longest = chains.into_iter().max_by_key(|c| c.len())?;
    Some(WheelCase { spec, points: longest.points_m })
}

fn wheel_errors(
    span_deg: (f64, f64),
    method: CircleMethod,
    plane_of: impl Fn(&ArcSpec, &mut rand_pcg::Pcg64) -> PlaneChoice,
) -> (Vec<f64>, Vec<f64>, usize) {
    let (mut radius_errors, mut axis_errors, mut given_used) = (Vec::new(), Vec::new(), 0);
    for seed in 0..120 {
        let case = wheel_case(20_000 + seed, span_deg).expect("a chain");
        let mut rng = synthetic::rng(90_000 + seed);
        let plane = plane_of(&case.spec, &mut rng);
        let fit = fit_circle_3d(&case.points, &plane, method).expect("fit");
        radius_errors.push((fit.radius_m - case.spec.radius_m).abs());
        axis_errors.push(angle_between_lines(&fit.normal, &case.spec.axis));
        given_used += usize::from(fit.plane_source == PlaneSource::Given);
    }
    (radius_errors, axis_errors, given_used)
}

/// The segment plane as segmentation would give it: the true normal tilted by up to 1 degree.
fn segment_plane(spec: &ArcSpec, rng: &mut rand_pcg::Pcg64) -> GivenPlane {
    let normal = synthetic::random_direction_near(&spec.axis, 1_f64.to_radians(), rng);
    GivenPlane::new(normal, spec.center_m)
}

fn report(label: &str, name: &str, r: &[f64], a: &[f64]) {
    let p90 = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() * 9 / 10]
    };
    println!(
        "3D wheels (R 0.10-0.20 m, {label}, 1.5 mm, ~1 m, 120 seeds) {name:>20}: median |dr| {:.2} mm (p90 {:.2}), median axis {:.2} deg (p90 {:.2})",
        median(r.to_vec()) * 1e3,
        p90(r) * 1e3,
        median(a.to_vec()).to_degrees(),
        p90(a).to_degrees()
    );
}

/// Accuracy targets (docs/perception.md) on arcs with `span_deg` visible;
/// returns the own-plane and MLS figures for comparison.
fn check_wheel_targets(label: &str, span_deg: (f64, f64)) -> (f64, f64) {
    let hyper = CircleMethod::HyperLm;
    let (r_given, a_given, _) = wheel_errors(span_deg, hyper, |s, rng| PlaneChoice::Given(segment_plane(s, rng)));
    let (r_best, a_best, best_given) = wheel_errors(span_deg, hyper, |s, rng| PlaneChoice::Best(segment_plane(s, rng)));
    let (r_own, a_own, _) = wheel_errors(span_deg, hyper, |_, _| PlaneChoice::Own);
    let mls = CircleMethod::ModifiedLeastSquares;
    let (r_mls, a_mls, _) = wheel_errors(span_deg, mls, |_, _| PlaneChoice::Own);
    report(label, "hyper+lm segment", &r_given, &a_given);
    report(label, "hyper+lm best", &r_best, &a_best);
    report(label, "hyper+lm own", &r_own, &a_own);
    report(label, "mls own (thesis)", &r_mls, &a_mls);
    println!("{label}: best plane chose the segment plane for {best_given} of 120 chains");
    assert!(median(r_given.clone()) <= 0.005 && median(r_best.clone()) <= 0.005);
    assert!(median(a_given) <= 3_f64.to_radians() && median(a_best) <= 3_f64.to_radians());
    (median(r_own), median(r_mls))
}

#[test]
fn wheels_at_one_metre_meet_the_accuracy_targets() {
    check_wheel_targets("60-360 deg", (60.0, 360.0));
}

#[test]
fn short_wheel_arcs_at_one_metre_meet_the_accuracy_targets() {
    // The hard end of the requirement: only 60-90 degrees of rim visible.
    let (own, mls) = check_wheel_targets("60-90 deg", (60.0, 90.0));
    assert!(own < mls, "hyper+lm {own} should beat the thesis's MLS {mls}");
}

#[test]
fn arc_span_is_measured_about_the_centre() {
    let mut rng = synthetic::rng(7);
    for span_deg in [60.0_f64, 120.0, 270.0] {
        let spec = ArcSpec {
            center_m: Vector3::new(0.0, 0.0, 1.0),
            axis: Vector3::new(0.1, 0.2, -1.0).normalize(),
            radius_m: 0.15,
            start_rad: 2.5,
            span_rad: span_deg.to_radians(),
        };
        let points = synthetic::arc_points(&spec, 200, 0.0, &mut rng);
        let fit = fit_circle_3d(&points, &PlaneChoice::Own, CircleMethod::HyperLm).expect("fit");
        assert!((fit.arc_span_rad.to_degrees() - span_deg).abs() < 1.0, "{span_deg}: {}", fit.arc_span_rad);
        assert!((fit.center_m - spec.center_m).norm() < 1e-6);
        // Oriented towards the camera at the origin.
        assert!(fit.normal.dot(&fit.center_m) < 0.0);
    }
}

#[test]
fn best_plane_rejects_a_segment_plane_the_chain_does_not_lie_in() {
    // A full circle tilted 20 degrees from the segment plane (an edge on another face).
    let mut rng = synthetic::rng(8);
    let axis = Vector3::new(0.0, 20_f64.to_radians().sin(), -20_f64.to_radians().cos());
    let spec = ArcSpec { center_m: Vector3::new(0.0, 0.0, 1.0), axis, radius_m: 0.12, start_rad: 0.0, span_rad: TAU };
    let points = synthetic::arc_points(&spec, 300, 0.001, &mut rng);
    let segment = GivenPlane::new(Vector3::new(0.0, 0.0, -1.0), spec.center_m);
    let fit = fit_circle_3d(&points, &PlaneChoice::Best(segment), CircleMethod::HyperLm).expect("fit");
    assert_eq!(fit.plane_source, PlaneSource::Own);
    assert!(angle_between_lines(&fit.normal, &axis) < 1_f64.to_radians());
    // A short arc lying in the segment plane takes the segment plane.
    let short = ArcSpec { axis: Vector3::new(0.0, 0.0, -1.0), span_rad: 1.0, ..spec };
    let points = synthetic::arc_points(&short, 80, 0.0015, &mut rng);
    let fit = fit_circle_3d(&points, &PlaneChoice::Best(segment), CircleMethod::HyperLm).expect("fit");
    assert_eq!(fit.plane_source, PlaneSource::Given);
}

// ---------------------------------------------------------------- lines

#[test]
fn line_fit_recovers_a_noisy_edge_and_tests_straightness() {
    let mut rng = synthetic::rng(9);
    let (a, b) = (Vector3::new(-0.1, 0.05, 1.0), Vector3::new(0.15, 0.0, 0.95));
    let points = synthetic::line_points(a, b, 150, 0.001, &mut rng);
    let fit = fit_line_3d(&points).expect("line");
    assert!(angle_between_lines(&fit.direction, &(b - a)) < 1_f64.to_radians());
    assert!(fit.direction.dot(&(b - a)) > 0.0, "direction follows the chain order");
    assert!((fit.length_m - (b - a).norm()).abs() < 0.01);
    assert!(fit.is_straight(0.003));
    // A 60 degree arc of R = 0.15 m is not straight.
    let arc = face_on_rim(PI / 3.0);
    let curved = fit_line_3d(&synthetic::arc_points(&arc, 100, 0.001, &mut rng)).expect("line");
    assert!(!curved.is_straight(0.003), "rms {}", curved.rms_m);
}

/// A flap: a rectangle in a plane at ~1 m, hinge along one long edge.
struct Flap {
    chains: Vec<EdgeChain>,
    segment: SegmentInfo,
    hinge_direction: Vector3<f64>,
    hinge_point: Vector3<f64>,
}

fn flap(seed: u64, with_points: bool) -> Flap {
    flap_with(seed, with_points, FlapHinge::AnySide)
}

/// Where a synthetic flap's hinge is, and whether it shows as an edge.
#[derive(Clone, Copy, PartialEq)]
enum FlapHinge {
    /// Along one long side, which of the two as the seed has it; its edge is seen.
    AnySide,
    /// Along the long side farther from the camera (a lid opened towards it), with no edge of
    /// its own: the busy box's flap and box meet in nearly one colour.
    FarSideUnseen,
}

fn flap_with(seed: u64, with_points: bool, hinge: FlapHinge) -> Flap {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(seed);
    let center = Vector3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(0.9..1.1));
    let normal = synthetic::random_direction_near(&-center, 40_f64.to_radians(), &mut rng);
    let helper = synthetic::random_direction_near(&Vector3::x(), 30_f64.to_radians(), &mut rng);
    let u = normal.cross(&helper).normalize();
    let mut v = normal.cross(&u);
    if hinge == FlapHinge::FarSideUnseen && (center - v).norm() < (center + v).norm() {
        // -v towards the hinge: away from the camera.
        v = -v;
    }
    let (half_u, half_v) = (0.12, 0.08);
    let hinge_a = center - half_u * u - half_v * v;
    let hinge_b = center + half_u * u - half_v * v;
    let mut edges = match hinge {
        FlapHinge::AnySide => synthetic::line_edge_pixels(&camera, hinge_a, hinge_b, 0.0015, &mut rng),
        FlapHinge::FarSideUnseen => Vec::new(),
    };
    // The other three sides, as separate edges (corners are junctions in real images).
    let corners = [hinge_b, center + half_u * u + half_v * v, center - half_u * u + half_v * v, hinge_a];
    for w in corners.windows(2) {
        // Shorten each side a little so that the sides do not touch at the corners.
        let (a, b) = (w[0] + (w[1] - w[0]) * 0.05, w[1] - (w[1] - w[0]) * 0.05);
        edges.extend(synthetic::line_edge_pixels(&camera, a, b, 0.0015, &mut rng));
    }
    let mut seen = std::collections::HashSet::new();
    edges.retain(|e| seen.insert((e.u, e.v)));
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    let points = synthetic::rectangle_points(center, u, v, [half_u, half_v], 0.008, 0.001, &mut rng);
    let mut segment = SegmentInfo::from_points(points).expect("segment");
    segment.plane_normal_std_rad = 0.5_f64.to_radians();
    if !with_points {
        segment.points_m = None;
    }
    Flap { chains, segment, hinge_direction: u, hinge_point: hinge_a }
}

fn hinge_hypothesis(result: &ModelFitResult) -> Option<&JointHypothesis> {
    result.hypotheses.iter().find(|h| h.evidence.kind == EvidenceKind::HingeLine)
}

#[test]
fn flap_hinge_axis_within_five_degrees() {
    let mut errors = Vec::new();
    for seed in 0..40 {
        let flap = flap(40_000 + seed, true);
        let result = fit_joint_models(&flap.chains, &flap.segment, &ModelFitParams::default()).expect("fit");
        assert!(result.no_model.is_none(), "seed {seed}: {:?}", result.no_model);
        // The hinge side is the right one only if its line is the true hinge edge: find the
        // hinge hypothesis whose axis passes nearest the true hinge.
        let best = result
            .hypotheses
            .iter()
            .filter(|h| h.evidence.kind == EvidenceKind::HingeLine)
            .filter_map(|h| match h.kind {
                JointKind::Revolute { axis_point_m, axis_direction } => Some((axis_point_m, axis_direction, h)),
                JointKind::Prismatic { .. } => None,
            })
            .min_by(|a, b| {
                let d = |p: &Vector3<f64>| {
                    let r = p - flap.hinge_point;
                    (r - flap.hinge_direction * r.dot(&flap.hinge_direction)).norm()
                };
                d(&a.0).total_cmp(&d(&b.0))
            })
            .expect("a hinge hypothesis");
        let error = angle_between_lines(&best.1, &flap.hinge_direction);
        errors.push(error);
        // Grasp on the far edge (0.16 m from the hinge), force pulling towards the camera.
        let r = best.2.grasp_point_m - flap.hinge_point;
        let distance = (r - flap.hinge_direction * r.dot(&flap.hinge_direction)).norm();
        assert!((distance - 0.16).abs() < 0.02, "seed {seed}: grasp {distance} m from the hinge");
        assert!(best.2.force_direction.dot(&best.2.grasp_point_m) < 0.0);
        assert!((best.2.force_direction.norm() - 1.0).abs() < 1e-9);
        // A drawer pull is offered too, along the segment normal.
        assert!(result.hypotheses.iter().any(|h| matches!(h.kind, JointKind::Prismatic { .. })));
    }
    let max = errors.iter().copied().fold(0.0, f64::max);
    println!(
        "flap hinge axis error over 40 seeds: median {:.2} deg, max {:.2} deg",
        median(errors).to_degrees(),
        max.to_degrees()
    );
    assert!(max <= 5_f64.to_radians());
}

/// The busy box's flaps: the hinge shows no edge, only the free edge and the sides do. The
/// segment's far side from the free edge is then the hinge, and ranks first (the farther of
/// the two edges from the camera) when it runs across the line of sight; the free edge stays
/// on offer as the other hypothesis. A hinge that runs along the line of sight (as it lies
/// in the flap's plane) is offered too, below the sides (`along_sight_hinge_factor`).
#[test]
fn a_flap_hinge_without_an_edge_is_the_far_side_of_the_segment() {
    let (mut tilted, mut along_sight) = (0, 0);
    for seed in 0..40 {
        let flap = flap_with(42_000 + seed, true, FlapHinge::FarSideUnseen);
        // A flap facing the camera squarely has its two long edges at one range: nothing tells
        // its hinge from its free edge in one frame. Opened towards the camera by 15 degrees
        // or more, the free edge is 4 cm nearer.
        let c = flap.segment.centroid_m;
        let hinge_mid = flap.hinge_point + flap.hinge_direction * (c - flap.hinge_point).dot(&flap.hinge_direction);
        let free_mid = 2.0 * c - hinge_mid;
        let nearer_m = hinge_mid.norm() - free_mid.norm();
        if nearer_m < 0.04 {
            continue;
        }
        tilted += 1;
        let result = fit_joint_models(&flap.chains, &flap.segment, &ModelFitParams::default()).expect("fit");
        let sight = c.normalize();
        let normal = flap.segment.plane_normal.normalize();
        let sight_in_plane = sight - normal * sight.dot(&normal);
        let along = sight_in_plane.norm() >= 0.5
            && angle_between_lines(&flap.hinge_direction, &sight_in_plane) < 45_f64.to_radians();
        let best = if along {
            along_sight += 1;
            let on_offer = result.hypotheses.iter().find(|h| {
                h.evidence.kind == EvidenceKind::HingeOppositeEdge
                    && matches!(h.kind, JointKind::Revolute { axis_direction, .. }
                        if angle_between_lines(&axis_direction, &flap.hinge_direction) <= 5_f64.to_radians())
            });
            on_offer.expect("the far side from the free edge on offer")
        } else {
            let best = result.best().expect("a hypothesis");
            assert_eq!(best.evidence.kind, EvidenceKind::HingeOppositeEdge, "seed {seed}: {}", best.description);
            best
        };
        let JointKind::Revolute { axis_point_m, axis_direction } = best.kind else { panic!("revolute expected") };
        assert!(angle_between_lines(&axis_direction, &flap.hinge_direction) <= 5_f64.to_radians(), "seed {seed}");
        let off = |p: &Vector3<f64>| {
            let r = p - flap.hinge_point;
            (r - flap.hinge_direction * r.dot(&flap.hinge_direction)).norm()
        };
        // The segment's points reach the hinge within their spacing (8 mm).
        assert!(off(&axis_point_m) < 0.012, "seed {seed}: hinge {:.3} m off", off(&axis_point_m));
        // Grasped at the free edge, pulled towards the camera.
        assert!(
            (off(&best.grasp_point_m) - 0.16).abs() < 0.015,
            "seed {seed}: grasp {:.3} m",
            off(&best.grasp_point_m)
        );
        assert!(best.force_direction.dot(&best.grasp_point_m) < 0.0);
        // The edge seen, as a hinge, is the supervisor's other choice.
        let seen =
            result.hypotheses.iter().filter(|h| h.evidence.kind == EvidenceKind::HingeLine).find_map(|h| {
                match h.kind {
                    JointKind::Revolute { axis_point_m, axis_direction }
                        if angle_between_lines(&axis_direction, &flap.hinge_direction) <= 5_f64.to_radians() =>
                    {
                        Some((axis_point_m, h.score))
                    }
                    _ => None,
                }
            });
        let (free, score) = seen.expect("the free edge as a hinge");
        assert!(score < best.score);
        assert!((off(&free) - 0.16).abs() < 0.015, "seed {seed}: free edge {:.3} m from the hinge", off(&free));
    }
    println!("{tilted} tilted flaps, {along_sight} of them hinged along the line of sight");
    assert!(tilted - along_sight >= 10, "only {} tilted flaps hinged across the line of sight", tilted - along_sight);
}

/// A lid opened flush with the wall behind it: the segment takes in the wall's top beyond
/// the hinge (6-7 cm of it on the busy box), so the segment's far side is no hinge; the
/// straight edge where lid and wall meet, across the segment, is.
#[test]
fn a_lid_flush_with_the_wall_behind_it_hinges_at_the_edge_across_the_segment() {
    for seed in 0..20 {
        let flap = flap(43_000 + seed, true);
        let mut points = flap.segment.points_m.clone().expect("points");
        let c = flap.segment.centroid_m;
        let off = |p: &Vector3<f64>| {
            let r = p - flap.hinge_point;
            (r - flap.hinge_direction * r.dot(&flap.hinge_direction)).norm()
        };
        // From the hinge towards the free edge, in the lid's plane.
        let r = c - flap.hinge_point;
        let v = (r - flap.hinge_direction * r.dot(&flap.hinge_direction)).normalize();
        let mut rng = synthetic::rng(43_500 + seed);
        let wall_centre = c - (0.08 + 0.025) * v;
        points.extend(synthetic::rectangle_points(
            wall_centre,
            flap.hinge_direction,
            v,
            [0.12, 0.025],
            0.008,
            0.001,
            &mut rng,
        ));
        let mut segment = SegmentInfo::from_points(points).expect("segment");
        segment.plane_normal_std_rad = 0.5_f64.to_radians();
        let result = fit_joint_models(&flap.chains, &segment, &ModelFitParams::default()).expect("fit");
        let parallel: Vec<(Vector3<f64>, &JointHypothesis)> = result
            .hypotheses
            .iter()
            .filter_map(|h| match h.kind {
                JointKind::Revolute { axis_point_m, axis_direction }
                    if angle_between_lines(&axis_direction, &flap.hinge_direction) <= 5_f64.to_radians() =>
                {
                    Some((axis_point_m, h))
                }
                _ => None,
            })
            .collect();
        let list = || parallel.iter().map(|(p, h)| format!("{:.3} m: {}", off(p), h.description)).collect::<Vec<_>>();
        // At the hinge within the points' spacing; none at the wall's far end, 5 cm beyond.
        assert!(parallel.iter().any(|(p, _)| off(p) < 0.012), "seed {seed}: {:#?}", list());
        assert!(parallel.iter().all(|(p, _)| (off(p) - 0.05).abs() > 0.02), "seed {seed}: {:#?}", list());
        // Grasped at the free edge, 0.16 m from the hinge.
        let (_, first) = parallel.iter().find(|(p, _)| off(p) < 0.012).expect("at the hinge");
        assert!(
            (off(&first.grasp_point_m) - 0.16).abs() < 0.02,
            "seed {seed}: grasp {:.3} m",
            off(&first.grasp_point_m)
        );
    }
}

#[test]
fn flap_without_segment_points_still_finds_the_hinge() {
    let flap = flap(41_000, false);
    let result = fit_joint_models(&flap.chains, &flap.segment, &ModelFitParams::default()).expect("fit");
    let hinge = hinge_hypothesis(&result).expect("hinge");
    assert!(hinge.score > 0.0 && hinge.score <= 1.0);
    assert!(result.hypotheses.windows(2).all(|w| w[0].score >= w[1].score), "ranked");
}

#[test]
fn lever_bar_rotates_about_the_segment_normal_at_its_lower_end() {
    // A bar 0.25 m x 0.04 m facing the camera, pivot at its lower end (camera y down).
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(50);
    let center = Vector3::new(0.05, -0.05, 1.0);
    let normal = Vector3::new(0.1, 0.3, -1.0).normalize();
    let along = normal.cross(&Vector3::x()).normalize(); // roughly image-vertical
    let across = normal.cross(&along);
    let (half_len, half_w) = (0.125, 0.02);
    let mut edges = Vec::new();
    for s in [-1.0, 1.0] {
        let a = center - half_len * along + s * half_w * across;
        let b = center + half_len * along + s * half_w * across;
        edges.extend(synthetic::line_edge_pixels(&camera, a, b, 0.001, &mut rng));
    }
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    let points = synthetic::rectangle_points(center, along, across, [half_len, half_w], 0.005, 0.001, &mut rng);
    let segment = SegmentInfo::from_points(points).expect("segment");
    let result = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    let best = result.best().expect("a hypothesis");
    assert_eq!(best.evidence.kind, EvidenceKind::LeverLine, "{}", best.description);
    let JointKind::Revolute { axis_point_m, axis_direction } = best.kind else { panic!("revolute expected") };
    let error = angle_between_lines(&axis_direction, &normal);
    println!("lever axis error {:.2} deg", error.to_degrees());
    assert!(error <= 5_f64.to_radians());
    let lower_end = if along.y > 0.0 { center + half_len * along } else { center - half_len * along };
    assert!((axis_point_m - lower_end).norm() < 0.02, "pivot {axis_point_m:?} vs {lower_end:?}");
    // No flap hinge along a lever bar's long edges.
    assert!(hinge_hypothesis(&result).is_none());
}

// ---------------------------------------------------------------- joint models from circles

/// An open edge chain of 3D points (pixel positions unused by the fitting).
fn chain_of(points_m: Vec<Vector3<f64>>) -> EdgeChain {
    EdgeChain {
        pixels: vec![[0, 0]; points_m.len()],
        edge_indices: (0..points_m.len()).collect(),
        points_m,
        closed: false,
    }
}

/// A whole circle of `radius_m` about `center_m`, facing the camera, from angle 0.
fn face_on_circle(center_m: Vector3<f64>, radius_m: f64) -> ArcSpec {
    ArcSpec { center_m, axis: -Vector3::z(), radius_m, start_rad: 0.0, span_rad: TAU }
}

/// A rim of 0.15 m radius 1 m ahead, facing the camera, from angle 0 over `span_rad`.
fn face_on_rim(span_rad: f64) -> ArcSpec {
    ArcSpec { span_rad, ..face_on_circle(Vector3::new(0.0, 0.0, 1.0), 0.15) }
}

fn wheel_segment(spec: &ArcSpec) -> SegmentInfo {
    SegmentInfo {
        plane_normal: spec.axis,
        plane_point_m: spec.center_m,
        centroid_m: spec.center_m,
        diameter_m: 2.0 * spec.radius_m,
        plane_normal_std_rad: 0.5_f64.to_radians(),
        points_m: None,
        up_in_camera: None,
    }
}

#[test]
fn wheel_gives_a_revolute_hypothesis_about_its_axis() {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(60);
    let spec = ArcSpec {
        center_m: Vector3::new(0.05, 0.02, 1.0),
        axis: Vector3::new(0.2, -0.3, -1.0).normalize(),
        radius_m: 0.15,
        start_rad: 0.4,
        span_rad: 200_f64.to_radians(),
    };
    let edges = synthetic::arc_edge_pixels(&camera, &spec, 0.0015, &mut rng);
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    let result = fit_joint_models(&chains, &wheel_segment(&spec), &ModelFitParams::default()).expect("fit");
    let best = result.best().expect("a hypothesis");
    let JointKind::Revolute { axis_point_m, axis_direction } = best.kind else { panic!("revolute expected") };
    assert!(matches!(best.evidence.kind, EvidenceKind::Circle { method: CircleMethod::HyperLm, .. }));
    assert!(angle_between_lines(&axis_direction, &spec.axis) < 3_f64.to_radians());
    let offset = axis_point_m - spec.center_m;
    assert!((offset - spec.axis * offset.dot(&spec.axis)).norm() < 0.005, "axis passes the centre");
    assert!((best.evidence.radius_m.expect("radius") - 0.15).abs() < 0.005);
    // Grasp on the rim, force tangent to it.
    assert!(((best.grasp_point_m - axis_point_m).norm() - 0.15).abs() < 0.005);
    assert!(best.force_direction.dot(&(best.grasp_point_m - axis_point_m)).abs() < 1e-6);
    assert!(best.force_direction.dot(&axis_direction).abs() < 1e-6);
    assert!(best.standard_error.radius_m.expect("radius std") > 0.0);
    assert!(best.standard_error.direction_rad > 0.0);
}

#[test]
fn diameter_filter_rejects_a_bolt_head_against_a_large_selection() {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(61);
    let axis = Vector3::new(0.0, 0.2, -1.0).normalize();
    let bolt = ArcSpec { center_m: Vector3::new(0.0, 0.0, 1.0), axis, radius_m: 0.02, start_rad: 0.0, span_rad: TAU };
    let edges = synthetic::arc_edge_pixels(&camera, &bolt, 0.0005, &mut rng);
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    assert!(!chains.is_empty());
    let segment = SegmentInfo { diameter_m: 0.3, ..wheel_segment(&bolt) };
    let result = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    assert!(result.hypotheses.is_empty());
    assert_eq!(result.no_model, Some(NoModelReason::AllRejected));
    assert!(result.rejections.iter().any(|r| {
        r.reasons.iter().any(
            |x| matches!(x, RejectReason::DiameterTooSmall { diameter_m, .. } if (diameter_m - 0.04).abs() < 0.005),
        )
    }));
    // Against a selection its own size the same bolt head is accepted.
    let result = fit_joint_models(&chains, &wheel_segment(&bolt), &ModelFitParams::default()).expect("fit");
    assert!(result.best().is_some());
    // And a circle far larger than the selection is rejected too.
    let small_selection = SegmentInfo { diameter_m: 0.02, ..wheel_segment(&bolt) };
    let result = fit_joint_models(&chains, &small_selection, &ModelFitParams::default()).expect("fit");
    assert!(
        result.rejections.iter().any(|r| r.reasons.iter().any(|x| matches!(x, RejectReason::DiameterTooLarge { .. })))
    );
}

#[test]
fn axis_closest_to_the_segment_normal_ranks_first() {
    let mut rng = synthetic::rng(62);
    let normal = Vector3::new(0.0, 0.0, -1.0);
    let aligned =
        ArcSpec { center_m: Vector3::new(0.0, 0.0, 1.0), axis: normal, radius_m: 0.12, start_rad: 0.0, span_rad: 4.0 };
    let tilt = 30_f64.to_radians();
    let tilted = ArcSpec {
        axis: Vector3::new(tilt.sin(), 0.0, -tilt.cos()),
        radius_m: 0.13,
        center_m: Vector3::new(0.02, 0.0, 1.02),
        ..aligned
    };
    let chain = |spec: &ArcSpec, rng: &mut rand_pcg::Pcg64| chain_of(synthetic::arc_points(spec, 200, 0.001, rng));
    // The tilted circle first, so that order alone cannot make the aligned one win.
    let chains = vec![chain(&tilted, &mut rng), chain(&aligned, &mut rng)];
    let segment = SegmentInfo { diameter_m: 0.25, ..wheel_segment(&aligned) };
    let params = ModelFitParams { plane: PlaneStrategy::Own, ..ModelFitParams::default() };
    let result = fit_joint_models(&chains, &segment, &params).expect("fit");
    assert_eq!(result.hypotheses.len(), 2);
    assert_eq!(result.hypotheses[0].evidence.chain_indices, vec![1]);
    assert!(result.hypotheses[0].score > result.hypotheses[1].score);
    // Deterministic: the same input gives the same ranking.
    assert_eq!(result, fit_joint_models(&chains, &segment, &params).expect("fit"));
}

#[test]
fn rim_broken_into_pieces_is_refitted_as_one_circle() {
    let mut rng = synthetic::rng(63);
    let spec = face_on_rim(1.2);
    let pieces: Vec<EdgeChain> = (0..3)
        .map(|k| {
            let piece = ArcSpec { start_rad: k as f64 * 2.0, ..spec };
            chain_of(synthetic::arc_points(&piece, 90, 0.0015, &mut rng))
        })
        .collect();
    let result = fit_joint_models(&pieces, &wheel_segment(&spec), &ModelFitParams::default()).expect("fit");
    let best = result.best().expect("a hypothesis");
    assert_eq!(best.evidence.chain_indices, vec![0, 1, 2]);
    assert!(best.evidence.arc_span_rad.expect("span") > 4.0);
    assert!((best.evidence.radius_m.expect("radius") - 0.15).abs() < 0.003);
}

// ---------------------------------------------------------------- no model

#[test]
fn no_model_is_explicit() {
    let spec = face_on_rim(TAU);
    let segment = wheel_segment(&spec);
    let params = ModelFitParams::default();
    let result = fit_joint_models(&[], &segment, &params).expect("fit");
    assert_eq!(result.no_model, Some(NoModelReason::NoChains));
    assert!(result.hypotheses.is_empty() && result.best().is_none());

    let mut rng = synthetic::rng(70);
    let short = chain_of(synthetic::arc_points(&spec, 5, 0.0, &mut rng));
    let result = fit_joint_models(&[short], &segment, &params).expect("fit");
    assert_eq!(result.no_model, Some(NoModelReason::AllChainsTooShort));
    assert_eq!(result.rejections.len(), 1);

    // Random scatter: neither a circle nor a straight edge.
    let scatter: Vec<Vector3<f64>> = (0..60)
        .map(|_| {
            Vector3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), 1.0 + rng.random_range(-0.05..0.05))
        })
        .collect();
    let chain = chain_of(scatter);
    let result = fit_joint_models(&[chain], &segment, &params).expect("fit");
    assert_eq!(result.no_model, Some(NoModelReason::AllRejected));
    assert_eq!(result.rejections[0].reasons.len(), 2, "{:?}", result.rejections);

    // A straight edge through the middle of the segment: no boundary, no bar.
    let line = synthetic::line_points(Vector3::new(-0.1, 0.0, 1.0), Vector3::new(0.1, 0.0, 1.0), 100, 0.0005, &mut rng);
    let chain = chain_of(line);
    let result = fit_joint_models(&[chain], &segment, &params).expect("fit");
    assert_eq!(result.no_model, Some(NoModelReason::NoBoundaryLine), "{:?}", result.hypotheses);
}

/// A segment seen nearly edge-on gets no model, not hypotheses built on a plane, extent and
/// boundary the sensor hardly saw (an axis fitted to those would be a guess).
#[test]
fn a_segment_seen_edge_on_gets_no_model() {
    let spec = face_on_rim(TAU);
    let mut rng = synthetic::rng(71);
    let chains = [chain_of(synthetic::arc_points(&spec, 200, 0.0005, &mut rng))];
    let face_on = wheel_segment(&spec);
    let params = ModelFitParams::default();
    let result = fit_joint_models(&chains, &face_on, &params).expect("fit");
    assert!(result.no_model.is_none(), "{:?}", result.no_model);
    assert!(face_on.incidence_rad(face_on.plane_normal.normalize()) < 1e-9);

    // The same segment with its normal turned about x: the line of sight is +z.
    let turned = |deg: f64| {
        let a = deg.to_radians();
        SegmentInfo { plane_normal: Vector3::new(0.0, a.sin(), -a.cos()), ..face_on.clone() }
    };
    for deg in [76.0, 85.0, 90.0] {
        let s = turned(deg);
        assert!((s.incidence_rad(s.plane_normal).to_degrees() - deg).abs() < 1e-9);
        let result = fit_joint_models(&chains, &s, &params).expect("fit");
        assert_eq!(result.no_model, Some(NoModelReason::SeenEdgeOn), "{deg} deg");
        assert!(result.hypotheses.is_empty());
    }
    for deg in [30.0, 60.0, 74.0] {
        let result = fit_joint_models(&chains, &turned(deg), &params).expect("fit");
        assert_ne!(result.no_model, Some(NoModelReason::SeenEdgeOn), "{deg} deg");
    }
    // pi/2 fits whatever the view.
    let any_view = ModelFitParams { max_incidence_rad: FRAC_PI_2, ..ModelFitParams::default() };
    let result = fit_joint_models(&chains, &turned(85.0), &any_view).expect("fit");
    assert_ne!(result.no_model, Some(NoModelReason::SeenEdgeOn));
    for bad in [0.0, -0.1, 2.0, f64::NAN] {
        let params = ModelFitParams { max_incidence_rad: bad, ..ModelFitParams::default() };
        assert_eq!(fit_joint_models(&chains, &face_on, &params).expect_err("param").parameter(), "max_incidence_rad");
    }
}

// ---------------------------------------------------------------- edge linking

fn pixel(u: u32, v: u32, p: [f32; 3]) -> EdgePixel {
    EdgePixel { u, v, point_in_camera_m: p }
}

#[test]
fn linking_splits_at_a_depth_jump() {
    // A horizontal run of 40 pixels; the right half is 10 cm behind (table behind a rim).
    let edges: Vec<EdgePixel> =
        (0..40).map(|u| pixel(100 + u, 50, [u as f32 * 0.002, 0.0, if u < 20 { 1.0 } else { 1.1 }])).collect();
    let chains = link_edge_chains(&edges, 640, 480, &LinkParams::default()).expect("link");
    assert_eq!(chains.len(), 2);
    assert_eq!(chains[0].len(), 20);
    assert_eq!(chains[1].len(), 20);
    assert!(chains.iter().all(|c| c.points_m.windows(2).all(|w| (w[1] - w[0]).norm() < 0.02)));
    // Without the jump it is one chain.
    let flat: Vec<EdgePixel> = (0..40).map(|u| pixel(100 + u, 50, [u as f32 * 0.002, 0.0, 1.0])).collect();
    assert_eq!(link_edge_chains(&flat, 640, 480, &LinkParams::default()).expect("link").len(), 1);
}

#[test]
fn linking_splits_at_a_junction_and_handles_staircases() {
    // A T: horizontal 41 pixels, vertical stem of 20 below its middle pixel.
    let mut edges = Vec::new();
    for u in 0..41 {
        edges.push(pixel(200 + u, 100, [u as f32 * 0.002, 0.0, 1.0]));
    }
    for v in 1..=20 {
        edges.push(pixel(220, 100 + v, [0.04, v as f32 * 0.002, 1.0]));
    }
    let params = LinkParams { min_chain_points: 5, ..LinkParams::default() };
    let chains = link_edge_chains(&edges, 640, 480, &params).expect("link");
    let mut lengths: Vec<usize> = chains.iter().map(|c| c.len()).collect();
    lengths.sort_unstable();
    assert_eq!(lengths, vec![20, 20, 20], "three branches, the junction pixel left out");

    // A diagonal staircase (as a rasterised slanted edge gives) is one chain, not junctions.
    let mut stair = Vec::new();
    for k in 0..30u32 {
        stair.push(pixel(300 + k, 200 + k, [k as f32 * 0.003, k as f32 * 0.002, 1.0]));
        stair.push(pixel(301 + k, 200 + k, [k as f32 * 0.003 + 0.0015, k as f32 * 0.002, 1.0]));
    }
    let chains = link_edge_chains(&stair, 640, 480, &params).expect("link");
    assert_eq!(chains.len(), 1);
    assert_eq!(chains[0].len(), 60);
}

#[test]
fn linking_closes_loops_drops_missing_depth_and_is_order_independent() {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(80);
    let spec = face_on_circle(Vector3::new(0.0, 0.0, 1.0), 0.1);
    let mut edges = synthetic::arc_edge_pixels(&camera, &spec, 0.0, &mut rng);
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    assert_eq!(chains.len(), 1);
    assert!(chains[0].closed);
    // Reversed input, same output.
    edges.reverse();
    let again = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    assert_eq!(again.iter().map(|c| c.pixels.clone()).collect::<Vec<_>>(), vec![chains[0].pixels.clone()]);
    // Pixels without depth are dropped: the loop opens into one chain.
    for e in edges.iter_mut().take(3) {
        e.point_in_camera_m = [f32::NAN; 3];
    }
    let opened = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    assert_eq!(opened.len(), 1);
    assert!(!opened[0].closed);
    assert_eq!(opened[0].len(), chains[0].len() - 3);
}

// ---------------------------------------------------------------- errors

#[test]
fn invalid_parameters_are_named() {
    let edges = [pixel(1, 1, [0.0, 0.0, 1.0])];
    let bad_gap = LinkParams { max_gap_m: -1.0, ..LinkParams::default() };
    assert_eq!(link_edge_chains(&edges, 640, 480, &bad_gap).expect_err("gap").parameter(), "max_gap_m");
    let bad_min = LinkParams { min_chain_points: 1, ..LinkParams::default() };
    assert_eq!(link_edge_chains(&edges, 640, 480, &bad_min).expect_err("min").parameter(), "min_chain_points");
    assert_eq!(link_edge_chains(&edges, 0, 480, &LinkParams::default()).expect_err("w").parameter(), "width");
    let outside = [pixel(700, 1, [0.0, 0.0, 1.0])];
    let err = link_edge_chains(&outside, 640, 480, &LinkParams::default()).expect_err("outside");
    assert_eq!(err.parameter(), "edges");
    assert!(err.to_string().contains("edges[0]"), "{err}");
    let twice = [pixel(1, 1, [0.0, 0.0, 1.0]), pixel(1, 1, [0.0, 0.0, 1.0])];
    assert_eq!(link_edge_chains(&twice, 640, 480, &LinkParams::default()).expect_err("dup").parameter(), "edges");

    let two = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0)];
    assert!(matches!(fit_circle_hyper(&two), Err(FitError::TooFewPoints { name: "points", needed: 3, got: 2 })));
    let three = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0)];
    assert_eq!(refine_circle_lm(&three, Vector2::zeros(), -1.0, 10).expect_err("r").parameter(), "initial_radius_m");
    assert_eq!(refine_circle_lm(&three, Vector2::zeros(), 1.0, 0).expect_err("it").parameter(), "max_iterations");

    let points: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new((i as f64).cos(), (i as f64).sin(), 1.0)).collect();
    let zero_normal = GivenPlane::new(Vector3::zeros(), Vector3::zeros());
    let err = fit_circle_3d(&points, &PlaneChoice::Given(zero_normal), CircleMethod::HyperLm).expect_err("normal");
    assert_eq!(err.parameter(), "plane.normal");
    let nan = [Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros(), Vector3::x()];
    assert_eq!(fit_line_3d(&nan).expect_err("nan").parameter(), "points");

    let spec = face_on_circle(Vector3::new(0.0, 0.0, 1.0), 0.1);
    let segment = wheel_segment(&spec);
    let params = ModelFitParams { min_diameter_fraction: 0.0, ..ModelFitParams::default() };
    assert_eq!(fit_joint_models(&[], &segment, &params).expect_err("p").parameter(), "min_diameter_fraction");
    let params = ModelFitParams { max_diameter_fraction: 0.4, ..ModelFitParams::default() };
    assert_eq!(fit_joint_models(&[], &segment, &params).expect_err("p").parameter(), "max_diameter_fraction");
    let params = ModelFitParams { prismatic_prior: 2.0, ..ModelFitParams::default() };
    assert_eq!(fit_joint_models(&[], &segment, &params).expect_err("p").parameter(), "prismatic_prior");
    let params = ModelFitParams { plane_tilt_tolerance_rad: -0.1, ..ModelFitParams::default() };
    assert_eq!(fit_joint_models(&[], &segment, &params).expect_err("p").parameter(), "plane_tilt_tolerance_rad");
    let bad_segment = SegmentInfo { diameter_m: f64::NAN, ..segment.clone() };
    let err = fit_joint_models(&[], &bad_segment, &ModelFitParams::default()).expect_err("segment");
    assert_eq!(err.parameter(), "segment.diameter_m");
    assert!(err.to_string().contains("segment.diameter_m"), "{err}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// Noiseless arcs of any size, position and (non-trivial) span are recovered by every method.
    #[test]
    fn noiseless_arcs_are_recovered_by_every_method(
        cx in -2.0..2.0_f64,
        cy in -2.0..2.0_f64,
        radius in 0.02..1.5_f64,
        start in 0.0..TAU,
        span in 0.8..TAU,
    ) {
        let mut rng = synthetic::rng(0);
        let center = Vector2::new(cx, cy);
        let points = synthetic::arc_points_2d(center, radius, start, span, 40, 0.0, &mut rng);
        for (method, name) in all_2d_methods() {
            let fit = fit_circle(&points, method, 50).expect("fit");
            proptest::prop_assert!((fit.radius_m - radius).abs() < 1e-7 * (1.0 + radius), "{}: {}", name, fit.radius_m);
            proptest::prop_assert!((fit.center_m - center).norm() < 1e-7 * (1.0 + radius), "{}", name);
        }
    }
}

/// A valve's rim as the session sees it: the segment holds the rim's surface all round, but
/// the outline's edges survive only as a short arc on the far side, leaning 4 degrees out of
/// the wheel's plane (an outline traced over a round tube seen from above) and shifted 8 mm.
/// The circle is fitted in the segment's plane, its centre is taken from the rim's surface,
/// and the grasp goes on the rim where it is nearest the camera, not on the arc.
#[test]
fn a_leaning_short_rim_outline_is_fitted_in_the_wheel_plane_and_grasped_nearest_the_camera() {
    let mut rng = synthetic::rng(64);
    let truth = face_on_circle(Vector3::new(0.0, 0.2, 1.0), 0.12);
    // The rim's seen surface: an annulus 2 cm wide all round, 1 mm noise.
    let [e0, e1] = truth.basis();
    let noise = rand_distr::Normal::new(0.0, 0.001).expect("normal");
    let ring: Vec<Vector3<f64>> = (0..3000)
        .map(|_| {
            let a: f64 = rng.random_range(0.0..TAU);
            let r: f64 = rng.random_range(0.11..0.13);
            let jitter = Vector3::from_fn(|_, _| rand_distr::Distribution::sample(&noise, &mut rng));
            truth.center_m + r * (a.cos() * e0 + a.sin() * e1) + jitter
        })
        .collect();
    // The outline: 80 degrees of the far side (+y), on a circle 4 degrees out of the plane
    // and 8 mm off the centre.
    let tilt = 4_f64.to_radians();
    let far = e1.dot(&Vector3::y()).atan2(e0.dot(&Vector3::y()));
    let outline = ArcSpec {
        center_m: truth.center_m + Vector3::new(0.0, 0.008, 0.0),
        axis: Vector3::new(tilt.sin(), 0.0, -tilt.cos()),
        radius_m: 0.13,
        start_rad: far - 40_f64.to_radians(),
        span_rad: 80_f64.to_radians(),
    };
    let points = synthetic::arc_points(&outline, 200, 0.0005, &mut rng);
    let chains = vec![chain_of(points)];
    let segment = SegmentInfo::from_points(ring).expect("segment");
    let result = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    let best = result.best().expect("a hypothesis");
    let JointKind::Revolute { axis_point_m, axis_direction } = best.kind else { panic!("revolute expected") };
    assert!(
        matches!(best.evidence.kind, EvidenceKind::Circle { plane_source: PlaneSource::Given, .. }),
        "{:?}",
        best.evidence.kind
    );
    let axis_error = angle_between_lines(&axis_direction, &truth.axis);
    assert!(axis_error < 0.5_f64.to_radians(), "axis {:.2} deg off", axis_error.to_degrees());
    let offset = axis_point_m - truth.center_m;
    let offset = (offset - truth.axis * offset.dot(&truth.axis)).norm();
    assert!(offset < 0.002, "axis {:.1} mm from the centre", offset * 1e3);
    // The rim's nearest point to the camera (at the origin) is towards -y.
    let nearest = truth.center_m - Vector3::y() * 0.12;
    let miss = (best.grasp_point_m - nearest).norm();
    assert!(miss < 0.02, "grasp {:.3} m from the rim's nearest point", miss);
}

// ---------------------------------------------------------------- lids whose edges do not tell the hinge

/// The camera's view of the world: pitched down by 40 degrees, so that up is (0, -cos, -sin)
/// in its frame and (1, 0, 0) and the forward direction are level.
fn pitched_camera_up() -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let pitch = 40_f64.to_radians();
    let up = Vector3::new(0.0, -pitch.cos(), -pitch.sin());
    let forward = Vector3::new(0.0, -pitch.sin(), pitch.cos());
    (up, Vector3::x(), forward)
}

/// A square lid 0.2 m a side about 1 m in front of the pitched camera, tilted `tilt_rad` from
/// level about `hinge` (a level direction), its whole outline drawn as edges with no gaps at
/// the corners, so that it links into one chain.
fn square_lid(seed: u64, hinge: Vector3<f64>, tilt_rad: f64) -> (Vec<EdgeChain>, SegmentInfo) {
    let (up, _, _) = pitched_camera_up();
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(seed);
    let center = Vector3::new(0.1, 0.25, 1.0);
    let hinge = hinge.normalize();
    let normal = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(hinge), tilt_rad) * up;
    let across = normal.cross(&hinge).normalize();
    let half = 0.1;
    let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0)]
        .map(|(a, b)| center + half * a * hinge + half * b * across);
    let mut edges = Vec::new();
    for w in corners.windows(2) {
        edges.extend(synthetic::line_edge_pixels(&camera, w[0], w[1], 0.0005, &mut rng));
    }
    let mut seen = std::collections::HashSet::new();
    edges.retain(|e| seen.insert((e.u, e.v)));
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    let points = synthetic::rectangle_points(center, hinge, across, [half, half], 0.008, 0.0005, &mut rng);
    let segment = SegmentInfo::from_points(points).expect("segment");
    (chains, segment)
}

fn best_hinge_direction(result: &ModelFitResult) -> Vector3<f64> {
    result
        .hypotheses
        .iter()
        .find_map(|h| match h.kind {
            JointKind::Revolute { axis_direction, .. } => Some(axis_direction),
            JointKind::Prismatic { .. } => None,
        })
        .expect("a revolute hypothesis")
}

/// A lid's outline walked round as one chain is straight on each side: its sides are found
/// as lines (uncut at its corners, the chain is neither a circle nor a line, and the lid
/// would get no model).
#[test]
fn a_lid_outline_walked_as_one_chain_gives_its_sides() {
    let (_, level_x, level_forward) = pitched_camera_up();
    let (chains, segment) = square_lid(70, level_x, 0.0);
    assert_eq!(chains.len(), 1, "the outline should link into one chain");
    let result = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    assert!(result.no_model.is_none(), "{:?}", result.no_model);
    for side in [level_x, level_forward] {
        let found = result.hypotheses.iter().any(|h| {
            h.evidence.kind == EvidenceKind::HingeLine
                && matches!(h.kind, JointKind::Revolute { axis_direction, .. }
                    if angle_between_lines(&axis_direction, &side) <= 2_f64.to_radians())
        });
        assert!(found, "no hinge along {side:?}");
    }
}

/// A lid opened part way is tilted about its hinge: with gravity known, the hinge runs along
/// the lid's level line. Here the hinge runs along the line of sight, which without gravity
/// ranks below the other pair of edges (`along_sight_hinge_factor`).
#[test]
fn a_lid_tilted_from_level_is_hinged_along_its_level_line() {
    let (up, level_x, level_forward) = pitched_camera_up();
    for seed in 0..10 {
        let (chains, segment) = square_lid(80 + seed, level_forward, 20_f64.to_radians());
        let params = ModelFitParams::default();
        let without = fit_joint_models(&chains, &segment, &params).expect("fit");
        assert!(
            angle_between_lines(&best_hinge_direction(&without), &level_forward) > 45_f64.to_radians(),
            "seed {seed}: without gravity the prior should pick the edges across the line of sight"
        );
        let segment = SegmentInfo { up_in_camera: Some(up), ..segment };
        let with = fit_joint_models(&chains, &segment, &params).expect("fit");
        let error = angle_between_lines(&best_hinge_direction(&with), &level_forward);
        assert!(error <= 5_f64.to_radians(), "seed {seed}: hinge {:.1} deg off the level line", error.to_degrees());
    }
    // Level (closed) lids have no level line to go by: nothing changes.
    let (chains, segment) = square_lid(90, level_x, 0.0);
    let without = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    let segment = SegmentInfo { up_in_camera: Some(up), ..segment };
    let with = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    assert_eq!(with.hypotheses, without.hypotheses);
}

/// A part seen edge-on is a strip of points along its near edge: a plane through the camera
/// fits them as well as their own, whose normal the noise across the strip decides (so the
/// strip may pass for a lever bar). No model.
#[test]
fn a_sliver_seen_edge_on_gets_no_model() {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(95);
    let (start, end) = (Vector3::new(-0.12, 0.1, 1.0), Vector3::new(0.12, 0.1, 1.0));
    let ray: Vector3<f64> = ((start + end) * 0.5).normalize();
    let mut points = Vec::new();
    for k in 0..3 {
        let depth_offset = ray * (0.003 * k as f64);
        points.extend(synthetic::line_points(start + depth_offset, end + depth_offset, 60, 0.0015, &mut rng));
    }
    let edges = synthetic::line_edge_pixels(&camera, start, end, 0.001, &mut rng);
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    let mut segment = SegmentInfo::from_points(points).expect("segment");
    let ratio = segment.edge_on_rms_ratio().expect("ratio");
    assert!(ratio < 1.5, "edge-on ratio {ratio:.2}");
    // Its own plane as the noise may have it: 60 degrees from the line of sight.
    let along = (end - start).normalize();
    let tilted = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(along), 60_f64.to_radians());
    segment.plane_normal = tilted * -ray;
    let result = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    assert_eq!(result.no_model, Some(NoModelReason::SeenEdgeOn), "{:?}", result.hypotheses.first());
    // A bar 3 cm wide seen 45 degrees from face-on is no sliver.
    let normal =
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(along), 45_f64.to_radians()) * -ray;
    let across = normal.cross(&along).normalize();
    let bar = synthetic::rectangle_points((start + end) * 0.5, along, across, [0.12, 0.015], 0.004, 0.0015, &mut rng);
    let ratio = SegmentInfo::from_points(bar).expect("bar").edge_on_rms_ratio().expect("ratio");
    assert!(ratio > 3.0, "bar ratio {ratio:.2}");
}

/// An edge the sensor lost in places: four pieces of 4 cm, each too short for a line by
/// itself (the minimum is 0.3 of the selection diameter, 8.7 cm here), joined into one. No
/// other edge is seen, so without the join there would be no model at all.
#[test]
fn an_edge_broken_into_short_pieces_is_joined() {
    let camera = PinholeCamera::default();
    let mut rng = synthetic::rng(97);
    let center = Vector3::new(0.0, 0.05, 1.0);
    let normal = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 30_f64.to_radians()) * -Vector3::z();
    let u = Vector3::x();
    let v = normal.cross(&u).normalize();
    let (half_u, half_v) = (0.12, 0.08);
    let mut edges = Vec::new();
    for k in 0..4 {
        let a = -half_u + 0.06 * k as f64 + 0.01;
        let start = center + a * u + half_v * v;
        edges.extend(synthetic::line_edge_pixels(&camera, start, start + 0.04 * u, 0.001, &mut rng));
    }
    let chains = link_edge_chains(&edges, camera.width, camera.height, &LinkParams::default()).expect("link");
    assert_eq!(chains.len(), 4, "four separate pieces");
    let points = synthetic::rectangle_points(center, u, v, [half_u, half_v], 0.008, 0.001, &mut rng);
    let segment = SegmentInfo::from_points(points).expect("segment");
    let result = fit_joint_models(&chains, &segment, &ModelFitParams::default()).expect("fit");
    assert!(result.no_model.is_none(), "{:?} {:?}", result.no_model, result.rejections);
    let line = result
        .hypotheses
        .iter()
        .find(|h| h.evidence.kind == EvidenceKind::HingeLine)
        .expect("the joined edge as a hinge");
    assert_eq!(line.evidence.chain_indices, vec![0, 1, 2, 3]);
    assert!(line.evidence.line_length_m.is_some_and(|l| l > 0.2), "{:?}", line.evidence.line_length_m);
    let JointKind::Revolute { axis_direction, .. } = line.kind else { panic!("revolute expected") };
    assert!(angle_between_lines(&axis_direction, &u) <= 2_f64.to_radians());
}
