//! The virtual Kinect: pinhole intrinsics, the PR2 head mount and the depth error model.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::error::{SimError, finite, positive};

pub use surrogate_types::Intrinsics;

/// Rejects intrinsics the renderer cannot use: empty or huge images, non-finite or
/// non-positive focal lengths, a non-finite principal point.
pub fn check_intrinsics(k: &Intrinsics) -> Result<(), SimError> {
    if k.width == 0 || k.width > 8192 {
        return Err(SimError::invalid("intrinsics.width", format!("{} not in 1..=8192", k.width)));
    }
    if k.height == 0 || k.height > 8192 {
        return Err(SimError::invalid("intrinsics.height", format!("{} not in 1..=8192", k.height)));
    }
    positive("intrinsics.fx", k.fx)?;
    positive("intrinsics.fy", k.fy)?;
    finite("intrinsics.cx", k.cx)?;
    finite("intrinsics.cy", k.cy)?;
    Ok(())
}

/// Kinect v1 depth error model. Every effect can be switched off on its own (see each field).
///
/// Order of application per pixel: range gate and dropouts on the true depth, then axial noise,
/// disparity quantisation and whole-millimetre reporting.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModel {
    /// Axial (along z) noise standard deviation at 1 m, metres; grows as z^2. 0 = off.
    /// Kinect v1: about 1.4 mm at 1 m (Nguyen, Izadi & Lovell 2012; Khoshelham & Elberink 2012).
    pub axial_sigma_at_1m_m: f64,
    /// Coefficient of Nguyen's incidence-angle term, metres: sigma += c / sqrt(z) *
    /// theta^2 / (pi/2 - theta)^2 with theta the angle between ray and surface normal. 0 = off.
    pub angular_sigma_m: f64,
    /// Projector-to-camera baseline along the camera +x axis, metres (signed). Drives the
    /// disparity quantisation and the projector shadows. Kinect v1: 0.075 m.
    pub baseline_m: f64,
    /// Disparity quantisation step, pixels: d = fx * b / z is rounded to this step. 0 = off.
    /// Kinect v1: 1/8 px.
    pub disparity_step_px: f64,
    /// Report depth in whole millimetres, as OpenNI does: depth_m = (mm as f64 / 1000.0) as f32.
    pub quantize_mm: bool,
    /// No depth nearer than this, metres (0 = off). Kinect v1: about 0.5 m.
    pub min_range_m: f64,
    /// No depth farther than this, metres (infinity = off). Kinect v1: about 4 m.
    pub max_range_m: f64,
    /// Incidence angle (ray to surface normal) where dropouts start, radians.
    pub grazing_start_rad: f64,
    /// Incidence angle where every pixel drops out, radians; between start and this the
    /// dropout probability ramps linearly. Set both >= pi/2 to switch off.
    pub grazing_end_rad: f64,
    /// Drop pixels that the IR projector cannot see (the shadow beside near edges).
    pub projector_shadows: bool,
    /// Half width, in pixels, of the band around depth discontinuities where pixels may drop
    /// out (the driver's flying-pixel removal). 0 = off.
    pub edge_band_px: u32,
    /// A discontinuity is a depth jump within the band larger than this fraction of the depth.
    pub edge_jump_ratio: f64,
    /// Probability that a pixel in the discontinuity band drops out.
    pub edge_dropout_prob: f64,
    /// Standard deviation of the colour noise, in 8-bit levels. 0 = off.
    pub color_sigma: f64,
}

impl NoiseModel {
    /// A Kinect v1 (structured light, OpenNI registered depth) as the literature describes it.
    pub fn kinect() -> Self {
        NoiseModel {
            axial_sigma_at_1m_m: 0.0014,
            angular_sigma_m: 0.0001,
            baseline_m: 0.075,
            disparity_step_px: 0.125,
            quantize_mm: true,
            min_range_m: 0.5,
            max_range_m: 4.0,
            grazing_start_rad: 70f64.to_radians(),
            grazing_end_rad: 82f64.to_radians(),
            projector_shadows: true,
            edge_band_px: 1,
            edge_jump_ratio: 0.03,
            edge_dropout_prob: 0.5,
            color_sigma: 2.0,
        }
    }

    /// Exact geometry: depth is the true ray-hit z (as f32) wherever a surface is hit, no range
    /// limits, no dropouts, no colour noise.
    pub fn off() -> Self {
        NoiseModel {
            axial_sigma_at_1m_m: 0.0,
            angular_sigma_m: 0.0,
            baseline_m: 0.075,
            disparity_step_px: 0.0,
            quantize_mm: false,
            min_range_m: 0.0,
            max_range_m: f64::INFINITY,
            grazing_start_rad: FRAC_PI_2,
            grazing_end_rad: FRAC_PI_2,
            projector_shadows: false,
            edge_band_px: 0,
            edge_jump_ratio: 0.03,
            edge_dropout_prob: 0.0,
            color_sigma: 0.0,
        }
    }

    /// Standard deviation of the axial noise at depth `z_m` and incidence angle `theta_rad`.
    pub fn depth_sigma_m(&self, z_m: f64, theta_rad: f64) -> f64 {
        let mut sigma = self.axial_sigma_at_1m_m * z_m * z_m;
        if self.angular_sigma_m > 0.0 {
            // Capped short of pi/2 where the term diverges; such pixels are dropped anyway.
            let theta = theta_rad.clamp(0.0, 85f64.to_radians());
            let g = theta / (FRAC_PI_2 - theta);
            sigma += self.angular_sigma_m / z_m.sqrt() * g * g;
        }
        sigma
    }

    /// Depth step of the disparity quantisation at `z_m`, metres (0 when quantisation is off).
    pub fn depth_step_m(&self, z_m: f64, fx: f64) -> f64 {
        if self.disparity_step_px > 0.0 && self.baseline_m != 0.0 {
            z_m * z_m * self.disparity_step_px / (fx * self.baseline_m.abs())
        } else {
            0.0
        }
    }

    /// Rejects non-finite values, negative sigmas, probabilities outside [0, 1] and an empty range.
    pub fn validate(&self) -> Result<(), SimError> {
        let non_negative = |field: &str, v: f64| -> Result<(), SimError> {
            finite(field, v)?;
            if v < 0.0 {
                return Err(SimError::invalid(field, format!("{v} must be >= 0")));
            }
            Ok(())
        };
        non_negative("noise.axial_sigma_at_1m_m", self.axial_sigma_at_1m_m)?;
        non_negative("noise.angular_sigma_m", self.angular_sigma_m)?;
        finite("noise.baseline_m", self.baseline_m)?;
        non_negative("noise.disparity_step_px", self.disparity_step_px)?;
        if self.disparity_step_px > 0.0 && self.baseline_m == 0.0 {
            return Err(SimError::invalid("noise.baseline_m", "disparity quantisation needs a non-zero baseline"));
        }
        non_negative("noise.min_range_m", self.min_range_m)?;
        if self.max_range_m.is_nan() || self.max_range_m <= self.min_range_m {
            return Err(SimError::invalid("noise.max_range_m", format!("{} must be > min_range_m", self.max_range_m)));
        }
        non_negative("noise.grazing_start_rad", self.grazing_start_rad)?;
        non_negative("noise.grazing_end_rad", self.grazing_end_rad)?;
        if self.grazing_end_rad < self.grazing_start_rad {
            return Err(SimError::invalid("noise.grazing_end_rad", "must be >= grazing_start_rad"));
        }
        non_negative("noise.edge_jump_ratio", self.edge_jump_ratio)?;
        if !(0.0..=1.0).contains(&self.edge_dropout_prob) {
            return Err(SimError::invalid(
                "noise.edge_dropout_prob",
                format!("{} not in [0, 1]", self.edge_dropout_prob),
            ));
        }
        if self.edge_band_px > 16 {
            return Err(SimError::invalid("noise.edge_band_px", format!("{} > 16", self.edge_band_px)));
        }
        non_negative("noise.color_sigma", self.color_sigma)?;
        Ok(())
    }
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel::kinect()
    }
}

/// The PR2 head joints that place the Kinect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadPose {
    /// Torso lift, metres (PR2: 0 to 0.31).
    pub torso_lift_m: f64,
    /// Head pan about base z, radians (positive turns left).
    pub head_pan_rad: f64,
    /// Head tilt, radians (positive looks down).
    pub head_tilt_rad: f64,
}

impl HeadPose {
    /// The pose the default busy box is laid out for.
    pub const DEFAULT: HeadPose = HeadPose { torso_lift_m: 0.15, head_pan_rad: 0.0, head_tilt_rad: 0.72 };

    /// The pose [`crate::BusyBoxParams::right_arm_reach`] is laid out for: torso raised for the
    /// right arm's reach, head turned and tilted so every mechanism stays in view.
    pub const RIGHT_ARM_REACH: HeadPose = HeadPose { torso_lift_m: 0.3, head_pan_rad: 0.0, head_tilt_rad: 0.9 };

    /// Rejects non-finite values and values outside the PR2's joint limits.
    pub fn validate(&self) -> Result<(), SimError> {
        let check = |field: &str, v: f64, lo: f64, hi: f64| -> Result<(), SimError> {
            finite(field, v)?;
            if !(lo..=hi).contains(&v) {
                return Err(SimError::invalid(field, format!("{v} outside the PR2 limits [{lo}, {hi}]")));
            }
            Ok(())
        };
        check("head.torso_lift_m", self.torso_lift_m, 0.0, 0.33)?;
        check("head.head_pan_rad", self.head_pan_rad, -3.007, 3.007)?;
        check("head.head_tilt_rad", self.head_tilt_rad, -0.471, 1.396)?;
        Ok(())
    }
}

impl Default for HeadPose {
    fn default() -> Self {
        HeadPose::DEFAULT
    }
}

fn tr(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
}

/// `base_link` from the Kinect RGB optical frame (+x right, +y down, +z forward), following the
/// PR2 URDF chain through torso lift, head pan and head tilt.
pub fn pr2_base_from_kinect_optical(head: HeadPose) -> Isometry3<f64> {
    let base_from_torso = tr(-0.05, 0.0, 0.739675 + head.torso_lift_m);
    let torso_from_pan =
        tr(-0.01707, 0.0, 0.38145) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), head.head_pan_rad);
    let pan_from_tilt = tr(0.068, 0.0, 0.0) * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), head.head_tilt_rad);
    let tilt_from_plate = tr(0.0232, 0.0, 0.0645);
    let plate_from_mount = tr(-0.138, 0.0, 0.091);
    let mount_from_ir = tr(-0.032267, 0.0125, 0.136453);
    let ir_from_rgb = tr(0.0, -0.03, 0.0);
    let rgb_from_optical =
        Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(-FRAC_PI_2, 0.0, -FRAC_PI_2));
    base_from_torso
        * torso_from_pan
        * pan_from_tilt
        * tilt_from_plate
        * plate_from_mount
        * mount_from_ir
        * ir_from_rgb
        * rgb_from_optical
}

/// A Kinect v1 placed in the robot's `base_link` frame.
#[derive(Debug, Clone)]
pub struct VirtualKinect {
    pub intrinsics: Intrinsics,
    /// p_in_base = base_from_camera * p_in_camera, camera = RGB optical frame.
    pub base_from_camera: Isometry3<f64>,
    pub noise: NoiseModel,
}

impl VirtualKinect {
    /// Validates intrinsics, pose and noise model.
    pub fn new(intrinsics: Intrinsics, base_from_camera: Isometry3<f64>, noise: NoiseModel) -> Result<Self, SimError> {
        check_intrinsics(&intrinsics)?;
        let t = base_from_camera.translation.vector;
        let q = base_from_camera.rotation.coords;
        if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return Err(SimError::invalid("base_from_camera", "non-finite pose"));
        }
        noise.validate()?;
        Ok(VirtualKinect { intrinsics, base_from_camera, noise })
    }

    /// PR2 head mount looking at the default busy box.
    pub fn pr2_head(head: HeadPose, intrinsics: Intrinsics, noise: NoiseModel) -> Result<Self, SimError> {
        head.validate()?;
        VirtualKinect::new(intrinsics, pr2_base_from_kinect_optical(head), noise)
    }

    /// The camera the default busy box is laid out for: [`HeadPose::DEFAULT`], Kinect
    /// intrinsics, [`NoiseModel::kinect`].
    pub fn default_pr2() -> Self {
        VirtualKinect {
            intrinsics: Intrinsics::KINECT_640X480,
            base_from_camera: pr2_base_from_kinect_optical(HeadPose::DEFAULT),
            noise: NoiseModel::kinect(),
        }
    }
}

impl Default for VirtualKinect {
    fn default() -> Self {
        VirtualKinect::default_pr2()
    }
}
