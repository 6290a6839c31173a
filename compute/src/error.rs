//! Errors of the compute engine. Callers map them to their own domain (the
//! service maps them to gRPC status in one place).

/// What went wrong in a kernel call.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ComputeError {
    /// The caller's input is unusable; `field` names the offending input.
    #[error("invalid {field}: {reason}")]
    InvalidInput { field: &'static str, reason: String },
    /// A GPU backend was demanded but no usable adapter exists.
    #[error("no usable GPU adapter: {0}")]
    GpuUnavailable(String),
    /// The GPU device was lost (driver reset, hang, destroyed). The engine
    /// falls back to the CPU backend when it sees this.
    #[error("GPU device lost: {0}")]
    DeviceLost(String),
    /// Any other GPU failure (validation, out of memory, mapping).
    #[error("GPU error: {0}")]
    Gpu(String),
}

impl ComputeError {
    pub(crate) fn invalid(field: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidInput { field, reason: reason.into() }
    }
}

pub type Result<T, E = ComputeError> = std::result::Result<T, E>;
