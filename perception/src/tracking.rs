//! Following a selected segment through live frames by ICP (design note section 3).
//!
//! The model is the segment's points as seen in the first frame, in that frame's camera
//! coordinates, so the model frame *is* the first camera frame and the first pose is the
//! identity. Each live frame is an organised cloud in the camera optical frame; the model
//! (every point of a Kinect-sized segment, evenly thinned above
//! [`TrackerParams::max_model_points`]) is registered to it, warm-started from the last pose
//! or a constant-velocity prediction of it.
//!
//! The default association ([`TrackAssociation::ProjectiveWindow`]) takes as partner the
//! nearest point among the pixels around where a model point projects, within the predicted
//! footprint, and minimises point-to-plane (Huber-weighted) plus a lightly weighted tangential
//! point-to-point residual: point-to-plane alone leaves a flat part free to slide and turn in
//! its own plane (a lever turning about its bar's normal), and the outline pins that. Pairs
//! whose model and target normals disagree, and model points that face away from the camera
//! at the current pose, are left out, so a face that turned away (a side of the bar) does not
//! drag the pose onto its neighbour. Large models register coarse to fine. That reduction
//! runs on the CPU (rayon) for both backends, since the compute kernels have no such
//! objective; the per-frame normals run on the backend given.
//!
//! Before registration, flat surfaces of the model and of the live footprint are projected
//! onto their local planes ([`crate::surface_smoothing`]): the sensor's depth terraces would
//! otherwise lock together and slide a flat part along its own plane as it moves.
//!
//! Every frame is checked before its pose is believed: overlap (fitness), tightness of the
//! fit (inlier ratio, inlier RMSE) and a plausible step from the last accepted pose. A frame
//! that fails is reported `Degraded` with the last accepted pose held; more than
//! [`TrackerParams::grace_frames`] failures in a row make the track `Lost`, and it stays lost
//! until [`Tracker::reinitialize`], so a lost track never silently snaps onto something else.
//!
//! Units: metres and radians; transforms are named `target_from_source`.

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3};
use rayon::prelude::*;
use surrogate_compute::cpu::{KF32, project_to_index, transform};
use surrogate_compute::icp::{self, Association, IcpMethod, IcpParams, IcpSums, IcpTarget, StopReason, pose_rows_f32};
use surrogate_compute::normals::{NAN3, NormalParams};
use surrogate_compute::types::{is_finite, validate_points};
use surrogate_compute::voxel::{centroids_by, validate_leaf, voxel_of};
use surrogate_compute::{Cloud, ComputeError, Intrinsics, Kernels, Point3};

use crate::surface_smoothing::{SurfaceSmoothing, project_onto_local_planes};
use crate::window_normals::{PixelBox, normals_in_box};

/// Neighbours of the model's k-nearest-neighbour normals: about a 4 mm radius at the
/// Kinect's 2 mm pixel pitch, local enough for the lever's 20 mm knob.
const MODEL_NORMAL_NEIGHBOURS: usize = 12;

/// Model points seen more obliquely than this are skipped: the Kinect drops such pixels
/// (70-82 degrees), and beyond 90 the surface faces away.
const MAX_INCIDENCE_RAD: f32 = 80.0 * std::f32::consts::PI / 180.0;

/// Errors of the tracker; invalid input names the field or parameter at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackingError {
    #[error("invalid {field}: {reason}")]
    InvalidInput { field: &'static str, reason: String },
    /// A kernel failed for a reason other than bad input (GPU lost, ...).
    #[error("compute kernel failed: {0}")]
    Compute(ComputeError),
}

impl TrackingError {
    fn invalid(field: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidInput { field, reason: reason.into() }
    }

    /// The field or parameter an `InvalidInput` is about.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            TrackingError::InvalidInput { field, .. } => Some(field),
            TrackingError::Compute(_) => None,
        }
    }
}

impl From<ComputeError> for TrackingError {
    // Keep one error shape for bad input whichever layer noticed it.
    fn from(e: ComputeError) -> Self {
        match e {
            ComputeError::InvalidInput { field, reason } => TrackingError::InvalidInput { field, reason },
            other => TrackingError::Compute(other),
        }
    }
}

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
    pub normals: NormalParams,
    /// Margin around the predicted image footprint of the model in which
    /// [`Tracker::update_with_roi_normals`] computes normals, pixels.
    pub roi_margin_px: u32,
    /// Flat surfaces of the model ([`Tracker::from_organized`]) and of each live frame
    /// ([`Tracker::update_with_roi_normals`]) are projected onto their local planes first,
    /// so that ICP does not lock the sensor's depth terraces together (see
    /// [`crate::surface_smoothing`]); `radius_px` 0 registers the points as measured.
    pub surface_smoothing: SurfaceSmoothing,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            // Every point of a Kinect-sized segment: voxel centroids blur the outline that
            // pins in-plane motion, and make even the first frame's fit inexact.
            voxel_leaf_m: 0.0,
            // The 30 frames/s budget: a 7k-point drawer front thinned to this tracks as well
            // (0.13 vs 0.11 deg median) at two thirds of the cost of 4000.
            max_model_points: 2000,
            min_model_points: 30,
            max_iterations: 30,
            max_correspondence_distance_m: 0.02,
            translation_epsilon_m: 1e-5,
            rotation_epsilon_rad: 1e-4,
            // Constant velocity amplifies sliding along the weakly constrained in-plane
            // directions of flat parts (measured: the turning lever is lost after ~35 frames).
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

/// Where the track stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrackState {
    /// This frame's pose passed every check.
    Tracking,
    /// This frame failed a check; the last accepted pose is held. Recovers on a good frame.
    Degraded,
    /// Too many failed frames in a row; stays lost until [`Tracker::reinitialize`].
    Lost,
}

/// The tracker's answer for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackUpdate {
    /// 0 for the first frame after [`Tracker::new`] or [`Tracker::reinitialize`].
    pub sequence: u64,
    /// Pose of the segment's model (the first frame's camera coordinates) in this frame's
    /// camera frame. The last accepted pose when the state is not `Tracking`.
    pub camera_from_segment: Isometry3<f64>,
    /// `base_from_camera * camera_from_segment`, when `base_from_camera` was given.
    pub base_from_segment: Option<Isometry3<f64>>,
    /// Share of model points with a partner within `max_correspondence_distance_m` (overlap).
    pub fitness: f64,
    /// Share of the paired points whose point-to-plane residual is within `inlier_distance_m`.
    pub inlier_ratio: f64,
    /// Share of model points hidden behind nearer surfaces (occlusion, not absence).
    pub occluded_ratio: f64,
    /// RMS point-to-point distance of the pairs, metres.
    pub inlier_rmse_m: f64,
    pub iterations: u32,
    /// Motion of the segment's centroid since the last accepted frame, metres.
    pub step_translation_m: f64,
    /// Rotation since the last accepted frame, radians.
    pub step_rotation_rad: f64,
    pub state: TrackState,
    /// Why the frame was not `Tracking`.
    pub reason: Option<String>,
}

/// A pixel rectangle: columns `u0..u0 + width`, rows `v0..v0 + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    pub u0: u32,
    pub v0: u32,
    pub width: u32,
    pub height: u32,
}

/// The frame in which the last accepted pose and its velocity are kept.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Reference {
    Camera,
    Base,
}

/// Follows one segment through live frames; see the module documentation.
#[derive(Debug, Clone)]
pub struct Tracker {
    params: TrackerParams,
    /// Downsampled model, finite points, in the model frame (first camera frame).
    model: Vec<Point3>,
    model_centroid: Vector3<f64>,
    /// Unit normal of each model point (k-nearest-neighbour PCA, facing the first camera).
    model_normals: Vec<Point3>,
    state: TrackState,
    sequence: u64,
    /// Last accepted pose and the `base_from_camera` it came with.
    camera_from_segment: Isometry3<f64>,
    base_from_camera: Option<Isometry3<f64>>,
    /// Per-frame motion, applied on the left of the pose in `velocity_in`.
    velocity: Option<Isometry3<f64>>,
    velocity_in: Reference,
    /// Frames since the last accepted one (1 right after acceptance's next frame).
    failed_in_a_row: u32,
    lost_reason: Option<String>,
    /// Full-frame normals buffer of `update_with_roi_normals`, NaN outside `roi_written`.
    roi_normals: Vec<Point3>,
    roi_written: Option<PixelRect>,
    /// The live frame with its flat surfaces projected around the footprint
    /// (`update_with_roi_normals` with surface smoothing); reused from frame to frame.
    roi_cloud: Cloud,
}

impl Tracker {
    /// A tracker for the segment `model_points`, given in the first frame's camera frame
    /// (all-NaN points, e.g. pixels without depth, are skipped). The first pose is identity.
    /// The points are registered as given: pair this with [`Tracker::update`] and frames
    /// prepared alike; [`Tracker::from_organized`] smooths the model as
    /// [`Tracker::update_with_roi_normals`] smooths the live frames.
    pub fn new(model_points: &[Point3], params: TrackerParams) -> Result<Self, TrackingError> {
        params.validate()?;
        if model_points.is_empty() {
            return Err(TrackingError::invalid("model_points", "the segment has no points"));
        }
        validate_points(model_points, "model_points", true)?;
        let finite: Vec<Point3> = model_points.iter().copied().filter(is_finite).collect();
        if finite.is_empty() {
            return Err(TrackingError::invalid("model_points", "the segment has no finite points"));
        }
        let mut model = if params.voxel_leaf_m > 0.0 {
            let inv_leaf = 1.0 / params.voxel_leaf_m;
            centroids_by(&finite, |i| voxel_of(&finite[i], inv_leaf))?
        } else {
            finite
        };
        if model.len() > params.max_model_points {
            // Voxel centroids come in grid order and raw segments in pixel order, so an even
            // stride thins uniformly either way.
            let n = model.len();
            model = (0..params.max_model_points).map(|i| model[i * n / params.max_model_points]).collect();
        }
        if model.len() < params.min_model_points {
            return Err(TrackingError::invalid(
                "model_points",
                format!(
                    "{} points after the {} m voxel grid; need at least min_model_points = {}",
                    model.len(),
                    params.voxel_leaf_m,
                    params.min_model_points
                ),
            ));
        }
        // Facing the first camera, the origin of the model frame.
        let model_normals = surrogate_compute::normals::normals_knn(&model, MODEL_NORMAL_NEIGHBOURS, [0.0; 3])?;
        let mut centroid = Vector3::zeros();
        for p in &model {
            centroid += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        }
        centroid /= model.len() as f64;
        Ok(Self {
            params,
            model,
            model_centroid: centroid,
            model_normals,
            state: TrackState::Tracking,
            sequence: 0,
            camera_from_segment: Isometry3::identity(),
            base_from_camera: None,
            velocity: None,
            velocity_in: Reference::Camera,
            failed_in_a_row: 0,
            lost_reason: None,
            roi_normals: Vec::new(),
            roi_written: None,
            roi_cloud: Cloud { width: 0, height: 0, points: Vec::new() },
        })
    }

    /// A tracker for the segment made of `indices` of the organised `cloud` (the first
    /// frame, camera frame), whose flat surfaces are first projected onto their local planes
    /// as [`TrackerParams::surface_smoothing`] says, the live frames' are in
    /// [`Tracker::update_with_roi_normals`]. Normals for that are computed on `k`.
    pub fn from_organized(
        k: &dyn Kernels,
        cloud: &Cloud,
        indices: &[u32],
        params: TrackerParams,
    ) -> Result<Self, TrackingError> {
        params.validate()?;
        cloud.validate("cloud")?;
        if !cloud.is_organized() {
            return Err(TrackingError::invalid("cloud", "must be organised (one point per pixel)"));
        }
        if let Some(&i) = indices.iter().find(|&&i| i as usize >= cloud.points.len()) {
            return Err(TrackingError::invalid(
                "indices",
                format!("index {i} is outside the {}-point cloud", cloud.points.len()),
            ));
        }
        let s = &params.surface_smoothing;
        let segment = PixelBox::around(indices.iter().copied(), cloud.width);
        let Some(segment) = segment.filter(|_| s.radius_px > 0) else {
            let points: Vec<Point3> = indices.iter().map(|&i| cloud.points[i as usize]).collect();
            return Self::new(&points, params);
        };
        // Normals a neighbourhood beyond the segment, so that its border pixels are judged
        // like the live frame's.
        let grown = segment.grown(s.radius_px, cloud.width, cloud.height);
        let mut normals = vec![NAN3; cloud.points.len()];
        normals_in_box(k, cloud, grown, &params.normals, &mut normals)?;
        let mut projected = vec![NAN3; cloud.points.len()];
        project_onto_local_planes(cloud, &normals, segment, s, &mut projected);
        let points: Vec<Point3> = indices.iter().map(|&i| projected[i as usize]).collect();
        Self::new(&points, params)
    }

    pub fn state(&self) -> TrackState {
        self.state
    }

    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// The downsampled model actually registered, in the model frame.
    pub fn model_points(&self) -> &[Point3] {
        &self.model
    }

    /// The last accepted pose.
    pub fn camera_from_segment(&self) -> Isometry3<f64> {
        self.camera_from_segment
    }

    /// Resume tracking from a known pose (e.g. after the supervisor re-selected the part),
    /// forgetting the velocity and any failure. The only way out of `Lost`.
    pub fn reinitialize(&mut self, camera_from_segment: Isometry3<f64>) -> Result<(), TrackingError> {
        if !isometry_is_finite(&camera_from_segment) {
            return Err(TrackingError::invalid("camera_from_segment", "transform is not finite"));
        }
        self.camera_from_segment = camera_from_segment;
        self.base_from_camera = None;
        self.velocity = None;
        self.state = TrackState::Tracking;
        self.sequence = 0;
        self.failed_in_a_row = 0;
        self.lost_reason = None;
        Ok(())
    }

    /// The pose the next frame's ICP starts from, given that frame's `base_from_camera`.
    pub fn predict(&self, base_from_camera: Option<&Isometry3<f64>>) -> Isometry3<f64> {
        // After failed frames the part kept moving; extrapolate over the whole gap.
        let frames = self.failed_in_a_row + 1;
        let velocity = match self.params.prediction {
            Prediction::ConstantVelocity => self.velocity,
            Prediction::Hold => None,
        };
        match (self.base_from_camera, base_from_camera) {
            (Some(last_base_from_camera), Some(base_from_camera_now)) => {
                let mut base_from_segment = last_base_from_camera * self.camera_from_segment;
                if let (Some(v), Reference::Base) = (velocity, self.velocity_in) {
                    for _ in 0..frames {
                        base_from_segment = v * base_from_segment;
                    }
                }
                base_from_camera_now.inverse() * base_from_segment
            }
            _ => {
                let mut camera_from_segment = self.camera_from_segment;
                if let (Some(v), Reference::Camera) = (velocity, self.velocity_in) {
                    for _ in 0..frames {
                        camera_from_segment = v * camera_from_segment;
                    }
                }
                camera_from_segment
            }
        }
    }

    /// The predicted image footprint of the model in a frame with these intrinsics, grown by
    /// `roi_margin_px`; `None` when no model point is predicted in view.
    pub fn predicted_roi(
        &self,
        intrinsics: &Intrinsics,
        base_from_camera: Option<&Isometry3<f64>>,
    ) -> Option<PixelRect> {
        let rows = pose_rows_f32(&self.predict(base_from_camera));
        let k = KF32::from(intrinsics);
        let (mut u_min, mut v_min, mut u_max, mut v_max) = (u32::MAX, u32::MAX, 0u32, 0u32);
        for p in &self.model {
            if let Some(j) = project_to_index(transform(&rows, p), &k) {
                let (u, v) = ((j % k.width as usize) as u32, (j / k.width as usize) as u32);
                u_min = u_min.min(u);
                v_min = v_min.min(v);
                u_max = u_max.max(u);
                v_max = v_max.max(v);
            }
        }
        if u_min == u32::MAX {
            return None;
        }
        let m = self.params.roi_margin_px;
        let (u0, v0) = (u_min.saturating_sub(m), v_min.saturating_sub(m));
        let u1 = (u_max + m + 1).min(k.width);
        // Window normals need an organised cloud: at least two rows.
        let v1 = (v_max + m + 1).min(k.height).max((v0 + 2).min(k.height));
        Some(PixelRect { u0, v0, width: u1 - u0, height: v1 - v0 })
    }

    /// One live frame with normals computed only around the predicted footprint of the
    /// model (window normals are pixel-local, so they equal the full-frame ones there);
    /// a fraction of the cost of full-frame normals when only tracking needs them. The
    /// footprint's flat surfaces are then projected onto their local planes
    /// ([`TrackerParams::surface_smoothing`]), as [`Tracker::from_organized`] does the model's.
    pub fn update_with_roi_normals(
        &mut self,
        k: &dyn Kernels,
        target: &Cloud,
        intrinsics: &Intrinsics,
        base_from_camera: Option<&Isometry3<f64>>,
    ) -> Result<TrackUpdate, TrackingError> {
        validate_target(target, intrinsics)?;
        let n = target.points.len();
        if self.roi_normals.len() != n {
            self.roi_normals = vec![NAN3; n];
            self.roi_written = None;
        }
        let roi = if self.state == TrackState::Lost { None } else { self.predicted_roi(intrinsics, base_from_camera) };
        let mut normals = std::mem::take(&mut self.roi_normals);
        let w = target.width as usize;
        if let Some(old) = self.roi_written.take() {
            for v in old.v0..old.v0 + old.height {
                let row = v as usize * w;
                normals[row + old.u0 as usize..row + (old.u0 + old.width) as usize].fill(NAN3);
            }
        }
        let filled = roi.map(|r| -> Result<(PixelRect, PixelBox), TrackingError> {
            let b = PixelBox { u0: r.u0, v0: r.v0, width: r.width, height: r.height };
            normals_in_box(k, target, b, &self.params.normals, &mut normals)?;
            Ok((r, b))
        });
        let result = match filled {
            Some(Err(e)) => Err(e),
            Some(Ok((r, b))) => {
                self.roi_written = Some(r);
                if self.params.surface_smoothing.radius_px > 0 {
                    // The whole frame as measured (other associations read all of it), the
                    // footprint projected.
                    let mut smoothed =
                        std::mem::replace(&mut self.roi_cloud, Cloud { width: 0, height: 0, points: Vec::new() });
                    smoothed.width = target.width;
                    smoothed.height = target.height;
                    smoothed.points.clear();
                    smoothed.points.extend_from_slice(&target.points);
                    let smoothing = &self.params.surface_smoothing;
                    project_onto_local_planes(target, &normals, b, smoothing, &mut smoothed.points);
                    let result = self.update(k, &smoothed, &normals, intrinsics, base_from_camera);
                    self.roi_cloud = smoothed;
                    result
                } else {
                    self.update(k, target, &normals, intrinsics, base_from_camera)
                }
            }
            None => self.update(k, target, &normals, intrinsics, base_from_camera),
        };
        self.roi_normals = normals;
        result
    }

    /// One live frame: an organised cloud in the camera optical frame with one normal per
    /// point (NaN where unknown, e.g. from `normals_organized`), the intrinsics it was
    /// unprojected with, and optionally the camera's pose in the robot base. The cloud is
    /// registered as given (no surface smoothing).
    pub fn update(
        &mut self,
        k: &dyn Kernels,
        target: &Cloud,
        target_normals: &[Point3],
        intrinsics: &Intrinsics,
        base_from_camera: Option<&Isometry3<f64>>,
    ) -> Result<TrackUpdate, TrackingError> {
        validate_target(target, intrinsics)?;
        if target_normals.len() != target.points.len() {
            return Err(TrackingError::invalid(
                "target_normals",
                format!("{} normals for {} target points", target_normals.len(), target.points.len()),
            ));
        }
        if let Some(t) = base_from_camera
            && !isometry_is_finite(t)
        {
            return Err(TrackingError::invalid("base_from_camera", "transform is not finite"));
        }
        let sequence = self.sequence;
        self.sequence += 1;

        if self.state == TrackState::Lost {
            return Ok(self.held_update(sequence, base_from_camera, Quality::default(), 0, TrackState::Lost, {
                let why = self.lost_reason.as_deref().unwrap_or("track lost");
                format!("{why}; call reinitialize to resume")
            }));
        }

        if !target.points.iter().any(is_finite) {
            return Ok(self.fail(sequence, base_from_camera, Quality::default(), 0, "frame has no depth".to_string()));
        }
        let predicted = self.predict(base_from_camera);
        let icp_params = IcpParams {
            method: IcpMethod::PointToPlane,
            max_iterations: self.params.max_iterations,
            max_correspondence_distance_m: self.params.max_correspondence_distance_m,
            translation_epsilon_m: self.params.translation_epsilon_m,
            rotation_epsilon_rad: self.params.rotation_epsilon_rad,
            relative_rmse_epsilon: 0.0,
            // Below half the required overlap the fit cannot pass; stop early rather than let
            // a handful of pairs drag the pose around.
            min_correspondences: ((self.model.len() as f64 * self.params.min_fitness * 0.5).ceil() as u32).max(6),
            initial_target_from_source: predicted,
        };
        let mut window = None;
        let result = match self.params.association {
            TrackAssociation::ProjectiveWindow => {
                let Some(roi) = self.predicted_roi(intrinsics, base_from_camera) else {
                    return Ok(self.fail(
                        sequence,
                        base_from_camera,
                        Quality::default(),
                        0,
                        "part predicted out of view".into(),
                    ));
                };
                let w = WindowTarget {
                    cloud: target,
                    normals: target_normals,
                    k: KF32::from(intrinsics),
                    roi,
                    radius_px: self.params.window_radius_px as i64,
                    max_d2: self.params.max_correspondence_distance_m.powi(2),
                };
                let objective = self.objective();
                // Coarse to fine: most iterations on an even subsample of the model, then a
                // few on all of it from there.
                let n_coarse = self.params.coarse_model_points.max(1);
                let stride = if self.model.len() > 2 * n_coarse { self.model.len().div_ceil(n_coarse) } else { 1 };
                let mut start = icp_params;
                let mut coarse_iterations = 0;
                if stride > 1 {
                    let coarse: Vec<Point3> = self.model.iter().step_by(stride).copied().collect();
                    let coarse_normals: Vec<Point3> = self.model_normals.iter().step_by(stride).copied().collect();
                    let coarse_params = IcpParams {
                        min_correspondences: (icp_params.min_correspondences as usize / stride).max(6) as u32,
                        ..icp_params
                    };
                    let r = icp::run(&coarse, &coarse_params, |t, centre| {
                        Ok(window_sums(&coarse, &coarse_normals, &w, t, centre, &objective))
                    })?;
                    if r.stop_reason != StopReason::TooFewCorrespondences {
                        start.initial_target_from_source = r.target_from_source;
                        start.max_iterations = self.params.fine_iterations;
                        coarse_iterations = r.iterations;
                    }
                }
                let mut r = icp::run(&self.model, &start, |t, centre| {
                    Ok(window_sums(&self.model, &self.model_normals, &w, t, centre, &objective))
                })?;
                r.iterations += coarse_iterations;
                window = Some(w);
                r
            }
            TrackAssociation::Projective => {
                let icp_target = IcpTarget {
                    cloud: target,
                    normals: Some(target_normals),
                    association: Association::Projective(*intrinsics),
                };
                k.icp(&self.model, &icp_target, &icp_params)?
            }
            TrackAssociation::NearestNeighborInRoi => {
                let Some(roi) = self.predicted_roi(intrinsics, base_from_camera) else {
                    return Ok(self.fail(
                        sequence,
                        base_from_camera,
                        Quality::default(),
                        0,
                        "part predicted out of view".into(),
                    ));
                };
                let (local, local_normals) = crop_finite(target, target_normals, &roi);
                if local.len() < icp_params.min_correspondences as usize {
                    return Ok(self.fail(
                        sequence,
                        base_from_camera,
                        Quality::default(),
                        0,
                        "no depth where the part should be".into(),
                    ));
                }
                let local = Cloud::unorganized(local);
                let icp_target = IcpTarget {
                    cloud: &local,
                    normals: Some(&local_normals),
                    association: Association::NearestNeighbor,
                };
                let coarse = k.icp(&self.model, &icp_target, &icp_params)?;
                if self.params.refine_point_to_point_iterations == 0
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
                }
            }
        };
        // Renormalised: the prediction composes the pose with the last motion every frame,
        // and a quaternion's norm error grows geometrically under that.
        let mut camera_from_segment = result.target_from_source;
        camera_from_segment.rotation.renormalize();
        let mut quality = match &window {
            Some(w) => self.window_quality(&camera_from_segment, w),
            None => Quality {
                fitness: result.fitness,
                ..self.quality(&camera_from_segment, target, target_normals, intrinsics)
            },
        };
        quality.inlier_rmse_m = result.inlier_rmse_m;
        let iterations = result.iterations;

        let (step_translation_m, step_rotation_rad) = self.step(&camera_from_segment, base_from_camera);
        quality.step_translation_m = step_translation_m;
        quality.step_rotation_rad = step_rotation_rad;
        let frames = (self.failed_in_a_row + 1) as f64;
        let p = &self.params;
        let failure = if result.stop_reason == StopReason::TooFewCorrespondences {
            Some(format!("too few correspondences ({} of {} model points)", result.correspondences, self.model.len()))
        } else if !(quality.fitness >= p.min_fitness) {
            Some(format!(
                "fitness {:.2} < {:.2} ({:.0}% of the model occluded by nearer surfaces)",
                quality.fitness,
                p.min_fitness,
                quality.occluded_ratio * 100.0
            ))
        } else if !(quality.inlier_ratio >= p.min_inlier_ratio) {
            Some(format!("inlier ratio {:.2} < {:.2}", quality.inlier_ratio, p.min_inlier_ratio))
        } else if !(quality.inlier_rmse_m <= p.max_inlier_rmse_m) {
            Some(format!("inlier RMSE {:.4} m > {:.4} m", quality.inlier_rmse_m, p.max_inlier_rmse_m))
        } else if !(step_translation_m <= p.max_step_translation_m * frames) {
            Some(format!(
                "implausible jump: centroid moved {:.3} m in {frames} frame(s), limit {:.3} m per frame",
                step_translation_m, p.max_step_translation_m
            ))
        } else if !(step_rotation_rad <= p.max_step_rotation_rad * frames) {
            Some(format!(
                "implausible jump: turned {:.3} rad in {frames} frame(s), limit {:.3} rad per frame",
                step_rotation_rad, p.max_step_rotation_rad
            ))
        } else {
            None
        };
        if let Some(reason) = failure {
            return Ok(self.fail(sequence, base_from_camera, quality, iterations, reason));
        }
        self.accept(camera_from_segment, base_from_camera);
        Ok(TrackUpdate {
            sequence,
            camera_from_segment,
            base_from_segment: base_from_camera.map(|b| b * camera_from_segment),
            fitness: quality.fitness,
            inlier_ratio: quality.inlier_ratio,
            occluded_ratio: quality.occluded_ratio,
            inlier_rmse_m: quality.inlier_rmse_m,
            iterations,
            step_translation_m,
            step_rotation_rad,
            state: TrackState::Tracking,
            reason: None,
        })
    }

    /// Take a good frame's pose and learn the per-frame motion from it.
    fn accept(&mut self, camera_from_segment: Isometry3<f64>, base_from_camera: Option<&Isometry3<f64>>) {
        // A velocity over a gap of failed frames, or across a change of reference frame,
        // would be wrong by the gap; start again from zero instead.
        let contiguous = self.failed_in_a_row == 0 && self.sequence > 1;
        self.velocity = match (contiguous, self.base_from_camera, base_from_camera) {
            (true, Some(last), Some(now)) => {
                self.velocity_in = Reference::Base;
                Some((now * camera_from_segment) * (last * self.camera_from_segment).inverse())
            }
            (true, None, None) => {
                self.velocity_in = Reference::Camera;
                Some(camera_from_segment * self.camera_from_segment.inverse())
            }
            _ => None,
        };
        if let Some(v) = &mut self.velocity {
            v.rotation.renormalize();
        }
        self.camera_from_segment = camera_from_segment;
        self.base_from_camera = base_from_camera.copied();
        self.failed_in_a_row = 0;
        self.state = TrackState::Tracking;
    }

    /// Record a failed frame: `Degraded` within the grace, then `Lost` for good.
    fn fail(
        &mut self,
        sequence: u64,
        base_from_camera: Option<&Isometry3<f64>>,
        quality: Quality,
        iterations: u32,
        reason: String,
    ) -> TrackUpdate {
        self.failed_in_a_row += 1;
        let state = if self.failed_in_a_row > self.params.grace_frames {
            self.lost_reason =
                Some(format!("lost after {} failed frames in a row (last: {reason})", self.failed_in_a_row));
            TrackState::Lost
        } else {
            TrackState::Degraded
        };
        self.state = state;
        self.held_update(sequence, base_from_camera, quality, iterations, state, reason)
    }

    /// An update that reports the last accepted pose, re-expressed in this frame's camera
    /// when the camera's base pose is known (the part is assumed to have stayed put).
    fn held_update(
        &self,
        sequence: u64,
        base_from_camera: Option<&Isometry3<f64>>,
        quality: Quality,
        iterations: u32,
        state: TrackState,
        reason: String,
    ) -> TrackUpdate {
        let camera_from_segment = match (self.base_from_camera, base_from_camera) {
            (Some(last), Some(now)) => now.inverse() * last * self.camera_from_segment,
            _ => self.camera_from_segment,
        };
        TrackUpdate {
            sequence,
            camera_from_segment,
            base_from_segment: base_from_camera.map(|b| b * camera_from_segment),
            fitness: quality.fitness,
            inlier_ratio: quality.inlier_ratio,
            occluded_ratio: quality.occluded_ratio,
            inlier_rmse_m: quality.inlier_rmse_m,
            iterations,
            step_translation_m: quality.step_translation_m,
            step_rotation_rad: quality.step_rotation_rad,
            state,
            reason: Some(reason),
        }
    }

    /// Motion from the last accepted pose: centroid displacement and rotation angle, in the
    /// base frame when both poses have one (head motion is not part motion).
    fn step(&self, camera_from_segment: &Isometry3<f64>, base_from_camera: Option<&Isometry3<f64>>) -> (f64, f64) {
        let (from, to) = match (self.base_from_camera, base_from_camera) {
            (Some(last), Some(now)) => (last * self.camera_from_segment, now * camera_from_segment),
            _ => (self.camera_from_segment, *camera_from_segment),
        };
        let c = NPoint3::from(self.model_centroid);
        ((to * c - from * c).norm(), (to.rotation * from.rotation.inverse()).angle())
    }

    /// Pairs at the final pose, by the same projective lookup (and `f32` rounding) as the ICP
    /// kernels: tight inliers, and which unpaired points are hidden behind nearer surfaces.
    fn quality(
        &self,
        camera_from_segment: &Isometry3<f64>,
        target: &Cloud,
        target_normals: &[Point3],
        intrinsics: &Intrinsics,
    ) -> Quality {
        let rows = pose_rows_f32(camera_from_segment);
        let k = KF32::from(intrinsics);
        let max_d2 = self.params.max_correspondence_distance_m.powi(2);
        let (mut paired, mut tight, mut occluded) = (0usize, 0usize, 0usize);
        for p in &self.model {
            let m = transform(&rows, p);
            let Some(j) = project_to_index(m, &k) else { continue };
            let q = target.points[j];
            if !is_finite(&q) {
                continue;
            }
            let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= max_d2 {
                let n = target_normals[j];
                if is_finite(&n) {
                    paired += 1;
                    if (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]).abs() <= self.params.inlier_distance_m {
                        tight += 1;
                    }
                }
            } else if q[2] < m[2] {
                occluded += 1;
            }
        }
        let n = self.model.len() as f64;
        Quality {
            inlier_ratio: if paired > 0 { tight as f64 / paired as f64 } else { 0.0 },
            occluded_ratio: occluded as f64 / n,
            ..Quality::default()
        }
    }
}

impl Tracker {
    fn objective(&self) -> Objective {
        let a = self.params.max_normal_angle_rad;
        Objective {
            tangential_weight: self.params.tangential_weight,
            huber_m: self.params.huber_m,
            min_normal_cos: a.cos(),
            max_facing_cos: -MAX_INCIDENCE_RAD.cos(),
        }
    }

    /// Tight inliers and occlusion at the final pose, by the window association itself.
    fn window_quality(&self, camera_from_segment: &Isometry3<f64>, target: &WindowTarget<'_>) -> Quality {
        let rows = pose_rows_f32(camera_from_segment);
        let tol = self.params.inlier_distance_m;
        let objective = self.objective();
        // [near, paired, tight, occluded]: near counts a partner within the correspondence
        // distance whatever its normal (overlap); paired also agrees in normal and facing.
        let [near, paired, tight, occluded] = self
            .model
            .par_chunks(256)
            .zip(self.model_normals.par_chunks(256))
            .map(|(chunk, normals)| {
                let mut c = [0usize; 4];
                for (p, nm) in chunk.iter().zip(normals) {
                    let m = transform(&rows, p);
                    match target.partner(m) {
                        Ok(_) => c[0] += 1,
                        Err(NoPartner::Far { nearer: true }) => c[3] += 1,
                        Err(_) => {}
                    }
                    if let Ok(Partner { q, n }) = target.pair(m, rotate(&rows, nm), &objective) {
                        c[1] += 1;
                        let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
                        if (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]).abs() <= tol {
                            c[2] += 1;
                        }
                    }
                }
                c
            })
            .reduce(|| [0; 4], |a, b| [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]);
        Quality {
            fitness: near as f64 / self.model.len() as f64,
            inlier_ratio: if paired > 0 { tight as f64 / paired as f64 } else { 0.0 },
            occluded_ratio: occluded as f64 / self.model.len() as f64,
            ..Quality::default()
        }
    }
}

/// The organised live frame as the window association sees it: positions, normals, the
/// pixel grid and the region where partners may be taken.
struct WindowTarget<'a> {
    cloud: &'a Cloud,
    normals: &'a [Point3],
    k: KF32,
    roi: PixelRect,
    radius_px: i64,
    max_d2: f32,
}

/// The partner of one model point: the target point and its normal, in the camera frame.
struct Partner {
    q: Point3,
    n: Point3,
}

/// Why a model point has no partner.
enum NoPartner {
    /// Nothing with a normal in the window within the correspondence distance; `nearer`
    /// when the pixel it projects to shows a surface in front of it (occlusion).
    Far { nearer: bool },
    /// Projects outside the region (or behind the camera).
    Outside,
    /// The model point's surface faces away from the camera at this pose.
    BackFacing,
    /// The nearest point's surface is not the model point's (normals disagree).
    Incompatible,
}

impl WindowTarget<'_> {
    /// The partner of the model point `m` with normal `nm` (both in the camera frame), or why
    /// it has none.
    #[inline]
    fn pair(&self, m: Point3, nm: Point3, objective: &Objective) -> Result<Partner, NoPartner> {
        let facing = if is_finite(&nm) {
            let l = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            (nm[0] * m[0] + nm[1] * m[1] + nm[2] * m[2]) / l
        } else {
            -1.0
        };
        if facing > objective.max_facing_cos {
            return Err(NoPartner::BackFacing);
        }
        let partner = self.partner(m)?;
        if is_finite(&nm) {
            let n = partner.n;
            if nm[0] * n[0] + nm[1] * n[1] + nm[2] * n[2] < objective.min_normal_cos {
                return Err(NoPartner::Incompatible);
            }
        }
        Ok(partner)
    }

    /// Nearest target point (3D distance) among the pixels within `radius_px` of where `m`
    /// projects: the pixel grid is the spatial index, and near convergence the true nearest
    /// neighbour lies within a few pixels of the projection.
    #[inline]
    fn partner(&self, m: Point3) -> Result<Partner, NoPartner> {
        if !(m[2] > 0.0) {
            return Err(NoPartner::Outside);
        }
        let u = (self.k.fx * m[0] / m[2] + self.k.cx + 0.5).floor();
        let v = (self.k.fy * m[1] / m[2] + self.k.cy + 0.5).floor();
        let (r0, c0) = (self.roi.v0 as f32, self.roi.u0 as f32);
        let (r1, c1) = ((self.roi.v0 + self.roi.height) as f32, (self.roi.u0 + self.roi.width) as f32);
        let rad = self.radius_px as f32;
        if !(u >= c0 - rad && u < c1 + rad && v >= r0 - rad && v < r1 + rad) {
            return Err(NoPartner::Outside);
        }
        let (u, v) = (u as i64, v as i64);
        let w = self.cloud.width as i64;
        let (ulo, uhi) = ((u - self.radius_px).max(self.roi.u0 as i64), (u + self.radius_px).min(c1 as i64 - 1));
        let (vlo, vhi) = ((v - self.radius_px).max(self.roi.v0 as i64), (v + self.radius_px).min(r1 as i64 - 1));
        let mut best = (f32::INFINITY, 0usize);
        for vv in vlo..=vhi {
            let row = (vv * w) as usize;
            for uu in ulo..=uhi {
                let j = row + uu as usize;
                let q = self.cloud.points[j];
                let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                // NaN compares false: pixels without depth never win.
                if d2 < best.0 && is_finite(&self.normals[j]) {
                    best = (d2, j);
                }
            }
        }
        if best.0 <= self.max_d2 {
            return Ok(Partner { q: self.cloud.points[best.1], n: self.normals[best.1] });
        }
        let nearer = (0..self.cloud.width as i64).contains(&u)
            && (0..self.cloud.height as i64).contains(&v)
            && self.cloud.points[(v * w + u) as usize][2] < m[2];
        Err(NoPartner::Far { nearer })
    }
}

/// The per-pair weighting of the tracker's objective.
#[derive(Debug, Clone, Copy)]
struct Objective {
    /// Weight of the tangential (in-plane) point-to-point residual against the
    /// point-to-plane one.
    tangential_weight: f64,
    /// Huber threshold of the point-to-plane residual, metres.
    huber_m: f64,
    /// Least cosine between model and target normal of a pair.
    min_normal_cos: f32,
    /// Model points with `normal · view_ray` above this face away (the ray points from the
    /// camera to the point, so face-on is -1).
    max_facing_cos: f32,
}

/// Rotate a normal by the rotation part of a row-major 3x4 pose.
#[inline]
fn rotate(r: &[[f32; 4]; 3], n: &Point3) -> Point3 {
    [
        r[0][0] * n[0] + r[0][1] * n[1] + r[0][2] * n[2],
        r[1][0] * n[0] + r[1][1] * n[1] + r[1][2] * n[2],
        r[2][0] * n[0] + r[2][1] * n[1] + r[2][2] * n[2],
    ]
}

#[inline]
fn huber_weight(r: f64, delta: f64) -> f64 {
    let a = r.abs();
    if a <= delta { 1.0 } else { delta / a }
}

/// Add `w * (j·x + r)^2` with `j = [p x n, n]` to the normal equations, the convention of
/// `IcpSums::add_pair` (the step applies on the left, about the centre).
#[inline]
fn add_row(s: &mut IcpSums, p: [f64; 3], n: [f64; 3], r: f64, w: f64) {
    let j = [p[1] * n[2] - p[2] * n[1], p[2] * n[0] - p[0] * n[2], p[0] * n[1] - p[1] * n[0], n[0], n[1], n[2]];
    let mut k = 0;
    for (a, ja) in j.iter().enumerate() {
        let wa = w * ja;
        for jb in &j[a..] {
            s.ata[k] += wa * jb;
            k += 1;
        }
        s.atb[a] -= wa * r;
    }
}

/// Two unit vectors spanning the plane normal to the unit `n`.
#[inline]
fn tangent_basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // Cross with the axis least aligned with n: never degenerate.
    let a = if n[0].abs() < 0.6 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let t1 = [n[1] * a[2] - n[2] * a[1], n[2] * a[0] - n[0] * a[2], n[0] * a[1] - n[1] * a[0]];
    let l = (t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2]).sqrt();
    let t1 = [t1[0] / l, t1[1] / l, t1[2] / l];
    let t2 = [n[1] * t1[2] - n[2] * t1[1], n[2] * t1[0] - n[0] * t1[2], n[0] * t1[1] - n[1] * t1[0]];
    (t1, t2)
}

/// Normal-equation sums of the objective over the model at `target_from_model`, coordinates
/// relative to `centre` (what `surrogate_compute::icp::run` asks of a reduction).
fn window_sums(
    model: &[Point3],
    model_normals: &[Point3],
    target: &WindowTarget<'_>,
    target_from_model: &Isometry3<f64>,
    centre: &Vector3<f64>,
    objective: &Objective,
) -> IcpSums {
    let rows = pose_rows_f32(target_from_model);
    model
        .par_chunks(256)
        .zip(model_normals.par_chunks(256))
        .map(|(chunk, normals)| {
            let mut s = IcpSums::default();
            for (p, nm) in chunk.iter().zip(normals) {
                let m = transform(&rows, p);
                let Ok(Partner { q, n }) = target.pair(m, rotate(&rows, nm), objective) else { continue };
                let pr = [m[0] as f64 - centre.x, m[1] as f64 - centre.y, m[2] as f64 - centre.z];
                let d = [(m[0] - q[0]) as f64, (m[1] - q[1]) as f64, (m[2] - q[2]) as f64];
                let n = [n[0] as f64, n[1] as f64, n[2] as f64];
                s.count += 1;
                s.sse += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let rn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
                add_row(&mut s, pr, n, rn, huber_weight(rn, objective.huber_m));
                if objective.tangential_weight > 0.0 {
                    let (t1, t2) = tangent_basis(n);
                    for t in [t1, t2] {
                        let rt = d[0] * t[0] + d[1] * t[1] + d[2] * t[2];
                        add_row(&mut s, pr, t, rt, objective.tangential_weight);
                    }
                }
            }
            s
        })
        .reduce(IcpSums::default, |mut a, b| {
            a.merge(&b);
            a
        })
}

/// Per-frame fit figures gathered before the state is decided.
#[derive(Debug, Clone, Copy, Default)]
struct Quality {
    fitness: f64,
    inlier_ratio: f64,
    occluded_ratio: f64,
    inlier_rmse_m: f64,
    step_translation_m: f64,
    step_rotation_rad: f64,
}

fn validate_target(target: &Cloud, intrinsics: &Intrinsics) -> Result<(), TrackingError> {
    intrinsics.validate()?;
    target.validate("target")?;
    if !target.is_organized() || target.width != intrinsics.width || target.height != intrinsics.height {
        return Err(TrackingError::invalid(
            "target",
            format!(
                "projective association needs an organised {}x{} cloud, got {}x{}",
                intrinsics.width, intrinsics.height, target.width, target.height
            ),
        ));
    }
    Ok(())
}

/// The points of `roi` that have a position and a normal, with their normals.
fn crop_finite(target: &Cloud, normals: &[Point3], roi: &PixelRect) -> (Vec<Point3>, Vec<Point3>) {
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

fn isometry_is_finite(t: &Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite()) && t.rotation.coords.iter().all(|v| v.is_finite())
}
