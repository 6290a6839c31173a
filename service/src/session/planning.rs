//! The robot's planning for the task: the grasp region and grasp candidates, the robot's
//! pick, the approach, the affordance motion previewed from the grasp and the retreat after
//! it, teleoperated joint steps and the stow, all on the planner service. The world model
//! hears of each result as an [`Update`].

use nalgebra::{Point3 as NPoint3, Vector3 as NVector3};
use surrogate_compute::Kernels as _;
use surrogate_session::{Affordance, GraspSummary, JointKind, PlanSummary, Session, Update, WorldState};
use tokio_stream::StreamExt as _;

use super::contact::SimContact;
use super::planner::{
    AffordanceMotion, CollisionScene, ExecutionState, GraspRequest, JogRequest, MotionPreview, MotionRequest, PlanGoal,
    PlanRequest, Planned,
};
use super::robot_link::RobotLink;
use crate::error::ServiceError;
use crate::frames::Payload;
use crate::perception::PerceptionApi;
use crate::perception::grasp_region::{GraspRegion, GraspTarget, grasp_region, point_in_base};
use crate::perception::selections::{lock, segment_indices};
use crate::wire::frames::wire_point;

/// The scene cloud takes every 4th pixel each way (19,200 points at 640x480): the
/// planner's distance field has 2 cm cells, so more points buy nothing.
const SCENE_STRIDE: usize = 4;
/// Grasp candidates asked of the planner, and how many the robot tries to reach.
const MAX_GRASPS: u32 = 60;
const MAX_GRASP_TRIES: usize = 16;
/// RRT-Connect extensions of one grasp's approach plan.
const APPROACH_RRT_ITERATIONS: u32 = 4000;
/// The robot's pick stops after this many candidates in a row that reach no more than
/// [`GRASP_GAIN`] beyond the best so far, once the best reaches [`NEARLY_ALL_OF_THE_GOAL`].
const GRASP_TRIES_WITHOUT_GAIN: usize = 5;
const GRASP_GAIN: f64 = 0.02;
const NEARLY_ALL_OF_THE_GOAL: f64 = 0.95;
/// A candidate's rank: quality minus this per metre from the affordance's grasp point
/// (the supervisor's grasp point steers the robot's pick).
const GRASP_DISTANCE_PENALTY_PER_M: f64 = 4.0;
/// Planning budgets and speeds: the approach at half speed, the motion with the part slower.
const PLANNING_TIME_S: f64 = 4.0;
const APPROACH_VELOCITY_SCALE: f64 = 1.0;
const MOTION_VELOCITY_SCALE: f64 = 0.5;
/// The motion with the part moves the tool at most this fast on average: slow enough for
/// the tracker to follow the part from frame to frame (docs/tasks.md).
const MAX_MOTION_TOOL_SPEED_M_PER_S: f64 = 0.05;
/// After the motion the gripper opens and backs off this far along its approach axis.
const RETREAT_M: f64 = 0.10;

/// The robot's side of a task: the world model it reports to, the perception that holds the
/// segment and the frames, the planner, and on the simulated busy box its contact.
#[derive(Debug, Clone)]
pub(crate) struct Robot {
    pub(crate) session: Session,
    pub(crate) perception: PerceptionApi,
    pub(crate) link: RobotLink,
    pub(crate) contact: Option<SimContact>,
}

impl Robot {
    /// What the fingers should close on at the affordance's grasp point, and what they may
    /// touch (see [`grasp_region`]), in the base frame of the accepted segment's frame.
    fn grasp_region_in_base(&self, state: &WorldState) -> Result<GraspRegion, ServiceError> {
        let id = state
            .selection_id
            .ok_or_else(|| ServiceError::FailedPrecondition("no selection: the segment is gone".into()))?;
        let s = self.perception.sessions().get(id)?;
        let s = lock(&s);
        let base_from_camera = s.frame.base_from_camera.ok_or_else(|| {
            ServiceError::FailedPrecondition(format!(
                "frame {} has no base_from_camera: the planner needs the segment in the robot's base frame",
                s.frame.id
            ))
        })?;
        let indices = segment_indices(&s, state.suggestions.is_empty(), id)?;
        let target = state.affordance.map(|a| GraspTarget {
            grasp_point: NPoint3::from(a.grasp_point_m),
            revolute_axis: (a.joint == JointKind::Revolute)
                .then(|| (NPoint3::from(a.axis_point_m), NVector3::from(a.axis_direction))),
        });
        grasp_region(&s.cloud.points, &indices, &base_from_camera, target.as_ref())
            .ok_or_else(|| ServiceError::FailedPrecondition("the segment has too few points for grasps".into()))
    }

    /// The latest frame as the planner's collision scene, base frame.
    async fn scene_in_base(&self, segment: &[NPoint3<f64>]) -> Result<CollisionScene, ServiceError> {
        let frame = self
            .perception
            .frames()?
            .latest()
            .ok_or_else(|| ServiceError::FailedPrecondition("no frame yet for the collision scene".into()))?;
        let base_from_camera = frame
            .base_from_camera
            .ok_or_else(|| ServiceError::FailedPrecondition(format!("frame {} has no base_from_camera", frame.id)))?;
        let Payload::Rgbd { intrinsics, depth, .. } = &frame.payload else {
            return Err(ServiceError::FailedPrecondition("the collision scene needs a depth frame".into()));
        };
        let (intrinsics, depth) = (*intrinsics, depth.clone());
        let cloud = self.perception.blocking(move |engine| Ok(engine.unproject(&depth, &intrinsics)?)).await?;
        let width = cloud.width as usize;
        let points: Vec<[f32; 3]> = cloud
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| (i % width).is_multiple_of(SCENE_STRIDE) && (i / width).is_multiple_of(SCENE_STRIDE))
            .filter_map(|(_, p)| point_in_base(&base_from_camera, p))
            .map(|q| wire_point(&q))
            .collect();
        Ok(CollisionScene {
            obstacles_in_base: points,
            // Nothing the fingers may touch (a stow): everything is an obstacle.
            touchable_in_base: segment.iter().map(wire_point).collect(),
            stamp: frame.timestamp,
        })
    }

    /// Grasp candidates for the accepted segment.
    pub(crate) async fn plan_grasps(&self) -> Result<(), ServiceError> {
        let robot = self.link.clone();
        let state = self.session.snapshot();
        let GraspRegion { points: segment, normal, touchable } = self.grasp_region_in_base(&state)?;
        let seg: Vec<[f32; 3]> = segment.iter().map(wire_point).collect();
        // Reach is checked against the scene the approaches will be planned in.
        let scene = self.scene_in_base(&touchable).await?;
        let req = GraspRequest {
            segment_in_base: seg,
            plane_normal_in_base: normal,
            max_grasps: MAX_GRASPS,
            check_reach: true,
            scene,
        };
        let grasps = robot.planner().plan_grasps(req).await?;
        let centroid = segment.iter().fold(NVector3::zeros(), |a, p| a + p.coords) / segment.len().max(1) as f64;
        tracing::info!(
            points = segment.len(),
            centroid = ?centroid.as_slice(),
            normal = ?normal.as_slice(),
            grasps = grasps.len(),
            reachable = grasps.iter().filter(|g| g.reachable).count(),
            "grasp candidates"
        );
        for g in &grasps {
            let tool = g.base_from_tool;
            tracing::debug!(
                index = g.index,
                quality = g.quality,
                reachable = g.reachable,
                why = %g.unreachable_reason,
                family = %g.family,
                at = ?tool.translation.vector.as_slice(),
                approach = ?(tool.rotation * NVector3::x()).as_slice(),
                "grasp"
            );
        }
        let summary = grasps
            .iter()
            .map(|g| {
                let tool = g.base_from_tool;
                let x = tool.rotation * NVector3::x();
                GraspSummary {
                    quality: g.quality,
                    reason: g.reason.clone(),
                    position_m: tool.translation.vector.into(),
                    approach: x.into(),
                    reachable: g.reachable,
                    unreachable_reason: g.unreachable_reason.clone(),
                }
            })
            .collect();
        {
            let mut st = robot.lock();
            st.grasps = grasps;
            st.region = touchable;
            st.approach = None;
            st.motion = None;
        }
        self.session.update(&Update::Grasps(summary))?;
        Ok(())
    }

    /// Plans the approach to grasp `index` from where the arm is.
    async fn plan_approach(&self, index: usize) -> Result<Planned, ServiceError> {
        let robot = self.link.clone();
        // What the fingers may touch is kept apart from the obstacles.
        let segment = robot.lock().region.clone();
        let scene = self.scene_in_base(&segment).await?;
        let req = PlanRequest {
            goal: PlanGoal::Grasp { index: index as u32 },
            scene,
            seed: 1 + index as u64,
            planning_time_s: PLANNING_TIME_S,
            velocity_scale: APPROACH_VELOCITY_SCALE,
            // A feasible approach connects well within this bound; a candidate whose pre-grasp
            // is boxed in would otherwise spend the whole planning time failing.
            max_iterations: APPROACH_RRT_ITERATIONS,
        };
        robot.planner().plan(req).await
    }

    /// The robot's pick: the best-ranked candidate it can reach.
    pub(crate) async fn pick_grasp(&self) -> Result<(), ServiceError> {
        let robot = self.link.clone();
        let state = self.session.snapshot();
        let target = state.affordance.map(|a| NVector3::from(a.grasp_point_m));
        let mut order: Vec<(usize, f64)> = robot
            .lock()
            .grasps
            .iter()
            .enumerate()
            // Out of the arm's reach: not worth planning for.
            .filter(|(_, g)| g.reachable)
            .map(|(i, g)| {
                let at = g.base_from_tool.translation.vector;
                let d = target.map_or(0.0, |t| (at - t).norm());
                (i, g.quality - GRASP_DISTANCE_PENALTY_PER_M * d)
            })
            .collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        let Some(affordance) = state.affordance else {
            return Err(ServiceError::FailedPrecondition("no affordance".into()));
        };
        // Picking again (a new goal): the grasp in hand is tried first, its approach as planned.
        let mut held = robot.lock().approach.clone();
        if let Some((i, _)) = &held
            && let Some(k) = order.iter().position(|(j, _)| j == i)
        {
            let first = order.remove(k);
            order.insert(0, first);
        }
        // A grasp is only as good as the motion it allows: the first whose approach plans
        // and whose motion reaches the whole goal wins; failing that, the one that gets furthest.
        let mut last = None;
        let mut best: Option<(usize, Planned, f64)> = None;
        let mut without_gain = 0;
        for &(i, _) in order.iter().take(MAX_GRASP_TRIES) {
            // Past the best few, candidates rarely beat a plan that reaches nearly all of the
            // goal: when several in a row have not, the robot takes it (each try plans an
            // approach). Short of that it goes on looking: how far a candidate's motion gets
            // does not follow its grasp quality.
            if best.as_ref().is_some_and(|b| b.2 >= NEARLY_ALL_OF_THE_GOAL) && without_gain >= GRASP_TRIES_WITHOUT_GAIN
            {
                break;
            }
            let t0 = std::time::Instant::now();
            let cached = held.take_if(|(j, _)| *j == i).map(|(_, p)| p);
            let approach = match cached {
                Some(p) => p,
                None => match self.plan_approach(i).await {
                    Ok(p) => p,
                    Err(e) => {
                        tracing::debug!(grasp = i, error = %e, elapsed_s = t0.elapsed().as_secs_f64(), "grasp approach failed");
                        last = Some(e);
                        continue;
                    }
                },
            };
            let fraction = match self.motion_preview(&robot, i, &approach, &affordance).await {
                Ok(r) => r.reachable_fraction,
                Err(e) => {
                    last = Some(e);
                    continue;
                }
            };
            tracing::debug!(grasp = i, fraction, goal = affordance.goal, "grasp tried");
            if best.as_ref().is_none_or(|b| fraction > b.2 + GRASP_GAIN) {
                best = Some((i, approach, fraction));
                without_gain = 0;
            } else {
                without_gain += 1;
            }
            if fraction >= 1.0 {
                break;
            }
        }
        let Some((i, approach, _)) = best else {
            return Err(ServiceError::FailedPrecondition(if order.is_empty() {
                // Nothing was planned: the reach check's own reason is all there is to say.
                let guard = robot.lock();
                let why = guard.grasps.iter().map(|g| g.unreachable_reason.as_str()).find(|r| !r.is_empty());
                match guard.grasps.len() {
                    0 => "the grasp planner found no grasp on the segment".to_string(),
                    n => format!(
                        "none of the {n} grasp candidates is within the arm's reach{}",
                        why.map(|w| format!(" (the best: {w})")).unwrap_or_default()
                    ),
                }
            } else {
                format!(
                    "none of the {} best grasps is reachable{}",
                    order.len().min(MAX_GRASP_TRIES),
                    last.map(|e| format!(": {e}")).unwrap_or_default()
                )
            }));
        };
        robot.lock().approach = Some((i, approach));
        self.session.update(&Update::GraspPicked(i))?;
        Ok(())
    }

    /// The affordance motion from the end of `approach` (grasp `index`), as the planner
    /// previews it (stored there for Execute).
    async fn motion_preview(
        &self,
        robot: &RobotLink,
        index: usize,
        approach: &Planned,
        affordance: &Affordance,
    ) -> Result<MotionPreview, ServiceError> {
        let grasp = robot.lock().grasps.get(index).cloned().ok_or_else(|| {
            ServiceError::FailedPrecondition(format!("grasp {index} is no longer on the planner: plan grasps again"))
        })?;
        let grasp_point = NPoint3::from(grasp.base_from_tool.translation.vector);
        let held = self.contact.as_ref().and_then(|c| c.at(&grasp_point));
        let mut req = MotionRequest {
            grasp_positions: approach.end_positions.clone(),
            after_plan_id: approach.plan_id,
            grasp_point,
            force_direction: NVector3::from(affordance.force_direction),
            motion: motion_of(affordance),
            velocity_scale: MOTION_VELOCITY_SCALE,
            mechanism: held,
        };
        let mut r = robot.planner().preview(req.clone()).await?;
        // Slow enough for the tracker to follow the part (the joint from the motion is the
        // robot's check on the axis): the joint-space velocity scale alone can move the tool
        // too far between frames, so a preview whose tool is too fast is planned again, slower.
        for _ in 0..2 {
            let speed = r.mean_tool_speed_m_per_s();
            if !speed.is_finite() || speed <= 1.1 * MAX_MOTION_TOOL_SPEED_M_PER_S {
                break;
            }
            req.velocity_scale = (req.velocity_scale * MAX_MOTION_TOOL_SPEED_M_PER_S / speed).max(0.02);
            r = robot.planner().preview(req.clone()).await?;
        }
        Ok(r)
    }

    /// The approach (planned now unless it is for this grasp already), the affordance motion
    /// from the grasp, and the retreat after it; the world model gets the summary.
    pub(crate) async fn preview(&self) -> Result<(), ServiceError> {
        let robot = self.link.clone();
        let state = self.session.snapshot();
        let index = state.chosen_grasp.ok_or_else(|| ServiceError::FailedPrecondition("no grasp chosen".into()))?;
        let affordance = state.affordance.ok_or_else(|| ServiceError::FailedPrecondition("no affordance".into()))?;
        let cached = robot.lock().approach.clone().filter(|(i, _)| *i == index).map(|(_, p)| p);
        let approach = match cached {
            Some(p) => p,
            None => {
                let p = self.plan_approach(index).await?;
                robot.lock().approach = Some((index, p.clone()));
                p
            }
        };
        let r = self.motion_preview(&robot, index, &approach, &affordance).await?;
        let tool = robot.lock().grasps.get(index).map(|g| g.base_from_tool).unwrap_or_default();
        let motion = r.plan.clone();
        let tool_path: Vec<[f64; 3]> = r.tool_path.iter().map(|t| t.translation.vector.into()).collect();
        // Back off along the approach axis from where the motion ends (no part held).
        let end_tool = r.tool_path.last().copied().unwrap_or(tool);
        let back = -(end_tool.rotation * NVector3::x());
        let retreat_req = MotionRequest {
            grasp_positions: motion.end_positions.clone(),
            after_plan_id: 0,
            grasp_point: NPoint3::from(end_tool.translation.vector),
            force_direction: back,
            motion: AffordanceMotion::Prismatic { axis_direction: back, distance_m: RETREAT_M },
            velocity_scale: APPROACH_VELOCITY_SCALE,
            mechanism: None,
        };
        let retreat = match robot.planner().preview(retreat_req).await {
            Ok(r) if r.reachable_fraction > 0.0 => Some(r.plan),
            // The gripper stays where the motion ended; the next plan starts from there.
            _ => None,
        };
        {
            let mut st = robot.lock();
            st.motion = Some(motion.clone());
            st.retreat = retreat;
        }
        let mut reason = String::new();
        if r.reachable_fraction < 1.0 {
            reason = format!(" (stops early: {})", r.stop_reason);
        }
        tracing::info!(grasp = index, reachable = r.reachable_fraction, achieved = r.achieved, "previewed{reason}");
        self.session.update(&Update::Planned(PlanSummary {
            waypoints: approach.waypoints + motion.waypoints,
            duration_s: approach.duration_s + motion.duration_s,
            reachable_fraction: r.reachable_fraction,
            tool_path_m: tool_path,
            grasp_waypoint: approach.path.len() as u32,
            joint_path: approach.path.iter().chain(&motion.path).cloned().collect(),
        }))?;
        Ok(())
    }

    /// A teleoperated joint step; holding, the simulated part under the gripper follows.
    pub(crate) async fn jog(&self, joint: u32, delta: f64, holding_at: Option<[f64; 3]>) -> Result<(), ServiceError> {
        let robot = self.link.clone();
        let held = self.contact.as_ref().and_then(|c| c.teleop(holding_at));
        let r = robot.jog(JogRequest { joint, delta, mechanism: held }).await?;
        let state = r.state;
        if state != ExecutionState::Succeeded {
            return Err(ServiceError::Robot(format!("jog ended {state:?}: {}", r.message)));
        }
        Ok(())
    }

    /// The arm to its rest configuration (the planner's home): whatever the planner still
    /// holds stops, then a collision-free plan from the live cloud, followed to its end. A
    /// heartbeat stop ends the stow (cancelled, not held for a Resume). Answers how it went.
    pub(crate) async fn stow(&self) -> Result<String, ServiceError> {
        let robot = self.link.clone();
        robot.stop_all().await?;
        robot.forget_plans();
        let home = robot.planner().home_positions().await?;
        let scene = self.scene_in_base(&[]).await?;
        let req = PlanRequest {
            goal: PlanGoal::Joints(home),
            scene,
            seed: 1,
            planning_time_s: PLANNING_TIME_S,
            velocity_scale: APPROACH_VELOCITY_SCALE,
            max_iterations: 0,
        };
        let plan = robot.planner().plan(req).await?;
        let mut stream = robot.planner().execute(plan.plan_id).await?;
        loop {
            let msg = match stream.next().await {
                Some(Ok(m)) => m,
                Some(Err(e)) => return Err(ServiceError::Robot(format!("execution stream failed: {e}"))),
                None => return Err(ServiceError::Robot("execution stream ended early".into())),
            };
            match msg.state {
                ExecutionState::Succeeded => return Ok(format!("{:.1} s to the rest configuration", plan.duration_s)),
                ExecutionState::Canceled => return Err(ServiceError::Robot("cancelled".into())),
                ExecutionState::Aborted => return Err(ServiceError::Robot(format!("aborted: {}", msg.message))),
                ExecutionState::StoppingHeartbeat | ExecutionState::StoppedHeartbeat => {
                    robot.cancel().await?;
                    return Err(ServiceError::Robot(format!("stopped: {}", msg.message)));
                }
                _ => {}
            }
        }
    }
}

/// The motion the affordance asks for, signed so the part first moves along the force.
fn motion_of(a: &Affordance) -> AffordanceMotion {
    let axis = NVector3::from(a.axis_direction);
    let force = NVector3::from(a.force_direction);
    match a.joint {
        JointKind::Revolute => {
            let lever = NVector3::from(a.grasp_point_m) - NVector3::from(a.axis_point_m);
            // A positive angle about the axis, turned so the grasp point starts along the force.
            let axis = if axis.cross(&lever).dot(&force) < 0.0 { -axis } else { axis };
            AffordanceMotion::Revolute {
                axis_origin: NPoint3::from(a.axis_point_m),
                axis_direction: axis,
                angle_rad: a.goal.abs(),
            }
        }
        JointKind::Prismatic => {
            let dir = if axis.dot(&force) < 0.0 { -axis } else { axis };
            AffordanceMotion::Prismatic { axis_direction: dir, distance_m: a.goal.abs() }
        }
    }
}
