//! Execution: a 100 Hz control loop that follows a [`Trajectory`] on a [`RobotDriver`], with
//! pause, resume and cancel at any time and a heartbeat watchdog.
//!
//! Every stop (pause, cancel, stale heartbeat) is a controlled deceleration along the path:
//! the loop scales the trajectory's clock by a rate in [0, 1] and ramps the rate to 0, so the
//! arm stays on the planned (collision-checked) path and every commanded velocity is the
//! planned one times the rate, inside the velocity limits. The ramp lasts long enough that
//! the deceleration of each joint stays within its acceleration limit.
//!
//! Watchdog: when the supervisor's last heartbeat is [`HEARTBEAT_TIMEOUT`] old or older, the
//! next tick starts the stop. A returning heartbeat does not restart motion: only a Resume
//! (with a fresh heartbeat) does.
//!
//! While the gripper holds a mechanism, each tick projects the tool's motion onto the
//! mechanism's joint (angle about its axis, or distance along it) and hands the value to a
//! [`MechanismSink`] (the simulator's SetJoints in the service), latest value wins.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use nalgebra::{Point3, Unit, Vector3};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::{Instant, MissedTickBehavior};

use crate::error::{PlannerError, Result};
use crate::robot::Chain;
use crate::trajectory::Trajectory;

/// Control period (100 Hz).
pub const TICK: Duration = Duration::from_millis(10);
/// A heartbeat this old stops the robot (docs/reliability.md, Heartbeat and controlled stop).
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(250);
/// Shortest ramp of the trajectory rate, seconds.
const MIN_RAMP_S: f64 = 0.05;
/// Largest difference between the robot's position and a trajectory's start, rad or m.
pub const START_TOLERANCE: f64 = 0.01;

/// Measured joint state.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    /// Seconds since the executor started.
    pub time_s: f64,
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

/// What a real or simulated robot must do for the executor.
pub trait RobotDriver: Send + 'static {
    /// Current positions and velocities.
    fn read(&mut self) -> (Vec<f64>, Vec<f64>);
    /// Command a position and velocity set-point for the next control period.
    fn command(&mut self, positions: &[f64], velocities: &[f64]);
}

/// A robot that reaches every set-point exactly (the stand-in until a real driver exists).
#[derive(Debug, Clone)]
pub struct SimulatedRobot {
    positions: Vec<f64>,
    velocities: Vec<f64>,
}

impl SimulatedRobot {
    pub fn new(positions: Vec<f64>) -> Self {
        let n = positions.len();
        SimulatedRobot { positions, velocities: vec![0.0; n] }
    }
}

impl RobotDriver for SimulatedRobot {
    fn read(&mut self) -> (Vec<f64>, Vec<f64>) {
        (self.positions.clone(), self.velocities.clone())
    }
    fn command(&mut self, positions: &[f64], velocities: &[f64]) {
        self.positions.copy_from_slice(positions);
        self.velocities.copy_from_slice(velocities);
    }
}

/// Future returned by a [`MechanismSink`].
pub type SinkFuture = Pin<Box<dyn Future<Output = Result<()>> + Send>>;

/// Where a held mechanism's joint value goes (the simulator in the service; a fake in tests).
pub trait MechanismSink: Send + Sync + 'static {
    fn set_joint(&self, name: String, value: f64) -> SinkFuture;
}

/// The mechanism joint a grasp holds.
#[derive(Debug, Clone, PartialEq)]
pub enum HeldJoint {
    Revolute { axis_origin_in_base: Point3<f64>, axis_in_base: Unit<Vector3<f64>> },
    Prismatic { axis_in_base: Unit<Vector3<f64>> },
}

/// A mechanism held by the gripper during an execution.
#[derive(Debug, Clone, PartialEq)]
pub struct MechanismHold {
    pub name: String,
    pub joint: HeldJoint,
    /// Joint value when the execution starts, and its limits (the mechanism stops there).
    pub initial_value: f64,
    pub lower: f64,
    pub upper: f64,
}

impl MechanismHold {
    /// The joint value that the tool's move from `p0` to `p` implies.
    pub fn value_for(&self, p0: &Point3<f64>, p: &Point3<f64>) -> f64 {
        let delta = match &self.joint {
            HeldJoint::Prismatic { axis_in_base } => (p - p0).dot(axis_in_base),
            HeldJoint::Revolute { axis_origin_in_base, axis_in_base } => {
                let a = axis_in_base.into_inner();
                let r0 = (p0 - axis_origin_in_base) - a * (p0 - axis_origin_in_base).dot(&a);
                let r1 = (p - axis_origin_in_base) - a * (p - axis_origin_in_base).dot(&a);
                if r0.norm() < 1e-6 || r1.norm() < 1e-6 { 0.0 } else { a.dot(&r0.cross(&r1)).atan2(r0.dot(&r1)) }
            }
        };
        // A mechanism cannot move past its own stops.
        (self.initial_value + delta).clamp(self.lower, self.upper)
    }
}

pub use surrogate_types::ExecutionState;

/// Progress of the current (or last) execution.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecStatus {
    pub execution_id: u64,
    pub state: ExecutionState,
    /// Trajectory time reached and total, seconds.
    pub trajectory_time_s: f64,
    pub duration_s: f64,
    /// Rate of the trajectory clock in [0, 1] (0 = at rest).
    pub rate: f64,
    pub positions: Vec<f64>,
    /// Joint value sent for the held mechanism, if any.
    pub mechanism_value: Option<f64>,
    pub message: String,
}

enum Command {
    Execute { trajectory: Trajectory, hold: Option<MechanismHold>, reply: oneshot::Sender<Result<u64>> },
    Pause(oneshot::Sender<Result<()>>),
    Resume(oneshot::Sender<Result<()>>),
    Cancel(oneshot::Sender<Result<()>>),
}

/// Handle to the control loop; cheap to clone.
#[derive(Debug, Clone)]
pub struct Executor {
    commands: mpsc::Sender<Command>,
    status: watch::Receiver<ExecStatus>,
    joints: broadcast::Sender<JointState>,
    heartbeat: Arc<Mutex<Option<Instant>>>,
    /// The last mechanism value handed to the sink, and the last one it took.
    mechanism: Option<(MechanismValues, MechanismValues)>,
}

/// A held mechanism's joint value, by name.
type MechanismValues = watch::Receiver<Option<(String, f64)>>;

struct Active {
    id: u64,
    trajectory: Trajectory,
    hold: Option<MechanismHold>,
    tool_start: Point3<f64>,
    t: f64,
    rate: f64,
    /// Rate change per second while ramping (sign = direction).
    ramp_per_s: f64,
    target_rate: f64,
}

struct Loop<D: RobotDriver> {
    driver: D,
    chain: Chain,
    accelerations: Vec<f64>,
    active: Option<Active>,
    state: ExecutionState,
    next_id: u64,
    status: watch::Sender<ExecStatus>,
    joints: broadcast::Sender<JointState>,
    heartbeat: Arc<Mutex<Option<Instant>>>,
    mechanism: Option<watch::Sender<Option<(String, f64)>>>,
    started: Instant,
    message: String,
    mechanism_value: Option<f64>,
    /// (id, trajectory time, duration) of the last execution, kept after it ends.
    last: (u64, f64, f64),
}

impl Executor {
    /// Starts the control loop on the current tokio runtime. `accelerations` are the per-joint
    /// limits the stop ramps respect; `sink` receives held mechanisms' joint values.
    pub fn spawn<D: RobotDriver>(
        mut driver: D,
        chain: Chain,
        accelerations: Vec<f64>,
        sink: Option<Arc<dyn MechanismSink>>,
    ) -> Executor {
        let (cmd_tx, cmd_rx) = mpsc::channel(16);
        let (positions, _) = driver.read();
        let (status_tx, status_rx) = watch::channel(ExecStatus {
            execution_id: 0,
            state: ExecutionState::Idle,
            trajectory_time_s: 0.0,
            duration_s: 0.0,
            rate: 0.0,
            positions,
            mechanism_value: None,
            message: String::new(),
        });
        let (joints_tx, _) = broadcast::channel(64);
        let heartbeat = Arc::new(Mutex::new(None));
        // The sink is called off the control loop (it may be a network call); what it has
        // taken is published so that a caller can wait for the mechanism to catch up.
        let (mechanism, delivery) = match sink {
            Some(sink) => {
                let (tx, mut rx) = watch::channel::<Option<(String, f64)>>(None);
                let (taken_tx, taken_rx) = watch::channel::<Option<(String, f64)>>(None);
                let sent_rx = tx.subscribe();
                tokio::spawn(async move {
                    while rx.changed().await.is_ok() {
                        let latest = rx.borrow_and_update().clone();
                        if let Some((name, value)) = latest.clone()
                            && let Err(e) = sink.set_joint(name, value).await
                        {
                            tracing::warn!(error = %e, "mechanism update failed");
                        }
                        taken_tx.send_replace(latest);
                    }
                });
                (Some(tx), Some((sent_rx, taken_rx)))
            }
            None => (None, None),
        };
        let lp = Loop {
            driver,
            chain,
            accelerations,
            active: None,
            state: ExecutionState::Idle,
            next_id: 1,
            status: status_tx,
            joints: joints_tx.clone(),
            heartbeat: Arc::clone(&heartbeat),
            mechanism,
            started: Instant::now(),
            message: String::new(),
            mechanism_value: None,
            last: (0, 0.0, 0.0),
        };
        tokio::spawn(lp.run(cmd_rx));
        Executor { commands: cmd_tx, status: status_rx, joints: joints_tx, heartbeat, mechanism: delivery }
    }

    /// Waits until the mechanism sink has taken the last value handed to it, at most
    /// `timeout`; false if it has not by then. An execution ends when the arm stops, but the
    /// held part's last value may still be on its way: whoever reads the part next (the
    /// next jog starts from its value) must wait for it.
    pub async fn mechanism_delivered(&self, timeout: Duration) -> bool {
        let Some((sent, taken)) = &self.mechanism else { return true };
        let (sent, mut taken) = (sent.clone(), taken.clone());
        let caught_up = taken.wait_for(|t| *t == *sent.borrow());
        matches!(tokio::time::timeout(timeout, caught_up).await, Ok(Ok(_)))
    }

    /// Records a supervisor heartbeat now.
    pub fn heartbeat(&self) {
        if let Ok(mut h) = self.heartbeat.lock() {
            *h = Some(Instant::now());
        }
    }

    async fn call<T>(&self, make: impl FnOnce(oneshot::Sender<Result<T>>) -> Command) -> Result<T> {
        let (tx, rx) = oneshot::channel();
        self.commands
            .send(make(tx))
            .await
            .map_err(|_| PlannerError::FailedPrecondition("the executor has stopped".into()))?;
        rx.await.map_err(|_| PlannerError::FailedPrecondition("the executor has stopped".into()))?
    }

    /// Starts following `trajectory`; its start must be the robot's position. Needs a fresh
    /// heartbeat and no execution in progress. Returns the execution id.
    pub async fn execute(&self, trajectory: Trajectory, hold: Option<MechanismHold>) -> Result<u64> {
        self.call(|reply| Command::Execute { trajectory, hold, reply }).await
    }

    pub async fn pause(&self) -> Result<()> {
        self.call(Command::Pause).await
    }

    /// Resumes a paused or heartbeat-stopped execution (needs a fresh heartbeat).
    pub async fn resume(&self) -> Result<()> {
        self.call(Command::Resume).await
    }

    pub async fn cancel(&self) -> Result<()> {
        self.call(Command::Cancel).await
    }

    pub fn status(&self) -> watch::Receiver<ExecStatus> {
        self.status.clone()
    }

    pub fn joint_states(&self) -> broadcast::Receiver<JointState> {
        self.joints.subscribe()
    }
}

impl<D: RobotDriver> Loop<D> {
    async fn run(mut self, mut commands: mpsc::Receiver<Command>) {
        let mut ticker = tokio::time::interval(TICK);
        ticker.set_missed_tick_behavior(MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                biased;
                cmd = commands.recv() => match cmd {
                    Some(c) => self.handle(c),
                    None => return,
                },
                _ = ticker.tick() => self.tick(),
            }
        }
    }

    fn heartbeat_fresh(&self) -> bool {
        let last = self.heartbeat.lock().ok().and_then(|h| *h);
        last.is_some_and(|t| Instant::now().duration_since(t) < HEARTBEAT_TIMEOUT)
    }

    /// Ramp time to stop from the current velocities within the acceleration limits.
    fn stop_ramp(&self, a: &Active) -> f64 {
        let p = a.trajectory.sample(a.t);
        let mut t = MIN_RAMP_S;
        for (v, acc) in p.velocities.iter().zip(&self.accelerations) {
            t = t.max((v * a.rate).abs() / acc.max(1e-6));
        }
        t
    }

    fn begin_stop(&mut self, state: ExecutionState) {
        if let Some(mut a) = self.active.take() {
            let ramp = self.stop_ramp(&a);
            a.target_rate = 0.0;
            a.ramp_per_s = -(a.rate.max(1e-9)) / ramp;
            self.active = Some(a);
        }
        self.state = state;
    }

    fn handle(&mut self, cmd: Command) {
        match cmd {
            Command::Execute { trajectory, hold, reply } => {
                let _ = reply.send(self.start(trajectory, hold));
            }
            Command::Pause(reply) => {
                let r = match self.state {
                    ExecutionState::Executing => {
                        self.message = "paused by the supervisor".into();
                        self.begin_stop(ExecutionState::Pausing);
                        Ok(())
                    }
                    ExecutionState::Pausing | ExecutionState::Paused => Ok(()),
                    s => Err(PlannerError::FailedPrecondition(format!("nothing to pause (state {s:?})"))),
                };
                let _ = reply.send(r);
            }
            Command::Resume(reply) => {
                let r = match self.state {
                    ExecutionState::Paused
                    | ExecutionState::Pausing
                    | ExecutionState::StoppedHeartbeat
                    | ExecutionState::StoppingHeartbeat => {
                        if !self.heartbeat_fresh() {
                            Err(PlannerError::FailedPrecondition(
                                "no fresh heartbeat: send Heartbeat before Resume".into(),
                            ))
                        } else if let Some(mut a) = self.active.take() {
                            // Ramp up as gently as a stop from full speed would ramp down.
                            let saved = a.rate;
                            a.rate = 1.0;
                            let ramp = self.stop_ramp(&a);
                            a.rate = saved;
                            a.target_rate = 1.0;
                            a.ramp_per_s = 1.0 / ramp;
                            self.active = Some(a);
                            self.state = ExecutionState::Executing;
                            self.message = "resumed".into();
                            Ok(())
                        } else {
                            Err(PlannerError::FailedPrecondition("no execution to resume".into()))
                        }
                    }
                    ExecutionState::Executing => Ok(()),
                    s => Err(PlannerError::FailedPrecondition(format!("nothing to resume (state {s:?})"))),
                };
                let _ = reply.send(r);
            }
            Command::Cancel(reply) => {
                let r = match self.state {
                    ExecutionState::Executing | ExecutionState::Pausing | ExecutionState::StoppingHeartbeat => {
                        self.message = "canceled by the supervisor".into();
                        self.begin_stop(ExecutionState::Canceling);
                        Ok(())
                    }
                    ExecutionState::Paused | ExecutionState::StoppedHeartbeat => {
                        self.active = None;
                        self.state = ExecutionState::Canceled;
                        self.message = "canceled by the supervisor".into();
                        Ok(())
                    }
                    ExecutionState::Canceling => Ok(()),
                    s => Err(PlannerError::FailedPrecondition(format!("nothing to cancel (state {s:?})"))),
                };
                let _ = reply.send(r);
            }
        }
        self.publish();
    }

    fn start(&mut self, trajectory: Trajectory, hold: Option<MechanismHold>) -> Result<u64> {
        if !self.state.is_final() {
            return Err(PlannerError::FailedPrecondition(format!(
                "execution {} is in progress (state {:?})",
                self.next_id - 1,
                self.state
            )));
        }
        if !self.heartbeat_fresh() {
            return Err(PlannerError::FailedPrecondition("no fresh heartbeat from the supervisor".into()));
        }
        let (q, _) = self.driver.read();
        if trajectory.dof() != q.len() {
            return Err(PlannerError::invalid(
                "trajectory",
                format!("has {} joints, the robot {}", trajectory.dof(), q.len()),
            ));
        }
        let start = trajectory.sample(0.0).positions;
        let off = start.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        if off > START_TOLERANCE {
            return Err(PlannerError::FailedPrecondition(format!(
                "the trajectory starts {off:.4} away from the robot's position (tolerance {START_TOLERANCE})"
            )));
        }
        let id = self.next_id;
        self.next_id += 1;
        let tool_start = Point3::from(self.chain.fk(&q).translation.vector);
        self.mechanism_value = hold.as_ref().map(|h| h.initial_value);
        self.active =
            Some(Active { id, trajectory, hold, tool_start, t: 0.0, rate: 1.0, ramp_per_s: 0.0, target_rate: 1.0 });
        self.state = ExecutionState::Executing;
        self.message = "executing".into();
        Ok(id)
    }

    fn tick(&mut self) {
        let dt = TICK.as_secs_f64();
        if let Some(a) = &self.active
            && a.target_rate > 0.0
            && !self.heartbeat_fresh()
        {
            let _ = a.id;
            self.message = format!("heartbeat older than {} ms: stopping", HEARTBEAT_TIMEOUT.as_millis());
            self.begin_stop(ExecutionState::StoppingHeartbeat);
        }
        let mut finished: Option<ExecutionState> = None;
        if let Some(a) = self.active.as_mut() {
            if a.ramp_per_s != 0.0 {
                a.rate = (a.rate + a.ramp_per_s * dt).clamp(0.0, 1.0);
                if (a.ramp_per_s < 0.0 && a.rate <= a.target_rate) || (a.ramp_per_s > 0.0 && a.rate >= a.target_rate) {
                    a.rate = a.target_rate;
                    a.ramp_per_s = 0.0;
                }
            }
            a.t = (a.t + a.rate * dt).min(a.trajectory.duration_s());
            let p = a.trajectory.sample(a.t);
            let v: Vec<f64> = p.velocities.iter().map(|x| x * a.rate).collect();
            self.driver.command(&p.positions, &v);
            if let Some(h) = &a.hold {
                let tool = Point3::from(self.chain.fk(&p.positions).translation.vector);
                let value = h.value_for(&a.tool_start, &tool);
                self.mechanism_value = Some(value);
                if let Some(tx) = &self.mechanism {
                    let _ = tx.send(Some((h.name.clone(), value)));
                }
            }
            let at_rest = a.rate == 0.0 && a.ramp_per_s == 0.0;
            if a.t >= a.trajectory.duration_s() {
                finished = Some(ExecutionState::Succeeded);
            } else if at_rest {
                finished = Some(match self.state {
                    ExecutionState::Pausing => ExecutionState::Paused,
                    ExecutionState::StoppingHeartbeat => ExecutionState::StoppedHeartbeat,
                    ExecutionState::Canceling => ExecutionState::Canceled,
                    s => s,
                });
            }
        }
        if let Some(s) = finished {
            if let Some(a) = &self.active {
                self.last = (a.id, a.t, a.trajectory.duration_s());
            }
            match s {
                ExecutionState::Succeeded => {
                    self.active = None;
                    self.message = "trajectory complete".into();
                }
                ExecutionState::Canceled => self.active = None,
                _ => {}
            }
            self.state = s;
        }
        let (positions, velocities) = self.driver.read();
        let _ = self.joints.send(JointState { time_s: self.started.elapsed().as_secs_f64(), positions, velocities });
        self.publish();
    }

    fn publish(&mut self) {
        let (positions, _) = self.driver.read();
        if let Some(a) = &self.active {
            self.last = (a.id, a.t, a.trajectory.duration_s());
        }
        let rate = self.active.as_ref().map_or(0.0, |a| a.rate);
        let (id, t, d) = self.last;
        let status = ExecStatus {
            execution_id: id,
            state: self.state,
            trajectory_time_s: t,
            duration_s: d,
            rate,
            positions,
            mechanism_value: self.mechanism_value,
            message: self.message.clone(),
        };
        self.status.send_if_modified(|s| {
            if *s != status {
                *s = status;
                true
            } else {
                false
            }
        });
    }
}
