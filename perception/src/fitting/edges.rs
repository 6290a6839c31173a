//! From a colour edge mask and a segment to ranked joint hypotheses: the edges near the
//! segment are lifted into 3D by the edge-projection kernel, linked into chains and fitted
//! ([`fit_joint_models`]). The caller supplies the edge mask (Canny on the RGB image, in the
//! service through OpenCV), so this crate stays free of image-processing dependencies.

use nalgebra::Vector3;
use surrogate_compute::ComputeError;
use surrogate_compute::{Cloud, DepthImage, EdgeMask, Intrinsics, Kernels};

use super::FitError;
use super::chains::{EdgePixel, LinkParams, link_edge_chains};
use super::geometry::fit_plane_pca;
use super::hypotheses::{ModelFitParams, ModelFitResult, SegmentInfo, fit_joint_models};

/// How edge pixels near a segment are lifted into 3D.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeLiftParams {
    /// Edge pixels this far outside the segment still count: Canny puts a part's outline on
    /// either side of its boundary.
    pub margin_px: u32,
    /// An edge pixel takes the nearest depth within this window (Chebyshev radius): an edge on
    /// a silhouette belongs to the nearer surface, while its own pixel often holds the
    /// background's depth or none (the Kinect loses depth in a band along depth edges). Lifting
    /// only the pixels with their own depth dropped about 60% of a valve rim's edge pixels and
    /// left no chain long enough to fit.
    pub depth_window_px: u32,
}

impl Default for EdgeLiftParams {
    fn default() -> Self {
        Self { margin_px: 3, depth_window_px: 2 }
    }
}

impl EdgeLiftParams {
    pub fn validate(&self) -> Result<(), FitError> {
        if self.margin_px > 64 {
            return Err(FitError::invalid("margin_px", format!("{} exceeds 64", self.margin_px)));
        }
        if self.depth_window_px > 16 {
            return Err(FitError::invalid("depth_window_px", format!("{} exceeds 16", self.depth_window_px)));
        }
        Ok(())
    }
}

/// The edge pixels within `margin_px` of `segment` (pixel indices into the frame), each with
/// the nearest depth in its window, lifted into the camera frame by `k.project_edges`.
/// Pixels with no depth in their window are dropped.
pub fn lift_segment_edges(
    k: &dyn Kernels,
    edges: &EdgeMask,
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    segment: &[u32],
    params: &EdgeLiftParams,
) -> Result<Vec<EdgePixel>, FitError> {
    params.validate()?;
    let (w, h) = (depth.width as usize, depth.height as usize);
    if edges.width != depth.width || edges.height != depth.height || edges.data.len() != w * h {
        return Err(FitError::invalid(
            "edges",
            format!("a {}x{} mask for a {}x{} depth image", edges.width, edges.height, depth.width, depth.height),
        ));
    }
    if depth.depth_m.len() != w * h {
        return Err(FitError::invalid("depth", format!("{} values for {w}x{h}", depth.depth_m.len())));
    }
    let valid = |z: f32| z.is_finite() && z > 0.0;
    let m = params.margin_px as usize;
    let mut near = vec![false; w * h];
    for &i in segment {
        let i = i as usize;
        if i >= w * h {
            return Err(FitError::invalid("segment", format!("pixel index {i} outside a {w}x{h} image")));
        }
        let (u, v) = (i % w, i / w);
        for vv in v.saturating_sub(m)..=(v + m).min(h - 1) {
            near[vv * w + u.saturating_sub(m)..=vv * w + (u + m).min(w - 1)].fill(true);
        }
    }
    let r = params.depth_window_px as usize;
    let mut masked = EdgeMask { width: edges.width, height: edges.height, data: vec![0; w * h] };
    let mut filled = DepthImage { width: depth.width, height: depth.height, depth_m: depth.depth_m.clone() };
    for i in (0..w * h).filter(|&i| near[i] && edges.data[i] != 0) {
        let (u, v) = (i % w, i / w);
        let mut nearest = f32::INFINITY;
        for vv in v.saturating_sub(r)..=(v + r).min(h - 1) {
            for uu in u.saturating_sub(r)..=(u + r).min(w - 1) {
                let z = depth.depth_m[vv * w + uu];
                if valid(z) && z < nearest {
                    nearest = z;
                }
            }
        }
        if nearest.is_finite() {
            masked.data[i] = 255;
            filled.depth_m[i] = nearest;
        }
    }
    let lifted = k.project_edges(&masked, &filled, intrinsics).map_err(|e| match e {
        // Bad input keeps its shape; a failing kernel is no fault of the edges.
        ComputeError::InvalidInput { .. } => FitError::invalid("edges", e.to_string()),
        e => FitError::Compute { name: "edges", source: e },
    })?;
    Ok(lifted.into_iter().map(|e| EdgePixel { u: e.u, v: e.v, point_in_camera_m: e.point }).collect())
}

/// The segment's plane, refitted three times on the points within 2.5 robust sigmas (at
/// least 3 mm) of the last fit: a segment keeps its part's thin edge faces and curved
/// borders, which tilt a plain least-squares plane by several degrees on a 12 mm lever bar.
fn robust_plane(points: &[Vector3<f64>]) -> Result<super::geometry::PlaneFit, FitError> {
    let mut plane = fit_plane_pca(points)?;
    for _ in 0..3 {
        let n = plane.normal();
        let dist: Vec<f64> = points.iter().map(|p| (p - plane.centroid_m).dot(&n).abs()).collect();
        let mut sorted = dist.clone();
        sorted.sort_by(f64::total_cmp);
        let mad = sorted[sorted.len() / 2];
        let cut = (2.5 * 1.4826 * mad).max(0.003);
        let inliers: Vec<Vector3<f64>> =
            points.iter().zip(&dist).filter(|(_, d)| **d <= cut).map(|(p, _)| *p).collect();
        if inliers.len() < 3 || inliers.len() == points.len() {
            break;
        }
        plane = fit_plane_pca(&inliers)?;
    }
    Ok(plane)
}

/// Everything [`fit_segment`] needs of a frame and a segment.
#[derive(Debug, Clone, Copy)]
pub struct SegmentEdgesInput<'a> {
    /// The frame's organised cloud (camera frame) and the depth image it came from.
    pub cloud: &'a Cloud,
    pub depth: &'a DepthImage,
    pub intrinsics: &'a Intrinsics,
    /// Edge mask of the frame's colour image, same size.
    pub edges: &'a EdgeMask,
    /// The segment's pixel indices.
    pub segment: &'a [u32],
    /// The thesis's selection diameter for the 50% filter: the segment's, not the rough
    /// rectangle's (which reaches the table). `None`: computed from the segment's points.
    pub diameter_m: Option<f64>,
    /// [`SegmentInfo::up_in_camera`]: against gravity, camera frame, when the pose is known.
    pub up_in_camera: Option<Vector3<f64>>,
}

/// What [`fit_segment`] returns: the hypotheses and what they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentFit {
    pub result: ModelFitResult,
    /// Edge pixels lifted near the segment, and the chains they linked into.
    pub edge_pixels: usize,
    pub chains: usize,
    /// How obliquely the segment's plane is seen: 0 face-on, pi/2 edge-on (see
    /// [`ModelFitParams::max_incidence_rad`]).
    pub incidence_rad: f64,
}

/// Lifts the edges near the segment, links them and fits joint models against the
/// segment's plane, centroid and diameter.
pub fn fit_segment(
    k: &dyn Kernels,
    input: &SegmentEdgesInput,
    lift: &EdgeLiftParams,
    link: &LinkParams,
    model: &ModelFitParams,
) -> Result<SegmentFit, FitError> {
    if input.cloud.points.len() != input.depth.depth_m.len() {
        return Err(FitError::invalid("cloud", "the cloud and the depth image differ in size"));
    }
    let edges = lift_segment_edges(k, input.edges, input.depth, input.intrinsics, input.segment, lift)?;
    let chains = link_edge_chains(&edges, input.depth.width, input.depth.height, link)?;
    let with_depth: Vec<u32> = input
        .segment
        .iter()
        .copied()
        .filter(|&i| input.cloud.points[i as usize].iter().all(|c| c.is_finite()))
        .collect();
    let points: Vec<Vector3<f64>> = with_depth
        .iter()
        .map(|&i| input.cloud.points[i as usize])
        .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    if points.len() < 3 {
        return Err(FitError::TooFewPoints { name: "segment", needed: 3, got: points.len() });
    }
    let plane = robust_plane(&points)?;
    let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let diameter_m = match input.diameter_m {
        Some(d) => d,
        None => crate::segmentation::approx_diameter_m(&input.cloud.points, with_depth.iter().copied()),
    };
    let segment = SegmentInfo {
        plane_normal: plane.normal(),
        plane_point_m: plane.centroid_m,
        centroid_m: centroid,
        diameter_m,
        plane_normal_std_rad: plane.normal_std_rad,
        points_m: Some(points),
        up_in_camera: input.up_in_camera,
    };
    let result = fit_joint_models(&chains, &segment, model)?;
    let incidence_rad = segment.incidence_rad(plane.normal());
    Ok(SegmentFit { result, edge_pixels: edges.len(), chains: chains.len(), incidence_rad })
}
