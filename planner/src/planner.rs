//! The planner as one object: a robot model, its planning chain, collision checker and IK,
//! with the calls the service makes (plan to a configuration or a pose, grasps, affordance
//! motions), all validating their inputs and never clipping a goal.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::affordance::{AffordanceMotion, AffordanceOptions, AffordancePath, affordance_path};
use crate::collision::{CollisionChecker, CollisionOptions, CollisionWorld};
use crate::error::{PlannerError, Result};
use crate::ik::{IkOptions, IkSolver};
use crate::robot::{Chain, ChainOptions, RobotModel};
use crate::rrt::{PlanStats, RrtOptions, plan};
use crate::trajectory::{Limits, Trajectory};

/// What the planner plans for.
#[derive(Debug, Clone)]
pub struct PlannerConfig {
    pub base_link: String,
    pub tip_link: String,
    /// Joints (by name) held at a value, on or off the chain.
    pub joint_values: Vec<(String, f64)>,
    /// Chain joints among `joint_values` are locked (become fixed).
    pub lock_chain_joints: bool,
    pub soft_limits: bool,
    /// A valid chain configuration: the executor's start and the self-collision reference.
    pub home: Vec<f64>,
    pub collision: CollisionOptions,
}

/// PR2 tuck pose of the left arm (pr2_tuckarm's values), so it stays out of the right arm's way.
pub const PR2_LEFT_TUCKED: [(&str, f64); 7] = [
    ("l_shoulder_pan_joint", 0.06024),
    ("l_shoulder_lift_joint", 1.248526),
    ("l_upper_arm_roll_joint", 1.78907),
    ("l_elbow_flex_joint", -1.683386),
    ("l_forearm_roll_joint", -1.7343417),
    ("l_wrist_flex_joint", -0.0962141),
    ("l_wrist_roll_joint", -0.0864407),
];

/// PR2 tuck pose of the right arm (pr2_tuckarm's values, elbow at its limit): forearm across
/// the chest, clear of a table the robot stands close to, where [`PR2_RIGHT_HOME`] (hand at
/// table height 0.5 m ahead) would be inside the busy box.
pub const PR2_RIGHT_TUCKED: [f64; 7] = [-0.023593, 1.10728, -1.5566882, -2.1, -1.4175, -1.8417, 0.21436];

/// Right-arm home: elbow bent, hand in front of the torso below the table height.
pub const PR2_RIGHT_HOME: [f64; 7] = [-1.2, 0.6, -1.5, -1.7, 0.0, -0.6, 0.0];

impl PlannerConfig {
    /// Any robot: the chain from `base_link` to `tip_link`, every other joint at 0, home at the
    /// middle of each joint's range (0 for continuous joints), no contact links.
    pub fn generic(model: &RobotModel, base_link: &str, tip_link: &str) -> Result<Self> {
        let chain = Chain::new(model, base_link, tip_link, &ChainOptions::default())?;
        let home = chain
            .joints
            .iter()
            .map(|j| if j.lower.is_finite() && j.upper.is_finite() { 0.5 * (j.lower + j.upper) } else { 0.0 })
            .collect();
        Ok(PlannerConfig {
            base_link: base_link.into(),
            tip_link: tip_link.into(),
            joint_values: Vec::new(),
            lock_chain_joints: false,
            soft_limits: false,
            home,
            collision: CollisionOptions::default(),
        })
    }

    /// The PR2's right arm from `base_link` with the torso at `torso_m` (locked), the left arm
    /// tucked, the head at the pose the simulated Kinect uses and the gripper half open.
    pub fn pr2_right_arm(torso_m: f64) -> Self {
        Self::pr2_right_arm_with_head(torso_m, 0.0, 0.72)
    }

    /// [`PlannerConfig::pr2_right_arm`] with the head at another pan and tilt (radians), e.g.
    /// the simulated Kinect's `HeadPose` when the robot stands elsewhere.
    pub fn pr2_right_arm_with_head(torso_m: f64, head_pan_rad: f64, head_tilt_rad: f64) -> Self {
        let mut joint_values: Vec<(String, f64)> = vec![
            ("torso_lift_joint".into(), torso_m),
            ("head_pan_joint".into(), head_pan_rad),
            ("head_tilt_joint".into(), head_tilt_rad),
            ("r_gripper_l_finger_joint".into(), 0.3),
            ("l_gripper_l_finger_joint".into(), 0.0),
        ];
        joint_values.extend(PR2_LEFT_TUCKED.iter().map(|(n, v)| ((*n).to_string(), *v)));
        PlannerConfig {
            base_link: "base_link".into(),
            tip_link: "r_gripper_tool_frame".into(),
            joint_values,
            lock_chain_joints: true,
            soft_limits: true,
            home: PR2_RIGHT_HOME.to_vec(),
            collision: CollisionOptions {
                contact_links: [
                    "r_gripper_l_finger_link",
                    "r_gripper_r_finger_link",
                    "r_gripper_l_finger_tip_link",
                    "r_gripper_r_finger_tip_link",
                ]
                .iter()
                .map(|s| s.to_string())
                .collect(),
                ..CollisionOptions::default()
            },
        }
    }
}

/// A planned, timed motion.
#[derive(Debug, Clone)]
pub struct PlannedMotion {
    pub waypoints: Vec<Vec<f64>>,
    pub trajectory: Trajectory,
    pub stats: PlanStats,
}

/// The planner.
#[derive(Debug, Clone)]
pub struct Planner {
    pub model: RobotModel,
    pub chain: Chain,
    pub checker: CollisionChecker,
    pub ik: IkSolver,
    pub config: PlannerConfig,
}

impl Planner {
    pub fn new(model: RobotModel, config: PlannerConfig) -> Result<Self> {
        let mut defaults = vec![0.0; model.joints.len()];
        let mut locked = Vec::new();
        for (i, (name, v)) in config.joint_values.iter().enumerate() {
            let ji = model
                .joint_index(name)
                .ok_or_else(|| PlannerError::invalid(format!("joint_values[{i}]"), format!("no joint {name:?}")))?;
            defaults[ji] = *v;
            if config.lock_chain_joints {
                locked.push((name.clone(), *v));
            }
        }
        let chain = Chain::new(
            &model,
            &config.base_link,
            &config.tip_link,
            &ChainOptions { locked, soft_limits: config.soft_limits },
        )?;
        chain.check_config("home", &config.home)?;
        let checker = CollisionChecker::new(&model, &chain, &defaults, &config.home, config.collision.clone());
        if let Some(c) = checker.contact(&config.home) {
            return Err(PlannerError::Model(format!("home configuration in collision: {c}")));
        }
        checker.reset_checks();
        let ik = IkSolver::new(chain.clone());
        Ok(Planner { model, chain, checker, ik, config })
    }

    /// Our PR2's right arm ([`PlannerConfig::pr2_right_arm`]).
    pub fn pr2_right_arm(torso_m: f64) -> Result<Self> {
        Self::new(RobotModel::pr2(), PlannerConfig::pr2_right_arm(torso_m))
    }

    pub fn set_world(&mut self, world: CollisionWorld) {
        self.checker.world = world;
    }

    /// Plans from `start` to the configuration `goal` (both validated, never clipped).
    pub fn plan_to_configuration(
        &self,
        start: &[f64],
        goal: &[f64],
        rrt: &RrtOptions,
        velocity_scale: f64,
    ) -> Result<PlannedMotion> {
        self.chain.check_config("start.joint_positions", start)?;
        self.chain.check_config("goal.joint_positions", goal)?;
        let (waypoints, stats) = plan(&self.checker, start, goal, rrt)?;
        let trajectory = Trajectory::from_waypoints(&waypoints, &Limits::for_chain(&self.chain, velocity_scale))?;
        Ok(PlannedMotion { waypoints, trajectory, stats })
    }

    /// A collision-free IK solution for `base_from_tool`, seeded at `seed`.
    pub fn solve_ik(&mut self, base_from_tool: &Isometry3<f64>, seed: &[f64], options: &IkOptions) -> Result<Vec<f64>> {
        let checker = &self.checker;
        let sol = self.ik.solve_accepting(base_from_tool, Some(seed), options, |q| checker.contact(q).is_none())?;
        Ok(sol.q)
    }

    /// Plans from `start` to a collision-free IK solution of `base_from_tool`.
    pub fn plan_to_pose(
        &mut self,
        start: &[f64],
        base_from_tool: &Isometry3<f64>,
        ik: &IkOptions,
        rrt: &RrtOptions,
        velocity_scale: f64,
    ) -> Result<PlannedMotion> {
        self.chain.check_config("start.joint_positions", start)?;
        let goal = self.solve_ik(base_from_tool, start, ik)?;
        self.plan_to_configuration(start, &goal, rrt, velocity_scale)
    }

    /// The joint path and timing of an affordance motion from the grasp configuration.
    pub fn affordance(
        &mut self,
        q_grasp: &[f64],
        grasp_point_in_base: &Point3<f64>,
        force_in_base: &Vector3<f64>,
        motion: &AffordanceMotion,
        options: &AffordanceOptions,
        velocity_scale: f64,
    ) -> Result<(AffordancePath, Trajectory)> {
        self.chain.check_config("grasp_configuration", q_grasp)?;
        // The grasp point must be where the tool is: the arc starts from the tool pose.
        let tool_now = self.chain.fk(q_grasp).translation.vector;
        if (tool_now - grasp_point_in_base.coords).norm() > 0.02 {
            return Err(PlannerError::invalid(
                "grasp_point",
                format!(
                    "is {:.3} m from the tool frame at the grasp configuration (at most 0.02)",
                    (tool_now - grasp_point_in_base.coords).norm()
                ),
            ));
        }
        let base_from_grasp = self.chain.fk(q_grasp);
        // Held part moves with the tool: the static segment is no obstacle during the motion.
        let mut checker = self.checker.clone();
        checker.world.segment = None;
        let path =
            affordance_path(&mut self.ik, Some(&checker), q_grasp, &base_from_grasp, force_in_base, motion, options)?;
        let trajectory = Trajectory::from_waypoints(&path.waypoints, &Limits::for_chain(&self.chain, velocity_scale))?;
        Ok((path, trajectory))
    }
}
