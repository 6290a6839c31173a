//! The driver's link to the planner ([`Planner`]) and what it keeps of the planner's answers
//! for the task under way: the grasp candidates (the planner's indices), what their fingers may
//! touch, the plans stored on the planner for Execute, and the execution running them. The
//! world model holds what the supervisor sees of these; the plan handles are the planner's.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use nalgebra::Point3 as NPoint3;

use super::grpc_planner::GrpcPlanner;
use super::planner::{ExecutionEvent, ExecutionState, GraspCandidate, JogRequest, Planned, Planner, RobotWatch};
use crate::error::ServiceError;

#[derive(Debug, Default)]
pub(crate) struct LinkState {
    /// The last grasp answer, in the planner's order (its indices).
    pub(crate) grasps: Vec<GraspCandidate>,
    /// What the fingers of those grasps may touch, base frame.
    pub(crate) region: Vec<NPoint3<f64>>,
    /// The approach to a grasp: (grasp index, plan).
    pub(crate) approach: Option<(usize, Planned)>,
    /// The previewed affordance motion and the retreat after it.
    pub(crate) motion: Option<Planned>,
    pub(crate) retreat: Option<Planned>,
    /// The task's execution, so a new one never overlaps it.
    pub(crate) execution: Option<tokio::task::JoinHandle<()>>,
}

/// The planner and the task's plans on it; cheap to clone.
#[derive(Debug, Clone)]
pub struct RobotLink {
    planner: Arc<dyn Planner>,
    state: Arc<Mutex<LinkState>>,
}

impl RobotLink {
    pub fn new(planner: Arc<dyn Planner>) -> Self {
        Self { planner, state: Arc::default() }
    }

    /// The planner service at `url`, connected on first use so it may start after this one.
    pub fn connect_lazy(url: &str) -> Result<Self, ServiceError> {
        Ok(Self::new(Arc::new(GrpcPlanner::connect_lazy(url)?)))
    }

    pub(crate) fn planner(&self) -> &dyn Planner {
        self.planner.as_ref()
    }

    pub(crate) fn lock(&self) -> MutexGuard<'_, LinkState> {
        // Fields are replaced whole: a panic elsewhere leaves nothing half-written.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The planner's robot (with its URDF) and its joint-state stream, for drawing the arm.
    pub async fn watch(&self, max_rate_hz: f64) -> Result<RobotWatch, ServiceError> {
        self.planner.watch(max_rate_hz).await
    }

    /// Forwards one heartbeat; answers the planner's timeout.
    pub async fn heartbeat(&self) -> Result<u32, ServiceError> {
        self.planner.heartbeat().await
    }

    pub async fn pause(&self) -> Result<(), ServiceError> {
        self.planner.pause().await
    }

    pub async fn resume(&self) -> Result<(), ServiceError> {
        self.planner.resume().await
    }

    /// Cancels whatever the planner still runs (after a restart this process cannot know)
    /// and waits until the arm has stopped.
    pub async fn stop_all(&self) -> Result<(), ServiceError> {
        for _ in 0..100 {
            match self.planner.cancel().await? {
                Some(ExecutionState::Canceling | ExecutionState::Executing) => {}
                // Stopped, or nothing to cancel: nothing moves.
                _ => return Ok(()),
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        Err(ServiceError::Robot("the arm did not stop within 5 s of a cancel".into()))
    }

    /// One joint step (teleoperation); answers how it ended.
    pub async fn jog(&self, req: JogRequest) -> Result<ExecutionEvent, ServiceError> {
        self.planner.jog(req).await
    }

    /// Stops the arm if it moves; nothing to cancel is no error.
    pub async fn cancel(&self) -> Result<(), ServiceError> {
        self.planner.cancel().await.map(|_| ())
    }

    pub(crate) fn forget_plans(&self) {
        let mut st = self.lock();
        st.approach = None;
        st.motion = None;
        st.retreat = None;
    }
}
