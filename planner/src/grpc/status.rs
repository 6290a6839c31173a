//! The one place where planner errors become gRPC status codes.
//!
//! | error | code |
//! |---|---|
//! | `InvalidArgument`, a wire message failing validation | INVALID_ARGUMENT, message "invalid FIELD: REASON" plus a `google.rpc.BadRequest` field violation |
//! | `NotFound` (unknown plan id) | NOT_FOUND |
//! | `FailedPrecondition` (busy, no heartbeat, wrong start), `InCollision` (start or goal) | FAILED_PRECONDITION |
//! | `NoIkSolution`, `NoPlan` (nothing found within the budget) | ABORTED |
//! | `Downstream` (simulator unreachable) | UNAVAILABLE |
//! | `Model`, anything else | INTERNAL |

use surrogate_proto::convert::ConversionError;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

use crate::error::PlannerError;

impl From<ConversionError> for PlannerError {
    fn from(e: ConversionError) -> Self {
        PlannerError::InvalidArgument { field: e.field, reason: e.reason }
    }
}

impl From<PlannerError> for Status {
    fn from(err: PlannerError) -> Self {
        if let PlannerError::InvalidArgument { field, reason } = &err {
            tracing::debug!(%field, %reason, "rejected request");
            let details = ErrorDetails::with_bad_request_violation(field.clone(), reason.clone());
            return Status::with_error_details(Code::InvalidArgument, err.to_string(), details);
        }
        let code = match &err {
            PlannerError::NotFound(_) => Code::NotFound,
            PlannerError::FailedPrecondition(_) | PlannerError::InCollision { .. } => Code::FailedPrecondition,
            PlannerError::NoIkSolution(_) | PlannerError::NoPlan(_) => Code::Aborted,
            PlannerError::Downstream(_) => Code::Unavailable,
            _ => Code::Internal,
        };
        if code == Code::Internal {
            tracing::error!(error = %err, "request failed");
        } else {
            tracing::debug!(error = %err, ?code, "request refused");
        }
        Status::new(code, err.to_string())
    }
}

#[cfg(test)]
#[expect(clippy::unwrap_used, reason = "tests")]
mod tests {
    use super::*;

    #[test]
    fn invalid_argument_names_the_field_in_message_and_details() {
        let s = Status::from(PlannerError::invalid("goal.joint_positions[3]", "outside the limits"));
        assert_eq!(s.code(), Code::InvalidArgument);
        assert!(s.message().contains("goal.joint_positions[3]"), "{}", s.message());
        assert_eq!(s.get_details_bad_request().unwrap().field_violations[0].field, "goal.joint_positions[3]");
        let s = Status::from(PlannerError::from(ConversionError::new("scene.cloud.point_step", "must be > 0")));
        assert_eq!(s.get_details_bad_request().unwrap().field_violations[0].field, "scene.cloud.point_step");
    }

    #[test]
    fn code_table() {
        let code = |e: PlannerError| Status::from(e).code();
        assert_eq!(code(PlannerError::NotFound("plan 9".into())), Code::NotFound);
        assert_eq!(code(PlannerError::FailedPrecondition("busy".into())), Code::FailedPrecondition);
        assert_eq!(
            code(PlannerError::InCollision { which: "goal".into(), detail: "x".into() }),
            Code::FailedPrecondition
        );
        assert_eq!(code(PlannerError::NoIkSolution("x".into())), Code::Aborted);
        assert_eq!(code(PlannerError::NoPlan("x".into())), Code::Aborted);
        assert_eq!(code(PlannerError::Downstream("sim".into())), Code::Unavailable);
        assert_eq!(code(PlannerError::Model("bad".into())), Code::Internal);
    }
}
