//! The tracker's settings and how it predicts and associates, with their defaults and checks.

use surrogate_compute::normals::NormalParams;
use surrogate_compute::voxel::validate_leaf;

use super::TrackingError;
use crate::surface_smoothing::SurfaceSmoothing;

/// How the ICP warm start for a new frame is guessed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Prediction {
    /// The last accepted pose.
    #[default]
    Hold,
    /// The last accepted pose moved on by the last accepted per-frame motion (in the base
    /// frame when `base_from_camera` is given, so head motion is not mistaken for part motion).
    ConstantVelocity,
}

/// How model points find their partner in the live frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrackAssociation {
    /// Look the point up in the organised frame's pixel grid: O(1) per point, but slow to
    /// converge along surfaces (in-plane motion of a flat part has no residual).
    Projective,
    /// Exact nearest neighbour among the frame's points in the predicted footprint (a k-d
    /// tree per frame on the CPU): converges where edges and curved parts constrain the pose.
    NearestNeighborInRoi,
    /// Nearest neighbour among the pixels within [`TrackerParams::window_radius_px`] of where
    /// the model point projects (the pixel grid is the spatial index), minimising
    /// point-to-plane plus a weighted tangential point-to-point residual so that sliding
    /// along a flat part is pinned by its outline. The reduction runs on the CPU whichever
    /// backend computes the normals: the compute kernels have no such objective.
    #[default]
    ProjectiveWindow,
}

/// Tracker settings. Defaults suit a Kinect-class sensor at 0.5-2 m and 30 frames/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerParams {
    /// Voxel leaf of the model's downsampling (PCL semantics), metres; 0 keeps every point.
    pub voxel_leaf_m: f32,
    /// After the voxel grid, at most this many model points (evenly thinned); bounds the
    /// per-frame cost whatever the segment's size.
    pub max_model_points: usize,
    /// Fewer model points than this after downsampling is an error: too little to register.
    pub min_model_points: usize,
    pub max_iterations: u32,
    /// Pairs farther apart are outliers (e.g. model points that now fall on the background).
    pub max_correspondence_distance_m: f32,
    pub translation_epsilon_m: f64,
    pub rotation_epsilon_rad: f64,
    pub prediction: Prediction,
    pub association: TrackAssociation,
    /// Point-to-point iterations after the point-to-plane fit (nearest-neighbour association
    /// only; 0 disables). Point-to-plane leaves sliding along a flat part unconstrained, and
    /// noise then walks the pose frame after frame; point-to-point pins it by the outline.
    pub refine_point_to_point_iterations: u32,
    /// Coarse-to-fine (`ProjectiveWindow` only): a model of more than twice this many points
    /// first registers an even subsample of about this many, then runs at most
    /// `fine_iterations` on all of it.
    pub coarse_model_points: usize,
    pub fine_iterations: u32,
    /// Half width of the pixel window searched for a partner (`ProjectiveWindow` only).
    pub window_radius_px: u32,
    /// Weight of the tangential point-to-point residual against the point-to-plane one
    /// (`ProjectiveWindow` only; 0 is plain point-to-plane).
    pub tangential_weight: f64,
    /// Point-to-plane residuals beyond this are down-weighted (Huber), metres
    /// (`ProjectiveWindow` only).
    pub huber_m: f64,
    /// Pairs whose model and target normals differ by more than this are rejected, and model
    /// points seen at more than 80 degrees from face-on are skipped (`ProjectiveWindow`
    /// only): a face that turned away must not pull on the one beside it.
    pub max_normal_angle_rad: f32,
    /// A pair fits tightly when its point-to-plane residual is within this.
    pub inlier_distance_m: f32,
    /// Below this share of model points with a partner, the frame fails (occluded or gone).
    pub min_fitness: f64,
    /// Below this share of paired points fitting tightly, the frame fails (misaligned).
    pub min_inlier_ratio: f64,
    /// Above this inlier RMSE (point-to-point), the frame fails.
    pub max_inlier_rmse_m: f64,
    /// Largest plausible motion of the segment's centroid per frame, metres.
    pub max_step_translation_m: f64,
    /// Largest plausible rotation per frame, radians.
    pub max_step_rotation_rad: f64,
    /// Failed frames in a row reported `Degraded` before the track is `Lost`.
    pub grace_frames: u32,
    /// Normals computed by [`Tracker::update_with_roi_normals`].
    ///
    /// [`Tracker::update_with_roi_normals`]: super::Tracker::update_with_roi_normals
    pub normals: NormalParams,
    /// Margin around the predicted image footprint of the model in which
    /// [`Tracker::update_with_roi_normals`] computes normals, pixels.
    ///
    /// [`Tracker::update_with_roi_normals`]: super::Tracker::update_with_roi_normals
    pub roi_margin_px: u32,
    /// Flat surfaces of the model ([`Tracker::from_organized`]) and of each live frame
    /// ([`Tracker::update_with_roi_normals`]) are projected onto their local planes first,
    /// so that ICP does not lock the sensor's depth terraces together (see
    /// [`crate::surface_smoothing`]); `radius_px` 0 registers the points as measured.
    ///
    /// [`Tracker::from_organized`]: super::Tracker::from_organized
    /// [`Tracker::update_with_roi_normals`]: super::Tracker::update_with_roi_normals
    pub surface_smoothing: SurfaceSmoothing,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            // Every point of a Kinect-sized segment: voxel centroids blur the outline that
            // pins in-plane motion, and make even the first frame's fit inexact.
            voxel_leaf_m: 0.0,
            // The 30 frames/s budget: a 7k-point drawer front thinned to this tracks about as
            // well as at 4000, for less cost (docs/perception.md).
            max_model_points: 2000,
            min_model_points: 30,
            max_iterations: 30,
            max_correspondence_distance_m: 0.02,
            translation_epsilon_m: 1e-5,
            rotation_epsilon_rad: 1e-4,
            // Constant velocity amplifies sliding along the weakly constrained in-plane
            // directions of flat parts, until the track of a turning lever is lost.
            prediction: Prediction::Hold,
            association: TrackAssociation::ProjectiveWindow,
            refine_point_to_point_iterations: 0,
            coarse_model_points: 1000,
            fine_iterations: 10,
            window_radius_px: 3,
            tangential_weight: 0.2,
            huber_m: 0.003,
            // Window and k-nearest-neighbour normals differ by up to ~35 degrees on thin
            // curved parts (valve spokes); faces of a box differ by 90.
            max_normal_angle_rad: 0.8,
            inlier_distance_m: 0.005,
            min_fitness: 0.5,
            min_inlier_ratio: 0.7,
            max_inlier_rmse_m: 0.008,
            // 1.5 m/s and ~17 rad/s: far beyond a hand-driven mechanism, so only jumps trip it.
            max_step_translation_m: 0.05,
            max_step_rotation_rad: 0.3,
            grace_frames: 3,
            normals: NormalParams::default(),
            roi_margin_px: 24,
            surface_smoothing: SurfaceSmoothing::default(),
        }
    }
}

impl TrackerParams {
    /// Every parameter finite and in range; the error names the parameter.
    pub fn validate(&self) -> Result<(), TrackingError> {
        if self.voxel_leaf_m != 0.0 {
            validate_leaf(self.voxel_leaf_m).map_err(|_| {
                TrackingError::invalid("voxel_leaf_m", format!("{} must be 0 or in [0.0001, 100] m", self.voxel_leaf_m))
            })?;
        }
        if self.min_model_points < 6 {
            return Err(TrackingError::invalid("min_model_points", "needs at least 6 (a 6-DoF fit)"));
        }
        if self.max_model_points < self.min_model_points {
            return Err(TrackingError::invalid(
                "max_model_points",
                format!("{} is below min_model_points {}", self.max_model_points, self.min_model_points),
            ));
        }
        if !(1..=1000).contains(&self.max_iterations) {
            return Err(TrackingError::invalid(
                "max_iterations",
                format!("{} is outside 1..=1000", self.max_iterations),
            ));
        }
        for (field, v) in [
            ("max_correspondence_distance_m", self.max_correspondence_distance_m as f64),
            ("inlier_distance_m", self.inlier_distance_m as f64),
            ("max_inlier_rmse_m", self.max_inlier_rmse_m),
            ("max_step_translation_m", self.max_step_translation_m),
            ("max_step_rotation_rad", self.max_step_rotation_rad),
            ("huber_m", self.huber_m),
            ("max_normal_angle_rad", self.max_normal_angle_rad as f64),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(TrackingError::invalid(field, format!("{v} must be finite and > 0")));
            }
        }
        if self.max_correspondence_distance_m > 1.0 {
            return Err(TrackingError::invalid(
                "max_correspondence_distance_m",
                format!("{} m is beyond 1 m: tracking needs a local search", self.max_correspondence_distance_m),
            ));
        }
        for (field, v) in
            [("translation_epsilon_m", self.translation_epsilon_m), ("rotation_epsilon_rad", self.rotation_epsilon_rad)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TrackingError::invalid(field, format!("{v} must be finite and >= 0")));
            }
        }
        for (field, v) in [("min_fitness", self.min_fitness), ("min_inlier_ratio", self.min_inlier_ratio)] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(TrackingError::invalid(field, format!("{v} must be in [0, 1]")));
            }
        }
        if !(self.tangential_weight.is_finite() && (0.0..=100.0).contains(&self.tangential_weight)) {
            return Err(TrackingError::invalid(
                "tangential_weight",
                format!("{} must be in [0, 100]", self.tangential_weight),
            ));
        }
        if !(1..=1000).contains(&self.fine_iterations) {
            return Err(TrackingError::invalid(
                "fine_iterations",
                format!("{} is outside 1..=1000", self.fine_iterations),
            ));
        }
        if !(1..=15).contains(&self.window_radius_px) {
            return Err(TrackingError::invalid(
                "window_radius_px",
                format!("{} is outside 1..=15", self.window_radius_px),
            ));
        }
        if self.roi_margin_px > 1000 {
            return Err(TrackingError::invalid("roi_margin_px", format!("{} exceeds 1000", self.roi_margin_px)));
        }
        self.normals.validate()?;
        self.surface_smoothing.validate().map_err(|(field, reason)| TrackingError::invalid(field, reason))?;
        Ok(())
    }
}
