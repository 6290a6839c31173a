//! Following a selected segment through live frames by ICP (docs/design.md, ICP tracking).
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

mod nearest_neighbor_in_roi;
mod params;
mod projective;
mod projective_window;
mod quality;

pub use params::{Prediction, TrackAssociation, TrackerParams};

use nalgebra::{Isometry3, Point3 as NPoint3, Vector3};
use surrogate_compute::cpu::{KF32, project_to_index, transform};
use surrogate_compute::icp::{IcpMethod, IcpParams, pose_rows_f32};
use surrogate_compute::normals::NAN3;
use surrogate_compute::types::{is_finite, validate_points};
use surrogate_compute::voxel::{centroids_by, voxel_of};
use surrogate_compute::{Cloud, CloudPoint, ComputeError, Intrinsics, Kernels};

use crate::surface_smoothing::project_onto_local_planes;
use crate::window_normals::{PixelBox, normals_in_box};
use quality::Quality;

/// Neighbours of the model's k-nearest-neighbour normals: about a 4 mm radius at the
/// Kinect's 2 mm pixel pitch, local enough for the lever's 20 mm knob.
const MODEL_NORMAL_NEIGHBOURS: usize = 12;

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

impl TrackUpdate {
    /// The one place a frame's figures become its answer, accepted or held, so the two
    /// cannot drift apart in what they report.
    fn from_quality(
        sequence: u64,
        camera_from_segment: Isometry3<f64>,
        base_from_camera: Option<&Isometry3<f64>>,
        quality: Quality,
        iterations: u32,
        state: TrackState,
        reason: Option<String>,
    ) -> Self {
        Self {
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
            reason,
        }
    }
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
    model: Vec<CloudPoint>,
    model_centroid: Vector3<f64>,
    /// Unit normal of each model point (k-nearest-neighbour PCA, facing the first camera).
    model_normals: Vec<CloudPoint>,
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
    roi_normals: Vec<CloudPoint>,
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
    pub fn new(model_points: &[CloudPoint], params: TrackerParams) -> Result<Self, TrackingError> {
        params.validate()?;
        if model_points.is_empty() {
            return Err(TrackingError::invalid("model_points", "the segment has no points"));
        }
        validate_points(model_points, "model_points", true)?;
        let finite: Vec<CloudPoint> = model_points.iter().copied().filter(is_finite).collect();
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
            let points: Vec<CloudPoint> = indices.iter().map(|&i| cloud.points[i as usize]).collect();
            return Self::new(&points, params);
        };
        // Normals a neighbourhood beyond the segment, so that its border pixels are judged
        // like the live frame's.
        let grown = segment.grown(s.radius_px, cloud.width, cloud.height);
        let mut normals = vec![NAN3; cloud.points.len()];
        normals_in_box(k, cloud, grown, &params.normals, &mut normals)?;
        let mut projected = vec![NAN3; cloud.points.len()];
        project_onto_local_planes(cloud, &normals, segment, s, &mut projected);
        let points: Vec<CloudPoint> = indices.iter().map(|&i| projected[i as usize]).collect();
        Self::new(&points, params)
    }

    pub fn state(&self) -> TrackState {
        self.state
    }

    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// The downsampled model actually registered, in the model frame.
    pub fn model_points(&self) -> &[CloudPoint] {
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
        target_normals: &[CloudPoint],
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
        let registered = match self.params.association {
            TrackAssociation::ProjectiveWindow => {
                self.register_window(target, target_normals, intrinsics, base_from_camera, icp_params)?.map(|(r, w)| {
                    window = Some(w);
                    r
                })
            }
            TrackAssociation::Projective => {
                Ok(self.register_projective(k, target, target_normals, intrinsics, icp_params)?)
            }
            TrackAssociation::NearestNeighborInRoi => self.register_nearest_neighbor_in_roi(
                k,
                target,
                target_normals,
                intrinsics,
                base_from_camera,
                icp_params,
            )?,
        };
        let result = match registered {
            Ok(result) => result,
            Err(reason) => return Ok(self.fail(sequence, base_from_camera, Quality::default(), 0, reason)),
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
        let failure = self.failure(&result, &quality);
        if let Some(reason) = failure {
            return Ok(self.fail(sequence, base_from_camera, quality, iterations, reason));
        }
        self.accept(camera_from_segment, base_from_camera);
        Ok(TrackUpdate::from_quality(
            sequence,
            camera_from_segment,
            base_from_camera,
            quality,
            iterations,
            TrackState::Tracking,
            None,
        ))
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
        TrackUpdate::from_quality(
            sequence,
            camera_from_segment,
            base_from_camera,
            quality,
            iterations,
            state,
            Some(reason),
        )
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
}

fn validate_target(target: &Cloud, intrinsics: &Intrinsics) -> Result<(), TrackingError> {
    surrogate_compute::check_intrinsics(intrinsics)?;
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

fn isometry_is_finite(t: &Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite()) && t.rotation.coords.iter().all(|v| v.is_finite())
}
