//! Surrogate's perception algorithms above the compute kernels.
//!
//! - [`articulation`]: joint type and axis from the tracked 6-DoF poses of a
//!   moving part (rigid / prismatic / revolute / unknown).
//! - [`fitting`]: joint models from image edges lifted into 3D: circles for
//!   wheels and revolute joints, lines for levers, flaps and drawers.
//! - [`segmentation`]: the supervisor's rectangle selection in any camera
//!   view, and ranked segment suggestions (RANSAC planes split into clusters).
//! - [`tracking`]: following a segment through live frames by ICP.

// `!(a < b)` is how these modules reject NaN along with out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord, reason = "negated comparisons deliberately reject NaN")]

pub mod articulation;
pub mod fitting;
pub mod segmentation;
pub mod surface_smoothing;
pub mod tracking;
mod window_normals;
