//! Window normals of one pixel box of an organised cloud: the segment suggestions and the
//! tracker read normals only there, and a 640x480 frame's full normals cost several times
//! the work that uses them.

use surrogate_compute::{Cloud, CloudPoint, ComputeError, Kernels};

/// A box of pixels, `u0..u0 + width` by `v0..v0 + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PixelBox {
    pub u0: u32,
    pub v0: u32,
    pub width: u32,
    pub height: u32,
}

impl PixelBox {
    /// The bounding box of the pixels `indices` of a frame `width` pixels wide; `None`
    /// when there are none.
    pub fn around(indices: impl IntoIterator<Item = u32>, width: u32) -> Option<Self> {
        let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0u32, 0u32);
        for i in indices {
            let (u, v) = (i % width, i / width);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
        (u0 != u32::MAX).then(|| PixelBox { u0, v0, width: u1 - u0 + 1, height: v1 - v0 + 1 })
    }

    /// This box grown by `margin` pixels on every side, within a `width` x `height` frame.
    pub fn grown(self, margin: u32, width: u32, height: u32) -> Self {
        let (u0, v0) = (self.u0.saturating_sub(margin), self.v0.saturating_sub(margin));
        PixelBox {
            u0,
            v0,
            width: (self.u0 + self.width + margin).min(width) - u0,
            height: (self.v0 + self.height + margin).min(height) - v0,
        }
    }
}

/// Writes the window normals of `cloud`'s pixels in `b` into `out` (one per pixel of the
/// frame); nothing else in `out` changes. They are computed on a crop grown by the normal
/// window, so the pixels on the box's border see the same neighbours as in the full frame and
/// the values equal `k.normals_organized(cloud, params)` there.
pub(crate) fn normals_in_box(
    k: &dyn Kernels,
    cloud: &Cloud,
    b: PixelBox,
    params: &surrogate_compute::normals::NormalParams,
    out: &mut [CloudPoint],
) -> Result<(), ComputeError> {
    let w = cloud.width as usize;
    let g = params.window_radius_px;
    let (cu0, cv0) = (b.u0.saturating_sub(g), b.v0.saturating_sub(g));
    let cu1 = (b.u0 + b.width + g).min(cloud.width);
    let cv1 = (b.v0 + b.height + g).min(cloud.height);
    let cw = (cu1 - cu0) as usize;
    let mut crop = Vec::with_capacity(cw * (cv1 - cv0) as usize);
    for v in cv0..cv1 {
        let row = v as usize * w;
        crop.extend_from_slice(&cloud.points[row + cu0 as usize..row + cu1 as usize]);
    }
    let crop = Cloud { width: cu1 - cu0, height: cv1 - cv0, points: crop };
    let crop_normals = k.normals_organized(&crop, params)?;
    let du = (b.u0 - cu0) as usize;
    for v in b.v0..b.v0 + b.height {
        let from = (v - cv0) as usize * cw + du;
        let row = v as usize * w + b.u0 as usize;
        out[row..row + b.width as usize].copy_from_slice(&crop_normals[from..from + b.width as usize]);
    }
    Ok(())
}
