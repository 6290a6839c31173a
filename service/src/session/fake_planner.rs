//! A scripted [`Planner`] for the driver's unit tests: it answers from its script and records
//! every call, so a test can say what the planner answers and check what the driver asked.

use std::collections::VecDeque;
use std::sync::{Mutex, MutexGuard};

use super::planner::{
    ExecutionEvent, ExecutionEvents, ExecutionState, GraspCandidate, GraspRequest, JogRequest, MotionPreview,
    MotionRequest, PlanRequest, Planned, Planner, RobotWatch,
};
use crate::error::ServiceError;

/// One call the driver made.
#[derive(Debug, Clone, PartialEq)]
pub enum Call {
    HomePositions,
    PlanGrasps(GraspRequest),
    Plan(PlanRequest),
    Preview(MotionRequest),
    Execute(u64),
    Jog(JogRequest),
    Pause,
    Resume,
    Cancel,
    Heartbeat,
}

/// What the fake answers.
#[derive(Debug)]
pub struct Script {
    pub home: Vec<f64>,
    pub grasps: Vec<GraspCandidate>,
    /// Each plan's duration; plans get ids from 1 in the order asked.
    pub plan_duration_s: f64,
    /// The reachable fraction of a motion previewed after the approach to grasp `i` (the
    /// approach plan's seed says which grasp it was for); 1.0 for grasps not listed.
    pub reachable_by_grasp: Vec<f64>,
    /// Reports of each Execute in turn; once used up, an execution succeeds at once.
    pub executions: VecDeque<Vec<ExecutionEvent>>,
    /// Answers of each Cancel in turn; once used up, nothing is running (None).
    pub cancels: VecDeque<Option<ExecutionState>>,
    pub jog: ExecutionEvent,
    /// Refuse Resume with this FAILED_PRECONDITION reason.
    pub refuse_resume: Option<String>,
}

impl Default for Script {
    fn default() -> Self {
        Self {
            home: vec![0.0; 7],
            grasps: Vec::new(),
            plan_duration_s: 2.0,
            reachable_by_grasp: Vec::new(),
            executions: VecDeque::new(),
            cancels: VecDeque::new(),
            jog: succeeded(0.5),
            refuse_resume: None,
        }
    }
}

pub fn event(state: ExecutionState, trajectory_time_s: f64, message: &str) -> ExecutionEvent {
    ExecutionEvent { state, trajectory_time_s, message: message.into() }
}

pub fn succeeded(at_s: f64) -> ExecutionEvent {
    event(ExecutionState::Succeeded, at_s, "")
}

#[derive(Debug, Default)]
pub struct FakePlanner {
    script: Mutex<Script>,
    calls: Mutex<Vec<Call>>,
    next_plan_id: Mutex<u64>,
}

impl FakePlanner {
    pub fn new(script: Script) -> Self {
        Self { script: Mutex::new(script), ..Self::default() }
    }

    fn script(&self) -> MutexGuard<'_, Script> {
        self.script.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn record(&self, call: Call) {
        self.calls.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(call);
    }

    /// Every call so far, in order.
    pub fn calls(&self) -> Vec<Call> {
        self.calls.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }

    fn next_plan(&self) -> Planned {
        let mut id = self.next_plan_id.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *id += 1;
        let points = vec![vec![0.0; 7], vec![0.1; 7]];
        Planned::new(*id, self.script().plan_duration_s, &points)
    }
}

#[tonic::async_trait]
impl Planner for FakePlanner {
    async fn home_positions(&self) -> Result<Vec<f64>, ServiceError> {
        self.record(Call::HomePositions);
        Ok(self.script().home.clone())
    }

    async fn plan_grasps(&self, req: GraspRequest) -> Result<Vec<GraspCandidate>, ServiceError> {
        self.record(Call::PlanGrasps(req));
        Ok(self.script().grasps.clone())
    }

    async fn plan(&self, req: PlanRequest) -> Result<Planned, ServiceError> {
        self.record(Call::Plan(req));
        Ok(self.next_plan())
    }

    async fn preview(&self, req: MotionRequest) -> Result<MotionPreview, ServiceError> {
        // Approach plans are seeded 1 + the grasp's index; the motion after one says which.
        let grasp = self.calls().iter().rev().find_map(|c| match c {
            Call::Plan(PlanRequest { seed, .. }) => Some(seed.saturating_sub(1) as usize),
            _ => None,
        });
        self.record(Call::Preview(req));
        let reachable_fraction = grasp.and_then(|g| self.script().reachable_by_grasp.get(g).copied()).unwrap_or(1.0);
        Ok(MotionPreview {
            plan: self.next_plan(),
            reachable_fraction,
            achieved: reachable_fraction,
            stop_reason: if reachable_fraction < 1.0 { "the arm's reach".into() } else { String::new() },
            tool_path: Vec::new(),
        })
    }

    async fn execute(&self, plan_id: u64) -> Result<ExecutionEvents, ServiceError> {
        self.record(Call::Execute(plan_id));
        let events = self.script().executions.pop_front().unwrap_or_else(|| vec![succeeded(0.0)]);
        Ok(Box::pin(tokio_stream::iter(events.into_iter().map(Ok))))
    }

    async fn jog(&self, req: JogRequest) -> Result<ExecutionEvent, ServiceError> {
        self.record(Call::Jog(req));
        Ok(self.script().jog.clone())
    }

    async fn pause(&self) -> Result<(), ServiceError> {
        self.record(Call::Pause);
        Ok(())
    }

    async fn resume(&self) -> Result<(), ServiceError> {
        self.record(Call::Resume);
        match self.script().refuse_resume.clone() {
            Some(why) => Err(ServiceError::FailedPrecondition(why)),
            None => Ok(()),
        }
    }

    async fn cancel(&self) -> Result<Option<ExecutionState>, ServiceError> {
        self.record(Call::Cancel);
        Ok(self.script().cancels.pop_front().flatten())
    }

    async fn heartbeat(&self) -> Result<u32, ServiceError> {
        self.record(Call::Heartbeat);
        Ok(250)
    }

    async fn watch(&self, _max_rate_hz: f64) -> Result<RobotWatch, ServiceError> {
        Err(ServiceError::Unavailable("the fake planner has no robot to show".into()))
    }
}
