//! The robot's execution of a previewed plan: the approach, the motion with the part (tracked
//! meanwhile, so the joint from the motion lands beside the supervisor's) and the retreat, each
//! followed to its end on the planner; progress, stops and the end reach the world model.

use std::sync::Arc;

use nalgebra::Vector3 as NVector3;
use surrogate_perception::articulation::JointClass;
use surrogate_session::{EstimateSummary, JointKind, Progress, Update};
use tokio_stream::StreamExt as _;

use super::planner::{ExecutionState, Planned};
use super::planning::Robot;
use super::robot_link::RobotLink;
use crate::error::ServiceError;
use crate::perception::tracking::{SupervisorAxis, TrackRequest, TrackedJoint};

/// How long the part is still tracked after the motion, while the hand holds it there.
const TRACK_AFTER_MOTION: std::time::Duration = std::time::Duration::from_millis(400);
/// Progress reaches the world model (and its journal) at most this often.
const PROGRESS_PERIOD_S: f64 = 0.25;

impl Robot {
    /// Starts the previewed plan: approach, the motion with the part, retreat. Returns at
    /// once; progress, stops and the end reach the world model as updates.
    pub(crate) async fn execute(&self) -> Result<(), ServiceError> {
        let robot = self.link.clone();
        let (approach, motion, retreat) = {
            let st = robot.lock();
            let approach = st.approach.clone().map(|(_, p)| p);
            (approach, st.motion.clone(), st.retreat.clone())
        };
        let (Some(approach), Some(motion)) = (approach, motion) else {
            return Err(ServiceError::FailedPrecondition("no previewed plan on the planner: preview again".into()));
        };
        // Whatever the planner still holds of an earlier one would refuse the new plan.
        stop_previous_execution(&robot).await?;
        let this = self.clone();
        let handle = tokio::spawn(async move {
            let (success, reason) = this.run_execution(&approach, &motion, retreat.as_ref()).await;
            robot.forget_plans();
            if let Err(e) = this.session.update(&Update::Finished { success, reason }) {
                // Cancelled meanwhile: the world model has already ended the task.
                tracing::debug!("end of execution not recorded: {e}");
            }
        });
        self.link.lock().execution = Some(handle);
        Ok(())
    }

    /// Runs the stages in order; the answer is (success, why).
    pub(crate) async fn run_execution(
        &self,
        approach: &Planned,
        motion: &Planned,
        retreat: Option<&Planned>,
    ) -> (bool, String) {
        let total_s = approach.duration_s + motion.duration_s;
        let mut done_s = 0.0;
        if let Err(why) = self.run_stage("approach", approach, done_s, total_s).await {
            return (false, why);
        }
        done_s += approach.duration_s;
        // Watch the part move: the joint from the motion is the robot's own check on the axis.
        let tracking = self.track_while_moving();
        let moved = self.run_stage("motion", motion, done_s, total_s).await;
        if moved.is_ok() && tracking.is_some() {
            // The hand still holds the part at its end pose: a few more frames of it there, so
            // that a short motion still leaves the joint estimate enough poses.
            tokio::time::sleep(TRACK_AFTER_MOTION).await;
        }
        let estimate = match tracking {
            Some(t) => {
                t.stop.notify_one();
                t.handle.await.ok().flatten()
            }
            None => None,
        };
        if let Some(e) = estimate {
            let e = if moved.is_ok() { held_through_the_motion(e) } else { e };
            let _ = self.session.update(&Update::Estimate(e));
        }
        if let Err(why) = moved {
            return (false, why);
        }
        if let Some(r) = retreat
            && let Err(why) = self.run_stage("retreat", r, total_s, total_s + r.duration_s).await
        {
            tracing::warn!("retreat after the motion: {why}");
        }
        (true, format!("approach {:.1} s and motion {:.1} s done", approach.duration_s, motion.duration_s))
    }

    /// Ends what the planner still runs for the task (a new task replaces a paused one):
    /// the motion is cancelled and its stage stops following it.
    pub(crate) async fn end_execution(&self) -> Result<(), ServiceError> {
        let robot = self.link.clone();
        if stop_previous_execution(&robot).await? {
            robot.forget_plans();
        }
        Ok(())
    }

    /// One trajectory on the planner, followed to its end.
    async fn run_stage(&self, name: &str, plan: &Planned, before_s: f64, total_s: f64) -> Result<(), String> {
        let robot = &self.link;
        let mut stream = match robot.planner().execute(plan.plan_id).await {
            Ok(s) => s,
            Err(e) => return Err(format!("{name}: the planner refused to execute: {e}")),
        };
        let mut last_progress_s = f64::NEG_INFINITY;
        let mut halted = false;
        loop {
            let msg = match stream.next().await {
                Some(Ok(m)) => m,
                Some(Err(e)) => return Err(format!("{name}: execution stream failed: {e}")),
                None => return Err(format!("{name}: execution stream ended early")),
            };
            match msg.state {
                ExecutionState::Executing => {
                    halted = false;
                    let t = before_s + msg.trajectory_time_s;
                    if t - last_progress_s >= PROGRESS_PERIOD_S {
                        last_progress_s = t;
                        let fraction = if total_s > 0.0 { (t / total_s).clamp(0.0, 1.0) } else { 1.0 };
                        let _ = self.session.update(&Update::Progress(Progress { fraction, time_s: t }));
                    }
                }
                ExecutionState::StoppingHeartbeat | ExecutionState::StoppedHeartbeat if !halted => {
                    halted = true;
                    let _ = self.session.update(&Update::Halted(format!("{name}: {}", msg.message)));
                }
                ExecutionState::Succeeded => return Ok(()),
                ExecutionState::Canceled => return Err(format!("{name}: cancelled")),
                ExecutionState::Aborted => return Err(format!("{name}: aborted: {}", msg.message)),
                _ => {}
            }
        }
    }

    /// Tracks the accepted segment in live frames until told to stop; the last joint
    /// estimate comes back.
    fn track_while_moving(&self) -> Option<Tracking> {
        let state = self.session.snapshot();
        let selection_id = state.selection_id?;
        let a = state.affordance?;
        let use_selection = state.suggestions.is_empty();
        let stop = Arc::new(tokio::sync::Notify::new());
        let api = self.perception.clone();
        let stop_rx = Arc::clone(&stop);
        let handle = tokio::spawn(async move {
            let axis_point = (a.joint == JointKind::Revolute).then(|| a.axis_point_m.into());
            let supervisor_axis = SupervisorAxis::new(NVector3::from(a.axis_direction), axis_point).ok()?;
            let req =
                TrackRequest { selection_id, use_selection, supervisor_axis: Some(supervisor_axis), max_frames: 0 };
            let mut stream = api.track_segment(req).await.ok()?;
            let mut last: Option<TrackedJoint> = None;
            loop {
                tokio::select! {
                    m = stream.next() => match m {
                        Some(Ok(u)) => last = Some(u.joint),
                        _ => break,
                    },
                    () = stop_rx.notified() => break,
                }
            }
            if let Some(e) = &last {
                tracing::debug!(
                    class = ?e.class,
                    confidence = e.confidence,
                    samples = e.samples,
                    travel = e.travel,
                    reason = %e.reason,
                    "joint from motion at the end of the motion"
                );
            }
            last.map(|e| estimate_summary(&e))
        });
        Some(Tracking { stop, handle })
    }
}

/// Stops the execution this service started last, if there is one: its stages stop following
/// it, and whatever the planner still holds of it (paused, stopped by the watchdog) is
/// cancelled. Answers whether there was one.
async fn stop_previous_execution(robot: &RobotLink) -> Result<bool, ServiceError> {
    let old = robot.lock().execution.take();
    let Some(old) = old else { return Ok(false) };
    old.abort();
    robot.stop_all().await?;
    Ok(true)
}

struct Tracking {
    stop: Arc<tokio::sync::Notify>,
    handle: tokio::task::JoinHandle<Option<EstimateSummary>>,
}

/// The gripper held the part through the whole motion: a part that did not move is then no
/// finding about its joint. Either the grasp slipped, or the tracker cannot see the motion (a
/// wheel's rim turning about its own axis looks the same at every angle), so "rigid" becomes
/// "unknown", saying why.
fn held_through_the_motion(e: EstimateSummary) -> EstimateSummary {
    if e.class != "rigid" {
        return e;
    }
    EstimateSummary {
        class: "unknown".into(),
        axis_direction: None,
        confidence: 0.0,
        axis_difference_rad: None,
        reason:
            "the tracked part did not move while the gripper moved it: the grasp slipped, or the part looks the same \
                 all along its motion (a rim turning about its own axis)"
                .into(),
    }
}

fn estimate_summary(e: &TrackedJoint) -> EstimateSummary {
    let class = match e.class {
        JointClass::Rigid => "rigid",
        JointClass::Prismatic => "prismatic",
        JointClass::Revolute => "revolute",
        JointClass::Unknown => "unknown",
    };
    let known = class == "prismatic" || class == "revolute";
    EstimateSummary {
        class: class.to_string(),
        axis_direction: e.axis_direction_in_base.filter(|_| known).map(Into::into),
        confidence: e.confidence,
        axis_difference_rad: known.then_some(e.supervisor_axis_error_rad),
        reason: String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_held_through_the_motion_that_did_not_move_is_no_rigid_joint() {
        let rigid = EstimateSummary {
            class: "rigid".into(),
            axis_direction: None,
            confidence: 0.97,
            axis_difference_rad: None,
            reason: String::new(),
        };
        let e = held_through_the_motion(rigid);
        assert_eq!((e.class.as_str(), e.confidence), ("unknown", 0.0));
        assert!(e.reason.contains("did not move while the gripper moved it"), "{}", e.reason);
        // What the motion showed otherwise stands.
        let revolute = EstimateSummary {
            class: "revolute".into(),
            axis_direction: Some([0.0, 0.0, 1.0]),
            confidence: 0.99,
            axis_difference_rad: Some(0.01),
            reason: String::new(),
        };
        assert_eq!(held_through_the_motion(revolute.clone()), revolute);
    }
}
