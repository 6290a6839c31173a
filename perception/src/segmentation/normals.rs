//! Window normals for the selected pixels only: suggestions read no other normal, and a
//! 640x480 frame's full normals cost several times the suggestions themselves.

use surrogate_compute::normals::{NAN3, NormalParams};
use surrogate_compute::{Cloud, Kernels, Point3};

use super::{SegmentationError, Selection};

/// The normals of `cloud` at the pixels of `selection`'s bounding box, NaN elsewhere.
///
/// They are computed on a crop grown by the normal window, so every pixel in the box sees
/// the neighbours it sees in the full frame: the result there equals
/// `k.normals_organized(cloud, params)` (tested). An empty selection gives all NaN.
pub fn normals_for_selection(
    k: &dyn Kernels,
    cloud: &Cloud,
    selection: &Selection,
    params: &NormalParams,
) -> Result<Vec<Point3>, SegmentationError> {
    selection.check_cloud(cloud)?;
    let (w, h) = (cloud.width, cloud.height);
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
    let g = params.window_radius_px;
    let (cu0, cv0) = (u0.saturating_sub(g), v0.saturating_sub(g));
    let (cu1, cv1) = ((u1 + 1 + g).min(w), (v1 + 1 + g).min(h));
    let cw = (cu1 - cu0) as usize;
    let mut crop = Vec::with_capacity(cw * (cv1 - cv0) as usize);
    for v in cv0..cv1 {
        let row = (v * w) as usize;
        crop.extend_from_slice(&cloud.points[row + cu0 as usize..row + cu1 as usize]);
    }
    let crop = Cloud { width: cu1 - cu0, height: cv1 - cv0, points: crop };
    let crop_normals = k.normals_organized(&crop, params)?;
    let (du, bw) = ((u0 - cu0) as usize, (u1 - u0 + 1) as usize);
    for v in v0..=v1 {
        let from = (v - cv0) as usize * cw + du;
        let row = (v * w + u0) as usize;
        out[row..row + bw].copy_from_slice(&crop_normals[from..from + bw]);
    }
    Ok(out)
}
