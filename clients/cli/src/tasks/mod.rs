//! `surrogate-cli tasks`: a scripted supervisor runs the busy-box tasks through the
//! session service, as a person at the GUI would, and reports each one.
//!
//! What the script knows is what the supervisor knows: the task (which part, which way,
//! how far), the image (it draws a rough rectangle around the part, here from the
//! simulator's label image) and, at the manual level, where he would place the axis by
//! hand (here the simulator's axis with a hand's imprecision). It never tells the robot
//! the truth at the approve level: it only checks what the robot proposes against the
//! task, as a supervisor looking at the 3D view would, and corrects it with commands
//! that are counted. Success is judged on the simulator's true joint value.

mod approve;
mod catalogue;
mod manual;
mod report;
mod session;
mod teleop;
mod view;

use std::time::{Duration, Instant};

use anyhow::Context as _;
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::{self as pb, AutonomyLevel, TaskPhase};
use tonic::transport::Channel;

use nalgebra::Vector3;
use report::angle_deg;
use session::Truth;
use view::View;

pub use catalogue::{TASKS, Task, select_tasks};
pub use report::{TaskReport, print_table};
pub use session::Supervisor;

/// The supervisor approves a plan that reaches at least this share of the goal.
const PLAN_SHARE: f64 = 0.95;

/// How long a task's execution may take (wall clock) before the script gives up.
const EXECUTION_DEADLINE: Duration = Duration::from_secs(120);

/// How the supervisor works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The robot prepares everything; the supervisor checks, corrects and approves.
    Approve,
    /// The supervisor sets segment, axis and grasp himself.
    Manual,
    /// Joint-by-joint teleoperation, the baseline (no perception, no planning at run time).
    Teleop,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Approve => "approve",
            Mode::Manual => "manual",
            Mode::Teleop => "teleop",
        }
    }
}

/// What each level works from: the task, the simulator's truth the script checks against,
/// and the image the supervisor sees; one value, as the levels pass all three along together.
#[derive(Clone, Copy)]
struct Attempt<'a> {
    task: &'a Task,
    truth: &'a Truth,
    view: &'a View,
}

/// A task the supervisor has set going.
#[derive(Debug)]
pub struct Pending {
    pub task: Task,
    pub report: TaskReport,
    started: Instant,
    /// False when preparation failed (the report says why).
    pub executing: bool,
    truth: Truth,
}

impl Supervisor {
    /// Runs one task from a fresh world model task to the end of the motion.
    pub async fn run(&mut self, task: &Task, mode: Mode) -> anyhow::Result<TaskReport> {
        let pending = self.begin(task, mode).await?;
        self.finish(pending).await
    }

    /// Everything up to and including Execute (or the reason it did not get there).
    pub async fn begin(&mut self, task: &Task, mode: Mode) -> anyhow::Result<Pending> {
        let mut report = TaskReport { task: task.key.into(), mode: mode.name().into(), ..TaskReport::default() };
        self.act(Action::NewTask(pb::Empty {}), false).await?;
        let level = match mode {
            Mode::Approve => AutonomyLevel::Approve,
            Mode::Manual | Mode::Teleop => AutonomyLevel::Manual,
        };
        self.act(Action::SetAutonomy(level as i32), false).await?;
        let (truth, _) = self.truth(task.mechanism).await?;
        report.start_value = truth.state.joint_value;
        report.goal_value = (truth.state.joint_value + task.goal).clamp(truth.state.lower, truth.state.upper);
        let view = self.view().await?;
        self.counted = 0;
        let started = Instant::now();
        let at = Attempt { task, truth: &truth, view: &view };
        let prepared = match mode {
            Mode::Approve => self.approve(at, &mut report).await,
            Mode::Manual => self.manual(at, &mut report).await,
            Mode::Teleop => match self.teleop(at, &mut report).await {
                Ok(jogging_s) => {
                    // Each jog ends before the next: the motion is done; judge it now.
                    report.commands = self.counted;
                    report.wall_s = started.elapsed().as_secs_f64();
                    report.motion_s = jogging_s;
                    let (after, _) = self.truth(task.mechanism).await?;
                    let (reached, moved) = report.judge(task, after.state.joint_value);
                    report.success = reached;
                    report.reason = moved;
                    report.world_version = self.world().map_or(0, |s| s.version);
                    return Ok(Pending { task: *task, report, started, executing: false, truth });
                }
                Err(e) => Err(e),
            },
        };
        report.commands = self.counted;
        if let Err(e) = prepared {
            report.reason = format!("{e:#}");
            report.wall_s = started.elapsed().as_secs_f64();
            return Ok(Pending { task: *task, report, started, executing: false, truth });
        }
        Ok(Pending { task: *task, report, started, executing: true, truth })
    }

    /// Waits for the end of the motion and judges it on the simulator's truth.
    pub async fn finish(&mut self, pending: Pending) -> anyhow::Result<TaskReport> {
        let Pending { task, mut report, started, executing, truth } = pending;
        if !executing {
            return Ok(report);
        }
        let task = &task;
        let end = tokio::time::timeout(
            EXECUTION_DEADLINE,
            self.latest.wait_for(|s| {
                s.as_ref().is_some_and(|s| {
                    matches!(s.phase(), TaskPhase::Succeeded | TaskPhase::Failed | TaskPhase::Cancelled)
                })
            }),
        )
        .await
        .context("the execution did not end in time")?
        .context("watch ended")?
        .clone()
        .unwrap_or_default();
        report.wall_s = started.elapsed().as_secs_f64();
        report.world_version = end.version;
        report.motion_s = end.progress.as_ref().map_or(0.0, |p| p.time_s);
        report.reason = end.events.last().map(|e| e.text.clone()).unwrap_or_default();
        if let Some(e) = &end.estimate {
            report.estimate_class = Some(e.class_name.clone());
            let axis = Vector3::from(e.axis_direction_in_base.unwrap_or_default());
            if axis.norm() > 0.5 {
                report.estimate_axis_error_deg =
                    Some(angle_deg(&axis, &Vector3::from(truth.state.axis_direction_in_base.unwrap_or_default())));
            }
        }
        let (after, _) = self.truth(task.mechanism).await?;
        let (reached, moved) = report.judge(task, after.state.joint_value);
        report.success = end.phase() == TaskPhase::Succeeded && reached;
        if end.phase() == TaskPhase::Succeeded && !reached {
            report.reason = moved;
        }
        Ok(report)
    }
}

/// Runs the tasks in both modes, resetting each mechanism and stowing the arm after each
/// run; prints one JSON line per run and a table.
pub async fn run_all(channel: Channel, tasks: &[Task], modes: &[Mode]) -> anyhow::Result<Vec<TaskReport>> {
    let mut sup = Supervisor::connect(channel, "scripted-supervisor").await?;
    sup.take_control().await?;
    let mut reports = Vec::new();
    for &mode in modes {
        for task in tasks {
            let (truth, _) = sup.truth(task.mechanism).await?;
            let start = truth.state.joint_value;
            eprintln!("{} ({} level)", task.title, mode.name());
            let r = sup.run(task, mode).await?;
            println!("{}", r.json());
            reports.push(r);
            sup.reset(task.mechanism, start).await?;
            let t0 = std::time::Instant::now();
            let stowed = sup.stow_arm().await?;
            eprintln!("  {stowed} ({:.1} s wall)", t0.elapsed().as_secs_f64());
        }
    }
    sup.release().await?;
    print_table(&reports);
    Ok(reports)
}
