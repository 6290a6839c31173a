//! What one task run gave: the JSON line, the table row, and the measures they report.

use nalgebra::Vector3;

use super::Task;

/// A task succeeds when the part travels at least this share of the goal.
const SUCCESS_SHARE: f64 = 0.9;

/// What one task run gave.
#[derive(Debug, Clone, Default)]
pub struct TaskReport {
    pub task: String,
    pub mode: String,
    pub success: bool,
    pub reason: String,
    /// Supervisor commands from the first selection to Execute, inclusive.
    pub commands: u32,
    /// Wall time from the first selection to the end of the motion, seconds.
    pub wall_s: f64,
    /// Simulated robot time of the executed trajectories, seconds.
    pub motion_s: f64,
    pub start_value: f64,
    pub end_value: f64,
    pub goal_value: f64,
    /// The fitted (or hand-set) axis against the truth, degrees; and the axis point's
    /// distance from the true axis (revolute), metres.
    pub axis_error_deg: Option<f64>,
    pub axis_offset_m: Option<f64>,
    /// The joint from the observed motion: class, and its axis against the truth (degrees).
    pub estimate_class: Option<String>,
    pub estimate_axis_error_deg: Option<f64>,
    pub grasp_quality: Option<f64>,
    /// The fitted hypothesis the supervisor approved, as the robot described its evidence;
    /// `None` where he set the axis by hand.
    pub hypothesis: Option<String>,
    pub world_version: u64,
}

impl TaskReport {
    /// Records the part's true end value; whether it travelled the success share of the
    /// asked change, and how far it moved.
    pub(super) fn judge(&mut self, task: &Task, end_value: f64) -> (bool, String) {
        self.end_value = end_value;
        let travelled = (end_value - self.start_value) * task.goal.signum();
        let asked = (self.goal_value - self.start_value).abs();
        (travelled >= SUCCESS_SHARE * asked, format!("the part moved {travelled:.3} of {asked:.3}"))
    }

    pub fn json(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("null".to_string(), |v| format!("{v:.4}"));
        format!(
            concat!(
                "{{\"task\":\"{}\",\"mode\":\"{}\",\"success\":{},\"commands\":{},\"wall_s\":{:.2},",
                "\"motion_s\":{:.2},\"start\":{:.4},\"end\":{:.4},\"goal\":{:.4},\"axis_error_deg\":{},",
                "\"axis_offset_m\":{},\"estimate\":{},\"estimate_axis_error_deg\":{},\"grasp_quality\":{},",
                "\"hypothesis\":{},\"version\":{},\"reason\":{:?}}}"
            ),
            self.task,
            self.mode,
            self.success,
            self.commands,
            self.wall_s,
            self.motion_s,
            self.start_value,
            self.end_value,
            self.goal_value,
            opt(self.axis_error_deg),
            opt(self.axis_offset_m),
            self.estimate_class.as_ref().map_or("null".to_string(), |c| format!("{c:?}")),
            opt(self.estimate_axis_error_deg),
            opt(self.grasp_quality),
            self.hypothesis.as_ref().map_or("null".to_string(), |h| format!("{h:?}")),
            self.world_version,
            self.reason,
        )
    }
}

pub fn print_table(reports: &[TaskReport]) {
    println!(
        "{:<7} {:<8} {:<7} {:>8} {:>7} {:>8} {:>16} {:>9} {:>9} {:>14}",
        "task",
        "level",
        "result",
        "commands",
        "wall s",
        "motion s",
        "joint start->end",
        "axis err",
        "axis off",
        "from motion"
    );
    for r in reports {
        let deg = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1} deg"));
        let est = match (&r.estimate_class, r.estimate_axis_error_deg) {
            (Some(c), Some(e)) => format!("{c} {e:.1} deg"),
            (Some(c), None) => c.clone(),
            _ => "-".into(),
        };
        println!(
            "{:<7} {:<8} {:<7} {:>8} {:>7.1} {:>8.1} {:>7.3}->{:<8.3} {:>9} {:>9} {:>14}",
            r.task,
            r.mode,
            if r.success { "ok" } else { "FAILED" },
            r.commands,
            r.wall_s,
            r.motion_s,
            r.start_value,
            r.end_value,
            deg(r.axis_error_deg),
            r.axis_offset_m.map_or("-".to_string(), |m| format!("{:.0} mm", m * 1e3)),
            est
        );
        if !r.success {
            println!("        why: {}", r.reason);
        }
    }
}

pub(super) fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    // Axes are lines: the sign of the direction does not matter.
    let c = (a.dot(b) / (a.norm() * b.norm()).max(1e-12)).abs().min(1.0);
    c.acos().to_degrees()
}

pub(super) fn distance_to_axis(p: &Vector3<f64>, origin: &Vector3<f64>, dir: &Vector3<f64>) -> f64 {
    let d = dir.normalize();
    let r = p - origin;
    (r - d * r.dot(&d)).norm()
}
