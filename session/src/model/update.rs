//! The robot's updates and what each does to the task.

use serde::{Deserialize, Serialize};

use super::WorldModel;
use super::state::{EstimateSummary, GraspSummary, HypothesisSummary, Phase, PlanSummary, Progress, SuggestionSummary};
use crate::SessionError;

/// A result from the robot's side (perception, planner, executor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Update {
    /// The selection after a rectangle operation, on the frozen frame.
    Selection {
        frame_id: u64,
        selection_id: u64,
        points: u32,
    },
    Suggestions(Vec<SuggestionSummary>),
    Fitted {
        hypotheses: Vec<HypothesisSummary>,
        no_model_reason: Option<String>,
    },
    Grasps(Vec<GraspSummary>),
    /// The robot's pick when the supervisor let it choose.
    GraspPicked(usize),
    Planned(PlanSummary),
    Progress(Progress),
    Estimate(EstimateSummary),
    Finished {
        success: bool,
        reason: String,
    },
    /// Something failed outside the state machine (a planner error, ...): logged.
    Fault(String),
    /// The robot stopped by itself mid-motion (e.g. the supervisor's heartbeat went
    /// stale); the task pauses until the supervisor resumes or cancels.
    Halted(String),
    /// The stow the supervisor asked for ended.
    Stowed {
        success: bool,
        reason: String,
    },
    /// After a restart the task's selection was made again on a fresh frame.
    Rebound {
        frame_id: u64,
        selection_id: u64,
    },
}

impl Update {
    /// The update's name, as in the journal.
    pub fn name(&self) -> &'static str {
        match self {
            Update::Selection { .. } => "selection",
            Update::Suggestions(_) => "suggestions",
            Update::Fitted { .. } => "fitted",
            Update::Grasps(_) => "grasps",
            Update::GraspPicked(_) => "grasp_picked",
            Update::Planned(_) => "planned",
            Update::Progress(_) => "progress",
            Update::Estimate(_) => "estimate",
            Update::Finished { .. } => "finished",
            Update::Fault(_) => "fault",
            Update::Halted(_) => "halted",
            Update::Stowed { .. } => "stowed",
            Update::Rebound { .. } => "rebound",
        }
    }
}

impl WorldModel {
    pub(super) fn apply_update(&mut self, update: &Update) -> Result<String, SessionError> {
        let phase = self.state.phase;
        let stale = |what: &str| SessionError::FailedPrecondition {
            phase,
            reason: format!("{what} arrived in phase {phase:?}: ignored"),
        };
        Ok(match update {
            Update::Selection { frame_id, selection_id, points } => {
                if phase != Phase::Selecting {
                    return Err(stale("a selection"));
                }
                self.state.frame_id = Some(*frame_id);
                self.state.selection_id = Some(*selection_id);
                self.state.selected_points = *points;
                format!("{points} points selected on frame {frame_id}")
            }
            Update::Suggestions(list) => {
                if phase != Phase::Selecting {
                    return Err(stale("suggestions"));
                }
                self.state.suggestions = list.clone();
                self.state.current_suggestion = (!list.is_empty()).then_some(0);
                if !list.is_empty() {
                    self.state.phase = Phase::Suggested;
                }
                format!("{} segment suggestions", list.len())
            }
            Update::Fitted { hypotheses, no_model_reason } => {
                if !matches!(phase, Phase::SegmentAccepted | Phase::AffordanceSet) {
                    return Err(stale("joint models"));
                }
                let mut checked = Vec::with_capacity(hypotheses.len());
                for h in hypotheses {
                    let affordance = h.affordance.validated("hypotheses")?;
                    checked.push(HypothesisSummary { affordance, ..h.clone() });
                }
                let hypotheses = &checked;
                self.state.hypotheses = checked.clone();
                self.state.no_model_reason = no_model_reason.clone();
                match hypotheses.first() {
                    Some(h) => {
                        self.state.chosen_hypothesis = Some(0);
                        self.state.affordance_proposed = Some(h.affordance);
                        self.state.affordance = Some(h.affordance);
                        self.invalidate_grasps();
                        format!("{} joint models; best: {}", hypotheses.len(), h.description)
                    }
                    None => format!("no joint model: {}", no_model_reason.as_deref().unwrap_or("unknown")),
                }
            }
            Update::Grasps(list) => {
                if phase != Phase::AffordanceSet && phase != Phase::GraspsReady {
                    return Err(stale("grasps"));
                }
                self.state.grasps = list.clone();
                self.state.chosen_grasp = None;
                self.state.grasp_picked_by_robot = false;
                self.state.phase = if list.is_empty() { Phase::AffordanceSet } else { Phase::GraspsReady };
                format!("{} grasp candidates", list.len())
            }
            Update::GraspPicked(i) => {
                if phase != Phase::GraspsReady || *i >= self.state.grasps.len() {
                    return Err(stale("a grasp pick"));
                }
                self.state.chosen_grasp = Some(*i);
                self.state.grasp_picked_by_robot = true;
                self.state.phase = Phase::GraspChosen;
                format!("the robot picked grasp {i}")
            }
            Update::Planned(plan) => {
                if !matches!(phase, Phase::GraspChosen | Phase::Previewed) {
                    return Err(stale("a plan"));
                }
                self.state.plan = Some(plan.clone());
                self.state.phase = Phase::Previewed;
                format!(
                    "plan: {} waypoints, {:.1} s, {:.0}% reachable",
                    plan.waypoints,
                    plan.duration_s,
                    plan.reachable_fraction * 100.0
                )
            }
            Update::Progress(p) => {
                if !matches!(phase, Phase::Executing | Phase::Paused) {
                    return Err(stale("progress"));
                }
                self.state.progress = Some(*p);
                format!("progress {:.0}%", p.fraction * 100.0)
            }
            Update::Estimate(e) => {
                self.state.estimate = Some(e.clone());
                if e.reason.is_empty() {
                    format!("joint from motion: {} ({:.2})", e.class, e.confidence)
                } else {
                    format!("joint from motion: {} ({:.2}): {}", e.class, e.confidence, e.reason)
                }
            }
            Update::Finished { success, reason } => {
                if !matches!(phase, Phase::Executing | Phase::Paused) {
                    return Err(stale("the end of execution"));
                }
                self.state.phase = if *success { Phase::Succeeded } else { Phase::Failed };
                format!("execution {}: {reason}", if *success { "succeeded" } else { "failed" })
            }
            Update::Fault(reason) => format!("fault: {reason}"),
            Update::Stowed { success, reason } => {
                if !self.state.stowing {
                    return Err(stale("the end of a stow"));
                }
                self.state.stowing = false;
                if *success { format!("arm stowed: {reason}") } else { format!("stow failed: {reason}") }
            }
            Update::Rebound { frame_id, selection_id } => {
                if matches!(phase, Phase::Executing | Phase::Paused) {
                    return Err(stale("a new frame for the selection"));
                }
                self.state.frame_id = Some(*frame_id);
                self.state.selection_id = Some(*selection_id);
                format!("selection made again on frame {frame_id} (selection {selection_id})")
            }
            Update::Halted(reason) => {
                if phase != Phase::Executing {
                    return Err(stale("a stop"));
                }
                self.state.phase = Phase::Paused;
                format!("robot stopped: {reason}")
            }
        })
    }
}
