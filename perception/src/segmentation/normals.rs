//! Window normals for the selected pixels only: suggestions read no other normal, and a
//! 640x480 frame's full normals cost several times the suggestions themselves.

use surrogate_compute::normals::{NAN3, NormalParams};
use surrogate_compute::{Cloud, Kernels, Point3};

use crate::window_normals::{PixelBox, normals_in_box};

use super::{SegmentationError, Selection};

/// The normals of `cloud` at the pixels of `selection`'s bounding box, NaN elsewhere.
///
/// They equal `k.normals_organized(cloud, params)` there (they come from a crop grown by the normal window; tested). An
/// empty selection gives all NaN.
pub fn normals_for_selection(
    k: &dyn Kernels,
    cloud: &Cloud,
    selection: &Selection,
    params: &NormalParams,
) -> Result<Vec<Point3>, SegmentationError> {
    selection.check_cloud(cloud)?;
    let w = cloud.width;
    let mut out = vec![NAN3; cloud.len()];
    let mask = selection.mask();
    let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0u32, 0u32);
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (u, v) = (i as u32 % w, i as u32 / w);
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    if u0 == u32::MAX {
        return Ok(out);
    }
    let b = PixelBox { u0, v0, width: u1 - u0 + 1, height: v1 - v0 + 1 };
    normals_in_box(k, cloud, b, params, &mut out)?;
    Ok(out)
}
