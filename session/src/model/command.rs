//! The supervisor's commands.

use serde::{Deserialize, Serialize};

use super::autonomy::AutonomyLevel;
use super::state::{Affordance, PixelRect, SelectOp, ViewCamera};

/// A supervisor action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    TakeControl,
    ReleaseControl,
    SetAutonomy(AutonomyLevel),
    /// A rectangle on the frame in use (the service freezes the newest frame on the first).
    Select {
        op: SelectOp,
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
    /// Whether the command acts at once instead of waiting for the work under way (another
    /// command's, the robot's steps). What stops or holds the arm, who has control and the
    /// autonomy level act at once: a supervisor taking autonomy back stops the robot's steps
    /// at their next.
    pub fn acts_at_once(&self) -> bool {
        matches!(
            self,
            Command::Pause
                | Command::Resume
                | Command::Cancel
                | Command::TakeControl
                | Command::ReleaseControl
                | Command::SetAutonomy(_)
        )
    }

    /// Which command this is, without its arguments.
    pub fn kind(&self) -> CommandKind {
        match self {
            Command::TakeControl => CommandKind::TakeControl,
            Command::ReleaseControl => CommandKind::ReleaseControl,
            Command::SetAutonomy(_) => CommandKind::SetAutonomy,
            Command::Select { .. } => CommandKind::Select,
            Command::NextSuggestion => CommandKind::NextSuggestion,
            Command::PreviousSuggestion => CommandKind::PreviousSuggestion,
            Command::AcceptSegment => CommandKind::AcceptSegment,
            Command::Fit => CommandKind::Fit,
            Command::ChooseHypothesis(_) => CommandKind::ChooseHypothesis,
            Command::SetAffordance(_) => CommandKind::SetAffordance,
            Command::AdjustAxis { .. } => CommandKind::AdjustAxis,
            Command::AdjustGrasp { .. } => CommandKind::AdjustGrasp,
            Command::SetGoal(_) => CommandKind::SetGoal,
            Command::PlanGrasps => CommandKind::PlanGrasps,
            Command::ChooseGrasp(_) => CommandKind::ChooseGrasp,
            Command::Preview => CommandKind::Preview,
            Command::Execute => CommandKind::Execute,
            Command::Pause => CommandKind::Pause,
            Command::Resume => CommandKind::Resume,
            Command::Cancel => CommandKind::Cancel,
            Command::ConfirmResume => CommandKind::ConfirmResume,
            Command::NewTask => CommandKind::NewTask,
            Command::Jog { .. } => CommandKind::JogJoint,
            Command::StowArm => CommandKind::StowArm,
        }
    }

    /// The command's name, as on the wire and in the journal.
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }
}

/// A kind of [`Command`], without its arguments: what [`WorldState::allowed_commands`] lists.
/// Serialized by its wire name (`accept_segment`, `jog_joint`, ...).
///
/// [`WorldState::allowed_commands`]: super::WorldState::allowed_commands
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandKind {
    TakeControl,
    ReleaseControl,
    SetAutonomy,
    Select,
    NextSuggestion,
    PreviousSuggestion,
    AcceptSegment,
    Fit,
    ChooseHypothesis,
    SetAffordance,
    AdjustAxis,
    AdjustGrasp,
    SetGoal,
    PlanGrasps,
    ChooseGrasp,
    Preview,
    Execute,
    Pause,
    Resume,
    Cancel,
    ConfirmResume,
    NewTask,
    JogJoint,
    StowArm,
}

impl CommandKind {
    /// Every kind, in the wire's order.
    pub const ALL: [CommandKind; 24] = [
        CommandKind::TakeControl,
        CommandKind::ReleaseControl,
        CommandKind::SetAutonomy,
        CommandKind::Select,
        CommandKind::NextSuggestion,
        CommandKind::PreviousSuggestion,
        CommandKind::AcceptSegment,
        CommandKind::Fit,
        CommandKind::ChooseHypothesis,
        CommandKind::SetAffordance,
        CommandKind::AdjustAxis,
        CommandKind::AdjustGrasp,
        CommandKind::SetGoal,
        CommandKind::PlanGrasps,
        CommandKind::ChooseGrasp,
        CommandKind::Preview,
        CommandKind::Execute,
        CommandKind::Pause,
        CommandKind::Resume,
        CommandKind::Cancel,
        CommandKind::ConfirmResume,
        CommandKind::NewTask,
        CommandKind::JogJoint,
        CommandKind::StowArm,
    ];

    /// The command's name, as on the wire and in the journal.
    pub fn name(self) -> &'static str {
        match self {
            CommandKind::TakeControl => "take_control",
            CommandKind::ReleaseControl => "release_control",
            CommandKind::SetAutonomy => "set_autonomy",
            CommandKind::Select => "select",
            CommandKind::NextSuggestion => "next_suggestion",
            CommandKind::PreviousSuggestion => "previous_suggestion",
            CommandKind::AcceptSegment => "accept_segment",
            CommandKind::Fit => "fit",
            CommandKind::ChooseHypothesis => "choose_hypothesis",
            CommandKind::SetAffordance => "set_affordance",
            CommandKind::AdjustAxis => "adjust_axis",
            CommandKind::AdjustGrasp => "adjust_grasp",
            CommandKind::SetGoal => "set_goal",
            CommandKind::PlanGrasps => "plan_grasps",
            CommandKind::ChooseGrasp => "choose_grasp",
            CommandKind::Preview => "preview",
            CommandKind::Execute => "execute",
            CommandKind::Pause => "pause",
            CommandKind::Resume => "resume",
            CommandKind::Cancel => "cancel",
            CommandKind::ConfirmResume => "confirm_resume",
            CommandKind::NewTask => "new_task",
            CommandKind::JogJoint => "jog_joint",
            CommandKind::StowArm => "stow_arm",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::JointKind;

    /// One command of each kind, in [`CommandKind::ALL`]'s order.
    fn one_of_each() -> Vec<Command> {
        let affordance = Affordance {
            joint: JointKind::Prismatic,
            axis_point_m: [0.5, 0.0, 0.8],
            axis_direction: [1.0, 0.0, 0.0],
            grasp_point_m: [0.5, 0.0, 0.8],
            force_direction: [1.0, 0.0, 0.0],
            goal: 0.1,
        };
        let rect = PixelRect { u_min: 1.0, v_min: 2.0, u_max: 3.0, v_max: 4.0 };
        vec![
            Command::TakeControl,
            Command::ReleaseControl,
            Command::SetAutonomy(AutonomyLevel::Suggest),
            Command::Select { op: SelectOp::Add, rect, view: None },
            Command::NextSuggestion,
            Command::PreviousSuggestion,
            Command::AcceptSegment,
            Command::Fit,
            Command::ChooseHypothesis(1),
            Command::SetAffordance(affordance),
            Command::AdjustAxis { axis_point_m: [0.0; 3], axis_direction: [0.0, 0.0, 1.0] },
            Command::AdjustGrasp { grasp_point_m: [0.0; 3], force_direction: [0.0, 0.0, 1.0] },
            Command::SetGoal(0.2),
            Command::PlanGrasps,
            Command::ChooseGrasp(None),
            Command::Preview,
            Command::Execute,
            Command::Pause,
            Command::Resume,
            Command::Cancel,
            Command::ConfirmResume,
            Command::NewTask,
            Command::Jog { joint: 1, delta: 0.1, holding_at_m: None },
            Command::StowArm,
        ]
    }

    #[test]
    fn what_stops_or_holds_the_arm_control_and_the_level_act_at_once() {
        let at_once: Vec<&str> = one_of_each().iter().filter(|c| c.acts_at_once()).map(Command::name).collect();
        assert_eq!(at_once, ["take_control", "release_control", "set_autonomy", "pause", "resume", "cancel"]);
    }

    #[test]
    fn each_kind_is_named_as_on_the_wire_once() {
        let commands = one_of_each();
        let kinds: Vec<CommandKind> = commands.iter().map(Command::kind).collect();
        assert_eq!(kinds, CommandKind::ALL);
        let names: Vec<&str> = commands.iter().map(Command::name).collect();
        assert_eq!(names.len(), names.iter().collect::<std::collections::HashSet<_>>().len());
        assert_eq!(names[6], "accept_segment");
        assert_eq!(names[22], "jog_joint");
        for kind in CommandKind::ALL {
            assert_eq!(serde_json::to_value(kind).ok(), Some(serde_json::Value::from(kind.name())), "{kind:?}");
        }
    }
}
