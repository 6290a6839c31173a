//! The world model's state and its state machine (thesis 3.5-3.7, design note section 2).
//!
//! Two kinds of input change it: the supervisor's [`Command`]s (from whichever client holds
//! control) and the robot's [`Update`]s (perception and planner results, execution progress,
//! brought in by the service). Every accepted input increments the version by one and is
//! described by one [`Change`]. The model is pure: no I/O, no clock (callers pass the time),
//! so the journal can replay it exactly.
//!
//! Frames: points and directions are in the robot's `base_link`, metres and radians.

use std::collections::{HashMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::SessionError;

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

/// Where the task stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Nothing selected.
    #[default]
    Idle,
    /// A selection exists on a frozen frame.
    Selecting,
    /// Segment suggestions are in; one is current.
    Suggested,
    /// The supervisor accepted a segment.
    SegmentAccepted,
    /// An affordance (joint, axis, grasp point, force) is set, fitted or by hand.
    AffordanceSet,
    /// Grasp candidates are in.
    GraspsReady,
    /// A grasp is chosen.
    GraspChosen,
    /// A plan is previewed and can be executed.
    Previewed,
    Executing,
    Paused,
    Succeeded,
    Failed,
    Cancelled,
    /// The service restarted while the robot was moving: the robot is stopped and the
    /// supervisor confirms before anything moves again.
    Interrupted,
}

impl Phase {
    pub fn is_terminal(self) -> bool {
        matches!(self, Phase::Succeeded | Phase::Failed | Phase::Cancelled)
    }

    /// The task has a plan that belongs to the current affordance and grasp.
    fn has_plan(self) -> bool {
        matches!(self, Phase::Previewed | Phase::Executing | Phase::Paused)
    }
}

/// A rectangle operation of the selection, in the named view's pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RectOp {
    Add,
    Intersect,
    Remove,
    Clear,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelRect {
    pub u_min: f64,
    pub v_min: f64,
    pub u_max: f64,
    pub v_max: f64,
}

/// The camera a GUI drew a rectangle in: its own image and where it looks from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewCamera {
    pub width: u32,
    pub height: u32,
    /// Pinhole intrinsics, pixels.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `view_from_camera` (the frame's camera in the view's optical frame): translation, metres.
    pub view_from_camera_translation_m: [f64; 3],
    /// Its rotation, unit quaternion x, y, z, w.
    pub view_from_camera_rotation_xyzw: [f64; 4],
}

/// One rectangle of the selection as the supervisor drew it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SelectionStep {
    pub op: RectOp,
    pub rect: PixelRect,
    /// None: drawn in the sensor's own image.
    pub view: Option<ViewCamera>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointType {
    Revolute,
    Prismatic,
}

/// The affordance the supervisor approves: joint, axis, grasp point, initial force, goal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Affordance {
    pub joint: JointType,
    /// A point on the axis (revolute) or any point along the motion (prismatic).
    pub axis_point_m: [f64; 3],
    /// Unit.
    pub axis_direction: [f64; 3],
    pub grasp_point_m: [f64; 3],
    /// Unit initial force direction at the grasp point.
    pub force_direction: [f64; 3],
    /// Requested motion: radians about the axis (revolute) or metres along it (prismatic).
    pub goal: f64,
}

impl Affordance {
    /// Checks finiteness and non-zero directions, naming the field; returns the affordance
    /// with unit directions.
    pub fn validated(mut self, prefix: &'static str) -> Result<Self, SessionError> {
        let field = |f: &'static str| -> &'static str {
            match (prefix, f) {
                ("affordance", "axis_point_m") => "affordance.axis_point_m",
                ("affordance", "axis_direction") => "affordance.axis_direction",
                ("affordance", "grasp_point_m") => "affordance.grasp_point_m",
                ("affordance", "force_direction") => "affordance.force_direction",
                ("affordance", "goal") => "affordance.goal",
                (_, f) => f,
            }
        };
        for (name, v) in [("axis_point_m", self.axis_point_m), ("grasp_point_m", self.grasp_point_m)] {
            if v.iter().any(|c| !c.is_finite()) {
                return Err(SessionError::invalid(field(name), format!("{v:?} is not finite")));
            }
        }
        self.axis_direction = unit(field("axis_direction"), self.axis_direction)?;
        self.force_direction = unit(field("force_direction"), self.force_direction)?;
        if !self.goal.is_finite() || self.goal == 0.0 {
            return Err(SessionError::invalid(field("goal"), format!("{} must be finite and non-zero", self.goal)));
        }
        Ok(self)
    }
}

fn unit(field: &'static str, v: [f64; 3]) -> Result<[f64; 3], SessionError> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if !n.is_finite() || n < 1e-9 {
        return Err(SessionError::invalid(field, format!("{v:?} is not a finite non-zero direction")));
    }
    Ok(v.map(|c| c / n))
}

/// One segment suggestion as the supervisor sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuggestionSummary {
    pub points: u32,
    pub score: f64,
    pub centroid_m: [f64; 3],
    pub normal: [f64; 3],
}

/// One fitted joint hypothesis, with the affordance it proposes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HypothesisSummary {
    pub affordance: Affordance,
    pub score: f64,
    pub description: String,
    /// Standard error of the axis direction, radians.
    #[serde(default)]
    pub axis_direction_std_rad: f64,
    /// Standard error of the axis position (or circle radius), metres.
    #[serde(default)]
    pub position_std_m: f64,
    /// Radius of the fitted circle, metres (0 for lines).
    #[serde(default)]
    pub radius_m: f64,
}

/// One grasp candidate from the planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspSummary {
    pub quality: f64,
    pub reason: String,
    /// Where the tool centre closes, base frame, metres.
    #[serde(default)]
    pub position_m: [f64; 3],
    /// Unit approach direction (the tool's x axis), base frame.
    #[serde(default)]
    pub approach: [f64; 3],
    /// The arm can take the pre-grasp clear of the scene and move straight in to the grasp.
    #[serde(default)]
    pub reachable: bool,
    /// When not reachable: why.
    #[serde(default)]
    pub unreachable_reason: String,
}

/// The planned motion, as previewed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanSummary {
    pub waypoints: u32,
    pub duration_s: f64,
    /// Fraction of the requested motion the arm can reach.
    pub reachable_fraction: f64,
    /// The tool centre along the affordance motion, base frame, metres (for the views).
    #[serde(default)]
    pub tool_path_m: Vec<[f64; 3]>,
    /// The arm's joint path, approach then motion (subsampled), planner joint order.
    #[serde(default)]
    pub joint_path: Vec<Vec<f64>>,
    /// Index in `joint_path` where the motion with the part starts.
    #[serde(default)]
    pub grasp_waypoint: u32,
}

/// Execution progress.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// In [0, 1].
    pub fraction: f64,
    pub time_s: f64,
}

/// The joint estimated from the observed motion, beside the supervisor's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateSummary {
    /// "rigid", "prismatic", "revolute" or "unknown".
    pub class: String,
    pub axis_direction: Option<[f64; 3]>,
    pub confidence: f64,
    /// Angle between the estimated and the supervisor's axis directions, radians.
    pub axis_difference_rad: Option<f64>,
    /// Why the class is what it is, where that needs saying (empty otherwise). Journals
    /// written before it read as empty.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub reason: String,
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    pub version: u64,
    pub time_ms: u64,
    pub text: String,
}

/// Everything the robot believes about the task: what every watcher sees.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct WorldState {
    pub version: u64,
    pub phase: Phase,
    pub autonomy: AutonomyLevel,
    /// The client holding control, if any.
    pub controller: Option<String>,
    pub frame_id: Option<u64>,
    pub selection_id: Option<u64>,
    pub selection_ops: Vec<SelectionStep>,
    pub selected_points: u32,
    pub suggestions: Vec<SuggestionSummary>,
    pub current_suggestion: Option<usize>,
    /// Pixel count of the accepted segment.
    pub segment_points: Option<u32>,
    pub hypotheses: Vec<HypothesisSummary>,
    pub no_model_reason: Option<String>,
    pub chosen_hypothesis: Option<usize>,
    /// The affordance as fitted (or first set by hand), before adjustments.
    pub affordance_proposed: Option<Affordance>,
    /// The affordance in force, with the supervisor's adjustments.
    pub affordance: Option<Affordance>,
    pub grasps: Vec<GraspSummary>,
    /// `None` with grasps present: the robot picks.
    pub chosen_grasp: Option<usize>,
    /// The chosen grasp is the robot's pick (not the supervisor's): a new goal has the robot
    /// pick again, since its pick was the grasp whose motion went furthest towards the old one.
    #[serde(default)]
    pub grasp_picked_by_robot: bool,
    pub plan: Option<PlanSummary>,
    pub progress: Option<Progress>,
    pub estimate: Option<EstimateSummary>,
    /// Last events, oldest first (at most [`MAX_EVENTS`]).
    pub events: VecDeque<EventRecord>,
    /// The arm is on its way to its rest configuration ([`Command::StowArm`]).
    #[serde(default)]
    pub stowing: bool,
}

/// Events kept in [`WorldState::events`].
pub const MAX_EVENTS: usize = 200;
/// Command ids remembered for retries.
pub const MAX_REMEMBERED_COMMANDS: usize = 1024;

/// A supervisor action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    TakeControl,
    ReleaseControl,
    SetAutonomy(AutonomyLevel),
    /// A rectangle on the frame in use (the service freezes the newest frame on the first).
    Select {
        op: RectOp,
        rect: PixelRect,
        /// The view it was drawn in; None: the sensor's image.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        view: Option<ViewCamera>,
    },
    NextSuggestion,
    PreviousSuggestion,
    AcceptSegment,
    /// Fit joint models to the accepted segment.
    Fit,
    ChooseHypothesis(usize),
    /// Set the whole affordance (manual level) or replace it.
    SetAffordance(Affordance),
    /// Adjust the axis: a point on it and its direction.
    AdjustAxis {
        axis_point_m: [f64; 3],
        axis_direction: [f64; 3],
    },
    /// Adjust the grasp point and the initial force direction.
    AdjustGrasp {
        grasp_point_m: [f64; 3],
        force_direction: [f64; 3],
    },
    SetGoal(f64),
    /// Plan grasps on the segment.
    PlanGrasps,
    /// `Some(i)`: the supervisor's choice; `None`: the robot picks the best.
    ChooseGrasp(Option<usize>),
    Preview,
    Execute,
    Pause,
    Resume,
    Cancel,
    /// After a restart: the supervisor has checked the robot and wants to go on.
    ConfirmResume,
    /// Start a new task (keeps autonomy and control).
    NewTask,
    /// Teleoperation at the manual level: one joint moves by `delta` (radians or metres);
    /// with `holding_at_m` the closed gripper holds the part there.
    Jog {
        joint: u32,
        delta: f64,
        holding_at_m: Option<[f64; 3]>,
    },
    /// Move the arm to its rest configuration on a collision-free path (between tasks, or
    /// to clear the view); Cancel stops it. Not while a plan is prepared or under way.
    StowArm,
}

impl Command {
    /// Commands that make the robot move.
    pub fn is_motion(&self) -> bool {
        matches!(
            self,
            Command::Execute | Command::Resume | Command::ConfirmResume | Command::Jog { .. } | Command::StowArm
        )
    }

    /// The command's name, as on the wire and in the journal.
    pub fn name(&self) -> &'static str {
        match self {
            Command::TakeControl => "take_control",
            Command::ReleaseControl => "release_control",
            Command::SetAutonomy(_) => "set_autonomy",
            Command::Select { .. } => "select",
            Command::NextSuggestion => "next_suggestion",
            Command::PreviousSuggestion => "previous_suggestion",
            Command::AcceptSegment => "accept_segment",
            Command::Fit => "fit",
            Command::ChooseHypothesis(_) => "choose_hypothesis",
            Command::SetAffordance(_) => "set_affordance",
            Command::AdjustAxis { .. } => "adjust_axis",
            Command::AdjustGrasp { .. } => "adjust_grasp",
            Command::SetGoal(_) => "set_goal",
            Command::PlanGrasps => "plan_grasps",
            Command::ChooseGrasp(_) => "choose_grasp",
            Command::Preview => "preview",
            Command::Execute => "execute",
            Command::Pause => "pause",
            Command::Resume => "resume",
            Command::Cancel => "cancel",
            Command::ConfirmResume => "confirm_resume",
            Command::NewTask => "new_task",
            Command::Jog { .. } => "jog_joint",
            Command::StowArm => "stow_arm",
        }
    }
}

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

    fn apply_command(&mut self, client: &str, command: &Command) -> Result<String, SessionError> {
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
    fn transition(&mut self, client: &str, command: &Command) -> Result<String, SessionError> {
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
                if *op != RectOp::Clear {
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
                if *op == RectOp::Clear {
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
    fn invalidate_grasps(&mut self) {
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

    fn apply_update(&mut self, update: &Update) -> Result<String, SessionError> {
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
    /// grasp, preview) are work the service does and reports as [`Update`]s.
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
