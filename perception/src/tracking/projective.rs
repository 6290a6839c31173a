//! [`TrackAssociation::Projective`](super::TrackAssociation::Projective): the model registered
//! by the compute kernels' own projective ICP.

use surrogate_compute::icp::{Association, IcpParams, IcpResult, IcpTarget};
use surrogate_compute::{Cloud, CloudPoint, Intrinsics, Kernels};

use super::{Tracker, TrackingError};

impl Tracker {
    /// The model registered to `target` on `k`, each point paired with the pixel it projects to.
    pub(super) fn register_projective(
        &self,
        k: &dyn Kernels,
        target: &Cloud,
        target_normals: &[CloudPoint],
        intrinsics: &Intrinsics,
        icp_params: IcpParams,
    ) -> Result<IcpResult, TrackingError> {
        let icp_target = IcpTarget {
            cloud: target,
            normals: Some(target_normals),
            association: Association::Projective(*intrinsics),
        };
        Ok(k.icp(&self.model, &icp_target, &icp_params)?)
    }
}
