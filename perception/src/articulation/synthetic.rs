//! Deterministic synthetic motions for tests and benchmarks (seeded `Pcg64`).
//!
//! Frames are `FRAME_RATE_HZ` apart; the configuration follows a smooth start-stop profile
//! `q(s) = start + (end - start) (1 - cos(pi s)) / 2`, s in [0, 1], like a hand or gripper
//! moving a part. Noise: the part origin's position gets N(0, sigma_t^2) per axis and the
//! orientation a left (base-frame) rotation exp(w), w ~ N(0, sigma_r^2) per axis, which is the
//! noise model the estimator assumes.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use super::PoseSample;

/// Simulated tracking rate (Hz).
pub const FRAME_RATE_HZ: f64 = 30.0;

/// Per-pose tracking noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseNoise {
    pub translation_sigma_m: f64,
    pub rotation_sigma_rad: f64,
}

/// A rotation about a fixed axis in base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RevoluteMotion {
    pub axis_point_in_base: Point3<f64>,
    pub axis_direction_in_base: Unit<Vector3<f64>>,
    /// The part's pose at angle 0.
    pub base_from_part_at_zero: Isometry3<f64>,
    pub start_rad: f64,
    pub end_rad: f64,
}

/// A translation along a fixed direction in base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrismaticMotion {
    pub axis_direction_in_base: Unit<Vector3<f64>>,
    /// The part's pose at configuration 0.
    pub base_from_part_at_zero: Isometry3<f64>,
    pub start_m: f64,
    pub end_m: f64,
}

fn profile(start: f64, end: f64, k: usize, frames: usize) -> f64 {
    let s = if frames > 1 { k as f64 / (frames - 1) as f64 } else { 0.0 };
    start + (end - start) * 0.5 * (1.0 - (std::f64::consts::PI * s).cos())
}

fn gaussian3(rng: &mut Pcg64, sigma: f64) -> Vector3<f64> {
    Vector3::new(rng.sample(StandardNormal), rng.sample(StandardNormal), rng.sample(StandardNormal)) * sigma
}

fn noisy(rng: &mut Pcg64, time_s: f64, pose: Isometry3<f64>, noise: PoseNoise) -> PoseSample {
    let rotation = UnitQuaternion::new(gaussian3(rng, noise.rotation_sigma_rad)) * pose.rotation;
    let translation = pose.translation.vector + gaussian3(rng, noise.translation_sigma_m);
    PoseSample { time_s, base_from_part: Isometry3::from_parts(Translation3::from(translation), rotation) }
}

/// Noisy poses of a part rotating about `motion`'s axis.
pub fn revolute(motion: &RevoluteMotion, frames: usize, noise: PoseNoise, seed: u64) -> Vec<PoseSample> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let to_axis =
        Isometry3::translation(motion.axis_point_in_base.x, motion.axis_point_in_base.y, motion.axis_point_in_base.z);
    (0..frames)
        .map(|k| {
            let angle = profile(motion.start_rad, motion.end_rad, k, frames);
            let rotation = UnitQuaternion::from_axis_angle(&motion.axis_direction_in_base, angle);
            // Rotate about the axis line: move it to the origin, rotate, move back.
            let base_motion = to_axis * Isometry3::from_parts(Translation3::identity(), rotation) * to_axis.inverse();
            noisy(&mut rng, k as f64 / FRAME_RATE_HZ, base_motion * motion.base_from_part_at_zero, noise)
        })
        .collect()
}

/// Noisy poses of a part sliding along `motion`'s direction.
pub fn prismatic(motion: &PrismaticMotion, frames: usize, noise: PoseNoise, seed: u64) -> Vec<PoseSample> {
    let mut rng = Pcg64::seed_from_u64(seed);
    (0..frames)
        .map(|k| {
            let offset = motion.axis_direction_in_base.into_inner() * profile(motion.start_m, motion.end_m, k, frames);
            let pose = Isometry3::from_parts(Translation3::from(offset), UnitQuaternion::identity())
                * motion.base_from_part_at_zero;
            noisy(&mut rng, k as f64 / FRAME_RATE_HZ, pose, noise)
        })
        .collect()
}

/// Noisy poses of a part that does not move.
pub fn rigid(base_from_part: &Isometry3<f64>, frames: usize, noise: PoseNoise, seed: u64) -> Vec<PoseSample> {
    let mut rng = Pcg64::seed_from_u64(seed);
    (0..frames).map(|k| noisy(&mut rng, k as f64 / FRAME_RATE_HZ, *base_from_part, noise)).collect()
}

/// Replace about `fraction` of the poses by gross tracking failures (a jump of 3-20 cm and a
/// rotation of 10-60 degrees about a random axis, like ICP locking onto the wrong surface).
/// Returns the replaced indices.
pub fn with_outliers(samples: &mut [PoseSample], fraction: f64, seed: u64) -> Vec<usize> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let count = ((samples.len() as f64) * fraction).round() as usize;
    let mut indices: Vec<usize> = (0..samples.len()).collect();
    // Partial Fisher-Yates: the first `count` entries are a uniform random subset.
    for i in 0..count.min(indices.len()) {
        let j = rng.random_range(i..indices.len());
        indices.swap(i, j);
    }
    indices.truncate(count);
    indices.sort_unstable();
    for &i in &indices {
        let jump = random_direction(&mut rng).into_inner() * rng.random_range(0.03..0.2);
        let turn = random_direction(&mut rng).into_inner() * rng.random_range(10f64..60.0).to_radians();
        let pose = &mut samples[i].base_from_part;
        pose.translation.vector += jump;
        pose.rotation = UnitQuaternion::new(turn) * pose.rotation;
    }
    indices
}

/// The part origin's trace, as a centroid tracker would report it.
pub fn centroid_trace(samples: &[PoseSample]) -> Vec<(f64, Point3<f64>)> {
    samples.iter().map(|s| (s.time_s, Point3::from(s.base_from_part.translation.vector))).collect()
}

/// A direction uniform on the sphere.
pub fn random_direction(rng: &mut Pcg64) -> Unit<Vector3<f64>> {
    loop {
        let v = gaussian3(rng, 1.0);
        if v.norm() > 1e-6 {
            return Unit::new_normalize(v);
        }
    }
}

/// A uniformly random orientation.
pub fn random_rotation(rng: &mut Pcg64) -> Rotation3<f64> {
    let q = nalgebra::Quaternion::new(
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
    );
    UnitQuaternion::from_quaternion(q).to_rotation_matrix()
}
