//! Joint models from image edges lifted into 3D (thesis section 3.4; docs/design.md, Circle fits).
//!
//! The pipeline, all in the camera frame (metres, radians):
//! 0. [`lift_segment_edges`] / [`fit_segment`]: the edge pixels near a segment, each with
//!    the nearest depth in a small window, lifted by the edge-projection kernel.
//! 1. [`link_edge_chains`]: 8-connected linking of edge pixels (Canny, lifted into 3D by the
//!    edge-projection kernel) into chains, split at junctions and at 3D depth jumps.
//! 2. Per chain: [`fit_circle_3d`] (PCA or segment plane, projection, 2D circle fit from
//!    [`circle2d`], centre lifted back) and [`fit_line_3d`].
//! 3. [`fit_joint_models`]: the thesis's 50% diameter filter against the selection diameter,
//!    preference for axes close to the segment's plane normal, line hinges for flaps and levers,
//!    a prismatic pull for drawers; ranked [`JointHypothesis`]es or an explicit "no model".
//!
//! [`synthetic`] generates seeded arcs and straight edges through a pinhole camera for tests.

pub mod chains;
pub mod circle2d;
pub mod edges;
pub mod geometry;
pub mod hypotheses;
pub mod synthetic;

pub use chains::{EdgeChain, EdgePixel, LinkParams, link_edge_chains};
pub use circle2d::{
    Circle2Fit, CircleMethod, CircleStdError, fit_circle, fit_circle_hyper, fit_circle_kasa, fit_circle_mls,
    fit_circle_taubin, refine_circle_lm,
};
pub use edges::{EdgeLiftParams, SegmentEdgesInput, SegmentFit, fit_segment, lift_segment_edges};
pub use geometry::{
    Circle3Fit, Circle3StdError, GivenPlane, LineFit, PlaneChoice, PlaneFit, PlaneSource, fit_circle_3d,
    fit_circle_3d_with, fit_line_3d, fit_plane_pca,
};
pub use hypotheses::{
    Evidence, EvidenceKind, JointHypothesis, JointKind, ModelFitParams, ModelFitResult, NoModelReason, PlaneStrategy,
    RejectReason, Rejection, SegmentInfo, StandardError, fit_joint_models,
};

/// Errors of the fitting module; each names the parameter or input at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    #[error("`{name}` needs at least {needed} points, got {got}")]
    TooFewPoints { name: &'static str, needed: usize, got: usize },
    #[error("`{name}` is degenerate: {reason}")]
    Degenerate { name: &'static str, reason: String },
    /// A kernel failed while working on `name` for a reason other than bad input (a lost GPU).
    #[error("`{name}`: compute kernel failed: {source}")]
    Compute { name: &'static str, source: surrogate_compute::ComputeError },
}

impl FitError {
    pub(crate) fn invalid(name: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidParameter { name, reason: reason.into() }
    }

    pub(crate) fn degenerate(name: &'static str, reason: impl Into<String>) -> Self {
        Self::Degenerate { name, reason: reason.into() }
    }

    /// The parameter or input this error is about.
    pub fn parameter(&self) -> &'static str {
        match self {
            FitError::InvalidParameter { name, .. }
            | FitError::TooFewPoints { name, .. }
            | FitError::Degenerate { name, .. }
            | FitError::Compute { name, .. } => name,
        }
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<(), FitError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(FitError::invalid(name, format!("{value} must be finite and > 0")))
    }
}

/// Checks that a direction is finite and non-zero; returns it normalised.
pub(crate) fn unit_direction(
    name: &'static str,
    v: nalgebra::Vector3<f64>,
) -> Result<nalgebra::Vector3<f64>, FitError> {
    let norm = v.norm();
    if norm.is_finite() && norm > 1e-12 {
        Ok(v / norm)
    } else {
        Err(FitError::invalid(name, format!("{v:?} is not a finite non-zero direction")))
    }
}

/// Checks that a point is finite.
pub(crate) fn check_point(name: &'static str, p: &nalgebra::Vector3<f64>) -> Result<(), FitError> {
    if p.iter().all(|c| c.is_finite()) { Ok(()) } else { Err(FitError::invalid(name, format!("{p:?} is not finite"))) }
}
