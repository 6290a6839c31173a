//! The one place where domain errors become gRPC status codes.
//!
//! | error | code |
//! |---|---|
//! | `ConversionError`, `ComputeError::InvalidInput`, `ServiceError::InvalidArgument` | INVALID_ARGUMENT, message "invalid FIELD: REASON" plus a `google.rpc.BadRequest` field violation |
//! | `ServiceError::NotFound` (a frame that left the ring) | NOT_FOUND |
//! | `ServiceError::FailedPrecondition` (e.g. PushFrames without the push source) | FAILED_PRECONDITION |
//! | `ServiceError::DeadlineExceeded` (the server's own deadline, an idle push stream) | DEADLINE_EXCEEDED |
//! | `ComputeError::GpuUnavailable`, `ComputeError::DeviceLost` | UNAVAILABLE (transient: the engine falls back to the CPU) |
//! | `ComputeError::Gpu`, a panicked or cancelled kernel task, anything else | INTERNAL |

use surrogate_compute::ComputeError;
use surrogate_proto::convert::ConversionError;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// Everything a handler can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// A request field is unusable; `field` is its dotted path in the request.
    #[error("invalid {field}: {reason}")]
    InvalidArgument { field: String, reason: String },
    /// A wire message failed validation at the edge.
    #[error(transparent)]
    Conversion(#[from] ConversionError),
    /// The compute engine refused or failed.
    #[error(transparent)]
    Compute(#[from] ComputeError),
    /// The blocking kernel task panicked or was cancelled.
    #[error("kernel task failed: {0}")]
    Task(String),
    /// The thing asked for does not exist (any more).
    #[error("{0}")]
    NotFound(String),
    /// The call does not fit the service's state or configuration.
    #[error("{0}")]
    FailedPrecondition(String),
    /// The server's own deadline passed.
    #[error("{0}")]
    DeadlineExceeded(String),
    /// The client may not do this (it does not hold control).
    #[error("{0}")]
    PermissionDenied(String),
    /// A service this one depends on (the planner) cannot be reached now.
    #[error("{0}")]
    Unavailable(String),
}

impl ServiceError {
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidArgument { field: field.into(), reason: reason.into() }
    }

    /// A required message field that the request left out.
    pub fn missing(field: &str) -> Self {
        Self::invalid(field, "is required")
    }

    /// A compute error whose field name is the engine's, renamed to the
    /// request's path: each `(from, to)` replaces a leading `from` (e.g. the
    /// engine's `points` becomes the request's `cloud`).
    pub fn from_compute_renamed(err: ComputeError, renames: &[(&str, &str)]) -> Self {
        match err {
            ComputeError::InvalidInput { field, reason } => {
                let field = renames
                    .iter()
                    .find_map(|(from, to)| field.strip_prefix(from).map(|rest| format!("{to}{rest}")))
                    .unwrap_or_else(|| field.to_string());
                Self::InvalidArgument { field, reason }
            }
            other => Self::Compute(other),
        }
    }

    /// The field at fault, for input errors.
    fn bad_field(&self) -> Option<(String, String)> {
        match self {
            Self::InvalidArgument { field, reason } => Some((field.clone(), reason.clone())),
            Self::Conversion(e) => Some((e.field.clone(), e.reason.clone())),
            Self::Compute(ComputeError::InvalidInput { field, reason }) => Some(((*field).to_string(), reason.clone())),
            _ => None,
        }
    }
}

impl From<ServiceError> for Status {
    fn from(err: ServiceError) -> Self {
        if let Some((field, reason)) = err.bad_field() {
            tracing::debug!(%field, %reason, "rejected request");
            let details = ErrorDetails::with_bad_request_violation(field, reason);
            return Status::with_error_details(Code::InvalidArgument, err.to_string(), details);
        }
        let code = match &err {
            ServiceError::Compute(ComputeError::GpuUnavailable(_) | ComputeError::DeviceLost(_)) => Code::Unavailable,
            ServiceError::NotFound(_) => Code::NotFound,
            ServiceError::FailedPrecondition(_) => Code::FailedPrecondition,
            ServiceError::DeadlineExceeded(_) => Code::DeadlineExceeded,
            ServiceError::PermissionDenied(_) => Code::PermissionDenied,
            ServiceError::Unavailable(_) => Code::Unavailable,
            _ => Code::Internal,
        };
        if code != Code::Internal && code != Code::Unavailable {
            tracing::debug!(error = %err, ?code, "request refused");
            return Status::new(code, err.to_string());
        }
        tracing::error!(error = %err, ?code, "request failed");
        Status::new(code, err.to_string())
    }
}

#[cfg(test)]
#[expect(clippy::unwrap_used, reason = "tests")]
mod tests {
    use super::*;

    #[test]
    fn invalid_input_names_the_field_in_message_and_details() {
        let e = ServiceError::from_compute_renamed(
            ComputeError::InvalidInput { field: "points", reason: "point 3 is bad".into() },
            &[("points", "cloud")],
        );
        let s = Status::from(e);
        assert_eq!(s.code(), Code::InvalidArgument);
        assert!(s.message().contains("cloud"), "{}", s.message());
        let br = s.get_details_bad_request().unwrap();
        assert_eq!(br.field_violations[0].field, "cloud");
    }

    #[test]
    fn code_table() {
        let code = |e: ServiceError| Status::from(e).code();
        assert_eq!(code(ComputeError::GpuUnavailable("x".into()).into()), Code::Unavailable);
        assert_eq!(code(ComputeError::DeviceLost("x".into()).into()), Code::Unavailable);
        assert_eq!(code(ComputeError::Gpu("x".into()).into()), Code::Internal);
        assert_eq!(code(ServiceError::Task("panic".into())), Code::Internal);
        assert_eq!(code(ConversionError::new("cloud.data", "short").into()), Code::InvalidArgument);
        assert_eq!(code(ServiceError::NotFound("frame 3".into())), Code::NotFound);
        assert_eq!(code(ServiceError::FailedPrecondition("no sim".into())), Code::FailedPrecondition);
        assert_eq!(code(ServiceError::DeadlineExceeded("late".into())), Code::DeadlineExceeded);
    }
}
