//! Window normals for the selected pixels only: suggestions read no other normal, and a
//! 640x480 frame's full normals cost several times the suggestions themselves.

use surrogate_compute::normals::{NAN3, NormalParams};
use surrogate_compute::{Cloud, CloudPoint, Kernels};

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
) -> Result<Vec<CloudPoint>, SegmentationError> {
    selection.check_cloud(cloud)?;
    let w = cloud.width;
    let mut out = vec![NAN3; cloud.len()];
    let selected = selection.mask().iter().enumerate().filter(|(_, m)| **m).map(|(i, _)| i as u32);
    let Some(b) = PixelBox::around(selected, w) else {
        return Ok(out);
    };
    normals_in_box(k, cloud, b, params, &mut out)?;
    Ok(out)
}
