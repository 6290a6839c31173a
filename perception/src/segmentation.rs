//! The supervisor's selection and the segment suggestions inside it (thesis 3.2, 3.3).
//!
//! - [`Selection`]: a bitmask over one frozen organised cloud, edited by rectangle
//!   operations ([`SelectOp`]) drawn in the image of any camera view ([`ViewCamera`]): the
//!   GUI may look at the cloud from anywhere, the sensor's own view is the identity pose.
//!   The caller keeps the frame the selection was made on (its cloud and normals) until
//!   tracking starts; every later call checks that the cloud has the same grid.
//! - [`suggest_segments`]: inside the selection, the largest planes by RANSAC (scored by the
//!   compute engine), each plane's inliers split into connected clusters on the pixel grid,
//!   ranked by [`Suggestion::score`]; [`SuggestionCursor`] steps through them.
//!
//! Frames: the cloud and its normals are in the sensor's optical frame (+x right, +y down,
//! +z forward), metres.

mod normals;
mod regions;
mod selection;
mod suggest;

pub use normals::normals_for_selection;
pub use selection::{PixelRect, SelectOp, Selection, ViewCamera, check_rect};
pub use suggest::{SuggestParams, Suggestion, SuggestionCursor, suggest_segments};

use surrogate_compute::ComputeError;

/// What went wrong in a segmentation call.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentationError {
    /// The caller's input is unusable; `field` names the offending input.
    #[error("invalid {field}: {reason}")]
    InvalidInput { field: &'static str, reason: String },
    /// A compute kernel failed (its own error names the field for invalid input).
    #[error("compute: {0}")]
    Compute(#[from] ComputeError),
}

impl SegmentationError {
    pub(crate) fn invalid(field: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidInput { field, reason: reason.into() }
    }

    /// The input field at fault, where the error is about one.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            Self::InvalidInput { field, .. } => Some(field),
            Self::Compute(ComputeError::InvalidInput { field, .. }) => Some(field),
            Self::Compute(_) => None,
        }
    }
}

/// Largest distance between two of `points` (indices into `cloud_points`), approximated from
/// the extreme points along 13 directions (the axes, face and body diagonals): never larger
/// than the true diameter, and within a few per cent of it for the compact sets a supervisor
/// selects. O(n), unlike the exact O(n²).
pub(crate) fn approx_diameter_m(cloud_points: &[surrogate_compute::CloudPoint], idx: impl Iterator<Item = u32>) -> f64 {
    const DIRS: [[f64; 3]; 13] = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 0.0],
        [1.0, -1.0, 0.0],
        [1.0, 0.0, 1.0],
        [1.0, 0.0, -1.0],
        [0.0, 1.0, 1.0],
        [0.0, 1.0, -1.0],
        [1.0, 1.0, 1.0],
        [1.0, 1.0, -1.0],
        [1.0, -1.0, 1.0],
        [-1.0, 1.0, 1.0],
    ];
    let mut lo = [(f64::INFINITY, [0.0f64; 3]); 13];
    let mut hi = [(f64::NEG_INFINITY, [0.0f64; 3]); 13];
    let mut any = false;
    for i in idx {
        let p = cloud_points[i as usize];
        let p = [p[0] as f64, p[1] as f64, p[2] as f64];
        any = true;
        for (k, d) in DIRS.iter().enumerate() {
            let s = p[0] * d[0] + p[1] * d[1] + p[2] * d[2];
            if s < lo[k].0 {
                lo[k] = (s, p);
            }
            if s > hi[k].0 {
                hi[k] = (s, p);
            }
        }
    }
    if !any {
        return 0.0;
    }
    // The diameter's end points are extreme along their own direction; the extremes of all
    // 13 directions together hold a close pair, so take the largest distance among them.
    let ext: Vec<[f64; 3]> = lo.iter().chain(hi.iter()).map(|e| e.1).collect();
    let mut best = 0.0f64;
    for a in 0..ext.len() {
        for b in a + 1..ext.len() {
            let d = (0..3).map(|c| (ext[a][c] - ext[b][c]).powi(2)).sum::<f64>();
            best = best.max(d);
        }
    }
    best.sqrt()
}
