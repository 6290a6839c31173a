//! Surrogate's shared world model (docs/design.md, Architecture; thesis 3.5-3.7).
//!
//! - [`model`]: the task's state, the supervisor's [`Command`]s and the robot's [`Update`]s,
//!   the state machine between them, autonomy levels and the control lease.
//! - [`hub`]: one owner ([`Session`]) that versions every change, journals it and broadcasts it
//!   to any number of watchers; a watcher that falls behind gets a fresh snapshot.
//! - [`journal`]: the append-only file a restarted service replays.
//! - [`review`](mod@review): a journal read back step by step for an after-action review.

pub mod hub;
pub mod journal;
pub mod model;
pub mod review;

pub use hub::{Session, WatchEvent, Watcher};
pub use journal::{JOURNAL_FORMAT, Journal, JournalEntry};
pub use model::{
    Affordance, AutoStep, AutonomyLevel, Change, Command, CommandKind, EstimateSummary, GraspSummary,
    HypothesisSummary, Intrinsics, JointKind, MAX_AUTO_STEPS_PER_COMMAND, Phase, PixelRect, PlanSummary, Progress,
    SelectOp, SelectionStep, StallMemory, SuggestionSummary, Update, ViewCamera, WorldModel, WorldState,
};
pub use review::{Review, ReviewStep, review, state_at};

/// What can go wrong with a session command; the service maps each to one gRPC status.
#[derive(Debug, Clone, PartialEq, thiserror::Error, serde::Serialize, serde::Deserialize)]
pub enum SessionError {
    /// The input is unusable; `field` names it (INVALID_ARGUMENT).
    #[error("invalid {field}: {reason}")]
    InvalidArgument { field: String, reason: String },
    /// The command does not fit the task's state (FAILED_PRECONDITION); says the phase.
    #[error("{reason}")]
    FailedPrecondition { phase: Phase, reason: String },
    /// The client does not hold control (PERMISSION_DENIED).
    #[error("{0}")]
    PermissionDenied(String),
    /// The journal could not be read or written (UNAVAILABLE / INTERNAL).
    #[error("journal: {0}")]
    Journal(String),
}

impl SessionError {
    pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> Self {
        Self::InvalidArgument { field: field.to_string(), reason: reason.into() }
    }
}
