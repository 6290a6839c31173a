//! Errors of the simulator; every variant names the parameter or mechanism at fault.

/// What went wrong while building a scene, moving a joint or parsing a script.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A parameter is non-finite, out of its valid range or inconsistent with another one.
    #[error("invalid parameter `{field}`: {reason}")]
    InvalidParameter { field: String, reason: String },
    /// No mechanism of that name exists in the scene.
    #[error("unknown mechanism `{0}`")]
    UnknownMechanism(String),
    /// A joint value outside the joint's limits (values are never clipped).
    #[error("joint `{name}` value {value} outside [{lower}, {upper}]")]
    JointOutOfRange { name: String, value: f64, lower: f64, upper: f64 },
    /// A scripted trajectory leaves the joint's limits at some time.
    #[error("trajectory for `{name}` reaches {value} at t = {t_s} s, outside [{lower}, {upper}]")]
    TrajectoryOutOfRange { name: String, t_s: f64, value: f64, lower: f64, upper: f64 },
    /// Two mechanisms' footprints intersect, or a mechanism leaves the platform.
    #[error("mechanism `{a}` overlaps `{b}`")]
    Overlap { a: String, b: String },
    /// A trajectory or script string does not follow the documented syntax.
    #[error("cannot parse `{input}`: {reason}")]
    Parse { input: String, reason: String },
}

impl SimError {
    pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        SimError::InvalidParameter { field: field.into(), reason: reason.into() }
    }

    pub(crate) fn parse(input: &str, reason: impl Into<String>) -> Self {
        SimError::Parse { input: input.to_string(), reason: reason.into() }
    }
}

/// Checks that `value` is finite, naming `field` otherwise.
pub(crate) fn finite(field: &str, value: f64) -> Result<f64, SimError> {
    if value.is_finite() { Ok(value) } else { Err(SimError::invalid(field, format!("{value} is not finite"))) }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(field: &str, value: f64) -> Result<f64, SimError> {
    finite(field, value)?;
    if value > 0.0 { Ok(value) } else { Err(SimError::invalid(field, format!("{value} must be > 0"))) }
}
