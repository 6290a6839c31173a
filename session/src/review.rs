//! After-action review: a journal read back, step by step, without touching it. Each step is
//! one accepted input (who gave it, what it was, the events it logged, where the task stood
//! after it); the world state at any version is rebuilt by replaying up to it, exactly as a
//! restarted service would.

use std::path::Path;

use serde::Serialize;

use crate::SessionError;
use crate::journal::{self, JournalEntry};
use crate::model::{AutonomyLevel, Phase, WorldModel, WorldState};

/// One accepted input and where the task stood after it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReviewStep {
    pub version: u64,
    pub time_ms: u64,
    /// `supervisor <client>`, `robot`, `automatic` (a step the autonomy level granted) or
    /// `restart`.
    pub by: String,
    /// The command, update or step (`select`, `planned`, `execute`, ...).
    pub input: String,
    /// What the world model logged for it.
    pub events: Vec<String>,
    pub phase: Phase,
    pub autonomy: AutonomyLevel,
    pub controller: Option<String>,
}

/// A whole journal, read back.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Review {
    pub steps: Vec<ReviewStep>,
    /// A torn last line (the service died mid-write): left out of the review, and why.
    pub torn: Option<String>,
}

/// Every step of the journal at `path`, in version order. The file is only read.
pub fn review(path: impl AsRef<Path>) -> Result<Review, SessionError> {
    let path = path.as_ref();
    let mut model = WorldModel::new();
    let mut steps = Vec::new();
    let read = journal::read(path, &mut model, |entry, model| {
        steps.push(step(entry, model.state()));
        true
    })?;
    Ok(Review { steps, torn: read.torn })
}

/// The world state right after version `version` of the journal at `path` (0: the empty
/// world before the first input). The file is only read.
pub fn state_at(path: impl AsRef<Path>, version: u64) -> Result<WorldState, SessionError> {
    let path = path.as_ref();
    let mut model = WorldModel::new();
    if version > 0 {
        journal::read(path, &mut model, |entry, _| entry.version() < version)?;
    } else {
        // Nothing to replay, but the journal must still be there.
        std::fs::metadata(path).map_err(|e| SessionError::Journal(format!("{}: {e}", path.display())))?;
    }
    let reached = model.state().version;
    if reached != version {
        return Err(SessionError::InvalidArgument {
            field: "version".into(),
            reason: format!("{version} is past the journal's last version {reached}"),
        });
    }
    Ok(model.state().clone())
}

fn step(entry: &JournalEntry, state: &WorldState) -> ReviewStep {
    let (time_ms, by, input) = match entry {
        JournalEntry::Command { time_ms, client, command, .. } => {
            (*time_ms, format!("supervisor {client}"), command.name().to_string())
        }
        JournalEntry::Update { time_ms, update, .. } => (*time_ms, "robot".to_string(), update.name().to_string()),
        JournalEntry::Auto { time_ms, step, .. } => (*time_ms, "automatic".to_string(), step.clone()),
        JournalEntry::Interrupted { time_ms, .. } => (*time_ms, "restart".to_string(), "interrupted".to_string()),
    };
    let version = entry.version();
    ReviewStep {
        version,
        time_ms,
        by,
        input,
        events: state.events.iter().filter(|e| e.version == version).map(|e| e.text.clone()).collect(),
        phase: state.phase,
        autonomy: state.autonomy,
        controller: state.controller.clone(),
    }
}
