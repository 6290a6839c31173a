//! What each command does to the task, and when it is refused; and, from the same checks,
//! what the task allows now.

use std::collections::{HashMap, VecDeque};

use super::WorldModel;
use super::autonomy::AutonomyLevel;
use super::command::{Command, CommandKind};
use super::state::{Affordance, JointKind, Phase, PixelRect, Progress, SelectOp, SelectionStep, WorldState};
use crate::SessionError;

impl WorldModel {
    pub(super) fn apply_command(&mut self, client: &str, command: &Command) -> Result<String, SessionError> {
        let s = &self.state;
        // Control first: observers watch.
        match command {
            Command::TakeControl => {
                return match &s.controller {
                    Some(holder) if holder != client => {
                        Err(SessionError::PermissionDenied(format!("{holder} holds control; they must release it")))
                    }
                    Some(_) => Ok(format!("{client} keeps control")),
                    None => {
                        self.state.controller = Some(client.to_string());
                        Ok(format!("{client} took control"))
                    }
                };
            }
            _ if s.controller.as_deref() != Some(client) => {
                let holder = s.controller.as_deref().unwrap_or("nobody");
                return Err(SessionError::PermissionDenied(format!(
                    "{client} does not hold control ({holder} does): take control first"
                )));
            }
            _ => {}
        }
        self.transition(client, command)
    }

    /// A command's effect, control already checked (the robot's own steps come here too).
    pub(super) fn transition(&mut self, client: &str, command: &Command) -> Result<String, SessionError> {
        let phase = self.state.phase;
        let level = self.state.autonomy;
        if self.state.stowing
            && matches!(
                command,
                Command::PlanGrasps
                    | Command::ChooseGrasp(_)
                    | Command::Preview
                    | Command::Execute
                    | Command::Resume
                    | Command::ConfirmResume
                    | Command::Jog { .. }
                    | Command::StowArm
            )
        {
            return Err(self.precondition(command, "the arm is stowing: wait for it or cancel"));
        }
        let event = match command {
            Command::TakeControl => format!("{client} took control"),
            Command::ReleaseControl => {
                self.require(command, !matches!(phase, Phase::Executing), "pause or cancel the motion first")?;
                self.state.controller = None;
                format!("{client} released control")
            }
            Command::SetAutonomy(l) => {
                self.state.autonomy = *l;
                format!("autonomy set to {l:?}")
            }
            Command::Select { op, rect, view } => {
                self.require(
                    command,
                    !phase.has_plan() && phase != Phase::Interrupted,
                    "the task has a plan; cancel it or start a new task",
                )?;
                if *op != SelectOp::Clear {
                    let r = rect;
                    for (name, v) in [
                        ("rect.u_min", r.u_min),
                        ("rect.v_min", r.v_min),
                        ("rect.u_max", r.u_max),
                        ("rect.v_max", r.v_max),
                    ] {
                        if !v.is_finite() {
                            return Err(SessionError::invalid(name, format!("{v} is not finite")));
                        }
                    }
                    if r.u_max <= r.u_min {
                        return Err(SessionError::invalid("rect.u_max", "must exceed rect.u_min"));
                    }
                    if r.v_max <= r.v_min {
                        return Err(SessionError::invalid("rect.v_max", "must exceed rect.v_min"));
                    }
                }
                if phase.is_terminal() {
                    self.reset_task();
                }
                self.clear_after_selection();
                if *op == SelectOp::Clear {
                    self.state.selection_ops.clear();
                } else {
                    self.state.selection_ops.push(SelectionStep { op: *op, rect: *rect, view: *view });
                }
                self.state.phase = if self.state.selection_ops.is_empty() { Phase::Idle } else { Phase::Selecting };
                format!("selection: {op:?}")
            }
            Command::NextSuggestion | Command::PreviousSuggestion => {
                // Until there is a plan, stepping goes back to the suggestions: what was
                // built on the previous segment goes.
                self.require(
                    command,
                    !self.state.suggestions.is_empty()
                        && matches!(
                            phase,
                            Phase::Suggested
                                | Phase::SegmentAccepted
                                | Phase::AffordanceSet
                                | Phase::GraspsReady
                                | Phase::GraspChosen
                                | Phase::Previewed
                        ),
                    "there are no suggestions to step through (or the arm has a plan under way)",
                )?;
                if phase != Phase::Suggested {
                    self.clear_after_segment();
                    self.state.phase = Phase::Suggested;
                }
                let n = self.state.suggestions.len();
                let cur = self.state.current_suggestion.unwrap_or(0);
                let next = if matches!(command, Command::NextSuggestion) { (cur + 1) % n } else { (cur + n - 1) % n };
                self.state.current_suggestion = Some(next);
                format!("suggestion {next} of {n}")
            }
            Command::AcceptSegment => {
                // Manual: the selection itself is the segment; otherwise the current suggestion.
                let points = match (level, phase) {
                    (_, Phase::Suggested) => {
                        self.state.current_suggestion.and_then(|i| self.state.suggestions.get(i)).map(|s| s.points)
                    }
                    (AutonomyLevel::Manual, Phase::Selecting) => Some(self.state.selected_points),
                    _ => None,
                };
                let Some(points) = points.filter(|&p| p > 0) else {
                    return Err(self.precondition(
                        command,
                        "nothing to accept: select (and, above manual, wait for suggestions) first",
                    ));
                };
                self.state.segment_points = Some(points);
                self.state.phase = Phase::SegmentAccepted;
                format!("segment accepted ({points} points)")
            }
            Command::Fit => {
                self.require(
                    command,
                    level != AutonomyLevel::Manual,
                    "at the manual level the supervisor sets the axis (SetAffordance)",
                )?;
                self.require(
                    command,
                    matches!(phase, Phase::SegmentAccepted | Phase::AffordanceSet),
                    "accept a segment first",
                )?;
                "joint models requested".to_string()
            }
            Command::ChooseHypothesis(i) => {
                self.require(
                    command,
                    matches!(phase, Phase::AffordanceSet | Phase::GraspsReady | Phase::GraspChosen | Phase::Previewed),
                    "no joint models yet",
                )?;
                let Some(h) = self.state.hypotheses.get(*i).cloned() else {
                    return Err(SessionError::invalid(
                        "hypothesis",
                        format!("{i} is beyond the {} hypotheses", self.state.hypotheses.len()),
                    ));
                };
                self.state.chosen_hypothesis = Some(*i);
                self.state.affordance_proposed = Some(h.affordance);
                self.state.affordance = Some(h.affordance);
                self.invalidate_grasps();
                format!("hypothesis {i}: {}", h.description)
            }
            Command::SetAffordance(a) => {
                let a = a.validated("affordance")?;
                self.require(
                    command,
                    matches!(
                        phase,
                        Phase::SegmentAccepted
                            | Phase::AffordanceSet
                            | Phase::GraspsReady
                            | Phase::GraspChosen
                            | Phase::Previewed
                            | Phase::Paused
                    ),
                    "accept a segment first",
                )?;
                if self.state.affordance_proposed.is_none() {
                    self.state.affordance_proposed = Some(a);
                }
                self.state.affordance = Some(a);
                self.invalidate_grasps();
                "affordance set by the supervisor".to_string()
            }
            Command::AdjustAxis { axis_point_m, axis_direction } => {
                let mut a = self.adjustable(command)?;
                a.axis_point_m = *axis_point_m;
                a.axis_direction = *axis_direction;
                let a = a.validated("affordance")?;
                self.state.affordance = Some(a);
                self.invalidate_grasps();
                "axis adjusted".to_string()
            }
            Command::AdjustGrasp { grasp_point_m, force_direction } => {
                let mut a = self.adjustable(command)?;
                a.grasp_point_m = *grasp_point_m;
                a.force_direction = *force_direction;
                let a = a.validated("affordance")?;
                self.state.affordance = Some(a);
                self.invalidate_grasps();
                "grasp point and force adjusted".to_string()
            }
            Command::SetGoal(goal) => {
                let mut a = self.adjustable(command)?;
                a.goal = *goal;
                let a = a.validated("affordance")?;
                self.state.affordance = Some(a);
                self.invalidate_plan();
                // Not while paused: the hand may be on the part. (From either phase the plan's
                // invalidation has left GraspChosen.)
                if self.state.grasp_picked_by_robot && matches!(phase, Phase::GraspChosen | Phase::Previewed) {
                    self.state.chosen_grasp = None;
                    self.state.grasp_picked_by_robot = false;
                    self.state.phase = Phase::GraspsReady;
                    format!("goal set to {goal}: the robot picks the grasp again for it")
                } else {
                    format!("goal set to {goal}")
                }
            }
            Command::PlanGrasps => {
                self.require(
                    command,
                    matches!(phase, Phase::AffordanceSet | Phase::GraspsReady | Phase::GraspChosen),
                    "set the affordance first",
                )?;
                "grasps requested".to_string()
            }
            Command::ChooseGrasp(choice) => {
                self.require(
                    command,
                    matches!(phase, Phase::GraspsReady | Phase::GraspChosen | Phase::Previewed),
                    "no grasp candidates yet",
                )?;
                if choice.is_none() {
                    self.require(
                        command,
                        level != AutonomyLevel::Manual,
                        "at the manual level the supervisor picks the grasp",
                    )?;
                }
                if let Some(i) = choice
                    && *i >= self.state.grasps.len()
                {
                    return Err(SessionError::invalid(
                        "grasp",
                        format!("{i} is beyond the {} candidates", self.state.grasps.len()),
                    ));
                }
                self.state.chosen_grasp = *choice;
                self.state.grasp_picked_by_robot = false;
                self.invalidate_plan();
                self.state.phase = if choice.is_some() { Phase::GraspChosen } else { Phase::GraspsReady };
                match choice {
                    Some(i) => format!("grasp {i} chosen"),
                    None => "the robot picks the grasp".to_string(),
                }
            }
            Command::Preview => {
                self.require(command, matches!(phase, Phase::GraspChosen | Phase::Previewed), "choose a grasp first")?;
                "plan requested".to_string()
            }
            Command::Execute => {
                self.require(command, phase == Phase::Previewed, "preview a plan first")?;
                self.state.phase = Phase::Executing;
                self.state.progress = Some(Progress { fraction: 0.0, time_s: 0.0 });
                "execution started".to_string()
            }
            Command::Pause => {
                self.require(command, phase == Phase::Executing, "nothing is moving")?;
                self.state.phase = Phase::Paused;
                "paused".to_string()
            }
            Command::Resume => {
                self.require(command, phase == Phase::Paused, "not paused")?;
                self.require(command, self.state.plan.is_some(), "the plan changed; preview again")?;
                self.state.phase = Phase::Executing;
                "resumed".to_string()
            }
            // A stow is stopped, the task left as it is.
            Command::Cancel if self.state.stowing => "stow cancelled".to_string(),
            Command::Cancel => {
                self.require(command, !phase.is_terminal() && phase != Phase::Idle, "there is no task to cancel")?;
                self.state.phase = Phase::Cancelled;
                "cancelled".to_string()
            }
            Command::ConfirmResume => {
                self.require(command, phase == Phase::Interrupted, "the task was not interrupted")?;
                // Grasps and plan were made from where the arm and the scene were: the robot
                // plans them again from where they are now; the affordance stands.
                if self.state.affordance.is_some() {
                    self.invalidate_grasps();
                } else {
                    self.invalidate_plan();
                    self.state.phase =
                        if self.state.segment_points.is_some() { Phase::SegmentAccepted } else { Phase::Selecting };
                }
                "supervisor confirmed after the restart: grasps and plan again from the arm's pose".to_string()
            }
            Command::NewTask => {
                self.require(command, !matches!(phase, Phase::Executing), "pause or cancel the motion first")?;
                self.reset_task();
                "new task".to_string()
            }
            Command::Jog { joint, delta, holding_at_m } => {
                self.require(
                    command,
                    level == AutonomyLevel::Manual,
                    "joint-by-joint teleoperation is for the manual level",
                )?;
                self.require(
                    command,
                    !matches!(phase, Phase::Executing | Phase::Paused | Phase::Interrupted),
                    "a plan is under way: cancel it first",
                )?;
                if !(delta.is_finite() && *delta != 0.0 && delta.abs() <= 1.0) {
                    return Err(SessionError::invalid(
                        "jog_joint.delta",
                        format!("{delta}: must be non-zero, at most 1 in size"),
                    ));
                }
                if let Some(p) = holding_at_m
                    && !p.iter().all(|c| c.is_finite())
                {
                    return Err(SessionError::invalid("jog_joint.holding_at_in_base", "must be finite"));
                }
                format!("jog joint {joint} by {delta:+.3}{}", if holding_at_m.is_some() { " holding" } else { "" })
            }
            Command::StowArm => {
                self.require(
                    command,
                    !matches!(
                        phase,
                        Phase::GraspChosen | Phase::Previewed | Phase::Executing | Phase::Paused | Phase::Interrupted
                    ),
                    "a plan is prepared or under way: cancel it (or start a new task) first",
                )?;
                self.state.stowing = true;
                "stowing the arm".to_string()
            }
        };
        Ok(event)
    }

    fn adjustable(&self, command: &Command) -> Result<Affordance, SessionError> {
        let ok = matches!(
            self.state.phase,
            Phase::AffordanceSet | Phase::GraspsReady | Phase::GraspChosen | Phase::Previewed | Phase::Paused
        );
        self.require(command, ok, "set or fit an affordance first (and pause a moving arm)")?;
        self.state.affordance.ok_or_else(|| self.precondition(command, "no affordance"))
    }

    /// A changed affordance invalidates grasps (they depend on the grasp point) and plans.
    pub(super) fn invalidate_grasps(&mut self) {
        self.state.grasps.clear();
        self.state.chosen_grasp = None;
        self.state.grasp_picked_by_robot = false;
        self.state.plan = None;
        self.state.progress = None;
        self.state.phase = Phase::AffordanceSet;
    }

    fn invalidate_plan(&mut self) {
        self.state.plan = None;
        if matches!(self.state.phase, Phase::Previewed | Phase::Paused) {
            self.state.phase = if self.state.grasps.is_empty() { Phase::AffordanceSet } else { Phase::GraspChosen };
        }
    }

    fn clear_after_selection(&mut self) {
        self.state.suggestions.clear();
        self.state.current_suggestion = None;
        self.clear_after_segment();
        self.state.estimate = None;
    }

    /// Everything built on the accepted segment.
    fn clear_after_segment(&mut self) {
        let s = &mut self.state;
        s.segment_points = None;
        s.hypotheses.clear();
        s.no_model_reason = None;
        s.chosen_hypothesis = None;
        s.affordance_proposed = None;
        s.affordance = None;
        s.grasps.clear();
        s.chosen_grasp = None;
        s.grasp_picked_by_robot = false;
        s.plan = None;
        s.progress = None;
    }

    fn reset_task(&mut self) {
        self.clear_after_selection();
        let s = &mut self.state;
        s.frame_id = None;
        s.selection_id = None;
        s.selection_ops.clear();
        s.selected_points = 0;
        s.phase = Phase::Idle;
    }
}

impl WorldState {
    /// Recomputes the derived fields from the others: each command kind is tried on a copy
    /// of the state through [`WorldModel::transition`] itself, so what the state says is
    /// allowed is what the state machine accepts.
    pub(super) fn refresh_derived(&mut self) {
        // The event log plays no part in what is accepted: the copies go without it.
        let events = std::mem::take(&mut self.events);
        let allowed: Vec<CommandKind> =
            CommandKind::ALL.into_iter().filter(|&kind| probes(kind, self).iter().any(|c| accepts(self, c))).collect();
        self.events = events;
        self.adjustable = [CommandKind::AdjustAxis, CommandKind::AdjustGrasp, CommandKind::SetGoal]
            .iter()
            .all(|k| allowed.contains(k));
        self.allowed_commands = allowed;
        self.frame_frozen = self.phase.frame_frozen();
    }
}

/// Stands in for the client in control: control is not what the probes ask about.
const PROBE_CLIENT: &str = "probe";
/// A jog's size for the probe, radians or metres: within the accepted range, which is all
/// the check asks of it.
const PROBE_JOG_DELTA: f64 = 0.01;

/// Whether the state machine accepts `command` in `state` from the client in control.
fn accepts(state: &WorldState, command: &Command) -> bool {
    let mut probe = WorldModel { state: state.clone(), outcomes: HashMap::new(), outcome_order: VecDeque::new() };
    probe.transition(PROBE_CLIENT, command).is_ok()
}

/// Commands of `kind` with arguments the state offers (its own affordance, indices into its
/// own lists); the kind is allowed when any of them is accepted.
fn probes(kind: CommandKind, s: &WorldState) -> Vec<Command> {
    // Without an affordance in force the checks that need one refuse before its values count.
    let a = s.affordance.unwrap_or(Affordance {
        joint: JointKind::Revolute,
        axis_point_m: [0.0; 3],
        axis_direction: [0.0, 0.0, 1.0],
        grasp_point_m: [0.0; 3],
        force_direction: [1.0, 0.0, 0.0],
        goal: 1.0,
    });
    let one = |c: Command| vec![c];
    match kind {
        CommandKind::TakeControl => one(Command::TakeControl),
        CommandKind::ReleaseControl => one(Command::ReleaseControl),
        CommandKind::SetAutonomy => one(Command::SetAutonomy(s.autonomy)),
        // Clearing: the task's checks come before the rectangle's.
        CommandKind::Select => one(Command::Select {
            op: SelectOp::Clear,
            rect: PixelRect { u_min: 0.0, v_min: 0.0, u_max: 1.0, v_max: 1.0 },
            view: None,
        }),
        CommandKind::NextSuggestion => one(Command::NextSuggestion),
        CommandKind::PreviousSuggestion => one(Command::PreviousSuggestion),
        CommandKind::AcceptSegment => one(Command::AcceptSegment),
        CommandKind::Fit => one(Command::Fit),
        CommandKind::ChooseHypothesis => one(Command::ChooseHypothesis(s.chosen_hypothesis.unwrap_or(0))),
        CommandKind::SetAffordance => one(Command::SetAffordance(a)),
        CommandKind::AdjustAxis => {
            one(Command::AdjustAxis { axis_point_m: a.axis_point_m, axis_direction: a.axis_direction })
        }
        CommandKind::AdjustGrasp => {
            one(Command::AdjustGrasp { grasp_point_m: a.grasp_point_m, force_direction: a.force_direction })
        }
        CommandKind::SetGoal => one(Command::SetGoal(a.goal)),
        CommandKind::PlanGrasps => one(Command::PlanGrasps),
        // The supervisor's choice, or the robot's pick (refused at the manual level).
        CommandKind::ChooseGrasp => {
            vec![Command::ChooseGrasp(Some(s.chosen_grasp.unwrap_or(0))), Command::ChooseGrasp(None)]
        }
        CommandKind::Preview => one(Command::Preview),
        CommandKind::Execute => one(Command::Execute),
        CommandKind::Pause => one(Command::Pause),
        CommandKind::Resume => one(Command::Resume),
        CommandKind::Cancel => one(Command::Cancel),
        CommandKind::ConfirmResume => one(Command::ConfirmResume),
        CommandKind::NewTask => one(Command::NewTask),
        CommandKind::JogJoint => one(Command::Jog { joint: 0, delta: PROBE_JOG_DELTA, holding_at_m: None }),
        CommandKind::StowArm => one(Command::StowArm),
    }
}
