//! Surrogate's on-robot planner: the only part of Surrogate that knows the robot.
//!
//! - [`robot`]: any URDF as a kinematic tree; [`robot::Chain`] between a base and a tip link
//!   with forward kinematics and the geometric Jacobian.
//! - [`ik`]: damped-least-squares IK with joint limits, seeded random restarts, a time budget.
//! - [`collision`] and [`scene`]: sphere-approximated links against the scene cloud (distance
//!   field), the grasped segment, the table plane and the robot itself.
//! - [`rrt`] and [`trajectory`]: RRT-Connect with shortcutting, time parameterisation within
//!   velocity and acceleration limits.
//! - [`grasp`]: cluster-planner grasps on a segment, ranked with a quality and a reason.
//! - [`affordance`]: revolute arcs and prismatic lines turned into joint paths by IK.
//! - [`execution`]: the 100 Hz executor behind [`execution::RobotDriver`], with pause, resume,
//!   cancel and the heartbeat watchdog, moving a held mechanism in the simulator.
//! - [`grpc`]: the `surrogate.v1.PlannerService` server.

pub mod affordance;
pub mod collision;
pub mod error;
pub mod execution;
pub mod grasp;
pub mod grpc;
pub mod ik;
pub mod planner;
pub mod robot;
pub mod rrt;
pub mod scene;
pub mod trajectory;

pub use error::{PlannerError, Result};
pub use planner::{Planner, PlannerConfig};
