//! The world model's state and its state machine (thesis 3.5-3.7; docs/design.md, Architecture).
//!
//! Two kinds of input change it: the supervisor's [`Command`]s (from whichever client holds
//! control) and the robot's [`Update`]s (perception and planner results, execution progress,
//! brought in by the service). Every accepted input increments the version by one and is
//! described by one [`Change`]. The model is pure: no I/O, no clock (callers pass the time),
//! so the journal can replay it exactly.
//!
//! Frames: points and directions are in the robot's `base_link`, metres and radians.

mod autonomy;
mod command;
mod state;
mod transition;
mod update;

use std::collections::{HashMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::SessionError;

pub use autonomy::{AutoStep, AutonomyLevel, MAX_AUTO_STEPS_PER_COMMAND, StallMemory};
pub use command::{Command, CommandKind};
pub use state::{
    Affordance, EstimateSummary, EventRecord, GraspSummary, HypothesisSummary, Intrinsics, JointKind, MAX_EVENTS,
    Phase, PixelRect, PlanSummary, Progress, SelectOp, SelectionStep, SuggestionSummary, ViewCamera, WorldState,
};
pub use update::Update;

/// Command ids remembered for retries.
pub const MAX_REMEMBERED_COMMANDS: usize = 1024;

/// One accepted input and the state after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    pub version: u64,
    pub time_ms: u64,
    /// What happened, in words (also the newest event).
    pub event: String,
    pub state: WorldState,
}

/// The outcome of a command, remembered by id for retries.
pub type Outcome = Result<u64, SessionError>;

/// The world model: state plus the memory of recent command ids.
#[derive(Debug, Clone, Default)]
pub struct WorldModel {
    state: WorldState,
    outcomes: HashMap<String, Outcome>,
    outcome_order: VecDeque<String>,
}

impl WorldModel {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn state(&self) -> &WorldState {
        &self.state
    }

    /// The outcome of an earlier command with this id, if remembered.
    pub fn outcome_of(&self, command_id: &str) -> Option<&Outcome> {
        self.outcomes.get(command_id)
    }

    /// Applies a supervisor command from `client`. A command id seen before returns its first
    /// outcome and changes nothing (a retried command acts once). On success the change is
    /// returned; an error changes nothing but is remembered too.
    pub fn command(
        &mut self,
        client: &str,
        command_id: &str,
        command: &Command,
        time_ms: u64,
    ) -> Result<Option<Change>, SessionError> {
        if command_id.is_empty() || command_id.len() > 128 {
            return Err(SessionError::invalid("command_id", "needs 1..=128 characters"));
        }
        if client.is_empty() || client.len() > 128 {
            return Err(SessionError::invalid("client_id", "needs 1..=128 characters"));
        }
        if let Some(previous) = self.outcomes.get(command_id) {
            return previous.clone().map(|_| None);
        }
        let result = self.apply_command(client, command);
        let outcome = match result {
            Ok(event) => Ok(self.commit(event, time_ms)),
            Err(e) => Err(e),
        };
        self.remember(command_id, outcome.clone());
        outcome.map(|_| Some(self.last_change()))
    }

    /// Applies a robot-side update.
    pub fn update(&mut self, update: &Update, time_ms: u64) -> Result<Change, SessionError> {
        let event = self.apply_update(update)?;
        self.commit(event, time_ms);
        Ok(self.last_change())
    }

    /// After a restart replayed the journal: a task that was moving is interrupted, the
    /// robot being stopped, and so is a stow. Returns the change when there was one.
    pub fn interrupt_after_restart(&mut self, time_ms: u64) -> Option<Change> {
        if self.state.stowing {
            // The stow's motion stopped with the old process's heartbeats.
            // (Never with a task moving: a stow waits for no plan.)
            self.state.stowing = false;
            self.commit("service restarted: the stow was stopped".into(), time_ms);
            return Some(self.last_change());
        }
        if matches!(self.state.phase, Phase::Executing | Phase::Paused) {
            self.state.phase = Phase::Interrupted;
            self.commit("service restarted: the robot is stopped; confirm to go on".into(), time_ms);
            Some(self.last_change())
        } else {
            None
        }
    }

    fn remember(&mut self, id: &str, outcome: Outcome) {
        self.outcomes.insert(id.to_string(), outcome);
        self.outcome_order.push_back(id.to_string());
        while self.outcome_order.len() > MAX_REMEMBERED_COMMANDS {
            if let Some(old) = self.outcome_order.pop_front() {
                self.outcomes.remove(&old);
            }
        }
    }

    fn commit(&mut self, event: String, time_ms: u64) -> u64 {
        self.state.version += 1;
        let version = self.state.version;
        self.state.events.push_back(EventRecord { version, time_ms, text: event });
        while self.state.events.len() > MAX_EVENTS {
            self.state.events.pop_front();
        }
        self.state.refresh_derived();
        version
    }

    fn last_change(&self) -> Change {
        let last =
            self.state.events.back().cloned().unwrap_or(EventRecord { version: 0, time_ms: 0, text: String::new() });
        Change { version: self.state.version, time_ms: last.time_ms, event: last.text, state: self.state.clone() }
    }

    fn precondition(&self, command: &Command, why: impl Into<String>) -> SessionError {
        SessionError::FailedPrecondition {
            phase: self.state.phase,
            reason: format!("{} refused in phase {:?}: {}", command.name(), self.state.phase, why.into()),
        }
    }

    fn require(&self, command: &Command, ok: bool, why: &str) -> Result<(), SessionError> {
        if ok { Ok(()) } else { Err(self.precondition(command, why)) }
    }
}
