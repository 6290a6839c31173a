//! Affordance trajectories: the tool path a confirmed affordance asks for, turned into a
//! continuous joint path by IK seeded from the previous point.
//!
//! Revolute: an arc about the axis through the grasp point, starting in the force direction
//! (the rotation sign is the one whose initial tangent agrees with the force), for the
//! requested angle; the tool turns with the part (a rigid grasp). Prismatic: a straight line
//! along the axis (signed to agree with the force) for the requested distance, orientation
//! held. Each step is solved from the previous configuration only (no random restarts, which
//! could jump to another IK branch) and accepted if it stays within `max_joint_jump` of it and
//! is valid; the path stops at the first step that fails, and the reachable fraction of the
//! requested motion is reported.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::collision::CollisionChecker;
use crate::error::{PlannerError, Result};
use crate::ik::{IkOptions, IkSolver};

/// The motion a mechanism allows.
#[derive(Debug, Clone, PartialEq)]
pub enum AffordanceMotion {
    Revolute { axis_origin_in_base: Point3<f64>, axis_in_base: Unit<Vector3<f64>>, angle_rad: f64 },
    Prismatic { axis_in_base: Unit<Vector3<f64>>, distance_m: f64 },
}

/// Settings of the conversion.
#[derive(Debug, Clone, PartialEq)]
pub struct AffordanceOptions {
    /// Step between tool waypoints: radians (revolute) or metres (prismatic).
    pub angle_step_rad: f64,
    pub distance_step_m: f64,
    /// Largest joint change between consecutive waypoints, rad or m.
    pub max_joint_jump: f64,
}

impl Default for AffordanceOptions {
    fn default() -> Self {
        AffordanceOptions { angle_step_rad: 1f64.to_radians(), distance_step_m: 0.005, max_joint_jump: 0.25 }
    }
}

/// The joint path of an affordance motion.
#[derive(Debug, Clone, PartialEq)]
pub struct AffordancePath {
    /// Joint waypoints; the first is the grasp configuration.
    pub waypoints: Vec<Vec<f64>>,
    /// Tool poses of the waypoints.
    pub base_from_tool: Vec<Isometry3<f64>>,
    /// Fraction of the requested motion that is reachable, in [0, 1].
    pub reachable_fraction: f64,
    /// Motion achieved: radians or metres, signed as commanded (>= 0).
    pub achieved: f64,
    /// Why the path ends early (empty when complete).
    pub stop_reason: String,
    /// +1 or -1: direction about or along the axis that agrees with the force.
    pub direction: f64,
}

/// The tool poses of the motion, from the grasp, `steps + 1` of them, and the direction sign.
pub fn tool_path(
    base_from_grasp: &Isometry3<f64>,
    force_in_base: &Vector3<f64>,
    motion: &AffordanceMotion,
    options: &AffordanceOptions,
) -> Result<(Vec<Isometry3<f64>>, f64)> {
    let f = force_in_base;
    if !f.iter().all(|v| v.is_finite()) || f.norm() < 1e-9 {
        return Err(PlannerError::invalid("force_direction", "must be a finite non-zero vector"));
    }
    let p0 = Point3::from(base_from_grasp.translation.vector);
    match motion {
        AffordanceMotion::Revolute { axis_origin_in_base, axis_in_base, angle_rad } => {
            if !(angle_rad.is_finite() && *angle_rad > 0.0 && *angle_rad <= 2.0 * std::f64::consts::PI) {
                return Err(PlannerError::invalid("revolute.angle_rad", format!("{angle_rad} not in (0, 2 pi]")));
            }
            let r = p0 - axis_origin_in_base;
            let tangent = axis_in_base.cross(&r);
            if tangent.norm() < 1e-3 {
                return Err(PlannerError::invalid("grasp", "the grasp point lies on the rotation axis"));
            }
            let dir = if tangent.dot(f) >= 0.0 { 1.0 } else { -1.0 };
            if tangent.normalize().dot(&f.normalize()).abs() < 0.1 {
                return Err(PlannerError::invalid(
                    "force_direction",
                    "is (nearly) perpendicular to the arc: it does not say which way to turn",
                ));
            }
            let steps = (angle_rad / options.angle_step_rad.max(1e-4)).ceil().max(1.0) as usize;
            let poses = (0..=steps)
                .map(|k| {
                    let th = dir * angle_rad * k as f64 / steps as f64;
                    let rot = UnitQuaternion::from_axis_angle(axis_in_base, th);
                    let about = Translation3::from(axis_origin_in_base.coords)
                        * rot
                        * Translation3::from(-axis_origin_in_base.coords);
                    about * base_from_grasp
                })
                .collect();
            Ok((poses, dir))
        }
        AffordanceMotion::Prismatic { axis_in_base, distance_m } => {
            if !(distance_m.is_finite() && *distance_m > 0.0 && *distance_m <= 2.0) {
                return Err(PlannerError::invalid("prismatic.distance_m", format!("{distance_m} not in (0, 2] m")));
            }
            if axis_in_base.dot(&f.normalize()).abs() < 0.1 {
                return Err(PlannerError::invalid(
                    "force_direction",
                    "is (nearly) perpendicular to the axis: it does not say which way to move",
                ));
            }
            let dir = if axis_in_base.dot(f) >= 0.0 { 1.0 } else { -1.0 };
            let steps = (distance_m / options.distance_step_m.max(1e-4)).ceil().max(1.0) as usize;
            let poses = (0..=steps)
                .map(|k| {
                    let d = axis_in_base.into_inner() * (dir * distance_m * k as f64 / steps as f64);
                    Translation3::from(d) * base_from_grasp
                })
                .collect();
            Ok((poses, dir))
        }
    }
}

/// The joint path of `motion` from the grasp configuration `q_grasp`.
pub fn affordance_path(
    ik: &mut IkSolver,
    checker: Option<&CollisionChecker>,
    q_grasp: &[f64],
    base_from_grasp: &Isometry3<f64>,
    force_in_base: &Vector3<f64>,
    motion: &AffordanceMotion,
    options: &AffordanceOptions,
) -> Result<AffordancePath> {
    ik.chain().check_config("grasp_configuration", q_grasp)?;
    let (poses, direction) = tool_path(base_from_grasp, force_in_base, motion, options)?;
    let total = match motion {
        AffordanceMotion::Revolute { angle_rad, .. } => *angle_rad,
        AffordanceMotion::Prismatic { distance_m, .. } => *distance_m,
    };
    let ik_options = IkOptions { budget: None, max_attempts: 1, max_iterations: 100, ..IkOptions::default() };
    let mut waypoints = vec![q_grasp.to_vec()];
    let mut tool = vec![poses[0]];
    let mut stop_reason = String::new();
    for (k, target) in poses.iter().enumerate().skip(1) {
        let prev = waypoints[waypoints.len() - 1].clone();
        match ik.solve(target, Some(&prev), &ik_options) {
            Err(_) => {
                stop_reason = format!("step {k}: no IK solution near the previous configuration");
                break;
            }
            Ok(sol) => {
                let jump = sol.q.iter().zip(&prev).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                if jump > options.max_joint_jump {
                    stop_reason = format!("step {k}: joint jump {jump:.3} exceeds {:.3}", options.max_joint_jump);
                    break;
                }
                if let Some(c) = checker
                    && let Some(contact) = c.contact(&sol.q)
                {
                    stop_reason = format!("step {k}: {contact}");
                    break;
                }
                waypoints.push(sol.q);
                tool.push(*target);
            }
        }
    }
    let steps = poses.len() - 1;
    let done = waypoints.len() - 1;
    Ok(AffordancePath {
        waypoints,
        base_from_tool: tool,
        reachable_fraction: done as f64 / steps as f64,
        achieved: total * done as f64 / steps as f64,
        stop_reason,
        direction,
    })
}
