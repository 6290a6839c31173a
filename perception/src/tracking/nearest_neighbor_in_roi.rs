//! [`TrackAssociation::NearestNeighborInRoi`](super::TrackAssociation::NearestNeighborInRoi):
//! exact nearest neighbours among the frame's points in the predicted footprint, on the
//! compute kernels.

use nalgebra::Isometry3;
use surrogate_compute::icp::{Association, IcpMethod, IcpParams, IcpResult, IcpTarget, StopReason};
use surrogate_compute::types::is_finite;
use surrogate_compute::{Cloud, CloudPoint, Intrinsics, Kernels};

use super::{PixelRect, Tracker, TrackingError};

impl Tracker {
    /// The model registered to the points of `target` in its predicted footprint on `k`; the
    /// inner error is why the frame fails before registering (the reason it reports).
    pub(super) fn register_nearest_neighbor_in_roi(
        &self,
        k: &dyn Kernels,
        target: &Cloud,
        target_normals: &[CloudPoint],
        intrinsics: &Intrinsics,
        base_from_camera: Option<&Isometry3<f64>>,
        icp_params: IcpParams,
    ) -> Result<Result<IcpResult, String>, TrackingError> {
        let Some(roi) = self.predicted_roi(intrinsics, base_from_camera) else {
            return Ok(Err("part predicted out of view".into()));
        };
        let (local, local_normals) = crop_finite(target, target_normals, &roi);
        if local.len() < icp_params.min_correspondences as usize {
            return Ok(Err("no depth where the part should be".into()));
        }
        let local = Cloud::unorganized(local);
        let icp_target =
            IcpTarget { cloud: &local, normals: Some(&local_normals), association: Association::NearestNeighbor };
        let coarse = k.icp(&self.model, &icp_target, &icp_params)?;
        let registered = if self.params.refine_point_to_point_iterations == 0
            || coarse.stop_reason == StopReason::TooFewCorrespondences
        {
            coarse
        } else {
            let refine = IcpParams {
                method: IcpMethod::PointToPoint,
                max_iterations: self.params.refine_point_to_point_iterations,
                initial_target_from_source: coarse.target_from_source,
                ..icp_params
            };
            let mut fine = k.icp(&self.model, &icp_target, &refine)?;
            fine.iterations += coarse.iterations;
            fine
        };
        Ok(Ok(registered))
    }
}

/// The points of `roi` that have a position and a normal, with their normals.
fn crop_finite(target: &Cloud, normals: &[CloudPoint], roi: &PixelRect) -> (Vec<CloudPoint>, Vec<CloudPoint>) {
    let w = target.width as usize;
    let mut points = Vec::with_capacity(roi.width as usize * roi.height as usize);
    let mut out_normals = Vec::with_capacity(points.capacity());
    for v in roi.v0..roi.v0 + roi.height {
        let row = v as usize * w;
        let span = row + roi.u0 as usize..row + (roi.u0 + roi.width) as usize;
        for (p, n) in target.points[span.clone()].iter().zip(&normals[span]) {
            if is_finite(p) && is_finite(n) {
                points.push(*p);
                out_normals.push(*n);
            }
        }
    }
    (points, out_normals)
}
