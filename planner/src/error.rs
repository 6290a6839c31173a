//! The planner's error type. The one mapping to gRPC status lives in `grpc::status`.

/// Everything the planner library can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlannerError {
    /// A URDF that does not parse or does not make a kinematic tree.
    #[error("bad robot model: {0}")]
    Model(String),
    /// An input field is unusable; `field` is its dotted path (e.g. `goal.joint_positions[3]`).
    #[error("invalid {field}: {reason}")]
    InvalidArgument { field: String, reason: String },
    /// The thing asked for does not exist (a plan id, a link name).
    #[error("{0}")]
    NotFound(String),
    /// The request is well formed but cannot be done now (executor busy, robot stopped).
    #[error("{0}")]
    FailedPrecondition(String),
    /// IK found no solution within its budget.
    #[error("no IK solution: {0}")]
    NoIkSolution(String),
    /// The motion planner found no path within its budget.
    #[error("no plan: {0}")]
    NoPlan(String),
    /// The start or goal configuration is in collision.
    #[error("{which} configuration in collision: {detail}")]
    InCollision { which: String, detail: String },
    /// The simulator or another downstream service failed.
    #[error("downstream: {0}")]
    Downstream(String),
}

impl PlannerError {
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidArgument { field: field.into(), reason: reason.into() }
    }
}

pub type Result<T> = std::result::Result<T, PlannerError>;

/// Rejects a non-finite number, naming the field.
pub fn finite(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() { Ok(v) } else { Err(PlannerError::invalid(field, format!("{v} is not finite"))) }
}
