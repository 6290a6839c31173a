//! Surrogate's simulated busy box and virtual Kinect: the ground truth for perception tests.
//!
//! A [`Scene`] holds a table with a busy box (lever, valve, steering wheel, box with flap,
//! drawer, soda box, faucet) in the PR2's `base_link` frame (x forward, y left, z up, metres,
//! radians). A [`Renderer`] ray-casts it through a [`VirtualKinect`] into depth, colour and
//! ground-truth labels with a Kinect v1 error model, deterministically for a seed.
//!
//! ```
//! use surrogate_sim::{Renderer, Scene, VirtualKinect};
//! let mut scene = Scene::default_busy_box();
//! scene.set_joint("drawer", 0.1).expect("within limits");
//! let renderer = Renderer::new(VirtualKinect::default_pr2());
//! let frame = renderer.render(&scene, 0, 0.0, 42);
//! assert_eq!(frame.depth_m.len(), 640 * 480);
//! ```

pub mod camera;
pub mod error;
mod geometry;
pub mod motion;
pub mod render;
pub mod scene;
pub mod truth;

pub use camera::{HeadPose, Intrinsics, NoiseModel, VirtualKinect, check_intrinsics, pr2_base_from_kinect_optical};
pub use error::SimError;
pub use motion::{JointTrajectory, Script};
pub use render::{RenderedFrame, Renderer};
pub use scene::{
    BoxFlapParams, BusyBoxParams, DrawerParams, FaucetParams, Joint, JointKind, JointParams, LabelInfo, LeverParams,
    Mechanism, MechanismKind, PR2_BASE_HALF_SIDE_M, PR2_BASE_HEIGHT_M, Placement, PlatformParams, RayHit, Rgb, Scene,
    SodaBoxParams, SteeringWheelParams, TableParams, ValveParams,
};
pub use truth::{FrameTruth, MechanismTruth, Pose};

/// Names of the default busy box's mechanisms.
pub const MECHANISM_NAMES: [&str; 7] = ["lever", "valve", "steering_wheel", "box_flap", "drawer", "soda_box", "faucet"];
