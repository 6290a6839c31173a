//! Whether a frame's pose is believed: the fit's figures at the final pose, and the checks
//! they and the step from the last accepted pose must pass.

use nalgebra::Isometry3;
use surrogate_compute::cpu::{KF32, project_to_index, transform};
use surrogate_compute::icp::{IcpResult, StopReason, pose_rows_f32};
use surrogate_compute::types::is_finite;
use surrogate_compute::{Cloud, CloudPoint, Intrinsics};

use super::Tracker;

/// Per-frame fit figures gathered before the state is decided.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Quality {
    pub(super) fitness: f64,
    pub(super) inlier_ratio: f64,
    pub(super) occluded_ratio: f64,
    pub(super) inlier_rmse_m: f64,
    pub(super) step_translation_m: f64,
    pub(super) step_rotation_rad: f64,
}

impl Tracker {
    /// Why the frame fails, if it does: too few pairs, too little overlap, a loose fit, or an
    /// implausible step from the last accepted pose (its limits scale with the frames since).
    pub(super) fn failure(&self, result: &IcpResult, quality: &Quality) -> Option<String> {
        let (step_translation_m, step_rotation_rad) = (quality.step_translation_m, quality.step_rotation_rad);
        let frames = (self.failed_in_a_row + 1) as f64;
        let p = &self.params;
        if result.stop_reason == StopReason::TooFewCorrespondences {
            Some(format!("too few correspondences ({} of {} model points)", result.correspondences, self.model.len()))
        } else if !(quality.fitness >= p.min_fitness) {
            Some(format!(
                "fitness {:.2} < {:.2} ({:.0}% of the model occluded by nearer surfaces)",
                quality.fitness,
                p.min_fitness,
                quality.occluded_ratio * 100.0
            ))
        } else if !(quality.inlier_ratio >= p.min_inlier_ratio) {
            Some(format!("inlier ratio {:.2} < {:.2}", quality.inlier_ratio, p.min_inlier_ratio))
        } else if !(quality.inlier_rmse_m <= p.max_inlier_rmse_m) {
            Some(format!("inlier RMSE {:.4} m > {:.4} m", quality.inlier_rmse_m, p.max_inlier_rmse_m))
        } else if !(step_translation_m <= p.max_step_translation_m * frames) {
            Some(format!(
                "implausible jump: centroid moved {:.3} m in {frames} frame(s), limit {:.3} m per frame",
                step_translation_m, p.max_step_translation_m
            ))
        } else if !(step_rotation_rad <= p.max_step_rotation_rad * frames) {
            Some(format!(
                "implausible jump: turned {:.3} rad in {frames} frame(s), limit {:.3} rad per frame",
                step_rotation_rad, p.max_step_rotation_rad
            ))
        } else {
            None
        }
    }

    /// Pairs at the final pose, by the same projective lookup (and `f32` rounding) as the ICP
    /// kernels: tight inliers, and which unpaired points are hidden behind nearer surfaces.
    pub(super) fn quality(
        &self,
        camera_from_segment: &Isometry3<f64>,
        target: &Cloud,
        target_normals: &[CloudPoint],
        intrinsics: &Intrinsics,
    ) -> Quality {
        let rows = pose_rows_f32(camera_from_segment);
        let k = KF32::from(intrinsics);
        let max_d2 = self.params.max_correspondence_distance_m.powi(2);
        let (mut paired, mut tight, mut occluded) = (0usize, 0usize, 0usize);
        for p in &self.model {
            let m = transform(&rows, p);
            let Some(j) = project_to_index(m, &k) else { continue };
            let q = target.points[j];
            if !is_finite(&q) {
                continue;
            }
            let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= max_d2 {
                let n = target_normals[j];
                if is_finite(&n) {
                    paired += 1;
                    if (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]).abs() <= self.params.inlier_distance_m {
                        tight += 1;
                    }
                }
            } else if q[2] < m[2] {
                occluded += 1;
            }
        }
        let n = self.model.len() as f64;
        Quality {
            inlier_ratio: if paired > 0 { tight as f64 / paired as f64 } else { 0.0 },
            occluded_ratio: occluded as f64 / n,
            ..Quality::default()
        }
    }
}
