//! Joint estimation from motion: accuracy batches mirroring the targets (docs/perception.md),
//! robustness, and the API's contracts. Every batch is seeded; the measured
//! figures are printed (`cargo test -p surrogate-perception --test articulation -- --nocapture`).

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use surrogate_perception::articulation::synthetic::{self, PoseNoise, PrismaticMotion, RevoluteMotion};
use surrogate_perception::articulation::{
    ArticulationError, ArticulationParams, JointClass, JointEstimate, PoseSample, compare_axis, estimate_joint,
    estimate_joint_from_centroids,
};

const LOW_ROTATION_NOISE: PoseNoise = PoseNoise { translation_sigma_m: 0.001, rotation_sigma_rad: 0.0035 }; // 0.2 deg
const HIGH_ROTATION_NOISE: PoseNoise = PoseNoise { translation_sigma_m: 0.001, rotation_sigma_rad: 0.0087 }; // 0.5 deg

fn noise_for(i: usize) -> PoseNoise {
    if i.is_multiple_of(2) { LOW_ROTATION_NOISE } else { HIGH_ROTATION_NOISE }
}

fn random_pose(rng: &mut Pcg64, position: Vector3<f64>) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_rotation_matrix(&synthetic::random_rotation(rng));
    Isometry3::from_parts(Translation3::from(position), rotation)
}

fn random_revolute(rng: &mut Pcg64, travel_deg: (f64, f64)) -> RevoluteMotion {
    let direction = synthetic::random_direction(rng);
    let axis_point = Point3::new(rng.random_range(0.4..1.0), rng.random_range(-0.4..0.4), rng.random_range(0.5..1.0));
    // Part origin 5-40 cm from the axis (levers, flaps, wheels), a little along it.
    let helper = synthetic::random_direction(rng).into_inner();
    let across = Unit::new_normalize(direction.cross(&helper)).into_inner();
    let radius_m = rng.random_range(0.05..0.40);
    let along_m = rng.random_range(-0.1..0.1);
    let origin = axis_point.coords + across * radius_m + direction.into_inner() * along_m;
    let travel = rng.random_range(travel_deg.0..=travel_deg.1).to_radians();
    let travel = if rng.random::<bool>() { travel } else { -travel };
    let start_rad = rng.random_range(-0.5..0.5);
    RevoluteMotion {
        axis_point_in_base: axis_point,
        axis_direction_in_base: direction,
        base_from_part_at_zero: random_pose(rng, origin),
        start_rad,
        end_rad: start_rad + travel,
    }
}

fn random_prismatic(rng: &mut Pcg64, travel_m: (f64, f64)) -> PrismaticMotion {
    let origin = Vector3::new(rng.random_range(0.4..1.0), rng.random_range(-0.4..0.4), rng.random_range(0.5..1.0));
    let travel = rng.random_range(travel_m.0..=travel_m.1);
    let travel = if rng.random::<bool>() { travel } else { -travel };
    let start_m = rng.random_range(-0.05..0.05);
    PrismaticMotion {
        axis_direction_in_base: synthetic::random_direction(rng),
        base_from_part_at_zero: random_pose(rng, origin),
        start_m,
        end_m: start_m + travel,
    }
}

fn estimate(samples: &[PoseSample]) -> JointEstimate {
    estimate_joint(samples, &ArticulationParams::default()).expect("valid input")
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    if values.is_empty() { f64::NAN } else { values[values.len() / 2] }
}

fn percentile(values: &mut [f64], p: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    if values.is_empty() { f64::NAN } else { values[((values.len() - 1) as f64 * p).round() as usize] }
}

#[derive(Default, Debug)]
struct Tally {
    rigid: usize,
    prismatic: usize,
    revolute: usize,
    unknown: usize,
}

impl Tally {
    fn add(&mut self, class: JointClass) {
        match class {
            JointClass::Rigid => self.rigid += 1,
            JointClass::Prismatic => self.prismatic += 1,
            JointClass::Revolute => self.revolute += 1,
            JointClass::Unknown => self.unknown += 1,
        }
    }
}

#[test]
fn revolute_batch_meets_targets() {
    let trials = 200;
    let mut rng = Pcg64::seed_from_u64(1001);
    let mut tally = Tally::default();
    let (mut direction_deg, mut point_mm, mut travel_err_deg) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..trials {
        let motion = random_revolute(&mut rng, (30.0, 120.0));
        let frames = rng.random_range(20..=60);
        let samples = synthetic::revolute(&motion, frames, noise_for(i), 5000 + i as u64);
        let e = estimate(&samples);
        tally.add(e.class);
        if e.class == JointClass::Revolute {
            let c = compare_axis(&e, &motion.axis_direction_in_base, Some(&motion.axis_point_in_base)).expect("axis");
            direction_deg.push(c.direction_error_rad.to_degrees());
            point_mm.push(c.point_distance_m.expect("point") * 1e3);
            let truth = motion.end_rad - motion.start_rad;
            let measured = e.travel_about(&motion.axis_direction_in_base).expect("axis");
            travel_err_deg.push((measured - truth).abs().to_degrees());
        }
    }
    let correct = tally.revolute as f64 / trials as f64;
    let confused = tally.prismatic as f64 / trials as f64;
    let (dir_median, dir_p95) = (median(&mut direction_deg), percentile(&mut direction_deg, 0.95));
    let (point_median, point_p95) = (median(&mut point_mm), percentile(&mut point_mm, 0.95));
    println!(
        "revolute 30-120 deg, 1 mm noise, {trials} trials: {tally:?}; correct {:.1}% (target >= 95%), called prismatic {:.1}% (<= 2%); \
         direction error median {dir_median:.2} deg (<= 2), p95 {dir_p95:.2}; axis point median {point_median:.2} mm, p95 {point_p95:.2} mm (<= 10); \
         travel error median {:.2} deg",
        correct * 100.0,
        confused * 100.0,
        median(&mut travel_err_deg)
    );
    assert!(correct >= 0.95, "correct {correct}");
    assert!(confused <= 0.02, "confused {confused}");
    assert!(dir_median <= 2.0);
    assert!(point_median <= 10.0 && point_p95 <= 10.0);
}

#[test]
fn prismatic_batch_meets_targets() {
    let trials = 200;
    let mut rng = Pcg64::seed_from_u64(2002);
    let mut tally = Tally::default();
    let (mut direction_deg, mut travel_err_mm) = (Vec::new(), Vec::new());
    for i in 0..trials {
        let motion = random_prismatic(&mut rng, (0.02, 0.30));
        let frames = rng.random_range(20..=60);
        let samples = synthetic::prismatic(&motion, frames, noise_for(i), 7000 + i as u64);
        let e = estimate(&samples);
        tally.add(e.class);
        if e.class == JointClass::Prismatic {
            let c = compare_axis(&e, &motion.axis_direction_in_base, None).expect("axis");
            direction_deg.push(c.direction_error_rad.to_degrees());
            assert_eq!(c.point_distance_m, None);
            let measured = e.travel_about(&motion.axis_direction_in_base).expect("axis");
            travel_err_mm.push((measured - (motion.end_m - motion.start_m)).abs() * 1e3);
        }
    }
    let correct = tally.prismatic as f64 / trials as f64;
    let confused = tally.revolute as f64 / trials as f64;
    let dir_median = median(&mut direction_deg);
    println!(
        "prismatic 2-30 cm, 1 mm noise, {trials} trials: {tally:?}; correct {:.1}% (target >= 95%), called revolute {:.1}% (<= 2%); \
         direction error median {dir_median:.2} deg (<= 2), p95 {:.2} deg; travel error median {:.2} mm",
        correct * 100.0,
        confused * 100.0,
        percentile(&mut direction_deg, 0.95),
        median(&mut travel_err_mm)
    );
    assert!(correct >= 0.95, "correct {correct}");
    assert!(confused <= 0.02, "confused {confused}");
    assert!(dir_median <= 2.0);
}

#[test]
fn rigid_is_never_called_moving() {
    let trials = 200;
    let mut rng = Pcg64::seed_from_u64(3003);
    let mut tally = Tally::default();
    for i in 0..trials {
        let origin = Vector3::new(rng.random_range(0.4..1.0), rng.random_range(-0.4..0.4), rng.random_range(0.5..1.0));
        let pose = random_pose(&mut rng, origin);
        let samples = synthetic::rigid(&pose, rng.random_range(20..=60), noise_for(i), 9000 + i as u64);
        let e = estimate(&samples);
        tally.add(e.class);
        assert!(
            !matches!(e.class, JointClass::Prismatic | JointClass::Revolute) || e.confidence < 0.5,
            "trial {i}: {e:?}"
        );
    }
    println!("rigid + 1 mm noise, {trials} trials: {tally:?} (Rigid or Unknown required)");
    assert_eq!(tally.prismatic + tally.revolute, 0);
    assert!(tally.rigid as f64 >= 0.9 * trials as f64, "a rigid part should mostly be called rigid: {tally:?}");
}

/// Motions near the noise floor: the answer may be Unknown or the true class, or anything at
/// confidence below 0.5, never a confident wrong class (rigid included: the part did move).
#[test]
fn small_motions_are_never_confidently_wrong() {
    let trials = 100;
    let mut rng = Pcg64::seed_from_u64(4004);
    let (mut revolute, mut prismatic) = (Tally::default(), Tally::default());
    let mut wrong = Vec::new();
    for i in 0..trials {
        let motion = random_revolute(&mut rng, (3.0, 3.0));
        let frames = rng.random_range(20..=60);
        let e = estimate(&synthetic::revolute(&motion, frames, noise_for(i), 11_000 + i as u64));
        revolute.add(e.class);
        if !matches!(e.class, JointClass::Revolute | JointClass::Unknown) && e.confidence >= 0.5 {
            wrong.push(format!(
                "revolute 3 deg trial {i}, {frames} frames: {:?} at {:.2}: {}",
                e.class, e.confidence, e.reason
            ));
        }
        let motion = random_prismatic(&mut rng, (0.003, 0.003));
        let frames = rng.random_range(20..=60);
        let e = estimate(&synthetic::prismatic(&motion, frames, noise_for(i), 12_000 + i as u64));
        prismatic.add(e.class);
        if !matches!(e.class, JointClass::Prismatic | JointClass::Unknown) && e.confidence >= 0.5 {
            wrong.push(format!(
                "prismatic 3 mm trial {i}, {frames} frames: {:?} at {:.2}: {}",
                e.class, e.confidence, e.reason
            ));
        }
    }
    println!("revolute 3 deg, {trials} trials: {revolute:?}");
    println!("prismatic 3 mm, {trials} trials: {prismatic:?}");
    println!("confidently wrong: {} {wrong:#?}", wrong.len());
    assert!(wrong.is_empty());
}

#[test]
fn ten_percent_gross_outliers_still_classify() {
    let trials = 40;
    let mut rng = Pcg64::seed_from_u64(5005);
    let (mut revolute_ok, mut prismatic_ok) = (0, 0);
    let mut direction_deg = Vec::new();
    for i in 0..trials {
        let motion = random_revolute(&mut rng, (30.0, 120.0));
        let mut samples = synthetic::revolute(&motion, rng.random_range(20..=60), noise_for(i), 13_000 + i as u64);
        let bad = synthetic::with_outliers(&mut samples, 0.1, 14_000 + i as u64);
        let e = estimate(&samples);
        if e.class == JointClass::Revolute {
            revolute_ok += 1;
            let c = compare_axis(&e, &motion.axis_direction_in_base, None).expect("axis");
            direction_deg.push(c.direction_error_rad.to_degrees());
            let fit = e.fit(JointClass::Revolute).expect("fit");
            assert!(bad.iter().all(|&k| !fit.inliers[k]), "an outlier was kept: {bad:?}");
        }
        let motion = random_prismatic(&mut rng, (0.02, 0.30));
        let mut samples = synthetic::prismatic(&motion, rng.random_range(20..=60), noise_for(i), 15_000 + i as u64);
        synthetic::with_outliers(&mut samples, 0.1, 16_000 + i as u64);
        if estimate(&samples).class == JointClass::Prismatic {
            prismatic_ok += 1;
        }
    }
    println!(
        "10% gross outliers, {trials} + {trials} trials: revolute correct {revolute_ok}, prismatic correct {prismatic_ok}; \
         revolute direction error median {:.2} deg",
        median(&mut direction_deg)
    );
    assert!(revolute_ok as f64 >= 0.95 * trials as f64);
    assert!(prismatic_ok as f64 >= 0.95 * trials as f64);
}

fn door() -> RevoluteMotion {
    RevoluteMotion {
        axis_point_in_base: Point3::new(0.8, 0.1, 0.9),
        axis_direction_in_base: Vector3::z_axis(),
        base_from_part_at_zero: Isometry3::translation(0.8, 0.3, 0.95),
        start_rad: 0.0,
        end_rad: 60f64.to_radians(),
    }
}

#[test]
fn travel_sign_and_magnitude() {
    let open = door();
    let e = estimate(&synthetic::revolute(&open, 40, LOW_ROTATION_NOISE, 1));
    assert_eq!(e.class, JointClass::Revolute, "{e:?}");
    let axis = e.axis_direction_in_base.expect("axis");
    assert!(axis.dot(&Vector3::z_axis()) > 0.99, "axis oriented along the motion: {axis:?}");
    assert!((e.travel - 60f64.to_radians()).abs() < 1f64.to_radians(), "travel {}", e.travel.to_degrees());
    let point = e.axis_point_in_base.expect("point");
    assert!((point.xy() - Point3::new(0.8, 0.1, 0.0).xy()).norm() < 0.005, "point {point:?}");
    // Closest to the part: the height of the part origin.
    assert!((point.z - 0.95).abs() < 0.01, "point {point:?}");

    let close = RevoluteMotion { start_rad: open.end_rad, end_rad: open.start_rad, ..open };
    let e = estimate(&synthetic::revolute(&close, 40, LOW_ROTATION_NOISE, 2));
    assert_eq!(e.class, JointClass::Revolute);
    let about_z = e.travel_about(&Vector3::z_axis()).expect("axis");
    assert!((about_z + 60f64.to_radians()).abs() < 1f64.to_radians(), "travel {}", about_z.to_degrees());

    let drawer = PrismaticMotion {
        axis_direction_in_base: Vector3::x_axis(),
        base_from_part_at_zero: Isometry3::translation(0.7, 0.0, 0.8),
        start_m: 0.0,
        end_m: -0.15,
    };
    let e = estimate(&synthetic::prismatic(&drawer, 30, HIGH_ROTATION_NOISE, 3));
    assert_eq!(e.class, JointClass::Prismatic, "{e:?}");
    assert!((e.travel - 0.15).abs() < 0.003);
    assert!((e.travel_about(&Vector3::x_axis()).expect("axis") + 0.15).abs() < 0.003);
    assert!(e.axis_direction_in_base.expect("axis").dot(&Vector3::x_axis()) < -0.99);
    let fit = e.fit(JointClass::Prismatic).expect("fit");
    assert!(fit.configurations[0].abs() < 1e-12 && (fit.configurations[29] - e.travel).abs() < 1e-12);
    assert!(e.confidence >= 0.99 && e.samples_used == 30);
}

#[test]
fn wheel_past_half_a_turn_is_unwrapped() {
    let wheel = RevoluteMotion {
        axis_point_in_base: Point3::new(0.9, 0.0, 0.9),
        axis_direction_in_base: Vector3::x_axis(),
        base_from_part_at_zero: Isometry3::translation(0.9, 0.08, 0.9),
        start_rad: 0.0,
        end_rad: 270f64.to_radians(),
    };
    let e = estimate(&synthetic::revolute(&wheel, 60, LOW_ROTATION_NOISE, 4));
    assert_eq!(e.class, JointClass::Revolute);
    assert!((e.travel_about(&Vector3::x_axis()).expect("axis") - 270f64.to_radians()).abs() < 2f64.to_radians());
}

#[test]
fn compare_axis_is_sign_agnostic_and_measures_offset() {
    let e = estimate(&synthetic::revolute(&door(), 40, LOW_ROTATION_NOISE, 5));
    let down = -Vector3::z_axis();
    let up = Vector3::z_axis();
    let a = compare_axis(&e, &down, Some(&Point3::new(0.8, 0.1, 0.0))).expect("axis");
    let b = compare_axis(&e, &up, Some(&Point3::new(0.8, 0.1, 0.0))).expect("axis");
    assert!((a.direction_error_rad - b.direction_error_rad).abs() < 1e-12 && a.direction_error_rad < 0.02);
    assert!(a.point_distance_m.expect("point") < 0.005);
    // A supervisor axis 3 cm off along y, and one tilted 10 degrees.
    let off = compare_axis(&e, &up, Some(&Point3::new(0.8, 0.13, 0.5))).expect("axis");
    assert!((off.point_distance_m.expect("point") - 0.03).abs() < 0.005);
    let tilted = Unit::new_normalize(Vector3::new(10f64.to_radians().sin(), 0.0, 10f64.to_radians().cos()));
    let t = compare_axis(&e, &tilted, None).expect("axis");
    assert!((t.direction_error_rad.to_degrees() - 10.0).abs() < 1.0 && t.point_distance_m.is_none());
    // No axis, no comparison.
    let still = estimate(&synthetic::rigid(&Isometry3::translation(0.8, 0.0, 0.9), 30, LOW_ROTATION_NOISE, 6));
    assert!(compare_axis(&still, &up, None).is_none());
}

#[test]
fn invalid_input_is_an_error_naming_the_field() {
    let params = ArticulationParams::default();
    let good = synthetic::revolute(&door(), 10, LOW_ROTATION_NOISE, 7);

    let mut bad = good.clone();
    bad[3].base_from_part.translation.vector.y = f64::NAN;
    assert_eq!(
        estimate_joint(&bad, &params),
        Err(ArticulationError::NonFinite { index: 3, field: "base_from_part.translation" })
    );
    let mut bad = good.clone();
    bad[2].time_s = f64::INFINITY;
    assert_eq!(estimate_joint(&bad, &params), Err(ArticulationError::NonFinite { index: 2, field: "time_s" }));
    let mut bad = good.clone();
    bad[5].time_s = bad[4].time_s;
    assert!(matches!(estimate_joint(&bad, &params), Err(ArticulationError::Unsorted { index: 5, .. })));
    let mut bad = good.clone();
    bad.swap(6, 7);
    assert!(matches!(estimate_joint(&bad, &params), Err(ArticulationError::Unsorted { index: 7, .. })));
    let mut bad = good.clone();
    bad[1].base_from_part.rotation = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(2.0, 0.0, 0.0, 0.0));
    assert!(matches!(estimate_joint(&bad, &params), Err(ArticulationError::NotUnit { index: 1, .. })));

    let wrong = ArticulationParams { translation_sigma_m: 0.0, ..params.clone() };
    let err = estimate_joint(&good, &wrong).expect_err("sigma 0");
    assert!(matches!(err, ArticulationError::InvalidParameter { field: "translation_sigma_m", .. }));
    assert!(err.to_string().contains("translation_sigma_m"));
    let wrong = ArticulationParams { min_confidence: 1.5, ..params.clone() };
    assert!(matches!(
        estimate_joint(&good, &wrong),
        Err(ArticulationError::InvalidParameter { field: "min_confidence", .. })
    ));
    let wrong = ArticulationParams { rotation_sigma_rad: f64::NAN, ..params.clone() };
    assert!(matches!(
        estimate_joint(&good, &wrong),
        Err(ArticulationError::InvalidParameter { field: "rotation_sigma_rad", .. })
    ));
    let mut trace = synthetic::centroid_trace(&good);
    trace[0].1.z = f64::NAN;
    assert_eq!(
        estimate_joint_from_centroids(&trace, &params),
        Err(ArticulationError::NonFinite { index: 0, field: "centroid" })
    );
}

#[test]
fn too_few_samples_is_unknown_not_an_error() {
    let params = ArticulationParams::default();
    for n in [0, 1, 2, 4] {
        let samples = synthetic::revolute(&door(), n, LOW_ROTATION_NOISE, 8);
        let e = estimate_joint(&samples, &params).expect("not an error");
        assert_eq!(e.class, JointClass::Unknown);
        assert!(e.reason.contains("too few samples"), "{}", e.reason);
        assert!(e.fits.is_empty() && e.confidence == 0.0);
    }
}

#[test]
fn noise_larger_than_assumed_is_unknown_not_wrong() {
    // 1 cm position noise against the default 2 mm model: most samples are outliers to every
    // model, which must read as "unreliable", not as a class.
    let loud = PoseNoise { translation_sigma_m: 0.01, rotation_sigma_rad: 0.05 };
    let e = estimate(&synthetic::rigid(&Isometry3::translation(0.8, 0.0, 0.9), 40, loud, 9));
    assert_eq!(e.class, JointClass::Unknown, "{e:?}");
}

#[test]
fn estimates_are_deterministic() {
    let samples = synthetic::revolute(&door(), 30, HIGH_ROTATION_NOISE, 10);
    assert_eq!(estimate(&samples), estimate(&samples));
}

#[test]
fn centroid_trace_fallback_long_arc_line_and_static() {
    let params = ArticulationParams::default();
    let arc = RevoluteMotion { end_rad: 120f64.to_radians(), ..door() };
    let trace = synthetic::centroid_trace(&synthetic::revolute(&arc, 40, LOW_ROTATION_NOISE, 11));
    let e = estimate_joint_from_centroids(&trace, &params).expect("valid");
    assert_eq!(e.class, JointClass::Revolute, "{e:?}");
    let c = compare_axis(&e, &Vector3::z_axis(), Some(&Point3::new(0.8, 0.1, 0.0))).expect("axis");
    println!(
        "centroid fallback, 120 deg arc at 20 cm: direction error {:.2} deg, point {:.2} mm, confidence {:.3}",
        c.direction_error_rad.to_degrees(),
        c.point_distance_m.expect("point") * 1e3,
        e.confidence
    );
    assert!(c.direction_error_rad < 3f64.to_radians() && c.point_distance_m.expect("point") < 0.01);
    assert!((e.travel - 120f64.to_radians()).abs() < 3f64.to_radians());

    let drawer = PrismaticMotion {
        axis_direction_in_base: Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0)),
        base_from_part_at_zero: Isometry3::translation(0.7, 0.0, 0.8),
        start_m: 0.0,
        end_m: 0.2,
    };
    let trace = synthetic::centroid_trace(&synthetic::prismatic(&drawer, 30, LOW_ROTATION_NOISE, 12));
    let e = estimate_joint_from_centroids(&trace, &params).expect("valid");
    assert_eq!(e.class, JointClass::Prismatic, "{e:?}");
    assert!(compare_axis(&e, &drawer.axis_direction_in_base, None).expect("axis").direction_error_rad < 0.02);

    let trace = synthetic::centroid_trace(&synthetic::rigid(
        &Isometry3::translation(0.7, 0.0, 0.8),
        30,
        LOW_ROTATION_NOISE,
        13,
    ));
    let e = estimate_joint_from_centroids(&trace, &params).expect("valid");
    assert!(matches!(e.class, JointClass::Rigid | JointClass::Unknown), "{e:?}");
}

/// Long rests around a short motion: the supervisor watches the part before the robot moves
/// it, and the tracker goes on after the hand stops. The rest must not hide the motion
/// (were each pose's own configuration to cost the moving models ln n in the BIC, 90 poses
/// at rest would make a lift of a few frames cheaper as outliers of "rigid").
#[test]
fn rests_before_and_after_a_short_motion_do_not_hide_it() {
    let quiet = PoseNoise { rotation_sigma_rad: 0.0, translation_sigma_m: 0.0 };
    let pad = |motion: Vec<PoseSample>, exact: &[PoseSample], seed: u64, noise: PoseNoise| -> Vec<PoseSample> {
        let (before, after) = (90, 12);
        let dt = 1.0 / synthetic::FRAME_RATE_HZ;
        let mut out = synthetic::rigid(&exact[0].base_from_part, before, noise, seed);
        let moved = motion.len();
        out.extend(motion.into_iter().map(|s| PoseSample { time_s: s.time_s + before as f64 * dt, ..s }));
        let last = exact[exact.len() - 1].base_from_part;
        out.extend(
            synthetic::rigid(&last, after, noise, seed + 1)
                .into_iter()
                .map(|s| PoseSample { time_s: s.time_s + (before + moved) as f64 * dt, ..s }),
        );
        out
    };
    let mut rng = Pcg64::seed_from_u64(4242);
    let (mut right, mut errors, mut total) = (0, Vec::new(), 0);
    for i in 0..40 {
        let noise = noise_for(i);
        let (samples, truth) = if i % 2 == 0 {
            let m = random_prismatic(&mut rng, (0.04, 0.10));
            let frames = 10;
            let exact = synthetic::prismatic(&m, frames, quiet, 0);
            (
                pad(synthetic::prismatic(&m, frames, noise, 100 + i as u64), &exact, 200 + i as u64, noise),
                (JointClass::Prismatic, m.axis_direction_in_base),
            )
        } else {
            let m = random_revolute(&mut rng, (40.0, 90.0));
            let frames = 12;
            let exact = synthetic::revolute(&m, frames, quiet, 0);
            (
                pad(synthetic::revolute(&m, frames, noise, 100 + i as u64), &exact, 200 + i as u64, noise),
                (JointClass::Revolute, m.axis_direction_in_base),
            )
        };
        total += 1;
        let e = estimate(&samples);
        if e.class == truth.0 {
            right += 1;
            if let Some(d) = e.axis_direction_in_base {
                errors.push(d.dot(&truth.1).abs().min(1.0).acos().to_degrees());
            }
        } else {
            println!("case {i}: {:?} expected, {:?} ({})", truth.0, e.class, e.reason);
        }
    }
    let median_deg = median(&mut errors.clone());
    println!("rests around short motions: {right} of {total} right, median axis error {median_deg:.2} deg");
    assert!(right * 100 >= total * 95, "{right} of {total} right");
    assert!(median_deg <= 2.0, "median axis error {median_deg:.2} deg");
}
