//! [`TrackAssociation::ProjectiveWindow`](super::TrackAssociation::ProjectiveWindow), the
//! default: partners searched in a pixel window around each model point's projection, and
//! the tracker's own objective reduced on the CPU.

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;
use surrogate_compute::cpu::{KF32, transform};
use surrogate_compute::icp::{self, IcpParams, IcpResult, IcpSums, StopReason, pose_rows_f32};
use surrogate_compute::types::is_finite;
use surrogate_compute::{Cloud, CloudPoint, Intrinsics};

use super::quality::Quality;
use super::{PixelRect, Tracker, TrackingError};

/// Model points seen more obliquely than this are skipped: the Kinect drops such pixels
/// (70-82 degrees), and beyond 90 the surface faces away.
const MAX_INCIDENCE_RAD: f32 = 80.0 * std::f32::consts::PI / 180.0;

impl Tracker {
    /// The model registered to `target` coarse to fine, with the window target it was paired
    /// against (the frame's quality is judged on it); the inner error is why the frame fails
    /// before registering (the reason it reports).
    pub(super) fn register_window<'a>(
        &self,
        target: &'a Cloud,
        target_normals: &'a [CloudPoint],
        intrinsics: &Intrinsics,
        base_from_camera: Option<&Isometry3<f64>>,
        icp_params: IcpParams,
    ) -> Result<Result<(IcpResult, WindowTarget<'a>), String>, TrackingError> {
        let Some(roi) = self.predicted_roi(intrinsics, base_from_camera) else {
            return Ok(Err("part predicted out of view".into()));
        };
        let w = WindowTarget {
            cloud: target,
            normals: target_normals,
            k: KF32::from(intrinsics),
            roi,
            radius_px: self.params.window_radius_px as i64,
            max_d2: self.params.max_correspondence_distance_m.powi(2),
        };
        let objective = self.objective();
        // Coarse to fine: most iterations on an even subsample of the model, then a
        // few on all of it from there.
        let n_coarse = self.params.coarse_model_points.max(1);
        let stride = if self.model.len() > 2 * n_coarse { self.model.len().div_ceil(n_coarse) } else { 1 };
        let mut start = icp_params;
        let mut coarse_iterations = 0;
        if stride > 1 {
            let coarse: Vec<CloudPoint> = self.model.iter().step_by(stride).copied().collect();
            let coarse_normals: Vec<CloudPoint> = self.model_normals.iter().step_by(stride).copied().collect();
            let coarse_params = IcpParams {
                min_correspondences: (icp_params.min_correspondences as usize / stride).max(6) as u32,
                ..icp_params
            };
            let r = icp::run(&coarse, &coarse_params, |t, centre| {
                Ok(window_sums(&coarse, &coarse_normals, &w, t, centre, &objective))
            })?;
            if r.stop_reason != StopReason::TooFewCorrespondences {
                start.initial_target_from_source = r.target_from_source;
                start.max_iterations = self.params.fine_iterations;
                coarse_iterations = r.iterations;
            }
        }
        let mut r = icp::run(&self.model, &start, |t, centre| {
            Ok(window_sums(&self.model, &self.model_normals, &w, t, centre, &objective))
        })?;
        r.iterations += coarse_iterations;
        Ok(Ok((r, w)))
    }

    fn objective(&self) -> Objective {
        let a = self.params.max_normal_angle_rad;
        Objective {
            tangential_weight: self.params.tangential_weight,
            huber_m: self.params.huber_m,
            min_normal_cos: a.cos(),
            max_facing_cos: -MAX_INCIDENCE_RAD.cos(),
        }
    }

    /// Tight inliers and occlusion at the final pose, by the window association itself.
    pub(super) fn window_quality(&self, camera_from_segment: &Isometry3<f64>, target: &WindowTarget<'_>) -> Quality {
        let rows = pose_rows_f32(camera_from_segment);
        let tol = self.params.inlier_distance_m;
        let objective = self.objective();
        // [near, paired, tight, occluded]: near counts a partner within the correspondence
        // distance whatever its normal (overlap); paired also agrees in normal and facing.
        let [near, paired, tight, occluded] = self
            .model
            .par_chunks(256)
            .zip(self.model_normals.par_chunks(256))
            .map(|(chunk, normals)| {
                let mut c = [0usize; 4];
                for (p, nm) in chunk.iter().zip(normals) {
                    let m = transform(&rows, p);
                    match target.partner(m) {
                        Ok(_) => c[0] += 1,
                        Err(NoPartner::Far { nearer: true }) => c[3] += 1,
                        Err(_) => {}
                    }
                    if let Ok(Partner { q, n }) = target.pair(m, rotate(&rows, nm), &objective) {
                        c[1] += 1;
                        let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
                        if (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]).abs() <= tol {
                            c[2] += 1;
                        }
                    }
                }
                c
            })
            .reduce(|| [0; 4], |a, b| [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]);
        Quality {
            fitness: near as f64 / self.model.len() as f64,
            inlier_ratio: if paired > 0 { tight as f64 / paired as f64 } else { 0.0 },
            occluded_ratio: occluded as f64 / self.model.len() as f64,
            ..Quality::default()
        }
    }
}

/// The organised live frame as the window association sees it: positions, normals, the
/// pixel grid and the region where partners may be taken.
pub(super) struct WindowTarget<'a> {
    cloud: &'a Cloud,
    normals: &'a [CloudPoint],
    k: KF32,
    roi: PixelRect,
    radius_px: i64,
    max_d2: f32,
}

/// The partner of one model point: the target point and its normal, in the camera frame.
struct Partner {
    q: CloudPoint,
    n: CloudPoint,
}

/// Why a model point has no partner.
enum NoPartner {
    /// Nothing with a normal in the window within the correspondence distance; `nearer`
    /// when the pixel it projects to shows a surface in front of it (occlusion).
    Far { nearer: bool },
    /// Projects outside the region (or behind the camera).
    Outside,
    /// The model point's surface faces away from the camera at this pose.
    BackFacing,
    /// The nearest point's surface is not the model point's (normals disagree).
    Incompatible,
}

impl WindowTarget<'_> {
    /// The partner of the model point `m` with normal `nm` (both in the camera frame), or why
    /// it has none.
    #[inline]
    fn pair(&self, m: CloudPoint, nm: CloudPoint, objective: &Objective) -> Result<Partner, NoPartner> {
        let facing = if is_finite(&nm) {
            let l = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            (nm[0] * m[0] + nm[1] * m[1] + nm[2] * m[2]) / l
        } else {
            -1.0
        };
        if facing > objective.max_facing_cos {
            return Err(NoPartner::BackFacing);
        }
        let partner = self.partner(m)?;
        if is_finite(&nm) {
            let n = partner.n;
            if nm[0] * n[0] + nm[1] * n[1] + nm[2] * n[2] < objective.min_normal_cos {
                return Err(NoPartner::Incompatible);
            }
        }
        Ok(partner)
    }

    /// Nearest target point (3D distance) among the pixels within `radius_px` of where `m`
    /// projects: the pixel grid is the spatial index, and near convergence the true nearest
    /// neighbour lies within a few pixels of the projection.
    #[inline]
    fn partner(&self, m: CloudPoint) -> Result<Partner, NoPartner> {
        if !(m[2] > 0.0) {
            return Err(NoPartner::Outside);
        }
        let u = (self.k.fx * m[0] / m[2] + self.k.cx + 0.5).floor();
        let v = (self.k.fy * m[1] / m[2] + self.k.cy + 0.5).floor();
        let (r0, c0) = (self.roi.v0 as f32, self.roi.u0 as f32);
        let (r1, c1) = ((self.roi.v0 + self.roi.height) as f32, (self.roi.u0 + self.roi.width) as f32);
        let rad = self.radius_px as f32;
        if !(u >= c0 - rad && u < c1 + rad && v >= r0 - rad && v < r1 + rad) {
            return Err(NoPartner::Outside);
        }
        let (u, v) = (u as i64, v as i64);
        let w = self.cloud.width as i64;
        let (ulo, uhi) = ((u - self.radius_px).max(self.roi.u0 as i64), (u + self.radius_px).min(c1 as i64 - 1));
        let (vlo, vhi) = ((v - self.radius_px).max(self.roi.v0 as i64), (v + self.radius_px).min(r1 as i64 - 1));
        let mut best = (f32::INFINITY, 0usize);
        for vv in vlo..=vhi {
            let row = (vv * w) as usize;
            for uu in ulo..=uhi {
                let j = row + uu as usize;
                let q = self.cloud.points[j];
                let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                // NaN compares false: pixels without depth never win.
                if d2 < best.0 && is_finite(&self.normals[j]) {
                    best = (d2, j);
                }
            }
        }
        if best.0 <= self.max_d2 {
            return Ok(Partner { q: self.cloud.points[best.1], n: self.normals[best.1] });
        }
        let nearer = (0..self.cloud.width as i64).contains(&u)
            && (0..self.cloud.height as i64).contains(&v)
            && self.cloud.points[(v * w + u) as usize][2] < m[2];
        Err(NoPartner::Far { nearer })
    }
}

/// The per-pair weighting of the tracker's objective.
#[derive(Debug, Clone, Copy)]
struct Objective {
    /// Weight of the tangential (in-plane) point-to-point residual against the
    /// point-to-plane one.
    tangential_weight: f64,
    /// Huber threshold of the point-to-plane residual, metres.
    huber_m: f64,
    /// Least cosine between model and target normal of a pair.
    min_normal_cos: f32,
    /// Model points with `normal · view_ray` above this face away (the ray points from the
    /// camera to the point, so face-on is -1).
    max_facing_cos: f32,
}

/// Rotate a normal by the rotation part of a row-major 3x4 pose.
#[inline]
fn rotate(r: &[[f32; 4]; 3], n: &CloudPoint) -> CloudPoint {
    [
        r[0][0] * n[0] + r[0][1] * n[1] + r[0][2] * n[2],
        r[1][0] * n[0] + r[1][1] * n[1] + r[1][2] * n[2],
        r[2][0] * n[0] + r[2][1] * n[1] + r[2][2] * n[2],
    ]
}

#[inline]
fn huber_weight(r: f64, delta: f64) -> f64 {
    let a = r.abs();
    if a <= delta { 1.0 } else { delta / a }
}

/// Add `w * (j·x + r)^2` with `j = [p x n, n]` to the normal equations, the convention of
/// `IcpSums::add_pair` (the step applies on the left, about the centre).
#[inline]
fn add_row(s: &mut IcpSums, p: [f64; 3], n: [f64; 3], r: f64, w: f64) {
    let j = [p[1] * n[2] - p[2] * n[1], p[2] * n[0] - p[0] * n[2], p[0] * n[1] - p[1] * n[0], n[0], n[1], n[2]];
    let mut k = 0;
    for (a, ja) in j.iter().enumerate() {
        let wa = w * ja;
        for jb in &j[a..] {
            s.ata[k] += wa * jb;
            k += 1;
        }
        s.atb[a] -= wa * r;
    }
}

/// Two unit vectors spanning the plane normal to the unit `n`.
#[inline]
fn tangent_basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // Cross with the axis least aligned with n: never degenerate.
    let a = if n[0].abs() < 0.6 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let t1 = [n[1] * a[2] - n[2] * a[1], n[2] * a[0] - n[0] * a[2], n[0] * a[1] - n[1] * a[0]];
    let l = (t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2]).sqrt();
    let t1 = [t1[0] / l, t1[1] / l, t1[2] / l];
    let t2 = [n[1] * t1[2] - n[2] * t1[1], n[2] * t1[0] - n[0] * t1[2], n[0] * t1[1] - n[1] * t1[0]];
    (t1, t2)
}

/// Normal-equation sums of the objective over the model at `target_from_model`, coordinates
/// relative to `centre` (what `surrogate_compute::icp::run` asks of a reduction).
fn window_sums(
    model: &[CloudPoint],
    model_normals: &[CloudPoint],
    target: &WindowTarget<'_>,
    target_from_model: &Isometry3<f64>,
    centre: &Vector3<f64>,
    objective: &Objective,
) -> IcpSums {
    let rows = pose_rows_f32(target_from_model);
    model
        .par_chunks(256)
        .zip(model_normals.par_chunks(256))
        .map(|(chunk, normals)| {
            let mut s = IcpSums::default();
            for (p, nm) in chunk.iter().zip(normals) {
                let m = transform(&rows, p);
                let Ok(Partner { q, n }) = target.pair(m, rotate(&rows, nm), objective) else { continue };
                let pr = [m[0] as f64 - centre.x, m[1] as f64 - centre.y, m[2] as f64 - centre.z];
                let d = [(m[0] - q[0]) as f64, (m[1] - q[1]) as f64, (m[2] - q[2]) as f64];
                let n = [n[0] as f64, n[1] as f64, n[2] as f64];
                s.count += 1;
                s.sse += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let rn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
                add_row(&mut s, pr, n, rn, huber_weight(rn, objective.huber_m));
                if objective.tangential_weight > 0.0 {
                    let (t1, t2) = tangent_basis(n);
                    for t in [t1, t2] {
                        let rt = d[0] * t[0] + d[1] * t[1] + d[2] * t[2];
                        add_row(&mut s, pr, t, rt, objective.tangential_weight);
                    }
                }
            }
            s
        })
        .reduce(IcpSums::default, |mut a, b| {
            a.merge(&b);
            a
        })
}
