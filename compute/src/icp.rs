//! Iterative closest point: parameters, the shared solver and convergence
//! test. Backends only supply the per-iteration reduction (correspondences
//! plus normal-equation sums), so CPU and GPU share every decision.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3 as NPoint3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

use crate::error::{ComputeError, Result};
use crate::types::{Cloud, CloudPoint, Intrinsics, is_finite};

/// Error metric minimised per iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IcpMethod {
    /// Closed-form rigid fit of matched points (Horn / Umeyama).
    PointToPoint,
    /// Linearised point-to-plane (Chen & Medioni); needs target normals.
    PointToPlane,
}

/// How source points find their target partner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Association {
    /// The target is an organised cloud in the optical frame of a camera with
    /// these intrinsics: project the source point and take that pixel. O(1).
    Projective(Intrinsics),
    /// Exact nearest neighbour in 3D (k-d tree on the CPU).
    NearestNeighbor,
}

/// The cloud registered against, with what the method needs.
#[derive(Debug, Clone, Copy)]
pub struct IcpTarget<'a> {
    pub cloud: &'a Cloud,
    /// One normal per target point (NaN allowed where unknown); required for
    /// point-to-plane.
    pub normals: Option<&'a [CloudPoint]>,
    pub association: Association,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpParams {
    pub method: IcpMethod,
    pub max_iterations: u32,
    /// Pairs farther apart than this are outliers and ignored.
    pub max_correspondence_distance_m: f32,
    /// Converged when one step moves less than this ...
    pub translation_epsilon_m: f64,
    /// ... and rotates less than this.
    pub rotation_epsilon_rad: f64,
    /// Also converged when the inlier RMSE changes by less than this
    /// fraction between iterations (0 disables; Open3D's criterion).
    pub relative_rmse_epsilon: f64,
    /// Fewer inlier pairs than this stops with `TooFewCorrespondences`.
    pub min_correspondences: u32,
    /// Initial guess of the transform that maps source into the target frame.
    pub initial_target_from_source: Isometry3<f64>,
}

impl Default for IcpParams {
    /// PCL's test settings: 50 iterations, 0.05 m, squared translation
    /// epsilon 1e-8 (so 1e-4 m).
    fn default() -> Self {
        Self {
            method: IcpMethod::PointToPoint,
            max_iterations: 50,
            max_correspondence_distance_m: 0.05,
            translation_epsilon_m: 1e-4,
            rotation_epsilon_rad: 1e-4,
            relative_rmse_epsilon: 0.0,
            min_correspondences: 6,
            initial_target_from_source: Isometry3::identity(),
        }
    }
}

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    Converged,
    MaxIterations,
    TooFewCorrespondences,
}

#[derive(Debug, Clone, PartialEq)]
pub struct IcpResult {
    pub target_from_source: Isometry3<f64>,
    pub iterations: u32,
    pub stop_reason: StopReason,
    /// Inlier pairs / finite source points, at the final transform.
    pub fitness: f64,
    /// RMS point-to-point distance of the inlier pairs, at the final transform.
    pub inlier_rmse_m: f64,
    pub correspondences: u32,
}

impl IcpResult {
    pub fn converged(&self) -> bool {
        self.stop_reason == StopReason::Converged
    }
}

/// Sums over inlier pairs for one iteration. Coordinates are relative to a
/// centre `c` chosen by the solver (the moved source centroid), which keeps
/// `f32` GPU partial sums well conditioned.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IcpSums {
    pub count: u64,
    /// Sum of squared point-to-point distances.
    pub sse: f64,
    /// Point-to-plane normal equations: upper triangle of JᵀJ, row-major.
    pub ata: [f64; 21],
    /// -Jᵀr.
    pub atb: [f64; 6],
    /// Point-to-point: sum of moved source points (relative to c).
    pub sum_src: [f64; 3],
    /// Point-to-point: sum of target points (relative to c).
    pub sum_tgt: [f64; 3],
    /// Point-to-point: sum of src·tgtᵀ, row-major.
    pub cross: [f64; 9],
}

/// Number of values in the flat layout shared with the GPU kernel.
pub const ICP_SUMS_LEN: usize = 44;

impl IcpSums {
    /// Accumulate one inlier pair. `p` is the moved source point and `q` the
    /// target point, both relative to the centre; `n` the target normal.
    #[inline]
    pub fn add_pair(&mut self, method: IcpMethod, p: [f64; 3], q: [f64; 3], n: [f64; 3]) {
        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
        self.count += 1;
        self.sse += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        match method {
            IcpMethod::PointToPlane => {
                let r = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
                let c = [p[1] * n[2] - p[2] * n[1], p[2] * n[0] - p[0] * n[2], p[0] * n[1] - p[1] * n[0]];
                let j = [c[0], c[1], c[2], n[0], n[1], n[2]];
                let mut k = 0;
                for a in 0..6 {
                    for b in a..6 {
                        self.ata[k] += j[a] * j[b];
                        k += 1;
                    }
                    self.atb[a] -= j[a] * r;
                }
            }
            IcpMethod::PointToPoint => {
                for a in 0..3 {
                    self.sum_src[a] += p[a];
                    self.sum_tgt[a] += q[a];
                    for b in 0..3 {
                        self.cross[a * 3 + b] += p[a] * q[b];
                    }
                }
            }
        }
    }

    pub fn merge(&mut self, o: &IcpSums) {
        self.count += o.count;
        self.sse += o.sse;
        for (a, b) in self.ata.iter_mut().zip(o.ata) {
            *a += b;
        }
        for (a, b) in self.atb.iter_mut().zip(o.atb) {
            *a += b;
        }
        for i in 0..3 {
            self.sum_src[i] += o.sum_src[i];
            self.sum_tgt[i] += o.sum_tgt[i];
        }
        for (a, b) in self.cross.iter_mut().zip(o.cross) {
            *a += b;
        }
    }

    /// From the flat layout `[count, sse, ata(21), atb(6), sum_src(3),
    /// sum_tgt(3), cross(9)]` written by the GPU kernel.
    pub fn from_flat(v: &[f64; ICP_SUMS_LEN]) -> Self {
        let mut s = IcpSums { count: v[0].round().max(0.0) as u64, sse: v[1], ..Default::default() };
        s.ata.copy_from_slice(&v[2..23]);
        s.atb.copy_from_slice(&v[23..29]);
        s.sum_src.copy_from_slice(&v[29..32]);
        s.sum_tgt.copy_from_slice(&v[32..35]);
        s.cross.copy_from_slice(&v[35..44]);
        s
    }
}

/// Validate parameters and target shape (shared by both backends).
pub fn validate(source: &[CloudPoint], target: &IcpTarget<'_>, params: &IcpParams) -> Result<()> {
    crate::types::validate_points(source, "source", true)?;
    target.cloud.validate("target")?;
    crate::types::validate_points(&target.cloud.points, "target", true)?;
    if !(1..=1000).contains(&params.max_iterations) {
        return Err(ComputeError::invalid("max_iterations", format!("{} is outside 1..=1000", params.max_iterations)));
    }
    let d = params.max_correspondence_distance_m;
    if !(d.is_finite() && d > 0.0 && d <= 10.0) {
        return Err(ComputeError::invalid("max_correspondence_distance_m", format!("{d} must be in (0, 10] m")));
    }
    for (field, e) in [
        ("translation_epsilon_m", params.translation_epsilon_m),
        ("rotation_epsilon_rad", params.rotation_epsilon_rad),
        ("relative_rmse_epsilon", params.relative_rmse_epsilon),
    ] {
        if !(e.is_finite() && e >= 0.0) {
            return Err(ComputeError::invalid(field, format!("{e} must be finite and >= 0")));
        }
    }
    let t = &params.initial_target_from_source;
    if !(t.translation.vector.iter().all(|v| v.is_finite()) && t.rotation.coords.iter().all(|v| v.is_finite())) {
        return Err(ComputeError::invalid("initial_target_from_source", "transform is not finite"));
    }
    if params.method == IcpMethod::PointToPlane {
        match target.normals {
            None => {
                return Err(ComputeError::invalid("target_normals", "point-to-plane ICP needs target normals"));
            }
            Some(n) if n.len() != target.cloud.points.len() => {
                return Err(ComputeError::invalid(
                    "target_normals",
                    format!("{} normals for {} target points", n.len(), target.cloud.points.len()),
                ));
            }
            Some(_) => {}
        }
    }
    if let Association::Projective(k) = target.association {
        crate::types::check_intrinsics(&k)?;
        if !target.cloud.is_organized() || target.cloud.width != k.width || target.cloud.height != k.height {
            return Err(ComputeError::invalid(
                "target",
                format!(
                    "projective association needs an organised {}x{} target, got {}x{}",
                    k.width, k.height, target.cloud.width, target.cloud.height
                ),
            ));
        }
    }
    if !source.iter().any(is_finite) {
        return Err(ComputeError::invalid("source", "no finite points"));
    }
    if !target.cloud.points.iter().any(is_finite) {
        return Err(ComputeError::invalid("target", "no finite points"));
    }
    Ok(())
}

/// Solve one step from the sums: the incremental transform applied on the
/// left of the current estimate.
fn solve_step(method: IcpMethod, s: &IcpSums, centre: &Vector3<f64>) -> Isometry3<f64> {
    let (rotation, t_rel) = match method {
        IcpMethod::PointToPlane => {
            let mut a = Matrix6::<f64>::zeros();
            let mut k = 0;
            for i in 0..6 {
                for j in i..6 {
                    a[(i, j)] = s.ata[k];
                    a[(j, i)] = s.ata[k];
                    k += 1;
                }
            }
            let b = Vector6::from_column_slice(&s.atb);
            // SVD solve: a plane or a cylinder leaves directions unconstrained;
            // the minimum-norm step leaves them alone instead of blowing up.
            let svd = a.svd(true, true);
            let tol = svd.singular_values.max() * 1e-10;
            let x = svd.solve(&b, tol).unwrap_or_else(|_| Vector6::zeros());
            let w = Vector3::new(x[0], x[1], x[2]);
            (Rotation3::new(w), Vector3::new(x[3], x[4], x[5]))
        }
        IcpMethod::PointToPoint => {
            let n = s.count as f64;
            let mp = Vector3::from_column_slice(&s.sum_src) / n;
            let mq = Vector3::from_column_slice(&s.sum_tgt) / n;
            let h = Matrix3::from_row_slice(&s.cross) / n - mp * mq.transpose();
            let svd = h.svd(true, true);
            let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
                return Isometry3::identity();
            };
            let v = v_t.transpose();
            let mut d = Matrix3::identity();
            if (v * u.transpose()).determinant() < 0.0 {
                d[(2, 2)] = -1.0;
            }
            let r = v * d * u.transpose();
            let rot = Rotation3::from_matrix_unchecked(r);
            (rot, mq - r * mp)
        }
    };
    // x -> R (x - c) + c + t
    let translation = centre + t_rel - rotation * centre;
    Isometry3::from_parts(Translation3::from(translation), UnitQuaternion::from_rotation_matrix(&rotation))
}

/// The shared ICP loop. `reduce(target_from_source, centre)` computes the
/// sums for the current estimate with coordinates relative to `centre`.
pub fn run<F>(source: &[CloudPoint], params: &IcpParams, mut reduce: F) -> Result<IcpResult>
where
    F: FnMut(&Isometry3<f64>, &Vector3<f64>) -> Result<IcpSums>,
{
    let finite: Vec<&CloudPoint> = source.iter().filter(|p| is_finite(p)).collect();
    let n_source = finite.len().max(1) as f64;
    let mut centroid = Vector3::zeros();
    for p in &finite {
        centroid += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    }
    centroid /= n_source;
    let min_pairs = params.min_correspondences.max(3) as u64;

    let mut t = params.initial_target_from_source;
    let mut iterations = 0;
    let mut stop_reason = StopReason::MaxIterations;
    let mut prev_rmse: Option<f64> = None;
    while iterations < params.max_iterations {
        let centre = (t * NPoint3::from(centroid)).coords;
        let sums = reduce(&t, &centre)?;
        if sums.count < min_pairs {
            stop_reason = StopReason::TooFewCorrespondences;
            break;
        }
        let step = solve_step(params.method, &sums, &centre);
        t = step * t;
        iterations += 1;
        let moved = step.translation.vector.norm();
        let turned = step.rotation.angle();
        let rmse = (sums.sse / sums.count as f64).sqrt();
        let rmse_settled = params.relative_rmse_epsilon > 0.0
            && prev_rmse.is_some_and(|p| p > 0.0 && ((p - rmse).abs() / p) < params.relative_rmse_epsilon);
        if (moved < params.translation_epsilon_m && turned < params.rotation_epsilon_rad) || rmse_settled {
            stop_reason = StopReason::Converged;
            break;
        }
        prev_rmse = Some(rmse);
    }
    let centre = (t * NPoint3::from(centroid)).coords;
    let last = reduce(&t, &centre)?;
    Ok(IcpResult {
        target_from_source: t,
        iterations,
        stop_reason,
        fitness: last.count as f64 / n_source,
        inlier_rmse_m: if last.count > 0 { (last.sse / last.count as f64).sqrt() } else { f64::INFINITY },
        correspondences: last.count as u32,
    })
}

/// The current estimate as an `f32` 3x4 row-major matrix, the form the
/// kernels use (the CPU twin rounds the same way the GPU does).
pub fn pose_rows_f32(t: &Isometry3<f64>) -> [[f32; 4]; 3] {
    let m = t.to_homogeneous();
    let mut rows = [[0f32; 4]; 3];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)] as f32;
        }
    }
    rows
}
