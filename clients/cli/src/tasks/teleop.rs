//! The teleoperation baseline: joint-by-joint jogging along a path the operator knows.

use std::time::Instant;

use anyhow::{Context as _, bail};
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::{self as pb, AutonomyLevel, TaskPhase};

use super::session::last_event;
use super::{Attempt, PLAN_SHARE, Supervisor, TaskReport};

/// Teleoperation: the operator's intermediate targets are this far apart (largest joint
/// change), free and holding the part; each command moves one joint at most
/// `TELEOP_MAX_STEP_RAD`, and smaller changes than `TELEOP_MIN_STEP_RAD` wait.
const TELEOP_FREE_TARGET_RAD: f64 = 0.2;
const TELEOP_HOLDING_TARGET_RAD: f64 = 0.08;
const TELEOP_MAX_STEP_RAD: f64 = 0.2;
const TELEOP_MIN_STEP_RAD: f64 = 0.005;
/// Where the hand closes on the part and at the path's end he settles every joint this
/// close to its goal. Within `TELEOP_MIN_STEP_RAD` of each, the hand would sit millimetres
/// off the planned grasp and end, and a push fall short or overshoot by chance; a watching
/// operator lines the hand up and pushes until the part is there.
const TELEOP_FINAL_SETTLE_RAD: f64 = 0.001;
/// Largest joint step of the fine staircase a cornered operator takes along the planned path.
const TELEOP_FINE_RAD: f64 = 0.02;
/// The waypoints before the grasp that count as near the part.
const TELEOP_NEAR_WAYPOINTS: usize = 30;

/// Which joint a teleoperation staircase moves first in each round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum JointOrder {
    ShoulderFirst,
    WristFirst,
}

/// How a teleoperation staircase steps: at most `max_step`, halved while nothing can move
/// down to `min_step`, the joints in `order`; a joint within `settle` of its target has
/// arrived.
#[derive(Debug, Clone, Copy)]
struct Stairs {
    max_step: f64,
    min_step: f64,
    order: JointOrder,
    settle: f64,
}

impl Supervisor {
    /// The teleoperation baseline: the operator moves the arm one joint at a time along a
    /// collision-free path, closes the gripper on the part and works the mechanism the same
    /// way. The path stands for a skilled operator's knowledge of where the arm must go: it
    /// is the one the planner finds for the task as he knows it, the axis as the manual
    /// level's supervisor sets it, not the robot's fit (planned, not executed, and not
    /// counted). Returns the wall time spent jogging, seconds.
    pub(super) async fn teleop(&mut self, at: Attempt<'_>, report: &mut TaskReport) -> anyhow::Result<f64> {
        self.act(Action::SetAutonomy(AutonomyLevel::Approve as i32), false).await?;
        self.prepare_approved(at, report).await?;
        // A path about the fitted axis would hold the operator to the robot's error (a
        // wheel turned about an axis off its own falls short of its goal).
        let (affordance, _) = Self::hand_affordance(at, report)?;
        let s = self.act(Action::SetAffordance(affordance), false).await?;
        let reach = s.plan.as_ref().map_or(0.0, |p| p.reachable_fraction);
        if s.phase() != TaskPhase::Previewed || reach < PLAN_SHARE {
            bail!(
                "no path for the operator's axis (phase {:?}, {:.0}% of the goal): {}",
                s.phase(),
                reach * 100.0,
                last_event(&s)
            );
        }
        let plan = s.plan.clone().context("no plan")?;
        let holding_at = s
            .chosen_grasp
            .and_then(|i| s.grasps.get(i as usize))
            .and_then(|g| g.position_in_base)
            .context("no grasp")?;
        self.act(Action::NewTask(pb::Empty {}), false).await?;
        self.act(Action::SetAutonomy(AutonomyLevel::Manual as i32), false).await?;
        // Nothing of the robot's perception is used from here on.
        (report.axis_error_deg, report.axis_offset_m, report.grasp_quality) = (None, None, None);
        self.counted = 0;
        let path: Vec<Vec<f64>> = plan.joint_path.iter().map(|w| w.positions.clone()).collect();
        let grasp_at = plan.grasp_waypoint as usize;
        let Some(mut q) = path.first().cloned() else { bail!("empty joint path") };
        let started = Instant::now();
        let mut previous = 0;
        for (k, target) in path.iter().enumerate().skip(1) {
            let holding = k >= grasp_at;
            // Intermediate targets: coarse while moving freely, finer near the part (the last
            // straight stretch in to the grasp) and with it, whose arc a joint-by-joint
            // staircase must follow.
            let near = k + TELEOP_NEAR_WAYPOINTS >= grasp_at;
            let threshold = if holding || near { TELEOP_HOLDING_TARGET_RAD } else { TELEOP_FREE_TARGET_RAD };
            let last = k + 1 == path.len() || k + 1 == grasp_at;
            let far = target.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if far < threshold && !last {
                continue;
            }
            let hold = holding.then_some(holding_at);
            let settle = |m: usize| {
                if m + 1 == path.len() || m + 1 == grasp_at { TELEOP_FINAL_SETTLE_RAD } else { TELEOP_MIN_STEP_RAD }
            };
            let mut steps = Vec::new();
            let stairs = Stairs {
                max_step: TELEOP_MAX_STEP_RAD,
                min_step: TELEOP_MIN_STEP_RAD,
                order: JointOrder::ShoulderFirst,
                settle: settle(k),
            };
            if !self.staircase(&mut q, target, stairs, hold, &mut steps).await? {
                // Cornered: he backs off the way he came and follows every waypoint since the
                // last target on a fine staircase, which keeps to the planned path.
                for &(j, step) in steps.iter().rev() {
                    if !self.jog_joint(j, -step, hold).await? {
                        bail!(
                            "stuck at waypoint {k} after {} commands: backing off collides (last: {})",
                            self.counted,
                            self.last_refusal
                        );
                    }
                    q[j] -= step;
                }
                for (m, waypoint) in path.iter().enumerate().take(k + 1).skip(previous + 1) {
                    let from = q.clone();
                    let span = waypoint.iter().zip(&from).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    let pieces = (span / TELEOP_FINE_RAD).ceil().max(1.0) as usize;
                    let hold = (m >= grasp_at).then_some(holding_at);
                    for piece in 1..=pieces {
                        let t = piece as f64 / pieces as f64;
                        let via: Vec<f64> = from.iter().zip(waypoint).map(|(a, b)| a + (b - a) * t).collect();
                        // Where even the fine staircase is cornered (the path grazes the scene
                        // or the arm itself), he creeps (steps a quarter of the smallest), then
                        // tries the wrist's joints first: another corner of the staircase.
                        let mut fine = Vec::new();
                        let mut through = false;
                        for (min_step, order) in [
                            (TELEOP_MIN_STEP_RAD, JointOrder::ShoulderFirst),
                            (TELEOP_MIN_STEP_RAD / 4.0, JointOrder::ShoulderFirst),
                            (TELEOP_MIN_STEP_RAD / 4.0, JointOrder::WristFirst),
                        ] {
                            if self
                                .staircase(
                                    &mut q,
                                    &via,
                                    Stairs {
                                        max_step: TELEOP_FINE_RAD,
                                        min_step,
                                        order,
                                        settle: if piece == pieces { settle(m) } else { TELEOP_MIN_STEP_RAD },
                                    },
                                    hold,
                                    &mut fine,
                                )
                                .await?
                            {
                                through = true;
                                break;
                            }
                        }
                        if !through {
                            bail!(
                                "stuck at waypoint {m} after {} commands: every joint step would collide (last: {})",
                                self.counted,
                                self.last_refusal
                            );
                        }
                    }
                }
            }
            previous = k;
        }
        Ok(started.elapsed().as_secs_f64())
    }

    /// One counted joint step; false when the robot refuses it (it would collide).
    async fn jog_joint(&mut self, joint: usize, delta: f64, holding_at: Option<pb::Vector3>) -> anyhow::Result<bool> {
        let jog = pb::JogJoint { joint_index: joint as u32, delta, holding_at_in_base: holding_at };
        let s = self.act(Action::JogJoint(jog), true).await?;
        let event = last_event(&s);
        if event.starts_with("fault") {
            self.last_refusal = event;
            return Ok(false);
        }
        Ok(true)
    }

    /// Joint by joint from `q` to `target`, steps of at most `max_step`; a step the robot
    /// refuses (it would collide) waits until the other joints have moved, and is halved if
    /// nothing else can move, down to `min_step`. Each step taken goes to `steps`; false when
    /// cornered.
    async fn staircase(
        &mut self,
        q: &mut [f64],
        target: &[f64],
        stairs: Stairs,
        holding_at: Option<pb::Vector3>,
        steps: &mut Vec<(usize, f64)>,
    ) -> anyhow::Result<bool> {
        let Stairs { mut max_step, min_step, order, settle } = stairs;
        loop {
            let mut pending: Vec<usize> = (0..q.len()).filter(|&j| (target[j] - q[j]).abs() >= settle).collect();
            if order == JointOrder::WristFirst {
                pending.reverse();
            }
            if pending.is_empty() {
                return Ok(true);
            }
            let mut moved = false;
            for j in pending {
                let step = (target[j] - q[j]).clamp(-max_step, max_step);
                if !self.jog_joint(j, step, holding_at).await? {
                    continue;
                }
                q[j] += step;
                steps.push((j, step));
                moved = true;
            }
            if !moved {
                max_step /= 2.0;
                if max_step < min_step {
                    return Ok(false);
                }
            }
        }
    }
}
