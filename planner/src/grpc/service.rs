//! The `PlannerService` implementation. Planning runs on blocking threads (it is CPU work);
//! execution goes to the [`Executor`].

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point3};
use surrogate_proto::v1 as pb;
use surrogate_proto::v1::planner_service_server::PlannerService;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::convert;
use crate::affordance::{AffordanceMotion, AffordanceOptions, AffordancePath, affordance_path};
use crate::error::{PlannerError, Result};
use crate::execution::{ExecutionState, Executor, HEARTBEAT_TIMEOUT, HeldJoint, MechanismHold};
use crate::grasp::{Grasp, GraspOptions, Plane, plan_grasps};
use crate::ik::IkOptions;
use crate::planner::Planner;
use crate::rrt::{PlanStats, RrtOptions};
use crate::scene::{WorldOptions, build_world};
use crate::trajectory::{Limits, Trajectory};

/// Most plans kept for Execute (oldest dropped first). One task's preparation stores a
/// plan per grasp candidate's approach and per motion preview (re-planned slower when the
/// tool would move too fast), and executes the approach it stored first, so the store holds
/// a whole task's plans with room to spare. A plan without its world is a timed path:
/// kilobytes, against the megabytes of a world.
const MAX_PLANS: usize = 512;
/// The newest plans that keep the collision world they were made in (megabytes each,
/// shared by the plans of one scene); older ones are previewed in the current world.
const MAX_PLAN_WORLDS: usize = 8;
/// How long a jog that holds a mechanism waits for the mechanism to take its last value.
const MECHANISM_DELIVERY_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, Clone)]
struct StoredPlan {
    trajectory: Trajectory,
    hold: Option<MechanismHold>,
    /// The scene the plan was checked in. A Preview of the plan makes it current again, so
    /// the motion from its grasp and the jogs after it are checked against the scene its path
    /// is clear in, not against whatever a later Plan call brought (each frame's noise differs,
    /// and a path clear in its own frame can graze a point of another).
    world: Option<crate::collision::CollisionWorld>,
}

#[derive(Debug)]
struct Shared {
    /// Held while planning (seconds): async handlers read the fixed facts below instead.
    planner: Mutex<Planner>,
    chain: crate::robot::Chain,
    robot_name: String,
    urdf_xml: String,
    /// Joints held at a value (off the chain, or locked), for drawing the robot.
    held_joints: Vec<(String, f64)>,
    home: Vec<f64>,
    plans: Mutex<HashMap<u64, StoredPlan>>,
    grasps: Mutex<Vec<Grasp>>,
    next_plan: AtomicU64,
    executor: Executor,
    world_options: WorldOptions,
}

/// The service; cheap to clone.
#[derive(Debug, Clone)]
pub struct PlannerApi {
    shared: Arc<Shared>,
}

fn lock<T>(m: &Mutex<T>) -> Result<std::sync::MutexGuard<'_, T>> {
    m.lock().map_err(|_| PlannerError::FailedPrecondition("planner state poisoned by an earlier panic".into()))
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T> + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| PlannerError::FailedPrecondition(format!("planning task failed: {e}")))?
}

fn velocity_scale(v: f64, default: f64, field: &str) -> Result<f64> {
    if v == 0.0 {
        return Ok(default);
    }
    if v.is_finite() && v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(PlannerError::invalid(field, format!("{v} not in (0, 1]")))
    }
}

fn stats(s: &PlanStats) -> pb::PlanStats {
    pb::PlanStats {
        validity_checks: s.validity_checks,
        planning_time_ms: s.planning_time_s * 1e3,
        iterations: s.iterations as u32,
        waypoints: s.waypoints as u32,
        direct: s.direct,
    }
}

impl PlannerApi {
    pub fn new(planner: Planner, executor: Executor) -> Self {
        PlannerApi {
            shared: Arc::new(Shared {
                chain: planner.chain.clone(),
                robot_name: planner.model.name.clone(),
                urdf_xml: planner.model.urdf_xml.clone(),
                held_joints: planner
                    .config
                    .joint_values
                    .iter()
                    .filter(|(name, _)| !planner.chain.joints.iter().any(|j| &j.name == name))
                    .cloned()
                    .collect(),
                home: planner.config.home.clone(),
                planner: Mutex::new(planner),
                plans: Mutex::new(HashMap::new()),
                grasps: Mutex::new(Vec::new()),
                next_plan: AtomicU64::new(1),
                executor,
                world_options: WorldOptions::default(),
            }),
        }
    }

    pub fn executor(&self) -> &Executor {
        &self.shared.executor
    }

    fn store(&self, plan: StoredPlan) -> Result<u64> {
        let id = self.shared.next_plan.fetch_add(1, Ordering::Relaxed);
        let mut plans = lock(&self.shared.plans)?;
        if plans.len() >= MAX_PLANS
            && let Some(&oldest) = plans.keys().min()
        {
            plans.remove(&oldest);
        }
        plans.insert(id, plan);
        let mut ids: Vec<u64> = plans.iter().filter(|(_, p)| p.world.is_some()).map(|(&k, _)| k).collect();
        if ids.len() > MAX_PLAN_WORLDS {
            ids.sort_unstable();
            for k in &ids[..ids.len() - MAX_PLAN_WORLDS] {
                if let Some(p) = plans.get_mut(k) {
                    p.world = None;
                }
            }
        }
        Ok(id)
    }

    fn current_positions(&self) -> Vec<f64> {
        self.shared.executor.status().borrow().positions.clone()
    }

    fn joint_names(&self) -> Result<Vec<String>> {
        Ok(self.shared.chain.joints.iter().map(|j| j.name.clone()).collect())
    }

    fn scene(&self, scene: &pb::CollisionScene) -> Result<crate::collision::CollisionWorld> {
        let cloud = convert::points(
            scene.cloud.as_ref().ok_or_else(|| PlannerError::invalid("scene.cloud", "is required"))?,
            "scene.cloud",
        )?;
        let segment = scene.segment.as_ref().map(|s| convert::points(s, "scene.segment")).transpose()?;
        let table = scene.table.as_ref().map(|t| convert::support_plane(t, "scene.table")).transpose()?;
        Ok(build_world(&cloud, segment.as_deref(), table, &self.shared.world_options))
    }

    /// Plan: validation happens here, planning on a blocking thread.
    async fn plan(&self, req: pb::PlanRequest) -> Result<pb::PlanResponse> {
        let start = if req.start_positions.is_empty() { self.current_positions() } else { req.start_positions.clone() };
        let scale = velocity_scale(req.velocity_scale, 0.5, "velocity_scale")?;
        let budget_s = match req.planning_time_s {
            0.0 => 5.0,
            t if t.is_finite() && t > 0.0 && t <= 60.0 => t,
            t => return Err(PlannerError::invalid("planning_time_s", format!("{t} not in (0, 60]"))),
        };
        let goal = req.goal.clone().ok_or_else(|| PlannerError::invalid("goal", "is required"))?;
        let pose_goal = match &goal {
            pb::plan_request::Goal::Pose(p) => {
                Some(convert::transform(p.base_from_tool.as_ref(), "goal.pose.base_from_tool")?)
            }
            _ => None,
        };
        let world = req.scene.as_ref().map(|s| self.scene(s)).transpose()?;
        let grasps = lock(&self.shared.grasps)?.clone();
        if let pb::plan_request::Goal::Grasp(g) = &goal
            && !g.auto
            && g.index as usize >= grasps.len()
        {
            return Err(PlannerError::invalid(
                "goal.grasp.index",
                format!("{} but the last PlanGrasps gave {} grasps", g.index, grasps.len()),
            ));
        }
        let max_iterations = match req.max_iterations {
            0 => RrtOptions::default().max_iterations,
            n @ 1..=100_000 => n as usize,
            n => return Err(PlannerError::invalid("max_iterations", format!("{n} not in 1..=100000"))),
        };
        let rrt = RrtOptions {
            budget: Duration::from_secs_f64(budget_s),
            max_iterations,
            rng_seed: req.seed,
            ..RrtOptions::default()
        };
        // Bounded by attempts (and a generous time cap): a loaded machine gets the same answer.
        let ik = IkOptions {
            budget: Some(Duration::from_secs(2)),
            max_attempts: PLAN_IK_ATTEMPTS,
            rng_seed: req.seed,
            ..IkOptions::default()
        };
        let this = self.clone();
        let (motion_traj, motion_stats, grasp_index, world) = blocking(move || {
            let mut planner = lock(&this.shared.planner)?;
            if let Some(w) = world {
                planner.set_world(w);
            }
            let world = planner.checker.world.clone();
            let with_world = |(t, s, i)| (t, s, i, world);
            planner.chain.check_config("start_positions", &start)?;
            match goal {
                pb::plan_request::Goal::Joints(j) => {
                    let m = planner.plan_to_configuration(&start, &j.joint_positions, &rrt, scale).map_err(
                        |e| match e {
                            PlannerError::InvalidArgument { field, reason }
                                if field.starts_with("goal.joint_positions") =>
                            {
                                PlannerError::InvalidArgument { field, reason }
                            }
                            other => other,
                        },
                    )?;
                    Ok(with_world((m.trajectory, m.stats, 0)))
                }
                pb::plan_request::Goal::Pose(_) => {
                    let target = pose_goal.unwrap_or_else(Isometry3::identity);
                    let m = planner.plan_to_pose(&start, &target, &ik, &rrt, scale)?;
                    Ok(with_world((m.trajectory, m.stats, 0)))
                }
                pb::plan_request::Goal::Grasp(g) => {
                    let order: Vec<usize> = if g.auto { (0..grasps.len()).collect() } else { vec![g.index as usize] };
                    if order.is_empty() {
                        return Err(PlannerError::FailedPrecondition("no grasps: call PlanGrasps first".into()));
                    }
                    let mut last_err = PlannerError::NoPlan("no grasp reachable".into());
                    for i in order {
                        let ik = IkOptions { rng_seed: pregrasp_seed(i), ..ik.clone() };
                        match plan_grasp(&mut planner, &start, &grasps[i], &ik, &rrt, scale) {
                            Ok((t, s)) => return Ok(with_world((t, s, i as u32))),
                            Err(e) => last_err = e,
                        }
                    }
                    Err(last_err)
                }
            }
        })
        .await?;
        let names = self.joint_names()?;
        let trajectory = convert::trajectory(&motion_traj, &names);
        let plan_id = self.store(StoredPlan { trajectory: motion_traj, hold: None, world: Some(world) })?;
        Ok(pb::PlanResponse { plan_id, trajectory: Some(trajectory), stats: Some(stats(&motion_stats)), grasp_index })
    }

    async fn preview(&self, req: pb::PreviewRequest) -> Result<pb::PreviewResponse> {
        let (q_grasp, plan_world) = {
            let plans = lock(&self.shared.plans)?;
            // Plan ids start at 1: 0 is "no plan".
            let stored = plans.get(&req.plan_id);
            let q_grasp = if req.grasp_positions.is_empty() {
                let p = stored.ok_or_else(|| {
                    PlannerError::invalid("plan_id", format!("no plan {} (and no grasp_positions)", req.plan_id))
                })?;
                p.trajectory.end_positions().to_vec()
            } else {
                req.grasp_positions.clone()
            };
            (q_grasp, stored.and_then(|p| p.world.clone()))
        };
        let grasp_point = Point3::from(convert::vector(req.grasp_point.as_ref(), "grasp_point")?);
        let force = convert::vector(req.force_direction.as_ref(), "force_direction")?;
        let motion = match req.motion.as_ref().ok_or_else(|| PlannerError::invalid("motion", "is required"))? {
            pb::preview_request::Motion::Revolute(r) => AffordanceMotion::Revolute {
                axis_origin_in_base: Point3::from(convert::vector(r.axis_origin.as_ref(), "revolute.axis_origin")?),
                axis_in_base: convert::unit(r.axis_direction.as_ref(), "revolute.axis_direction")?,
                angle_rad: r.angle_rad,
            },
            pb::preview_request::Motion::Prismatic(p) => AffordanceMotion::Prismatic {
                axis_in_base: convert::unit(p.axis_direction.as_ref(), "prismatic.axis_direction")?,
                distance_m: p.distance_m,
            },
        };
        let scale = velocity_scale(req.velocity_scale, 0.3, "velocity_scale")?;
        let hold = req.mechanism.as_ref().map(|m| mechanism_hold(m, Some(&motion))).transpose()?;
        let this = self.clone();
        let (path, traj, world) = blocking(move || {
            let mut planner = lock(&this.shared.planner)?;
            if let Some(w) = plan_world {
                planner.set_world(w);
            }
            let (path, traj) =
                planner.affordance(&q_grasp, &grasp_point, &force, &motion, &AffordanceOptions::default(), scale)?;
            Ok((path, traj, planner.checker.world.clone()))
        })
        .await?;
        let names = self.joint_names()?;
        let trajectory = convert::trajectory(&traj, &names);
        let plan_id = self.store(StoredPlan { trajectory: traj, hold, world: Some(world) })?;
        Ok(pb::PreviewResponse {
            plan_id,
            trajectory: Some(trajectory),
            reachable_fraction: path.reachable_fraction,
            achieved: path.achieved,
            stop_reason: path.stop_reason,
            tool_path: path.base_from_tool.iter().map(convert::pose).collect(),
        })
    }

    /// One joint from where the arm is, straight, checked against the current scene (the
    /// last Plan's, or the last previewed plan's own); waits for the move to end.
    async fn jog(&self, req: pb::JogRequest) -> Result<pb::JogResponse> {
        let n = self.shared.chain.joints.len();
        let j = req.joint_index as usize;
        if j >= n {
            return Err(PlannerError::invalid("joint_index", format!("{j} but the arm has {n} joints")));
        }
        if !(req.delta.is_finite() && req.delta != 0.0) {
            return Err(PlannerError::invalid("delta", format!("{} must be finite and non-zero", req.delta)));
        }
        let scale = velocity_scale(req.velocity_scale, 0.5, "velocity_scale")?;
        let hold = req.mechanism.as_ref().map(|m| mechanism_hold(m, None)).transpose()?;
        let status = self.shared.executor.status().borrow().clone();
        if matches!(
            status.state,
            ExecutionState::Executing
                | ExecutionState::Pausing
                | ExecutionState::Paused
                | ExecutionState::StoppingHeartbeat
                | ExecutionState::StoppedHeartbeat
                | ExecutionState::Canceling
        ) {
            return Err(PlannerError::FailedPrecondition(format!(
                "a plan is executing (state {:?}): cancel it first",
                status.state
            )));
        }
        let start = status.positions.clone();
        let mut goal = start.clone();
        goal[j] += req.delta;
        let holding = hold.is_some();
        let this = self.clone();
        let traj = blocking(move || {
            let planner = lock(&this.shared.planner)?;
            planner.chain.check_config("delta", &goal)?;
            // The held part moves with the gripper: its segment is no obstacle then.
            let mut checker = planner.checker.clone();
            if holding {
                checker.world.segment = None;
            }
            if !checker.motion_valid(&start, &goal) {
                // What it would hit, for the operator (at the step's end, else on the way).
                let hit = checker.contact(&goal).map_or_else(|| "on the way".to_string(), |c| c.to_string());
                return Err(PlannerError::NoPlan(format!(
                    "joint {j} by {:+.3} would collide: {hit}",
                    goal[j] - start[j]
                )));
            }
            Trajectory::from_waypoints(&[start, goal], &Limits::for_chain(&planner.chain, scale))
        })
        .await?;
        let duration_s = traj.duration_s();
        let mut rx = self.shared.executor.status();
        let id = self.shared.executor.execute(traj, hold).await?;
        loop {
            let answer = {
                let s = rx.borrow_and_update();
                (s.execution_id == id && s.state.is_final()).then(|| pb::JogResponse {
                    state: convert::state(s.state) as i32,
                    positions: s.positions.clone(),
                    duration_s,
                    mechanism_value: s.mechanism_value.unwrap_or(0.0),
                    has_mechanism_value: s.mechanism_value.is_some(),
                    message: s.message.clone(),
                })
            };
            if let Some(answer) = answer {
                // The next jog starts from the held part's value, so it must have arrived: a
                // tail lost at each step would add up over a push of many steps.
                if holding && !self.shared.executor.mechanism_delivered(MECHANISM_DELIVERY_TIMEOUT).await {
                    tracing::warn!(
                        timeout_s = MECHANISM_DELIVERY_TIMEOUT.as_secs_f64(),
                        "the held mechanism's last value was not taken in time"
                    );
                }
                return Ok(answer);
            }
            if rx.changed().await.is_err() {
                return Err(PlannerError::FailedPrecondition("the executor stopped".into()));
            }
        }
    }
}

/// The mechanism a grasp holds: its own joint when given, else the commanded motion's.
fn mechanism_hold(m: &pb::HeldMechanism, motion: Option<&AffordanceMotion>) -> Result<MechanismHold> {
    if m.name.is_empty() {
        return Err(PlannerError::invalid("mechanism.name", "is required"));
    }
    if !(m.lower.is_finite() && m.upper.is_finite() && m.lower <= m.upper) {
        return Err(PlannerError::invalid("mechanism.upper", "limits must be finite with lower <= upper"));
    }
    if !(m.initial_value.is_finite() && m.initial_value >= m.lower && m.initial_value <= m.upper) {
        return Err(PlannerError::invalid("mechanism.initial_value", "must be inside the limits"));
    }
    let joint = match (&m.joint_axis_direction, motion) {
        // The mechanism's own joint: it moves by the part of the motion along it.
        (Some(_), _) => {
            let axis_in_base = convert::unit(m.joint_axis_direction.as_ref(), "mechanism.joint_axis_direction")?;
            if m.joint_revolute {
                let origin = convert::vector(m.joint_axis_origin.as_ref(), "mechanism.joint_axis_origin")?;
                HeldJoint::Revolute { axis_origin_in_base: Point3::from(origin), axis_in_base }
            } else {
                HeldJoint::Prismatic { axis_in_base }
            }
        }
        (None, Some(AffordanceMotion::Revolute { axis_origin_in_base, axis_in_base, .. })) => {
            HeldJoint::Revolute { axis_origin_in_base: *axis_origin_in_base, axis_in_base: *axis_in_base }
        }
        (None, Some(AffordanceMotion::Prismatic { axis_in_base, .. })) => {
            HeldJoint::Prismatic { axis_in_base: *axis_in_base }
        }
        (None, None) => {
            return Err(PlannerError::invalid(
                "mechanism.joint_axis_direction",
                "is required without a commanded motion",
            ));
        }
    };
    Ok(MechanismHold { name: m.name.clone(), joint, initial_value: m.initial_value, lower: m.lower, upper: m.upper })
}

/// Random restarts of the collision-aware IK of a planned goal: many, since at the edge of
/// the reach a clear solution is rare; a goal without one costs all of them.
const PLAN_IK_ATTEMPTS: usize = 1500;

/// Pre-grasp configurations whose straight approach is tried: past a blocked approach
/// another arm configuration for the same pre-grasp pose often gets through (elbow up instead
/// of down), but each try costs another solve and a checked approach.
const APPROACH_TRIES: usize = 30;

/// Whether the arm can take the pre-grasp clear of the scene and move straight in to the
/// grasp (reachable poses solve within a few restarts, so the bound mostly limits the
/// misses). What is left to planning is the free motion to the pre-grasp. A candidate whose
/// pre-grasp is boxed in, or whose approach runs the arm into the scene, is not offered: its
/// plan would fail however often it is asked for. `Err` says why not.
///
/// The search is a plan's, as many restarts and approach tries: a cheaper check would drop
/// candidates at the edge of the reach (the valve's) for which a plan finds a clear pre-grasp.
fn reachable(planner: &mut Planner, index: usize, grasp: &Grasp, start: &[f64]) -> std::result::Result<(), String> {
    // Bounded by attempts, not time: the same answer on a loaded machine.
    let options = IkOptions {
        budget: None,
        max_attempts: PLAN_IK_ATTEMPTS,
        rng_seed: pregrasp_seed(index),
        ..IkOptions::default()
    };
    pregrasp_and_approach(planner, start, grasp, &options).map(|_| ()).map_err(|e| e.to_string())
}

/// The IK restarts of candidate `index`'s pre-grasp are seeded by the candidate, not by the
/// plan's seed: at the edge of the reach a clear pre-grasp is rare enough that two seeds
/// disagree, and a plan must find the one the reach check found (the seed still drives the
/// RRT).
fn pregrasp_seed(index: usize) -> u64 {
    1 + index as u64
}

/// A pre-grasp configuration clear of the scene, and the straight approach along the tool's
/// x axis from it to the grasp, each step checked against the scene: the IK's restarts go on
/// past pre-grasps whose approach is blocked, at most [`APPROACH_TRIES`] of them.
fn pregrasp_and_approach(
    planner: &mut Planner,
    start: &[f64],
    grasp: &Grasp,
    ik: &IkOptions,
) -> Result<(Vec<f64>, AffordancePath)> {
    let mut approach_ik = planner.ik.clone();
    let (solver, checker) = (&mut planner.ik, &planner.checker);
    let axis = nalgebra::Unit::new_normalize(grasp.base_from_tool.rotation * nalgebra::Vector3::x());
    let motion = AffordanceMotion::Prismatic {
        axis_in_base: axis,
        distance_m: (grasp.base_from_tool.translation.vector - grasp.base_from_pregrasp.translation.vector).norm(),
    };
    let (mut tries, mut approach, mut blocked) = (0, None, None);
    let pre = solver.solve_accepting(&grasp.base_from_pregrasp, Some(start), ik, |q| {
        if tries >= APPROACH_TRIES || checker.contact(q).is_some() {
            return false;
        }
        tries += 1;
        let path = affordance_path(
            &mut approach_ik,
            Some(checker),
            q,
            &grasp.base_from_pregrasp,
            &axis.into_inner(),
            &motion,
            &AffordanceOptions::default(),
        );
        match path {
            Ok(p) if p.reachable_fraction >= 1.0 => {
                approach = Some(p);
                true
            }
            Ok(p) => {
                blocked = Some(p.stop_reason);
                false
            }
            Err(e) => {
                blocked = Some(e.to_string());
                false
            }
        }
    });
    match (pre, approach, blocked) {
        (Ok(pre), Some(approach), _) => Ok((pre.q, approach)),
        (_, _, Some(why)) => Err(PlannerError::NoPlan(format!(
            "approach to the grasp blocked from each of {tries} pre-grasp configurations, the last: {why}"
        ))),
        (Err(e), _, None) => Err(PlannerError::NoPlan(format!("pre-grasp: no configuration clear of the scene ({e})"))),
        (Ok(_), None, None) => Err(PlannerError::NoPlan("pre-grasp accepted without an approach".into())),
    }
}

/// Pre-grasp and its straight approach, then RRT-Connect from `start` to the pre-grasp.
fn plan_grasp(
    planner: &mut Planner,
    start: &[f64],
    grasp: &Grasp,
    ik: &IkOptions,
    rrt: &RrtOptions,
    scale: f64,
) -> Result<(Trajectory, PlanStats)> {
    let (q_pre, approach) = pregrasp_and_approach(planner, start, grasp, ik)?;
    let (path, stats) = crate::rrt::plan(&planner.checker, start, &q_pre, rrt)?;
    let mut waypoints = path;
    waypoints.extend(approach.waypoints.into_iter().skip(1));
    let traj = Trajectory::from_waypoints(&waypoints, &Limits::for_chain(&planner.chain, scale))?;
    Ok((traj, stats))
}

type Stream<T> = ReceiverStream<std::result::Result<T, Status>>;

#[tonic::async_trait]
impl PlannerService for PlannerApi {
    async fn get_robot(
        &self,
        _req: Request<pb::GetRobotRequest>,
    ) -> std::result::Result<Response<pb::GetRobotResponse>, Status> {
        let chain = &self.shared.chain;
        let limits = Limits::for_chain(chain, 1.0);
        let joints = chain
            .joints
            .iter()
            .zip(&limits.acceleration)
            .map(|(j, a)| pb::ChainJointInfo {
                name: j.name.clone(),
                kind: j.kind.name().to_string(),
                lower: j.lower,
                upper: j.upper,
                velocity_limit: j.velocity,
                acceleration_limit: *a,
            })
            .collect();
        Ok(Response::new(pb::GetRobotResponse {
            robot_name: self.shared.robot_name.clone(),
            base_link: chain.base_link.clone(),
            tip_link: chain.tip_link.clone(),
            joints,
            home_positions: self.shared.home.clone(),
            current_positions: self.current_positions(),
            max_gripper_opening_m: GraspOptions::default().gripper.max_opening_m,
            heartbeat_timeout_ms: HEARTBEAT_TIMEOUT.as_millis() as u32,
            urdf_xml: self.shared.urdf_xml.clone(),
            held_joints: self
                .shared
                .held_joints
                .iter()
                .map(|(name, position)| pb::HeldJoint { name: name.clone(), position: *position })
                .collect(),
        }))
    }

    async fn plan_grasps(
        &self,
        req: Request<pb::PlanGraspsRequest>,
    ) -> std::result::Result<Response<pb::PlanGraspsResponse>, Status> {
        let req = req.into_inner();
        let t0 = Instant::now();
        let segment = convert::points(
            req.segment.as_ref().ok_or_else(|| PlannerError::invalid("segment", "is required"))?,
            "segment",
        )?;
        let normal = convert::unit(req.plane_normal.as_ref(), "plane_normal")?;
        let support = req
            .support
            .as_ref()
            .map(|s| convert::support_plane(s, "support"))
            .transpose()?
            .map(|t| Plane { normal: nalgebra::Unit::new_normalize(t.normal), d: t.d });
        let options = GraspOptions {
            max_grasps: if req.max_grasps == 0 { 20 } else { req.max_grasps.min(200) as usize },
            ..GraspOptions::default()
        };
        let start = self.current_positions();
        let world = req.scene.as_ref().map(|s| self.scene(s)).transpose()?;
        let this = self.clone();
        let check = req.check_reach;
        let (grasps, reach) = blocking(move || {
            let grasps = plan_grasps(&segment, &normal, support.as_ref(), &options)?;
            let reach = if check {
                let mut planner = lock(&this.shared.planner)?;
                if let Some(w) = world {
                    planner.set_world(w);
                }
                grasps.iter().enumerate().map(|(i, g)| reachable(&mut planner, i, g, &start)).collect()
            } else {
                vec![Err(String::new()); grasps.len()]
            };
            Ok((grasps, reach))
        })
        .await?;
        let out = grasps
            .iter()
            .enumerate()
            .map(|(i, g)| pb::GraspCandidate {
                index: i as u32,
                base_from_tool: Some(convert::pose(&g.base_from_tool)),
                base_from_pregrasp: Some(convert::pose(&g.base_from_pregrasp)),
                opening_m: g.opening_m,
                quality: g.quality,
                reason: g.reason.clone(),
                family: g.family.to_string(),
                reachable: reach[i].is_ok(),
                unreachable_reason: reach[i].clone().err().unwrap_or_default(),
            })
            .collect();
        *lock(&self.shared.grasps)? = grasps;
        Ok(Response::new(pb::PlanGraspsResponse { grasps: out, elapsed_ms: t0.elapsed().as_secs_f64() * 1e3 }))
    }

    async fn plan(&self, req: Request<pb::PlanRequest>) -> std::result::Result<Response<pb::PlanResponse>, Status> {
        Ok(Response::new(PlannerApi::plan(self, req.into_inner()).await?))
    }

    async fn preview(
        &self,
        req: Request<pb::PreviewRequest>,
    ) -> std::result::Result<Response<pb::PreviewResponse>, Status> {
        Ok(Response::new(PlannerApi::preview(self, req.into_inner()).await?))
    }

    async fn jog(&self, req: Request<pb::JogRequest>) -> std::result::Result<Response<pb::JogResponse>, Status> {
        Ok(Response::new(PlannerApi::jog(self, req.into_inner()).await?))
    }

    type ExecuteStream = Stream<pb::ExecuteResponse>;

    async fn execute(
        &self,
        req: Request<pb::ExecuteRequest>,
    ) -> std::result::Result<Response<Self::ExecuteStream>, Status> {
        let id = req.into_inner().plan_id;
        let plan = lock(&self.shared.plans)?
            .get(&id)
            .cloned()
            .ok_or_else(|| PlannerError::NotFound(format!("no plan {id}")))?;
        let executor = self.shared.executor.clone();
        let mut status = executor.status();
        let execution_id = executor.execute(plan.trajectory, plan.hold).await?;
        let (tx, rx) = tokio::sync::mpsc::channel(32);
        tokio::spawn(async move {
            let mut last_sent: Option<(ExecutionState, tokio::time::Instant)> = None;
            loop {
                let s = status.borrow_and_update().clone();
                if s.execution_id == execution_id {
                    // Every state change, and progress at most 20 times a second.
                    let due = match last_sent {
                        None => true,
                        Some((st, at)) => st != s.state || at.elapsed() >= Duration::from_millis(50),
                    };
                    if due || s.state.is_final() {
                        let msg = pb::ExecuteResponse {
                            execution_id,
                            state: convert::state(s.state) as i32,
                            trajectory_time_s: s.trajectory_time_s,
                            duration_s: s.duration_s,
                            rate: s.rate,
                            positions: s.positions.clone(),
                            mechanism_value: s.mechanism_value.unwrap_or(0.0),
                            has_mechanism_value: s.mechanism_value.is_some(),
                            message: s.message.clone(),
                        };
                        if tx.send(Ok(msg)).await.is_err() {
                            return;
                        }
                        last_sent = Some((s.state, tokio::time::Instant::now()));
                    }
                    if s.state.is_final() {
                        return;
                    }
                }
                if status.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn pause(&self, _req: Request<pb::PauseRequest>) -> std::result::Result<Response<pb::PauseResponse>, Status> {
        self.shared.executor.pause().await?;
        let state = convert::state(self.shared.executor.status().borrow().state) as i32;
        Ok(Response::new(pb::PauseResponse { state }))
    }

    async fn resume(
        &self,
        _req: Request<pb::ResumeRequest>,
    ) -> std::result::Result<Response<pb::ResumeResponse>, Status> {
        self.shared.executor.resume().await?;
        let state = convert::state(self.shared.executor.status().borrow().state) as i32;
        Ok(Response::new(pb::ResumeResponse { state }))
    }

    async fn cancel(
        &self,
        _req: Request<pb::CancelRequest>,
    ) -> std::result::Result<Response<pb::CancelResponse>, Status> {
        self.shared.executor.cancel().await?;
        let state = convert::state(self.shared.executor.status().borrow().state) as i32;
        Ok(Response::new(pb::CancelResponse { state }))
    }

    async fn heartbeat(
        &self,
        _req: Request<pb::HeartbeatRequest>,
    ) -> std::result::Result<Response<pb::HeartbeatResponse>, Status> {
        self.shared.executor.heartbeat();
        Ok(Response::new(pb::HeartbeatResponse { timeout_ms: HEARTBEAT_TIMEOUT.as_millis() as u32 }))
    }

    type StreamJointStatesStream = Stream<pb::StreamJointStatesResponse>;

    async fn stream_joint_states(
        &self,
        req: Request<pb::StreamJointStatesRequest>,
    ) -> std::result::Result<Response<Self::StreamJointStatesStream>, Status> {
        let rate = req.into_inner().max_rate_hz;
        let rate = match rate {
            0.0 => 100.0,
            r if r.is_finite() && r > 0.0 => r.min(100.0),
            r => return Err(PlannerError::invalid("max_rate_hz", format!("{r} must be > 0")).into()),
        };
        let min_gap = 1.0 / rate - 1e-6;
        let names = self.joint_names()?;
        let mut rx = self.shared.executor.joint_states();
        let (tx, out) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            let mut last = f64::NEG_INFINITY;
            loop {
                match rx.recv().await {
                    Ok(js) => {
                        if js.time_s - last < min_gap {
                            continue;
                        }
                        last = js.time_s;
                        let msg = pb::StreamJointStatesResponse {
                            time_s: js.time_s,
                            names: names.clone(),
                            positions: js.positions,
                            velocities: js.velocities,
                        };
                        if tx.send(Ok(msg)).await.is_err() {
                            return;
                        }
                    }
                    // A slow client skips states.
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(out)))
    }
}
