//! Rectangle selection in the image of any camera view.

use nalgebra::{Isometry3, Point3 as NPoint3};
use surrogate_compute::{Cloud, Intrinsics};

use super::{SegmentationError, approx_diameter_m};

/// The camera the supervisor looks through: its intrinsics and the pose of the cloud's frame
/// in the view's optical frame (+x right, +y down, +z forward). The sensor's own view is
/// `view_from_cloud = identity` with the sensor's intrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCamera {
    pub intrinsics: Intrinsics,
    pub view_from_cloud: Isometry3<f64>,
}

impl ViewCamera {
    /// The sensor's own view of a cloud in its optical frame.
    pub fn sensor(intrinsics: Intrinsics) -> Self {
        Self { intrinsics, view_from_cloud: Isometry3::identity() }
    }

    pub fn validate(&self) -> Result<(), SegmentationError> {
        // The compute crate names its fields after ROS CameraInfo; keep its reason but say
        // that the view's intrinsics are at fault.
        surrogate_compute::check_intrinsics(&self.intrinsics)
            .map_err(|e| SegmentationError::invalid("view.intrinsics", e.to_string()))?;
        let t = self.view_from_cloud.translation.vector;
        let q = self.view_from_cloud.rotation.coords;
        if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return Err(SegmentationError::invalid("view.view_from_cloud", "pose has a non-finite component"));
        }
        Ok(())
    }
}

pub use surrogate_types::PixelRect;

/// Rejects a rectangle that is not finite or has no area, naming the bound at fault.
pub fn check_rect(rect: &PixelRect) -> Result<(), SegmentationError> {
    for (field, v) in
        [("rect.u_min", rect.u_min), ("rect.v_min", rect.v_min), ("rect.u_max", rect.u_max), ("rect.v_max", rect.v_max)]
    {
        if !v.is_finite() {
            return Err(SegmentationError::invalid(field, format!("{v} is not finite")));
        }
    }
    if !(rect.u_min < rect.u_max) {
        return Err(SegmentationError::invalid(
            "rect.u_max",
            format!("u_max {} must exceed u_min {}", rect.u_max, rect.u_min),
        ));
    }
    if !(rect.v_min < rect.v_max) {
        return Err(SegmentationError::invalid(
            "rect.v_max",
            format!("v_max {} must exceed v_min {}", rect.v_max, rect.v_min),
        ));
    }
    Ok(())
}

/// Whether `(u, v)` is inside `rect` (bounds inclusive).
fn contains(rect: &PixelRect, u: f64, v: f64) -> bool {
    u >= rect.u_min && u <= rect.u_max && v >= rect.v_min && v <= rect.v_max
}

/// How a rectangle changes the selection (thesis 3.2).
pub use surrogate_types::SelectOp;

/// A set of points of one organised cloud: a bitmask over its grid. The points are the
/// frame frozen for the selection; the selection checks every cloud it is given against
/// that grid.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Selection {
    width: u32,
    height: u32,
    mask: Vec<bool>,
    count: usize,
}

impl Selection {
    /// An empty selection over a `width` x `height` organised cloud.
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, mask: vec![false; width as usize * height as usize], count: 0 }
    }

    /// An empty selection over `cloud`'s grid.
    pub fn for_cloud(cloud: &Cloud) -> Self {
        Self::new(cloud.width, cloud.height)
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Checks that `cloud` is the organised grid this selection is over.
    pub fn check_cloud(&self, cloud: &Cloud) -> Result<(), SegmentationError> {
        cloud.validate("cloud").map_err(SegmentationError::from)?;
        if !cloud.is_organized() {
            return Err(SegmentationError::invalid("cloud", "selection needs an organised cloud (height > 1)"));
        }
        if cloud.width != self.width || cloud.height != self.height {
            return Err(SegmentationError::invalid(
                "cloud",
                format!(
                    "cloud is {}x{} but the selection was made on a {}x{} frame",
                    cloud.width, cloud.height, self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    /// Applies one rectangle operation. A point is inside the rectangle when it lies in
    /// front of the view camera (z > 0 in the view frame), projects into the view's image
    /// and into the rectangle; points without depth are never selected.
    pub fn apply(
        &mut self,
        op: SelectOp,
        rect: &PixelRect,
        view: &ViewCamera,
        cloud: &Cloud,
    ) -> Result<(), SegmentationError> {
        check_rect(rect)?;
        view.validate()?;
        self.check_cloud(cloud)?;
        if op == SelectOp::Clear {
            self.clear();
            return Ok(());
        }
        let k = &view.intrinsics;
        // Clip to the view's image: the supervisor cannot have meant what the view does not show.
        let clipped = PixelRect {
            u_min: rect.u_min.max(-0.5),
            v_min: rect.v_min.max(-0.5),
            u_max: rect.u_max.min(k.width as f64 - 0.5),
            v_max: rect.v_max.min(k.height as f64 - 0.5),
        };
        // A matrix rotates a point in a third of a quaternion's operations.
        let rotation = view.view_from_cloud.rotation.to_rotation_matrix().into_inner();
        let translation = view.view_from_cloud.translation.vector;
        let inside = |p: &surrogate_compute::CloudPoint| -> bool {
            if !surrogate_compute::types::is_finite(p) {
                return false;
            }
            let q = rotation * NPoint3::new(p[0] as f64, p[1] as f64, p[2] as f64) + translation;
            // Behind (or in the plane of) the camera a pinhole projection flips sign and
            // would land inside mirrored rectangles.
            if !(q.z > 0.0) {
                return false;
            }
            let u = k.fx * q.x / q.z + k.cx;
            let v = k.fy * q.y / q.z + k.cy;
            contains(&clipped, u, v)
        };
        // Every point is projected into the view: in parallel, it is most of a rectangle's cost.
        use rayon::prelude::*;
        self.count = self
            .mask
            .par_iter_mut()
            .zip(cloud.points.par_iter())
            .with_min_len(4096)
            .map(|(m, p)| {
                *m = match op {
                    SelectOp::Add => *m || inside(p),
                    SelectOp::Intersect => *m && inside(p),
                    SelectOp::Remove => *m && !inside(p),
                    SelectOp::Clear => false,
                };
                usize::from(*m)
            })
            .sum();
        Ok(())
    }

    pub fn clear(&mut self) {
        self.mask.fill(false);
        self.count = 0;
    }

    /// Number of selected points.
    pub fn len(&self) -> usize {
        self.count
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// One flag per point of the cloud, row-major (`v * width + u`).
    pub fn mask(&self) -> &[bool] {
        &self.mask
    }

    pub fn contains(&self, index: u32) -> bool {
        self.mask.get(index as usize).copied().unwrap_or(false)
    }

    /// Indices of the selected points, ascending.
    pub fn indices(&self) -> Vec<u32> {
        (0..self.mask.len() as u32).filter(|&i| self.mask[i as usize]).collect()
    }

    /// The selection diameter of thesis 3.4 (largest distance between two selected points),
    /// in metres; see `approx_diameter_m` for the approximation (a lower bound within a few
    /// per cent). 0 when nothing is selected.
    pub fn diameter_m(&self, cloud: &Cloud) -> Result<f64, SegmentationError> {
        self.check_cloud(cloud)?;
        Ok(approx_diameter_m(&cloud.points, self.indices().into_iter()))
    }
}
