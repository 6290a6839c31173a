//! The one place where domain errors become gRPC status codes.
//!
//! | error | code |
//! |---|---|
//! | `ConversionError`, `ComputeError::InvalidInput`, `ServiceError::InvalidArgument` | INVALID_ARGUMENT, message "invalid FIELD: REASON" plus a `google.rpc.BadRequest` field violation |
//! | `ServiceError::NotFound` (a frame that left the ring) | NOT_FOUND |
//! | `ServiceError::FailedPrecondition` (e.g. PushFrames without the push source) | FAILED_PRECONDITION |
//! | `ServiceError::DeadlineExceeded` (the server's own deadline, an idle push stream) | DEADLINE_EXCEEDED |
//! | `ServiceError::PermissionDenied` (a client without control) | PERMISSION_DENIED |
//! | `ComputeError::GpuUnavailable`, `ComputeError::DeviceLost`, `ServiceError::Unavailable` | UNAVAILABLE (transient: the engine falls back to the CPU; the planner may come back) |
//! | `ServiceError::Robot` (the arm's motion was cancelled, aborted or stopped) | ABORTED |
//! | `ComputeError::Gpu`, a panicked or cancelled kernel task, anything else | INTERNAL |
//!
//! Errors of the crates below (segmentation, tracking, the world model) and of the planner's
//! answers become [`ServiceError`]s here too, keeping the field at fault and the code.

use surrogate_compute::ComputeError;
use surrogate_perception::segmentation::SegmentationError;
use surrogate_perception::tracking::TrackingError;
use surrogate_proto::convert::ConversionError;
use surrogate_session::SessionError;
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
    /// Something inside this service failed that the caller cannot fix (an edge detector
    /// error, the journal).
    #[error("{0}")]
    Internal(String),
    /// The robot did not do what it was asked: its motion was cancelled, aborted or stopped.
    #[error("{0}")]
    Robot(String),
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

    /// A planner's refusal as this service's error, with its code and, for bad input, the
    /// field the planner named.
    pub fn from_planner(s: Status) -> Self {
        let message = s.message().to_string();
        match s.code() {
            Code::InvalidArgument => {
                match s.get_details_bad_request().and_then(|b| b.field_violations.into_iter().next()) {
                    Some(v) => Self::InvalidArgument { field: v.field, reason: v.description },
                    None => Self::invalid("request", message),
                }
            }
            Code::NotFound => Self::NotFound(message),
            Code::FailedPrecondition => Self::FailedPrecondition(message),
            Code::DeadlineExceeded => Self::DeadlineExceeded(message),
            Code::PermissionDenied => Self::PermissionDenied(message),
            Code::Unavailable => Self::Unavailable(format!("the planner: {message}")),
            Code::Aborted | Code::Cancelled => Self::Robot(message),
            _ => Self::Internal(format!("the planner: {message}")),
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
            ServiceError::Robot(_) => Code::Aborted,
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

impl From<SegmentationError> for ServiceError {
    fn from(e: SegmentationError) -> Self {
        match e {
            SegmentationError::InvalidInput { field, reason } => Self::invalid(field, reason),
            SegmentationError::Compute(c) => Self::Compute(c),
            other => Self::Internal(other.to_string()),
        }
    }
}

impl From<TrackingError> for ServiceError {
    fn from(e: TrackingError) -> Self {
        match e {
            TrackingError::InvalidInput { field, .. } => Self::invalid(field, e.to_string()),
            // A lost GPU is no fault of the request.
            TrackingError::Compute(c) => Self::Compute(c),
        }
    }
}

impl From<SessionError> for ServiceError {
    fn from(e: SessionError) -> Self {
        match e {
            SessionError::InvalidArgument { field, reason } => Self::InvalidArgument { field, reason },
            SessionError::FailedPrecondition { reason, .. } => Self::FailedPrecondition(reason),
            SessionError::PermissionDenied(m) => Self::PermissionDenied(m),
            SessionError::Journal(m) => Self::Internal(format!("journal: {m}")),
        }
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
        assert_eq!(code(ServiceError::Robot("cancelled".into())), Code::Aborted);
        assert_eq!(code(ServiceError::Internal("journal: disk full".into())), Code::Internal);
    }

    #[test]
    fn a_planner_refusal_keeps_its_code_and_field() {
        let details = ErrorDetails::with_bad_request_violation("segment", "has 2 points");
        let s = Status::with_error_details(Code::InvalidArgument, "invalid segment: has 2 points", details);
        let e = ServiceError::from_planner(s);
        assert_eq!(e.to_string(), "invalid segment: has 2 points");
        let s = Status::from(e);
        assert_eq!(s.code(), Code::InvalidArgument);
        assert_eq!(s.get_details_bad_request().unwrap().field_violations[0].field, "segment");
        let code = |c: Code| Status::from(ServiceError::from_planner(Status::new(c, "x"))).code();
        for c in [Code::NotFound, Code::FailedPrecondition, Code::DeadlineExceeded, Code::Unavailable, Code::Aborted] {
            assert_eq!(code(c), c);
        }
        assert_eq!(code(Code::ResourceExhausted), Code::Internal);
    }

    #[test]
    fn a_lost_gpu_while_tracking_is_unavailable_not_bad_input() {
        let e: ServiceError = TrackingError::Compute(ComputeError::DeviceLost("reset".into())).into();
        assert_eq!(Status::from(e).code(), Code::Unavailable);
    }
}
