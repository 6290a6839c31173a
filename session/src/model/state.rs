//! The world state every watcher sees, and the values it is made of.

use std::collections::VecDeque;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub use surrogate_types::{Intrinsics, JointKind, PixelRect, SelectOp};

use super::autonomy::AutonomyLevel;
use super::command::CommandKind;
use crate::SessionError;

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
    pub(super) fn has_plan(self) -> bool {
        matches!(self, Phase::Previewed | Phase::Executing | Phase::Paused)
    }

    /// The task is being prepared on the selection's frame, so the views keep showing that
    /// frame: from the first rectangle until the arm moves. Moving, stopped or ended, the
    /// views show the live scene again.
    pub fn frame_frozen(self) -> bool {
        matches!(
            self,
            Phase::Selecting
                | Phase::Suggested
                | Phase::SegmentAccepted
                | Phase::AffordanceSet
                | Phase::GraspsReady
                | Phase::GraspChosen
                | Phase::Previewed
        )
    }
}

/// The camera a GUI drew a rectangle in: its own image and where it looks from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewCamera {
    /// Its image, pixels (flattened: the journal keeps `width`, `fx`, ... beside the pose).
    #[serde(flatten)]
    pub intrinsics: Intrinsics,
    /// `view_from_camera` (the frame's camera in the view's optical frame): translation, metres.
    pub view_from_camera_translation_m: [f64; 3],
    /// Its rotation, unit quaternion x, y, z, w.
    pub view_from_camera_rotation_xyzw: [f64; 4],
}

/// One rectangle of the selection as the supervisor drew it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SelectionStep {
    pub op: SelectOp,
    pub rect: PixelRect,
    /// None: drawn in the sensor's own image.
    pub view: Option<ViewCamera>,
}

/// The affordance the supervisor approves: joint, axis, grasp point, initial force, goal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Affordance {
    pub joint: JointKind,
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
///
/// The last fields are derived from the others by the state machine after every input, so
/// clients read what the task allows instead of copying its rules. They are never taken from
/// outside: deserializing a state recomputes them, and a state written before they existed
/// reads as well.
// `remote = "Self"` makes the derives plain functions, for the trait impls below to wrap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(remote = "Self")]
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
    ///
    /// [`Command::StowArm`]: super::Command::StowArm
    #[serde(default)]
    pub stowing: bool,
    /// The commands the state machine accepts now from the client in control, in
    /// [`CommandKind::ALL`]'s order (a client without control is refused all but
    /// take_control). A kind is listed when the command is accepted with some arguments:
    /// those it is given may still be refused (an index beyond the list, a zero goal).
    #[serde(skip_deserializing)]
    pub allowed_commands: Vec<CommandKind>,
    /// The affordance's axis, grasp point, force and goal can be adjusted now (adjust_axis,
    /// adjust_grasp and set_goal are allowed).
    #[serde(skip_deserializing)]
    pub adjustable: bool,
    /// The views keep the selection's frame frozen ([`Phase::frame_frozen`]).
    #[serde(skip_deserializing)]
    pub frame_frozen: bool,
}

impl Default for WorldState {
    /// The world before the first input, with what it allows.
    fn default() -> Self {
        let mut state = WorldState {
            version: 0,
            phase: Phase::default(),
            autonomy: AutonomyLevel::default(),
            controller: None,
            frame_id: None,
            selection_id: None,
            selection_ops: Vec::new(),
            selected_points: 0,
            suggestions: Vec::new(),
            current_suggestion: None,
            segment_points: None,
            hypotheses: Vec::new(),
            no_model_reason: None,
            chosen_hypothesis: None,
            affordance_proposed: None,
            affordance: None,
            grasps: Vec::new(),
            chosen_grasp: None,
            grasp_picked_by_robot: false,
            plan: None,
            progress: None,
            estimate: None,
            events: VecDeque::new(),
            stowing: false,
            allowed_commands: Vec::new(),
            adjustable: false,
            frame_frozen: false,
        };
        state.refresh_derived();
        state
    }
}

impl Serialize for WorldState {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        WorldState::serialize(self, serializer)
    }
}

impl<'de> Deserialize<'de> for WorldState {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let mut state = WorldState::deserialize(deserializer)?;
        state.refresh_derived();
        Ok(state)
    }
}

/// Events kept in [`WorldState::events`].
pub const MAX_EVENTS: usize = 200;
