//! `surrogate.v1.SessionService`: the world model over gRPC, and the loop that carries the
//! supervisor's commands out on the perception side.
//!
//! A command is first applied to the world model (which refuses it when out of order or
//! from a client without control); what it asks of perception (select, suggest, step, fit)
//! then runs in this process and comes back as an update, and the steps the autonomy level
//! grants the robot follow. The command's answer waits for all of that, so a scripted
//! supervisor sees the results of each command when it returns; watchers see every step.
//! Commands are carried out one at a time, in the order they came, except those that stop or
//! hold the arm, hand over control or change the autonomy level: they act at once. A command
//! taken is carried out to the end even when its caller stops waiting.
//!
//! Grasps, plans and execution go to the planner service ([`robot`], over [`robot_link`]);
//! without one connected the world model records a fault for them and stays where it is.
//!
//! The parts: the driver (this file), its perception steps ([`perceive`]), its gRPC handlers
//! ([`grpc`]), the robot's planning ([`planning`]) and execution ([`executor`]) on the
//! planner link ([`robot_link`]), and the simulated busy box's contact ([`contact`]).

pub mod contact;
pub mod executor;
#[cfg(test)]
mod fake_planner;
pub mod grpc;
pub mod grpc_planner;
pub mod perceive;
pub mod planner;
pub mod planning;
pub mod robot_link;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use surrogate_session::{AutoStep, Command, MAX_AUTO_STEPS_PER_COMMAND, Phase, Session, StallMemory, Update};

use self::contact::SimContact;
use self::perceive::Perceive;
use self::planning::Robot;
pub use self::robot_link::RobotLink;
use crate::error::ServiceError;
use crate::perception::PerceptionApi;
use crate::sources::sim::SimHandle;

/// The session service: the world model and the perception it drives.
#[derive(Debug, Clone)]
pub struct SessionApi {
    session: Session,
    perception: PerceptionApi,
    /// Turns true at shutdown: ends the watch streams, which never end by themselves.
    stop: tokio::sync::watch::Receiver<bool>,
    /// The planner service: grasps, plans, execution.
    link: Option<RobotLink>,
    /// The simulated busy box's contact, when it is the frame source.
    contact: Option<SimContact>,
    /// The robot's own step that failed last, with what it was tried on (see [`StallMemory`]).
    stalled: Arc<std::sync::Mutex<StallMemory>>,
    /// Held while a command's work and the robot's steps after it run (see
    /// [`Command::acts_at_once`]).
    /// Each step reads the world model, works (a fit, grasps, a plan: seconds) and writes what
    /// it found; two commands' steps interleaved would each act on what the other is replacing
    /// (a GUI's rectangle still under way when the level goes to approve: both would run the
    /// robot's steps, and a pick could arrive after the preview). Fair: commands queue in
    /// arrival order.
    work: Arc<tokio::sync::Mutex<()>>,
}

/// How a robot step ended, for [`SessionApi::drive`].
enum StepOutcome {
    /// Taken: the next may follow.
    Done,
    /// Nothing more for the robot to do by itself (the supervisor decides).
    Stop,
    /// It cannot be taken as things are (it said why in the world model).
    Stalled,
}

impl SessionApi {
    pub fn new(session: Session, perception: PerceptionApi, stop: tokio::sync::watch::Receiver<bool>) -> Self {
        Self { session, perception, stop, link: None, contact: None, stalled: Arc::default(), work: Arc::default() }
    }

    /// Grasps, plans and motion through this planner.
    pub fn with_robot(mut self, robot: RobotLink) -> Self {
        self.link = Some(robot);
        self
    }

    /// The simulated busy box behind the frames, for its simulated contact.
    pub fn with_sim(mut self, sim: Option<Arc<SimHandle>>) -> Self {
        self.contact = sim.map(SimContact::new);
        self
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Applies the robot-side work a command asks for, then the steps its autonomy grants.
    /// `work` is the turn a queued command waited for (see [`Command::acts_at_once`]).
    async fn carry_out(
        &self,
        command: &Command,
        mut work: Option<tokio::sync::OwnedMutexGuard<()>>,
    ) -> Result<(), ServiceError> {
        self.stalled().on_command(command);
        match command {
            Command::Select { op, rect, view } => self.perceive().select(*op, *rect, view.as_ref()).await?,
            Command::NextSuggestion | Command::PreviousSuggestion => {
                let step = if matches!(command, Command::NextSuggestion) { 1 } else { -1 };
                let state = self.session.snapshot();
                if let Some(id) = state.selection_id {
                    self.perception.step_suggestion(id, step)?;
                }
            }
            Command::Fit => self.perceive().fit().await?,
            Command::PlanGrasps | Command::Preview | Command::Execute | Command::Resume if self.link.is_none() => {
                self.no_planner(command)?;
            }
            Command::PlanGrasps => self.robot()?.plan_grasps().await?,
            Command::Preview => self.robot()?.preview().await?,
            Command::Execute => self.robot()?.execute().await?,
            Command::Jog { .. } if self.link.is_none() => self.no_planner(command)?,
            Command::Jog { joint, delta, holding_at_m } => self.robot()?.jog(*joint, *delta, *holding_at_m).await?,
            // The command answers when the arm is home (or the stow ended otherwise); the
            // world model says how it went.
            Command::StowArm => {
                // The robot's steps wait for the stow's end by themselves: others' work need
                // not wait for the arm to get home (the steps after it take a turn again).
                work = None;
                let stowed = match self.robot() {
                    Ok(robot) => robot.stow().await,
                    Err(e) => Err(e),
                };
                let (success, reason) = match stowed {
                    Ok(reason) => (true, reason),
                    Err(e) => (false, e.to_string()),
                };
                self.session.update(&Update::Stowed { success, reason })?;
            }
            Command::Pause => {
                if let Some(r) = &self.link {
                    r.pause().await?;
                }
            }
            Command::Resume => {
                if let Some(r) = &self.link
                    && let Err(e) = r.resume().await
                {
                    // The arm did not move (e.g. no fresh heartbeat): the world model must
                    // not say it executes.
                    self.session.update(&Update::Halted(format!("resume refused: {e}")))?;
                    return Err(e);
                }
            }
            // A task paused mid-motion (by the supervisor or the heartbeat watchdog) holds
            // the planner until cancelled; the new task must be able to move the arm.
            Command::NewTask if self.link.is_some() => self.robot()?.end_execution().await?,
            // A stow is stopped the same way: its command then reports the end.
            Command::Cancel => {
                if let Some(r) = &self.link {
                    r.cancel().await?;
                }
            }
            Command::ConfirmResume => {
                // Whatever the previous process left moving stops before anything is planned.
                if let Some(r) = &self.link {
                    r.stop_all().await?;
                }
                self.perceive().rebind_after_restart().await?;
            }
            _ => {}
        }
        if matches!(command, Command::Pause | Command::Resume | Command::Cancel) {
            // Paused, executing again or cancelled: the robot has no step of its own to take
            // (and steps under way see the new phase at their next).
            return Ok(());
        }
        let _work = match work {
            Some(w) => w,
            None => self.work.clone().lock_owned().await,
        };
        self.drive().await
    }

    /// The robot's own steps at the current autonomy level, until none is due.
    async fn drive(&self) -> Result<(), ServiceError> {
        for _ in 0..MAX_AUTO_STEPS_PER_COMMAND {
            let Some(step) = self.session.next_automatic_step() else { return Ok(()) };
            if self.stalled().blocks(step, &self.session.snapshot()) {
                return Ok(());
            }
            let done = self.take_step(step).await;
            // What the failure was tried on includes what it wrote (its event, a fault).
            let stall = || {
                let after = self.session.snapshot();
                self.stalled().record(step, &after);
            };
            match done {
                Ok(StepOutcome::Done) => self.stalled().clear(),
                Ok(StepOutcome::Stop) => return Ok(()),
                Ok(StepOutcome::Stalled) => {
                    stall();
                    return Ok(());
                }
                Err(e) => {
                    stall();
                    return Err(e);
                }
            }
        }
        Ok(())
    }

    fn stalled(&self) -> std::sync::MutexGuard<'_, StallMemory> {
        // Only ever holds plain data: a panic elsewhere leaves nothing half-written.
        self.stalled.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    async fn take_step(&self, step: AutoStep) -> Result<StepOutcome, ServiceError> {
        match step {
            AutoStep::AcceptSegment => {
                self.session.auto_step(step)?;
            }
            AutoStep::Fit => {
                let before = self.session.snapshot().version;
                self.perceive().fit().await?;
                // No model: the robot cannot go on by itself; the supervisor decides.
                if self.session.snapshot().phase == Phase::SegmentAccepted || self.session.snapshot().version == before
                {
                    return Ok(StepOutcome::Stop);
                }
            }
            AutoStep::PlanGrasps | AutoStep::PickGrasp | AutoStep::Preview | AutoStep::Execute
                if self.link.is_none() =>
            {
                self.no_planner(&step)?;
                return Ok(StepOutcome::Stalled);
            }
            AutoStep::PlanGrasps => self.robot()?.plan_grasps().await?,
            AutoStep::PickGrasp => self.robot()?.pick_grasp().await?,
            AutoStep::Preview => self.robot()?.preview().await?,
            AutoStep::Execute => {
                self.session.auto_step(step)?;
                self.robot()?.execute().await?;
            }
        }
        Ok(StepOutcome::Done)
    }

    /// Records that a command or step needs the planner, which this service does not call yet.
    fn no_planner(&self, what: &dyn std::fmt::Debug) -> Result<(), ServiceError> {
        self.session.update(&Update::Fault(format!("{what:?} needs the planner service, which is not connected")))?;
        Ok(())
    }

    /// The perception side of the task.
    fn perceive(&self) -> Perceive {
        Perceive { session: self.session.clone(), perception: self.perception.clone() }
    }

    /// The robot's side of the task, on the planner this service is connected to.
    fn robot(&self) -> Result<Robot, ServiceError> {
        let link = self.link.clone().ok_or_else(|| {
            ServiceError::FailedPrecondition("no planner service is connected (serve --planner URL)".into())
        })?;
        Ok(Robot {
            session: self.session.clone(),
            perception: self.perception.clone(),
            link,
            contact: self.contact.clone(),
        })
    }
}
