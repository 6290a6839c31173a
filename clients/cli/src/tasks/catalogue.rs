//! The busy-box tasks the scripted supervisor knows, and the command line's choice of them.

use anyhow::Context as _;

/// One busy-box task.
#[derive(Debug, Clone, Copy)]
pub struct Task {
    pub key: &'static str,
    pub title: &'static str,
    pub mechanism: &'static str,
    /// Signed change of the mechanism's joint value (radians or metres) the task asks for.
    pub goal: f64,
    /// Where on the part the supervisor wants the hand (base frame, the tasks layout at its
    /// start values): the part's visible point nearest this is his click. `None`: wherever
    /// the robot proposes.
    pub grasp_hint_m: Option<[f64; 3]>,
    /// Whether, at the approve level, he drags the robot's grasp point to his hint; else he
    /// keeps the robot's (the valve: the robot's point on the rim's top reaches grasps
    /// reliably where his, lower on the right, often reaches none).
    pub approve_moves_grasp: bool,
}

/// The thesis's three tasks, then the valve and the drawer.
pub const TASKS: [Task; 5] = [
    // The flap by its right edge, half way to the hinge; the valve's rim on the right,
    // where the right hand meets it (at the approve level he keeps the robot's point on the
    // rim's top); the drawer by its handle; the soda box from above.
    Task {
        key: "flap",
        title: "open the box flap",
        mechanism: "box_flap",
        goal: 0.5,
        grasp_hint_m: Some([0.535, -0.539, 0.912]),
        approve_moves_grasp: true,
    },
    Task {
        key: "lever",
        title: "push the lever",
        mechanism: "lever",
        goal: -0.4,
        grasp_hint_m: None,
        approve_moves_grasp: false,
    },
    Task {
        key: "soda",
        title: "lift the soda box",
        mechanism: "soda_box",
        goal: 0.08,
        grasp_hint_m: Some([0.548, -0.2, 0.849]),
        approve_moves_grasp: true,
    },
    Task {
        key: "valve",
        title: "turn the valve wheel",
        mechanism: "valve",
        goal: 1.0,
        grasp_hint_m: Some([0.765, 0.052, 1.119]),
        approve_moves_grasp: false,
    },
    Task {
        key: "drawer",
        title: "pull the drawer",
        mechanism: "drawer",
        goal: 0.08,
        grasp_hint_m: Some([0.714, -0.2, 0.952]),
        approve_moves_grasp: true,
    },
];

/// Parses `--tasks flap,lever` (all when empty).
pub fn select_tasks(list: &str) -> anyhow::Result<Vec<Task>> {
    if list.trim().is_empty() || list == "all" {
        return Ok(TASKS.to_vec());
    }
    list.split(',')
        .map(|k| {
            TASKS.iter().find(|t| t.key == k.trim()).copied().with_context(|| {
                format!("unknown task {k:?}; tasks: {}", TASKS.iter().map(|t| t.key).collect::<Vec<_>>().join(","))
            })
        })
        .collect()
}
