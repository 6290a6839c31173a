//! Autonomy levels and the steps the robot takes on its own.

use serde::{Deserialize, Serialize};

use super::command::Command;
use super::state::{Phase, WorldState};
use super::{Change, WorldModel};
use crate::SessionError;

/// The robot's own steps in a row after one command, at most (a safety net against a loop).
pub const MAX_AUTO_STEPS_PER_COMMAND: usize = 16;

/// Levels of automation after Parasuraman, Sheridan & Wickens (2000), from the supervisor
/// doing each step to the robot going ahead under his veto.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutonomyLevel {
    /// The supervisor sets the segment, the axis and the grasp himself; the robot proposes
    /// nothing and fits nothing.
    #[default]
    Manual,
    /// The robot proposes (segments, joint models, grasps); the supervisor picks each.
    Suggest,
    /// The robot prepares everything from the supervisor's selection and executes on approval.
    Approve,
    /// The robot prepares and executes on its own; the supervisor may pause or cancel.
    Supervised,
}
impl WorldModel {
    /// What the robot should do next on its own at the current autonomy level, if anything.
    pub fn next_automatic_step(&self) -> Option<AutoStep> {
        let s = &self.state;
        let step = match (s.autonomy, s.phase) {
            (AutonomyLevel::Manual, _) => None,
            // Suggest: only what produces proposals; the supervisor picks each.
            (AutonomyLevel::Suggest, Phase::SegmentAccepted) => Some(AutoStep::Fit),
            (AutonomyLevel::Suggest, Phase::AffordanceSet) if s.grasps.is_empty() && s.affordance.is_some() => {
                Some(AutoStep::PlanGrasps)
            }
            (AutonomyLevel::Suggest, _) => None,
            (_, Phase::Suggested) => Some(AutoStep::AcceptSegment),
            (_, Phase::SegmentAccepted) => Some(AutoStep::Fit),
            (_, Phase::AffordanceSet) if s.affordance.is_some() => Some(AutoStep::PlanGrasps),
            (_, Phase::GraspsReady) => Some(AutoStep::PickGrasp),
            (_, Phase::GraspChosen) => Some(AutoStep::Preview),
            (AutonomyLevel::Supervised, Phase::Previewed) => Some(AutoStep::Execute),
            _ => None,
        };
        // Grasps and plans start from where the arm will be once stowed.
        step.filter(|st| {
            !(s.stowing
                && matches!(st, AutoStep::PlanGrasps | AutoStep::PickGrasp | AutoStep::Preview | AutoStep::Execute))
        })
    }
}

impl WorldModel {
    /// Applies one of the robot's own steps that changes the task by itself (accepting the
    /// current suggestion, executing a previewed plan). The others (fit, plan grasps, pick a
    /// grasp, preview) are work the service does and reports as [`Update`](super::Update)s.
    pub fn auto_step(&mut self, step: AutoStep, time_ms: u64) -> Result<Change, SessionError> {
        let command = match step {
            AutoStep::AcceptSegment => Command::AcceptSegment,
            AutoStep::Execute => Command::Execute,
            other => {
                return Err(SessionError::invalid("step", format!("{other:?} is reported as an update, not applied")));
            }
        };
        if self.next_automatic_step() != Some(step) {
            return Err(self.precondition(
                &command,
                format!("the robot may not {step:?} at the {:?} level now", self.state.autonomy),
            ));
        }
        let event = self.transition("robot", &command)?;
        self.commit(format!("robot: {event}"), time_ms);
        Ok(self.last_change())
    }
}

/// A step the robot takes on its own (see [`WorldModel::next_automatic_step`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoStep {
    AcceptSegment,
    Fit,
    PlanGrasps,
    PickGrasp,
    Preview,
    Execute,
}

/// The robot's own step that failed or stalled last, with what it was tried on: it is not
/// tried again (and not reported again) until the task or the arm's pose changes, so that a
/// supervisor taking or releasing control does not wait for the same failure each time.
#[derive(Debug, Clone, Default)]
pub struct StallMemory {
    stalled: Option<(AutoStep, WorldState)>,
}

impl StallMemory {
    /// `step` stalled last on what `state` offers it now: not worth trying again.
    pub fn blocks(&self, step: AutoStep, state: &WorldState) -> bool {
        self.stalled.as_ref().is_some_and(|(s, inputs)| *s == step && *inputs == step_inputs(state))
    }

    /// `step` failed or stalled; `state` is the world after it, since what the step wrote
    /// (its event, a fault) is part of what it was tried on.
    pub fn record(&mut self, step: AutoStep, state: &WorldState) {
        self.stalled = Some((step, step_inputs(state)));
    }

    /// A step was taken: nothing is held back any more.
    pub fn clear(&mut self) {
        self.stalled = None;
    }

    /// A command that moves the arm by itself (a jog, a stow) clears the memory: what was out
    /// of the arm's reach may not be any more. The task's own motions change the task, and
    /// with it what a step is tried on.
    pub fn on_command(&mut self, command: &Command) {
        if matches!(command, Command::StowArm | Command::Jog { .. }) {
            self.clear();
        }
    }
}

/// What a robot step depends on: the world model less what changes with every command.
fn step_inputs(state: &WorldState) -> WorldState {
    WorldState { version: 0, controller: None, events: Default::default(), ..state.clone() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Affordance, EventRecord, JointKind};

    /// A task waiting for its grasps, as the robot's step last saw it.
    fn waiting_for_grasps() -> WorldState {
        WorldState {
            version: 12,
            phase: Phase::AffordanceSet,
            autonomy: AutonomyLevel::Approve,
            controller: Some("alice".into()),
            affordance: Some(Affordance {
                joint: JointKind::Revolute,
                axis_point_m: [0.8, 0.1, 0.9],
                axis_direction: [0.0, 0.0, 1.0],
                grasp_point_m: [0.75, 0.05, 0.95],
                force_direction: [-1.0, 0.0, 0.0],
                goal: 0.5,
            }),
            ..WorldState::default()
        }
    }

    #[test]
    fn nothing_is_held_back_until_a_step_stalls() {
        let memory = StallMemory::default();
        assert!(!memory.blocks(AutoStep::PlanGrasps, &waiting_for_grasps()));
    }

    #[test]
    fn a_stalled_step_is_held_back_on_the_same_inputs_whoever_has_control() {
        let state = waiting_for_grasps();
        let mut memory = StallMemory::default();
        memory.record(AutoStep::PlanGrasps, &state);
        assert!(memory.blocks(AutoStep::PlanGrasps, &state));
        // Control changing hands, and the events and versions that come with it, are no new
        // inputs for the step.
        let mut handed_over = state.clone();
        handed_over.version += 3;
        handed_over.controller = None;
        handed_over.events.push_back(EventRecord { version: 15, time_ms: 9, text: "alice released control".into() });
        assert!(memory.blocks(AutoStep::PlanGrasps, &handed_over));
        // Another step is not held back by it.
        assert!(!memory.blocks(AutoStep::Preview, &state));
    }

    #[test]
    fn a_stalled_step_goes_again_once_the_task_changes() {
        let state = waiting_for_grasps();
        let mut memory = StallMemory::default();
        memory.record(AutoStep::PlanGrasps, &state);
        let mut moved_goal = state.clone();
        if let Some(a) = moved_goal.affordance.as_mut() {
            a.goal = 0.3;
        }
        assert!(!memory.blocks(AutoStep::PlanGrasps, &moved_goal));
        let other_level = WorldState { autonomy: AutonomyLevel::Supervised, ..state };
        assert!(!memory.blocks(AutoStep::PlanGrasps, &other_level));
    }

    #[test]
    fn a_step_taken_clears_the_memory() {
        let state = waiting_for_grasps();
        let mut memory = StallMemory::default();
        memory.record(AutoStep::PlanGrasps, &state);
        memory.clear();
        assert!(!memory.blocks(AutoStep::PlanGrasps, &state));
    }

    #[test]
    fn only_commands_that_move_the_arm_by_themselves_clear_the_memory() {
        let state = waiting_for_grasps();
        let jog = Command::Jog { joint: 2, delta: 0.1, holding_at_m: None };
        for command in [Command::StowArm, jog] {
            let mut memory = StallMemory::default();
            memory.record(AutoStep::PlanGrasps, &state);
            memory.on_command(&command);
            assert!(!memory.blocks(AutoStep::PlanGrasps, &state), "{command:?}");
        }
        for command in [Command::TakeControl, Command::ReleaseControl, Command::Execute, Command::Cancel] {
            let mut memory = StallMemory::default();
            memory.record(AutoStep::PlanGrasps, &state);
            memory.on_command(&command);
            assert!(memory.blocks(AutoStep::PlanGrasps, &state), "{command:?}");
        }
    }
}
