//! Can the right arm do the busy-box tasks? For each task (open the box flap, push the lever,
//! lift the soda box, turn the valve wheel, pull the drawer): render a Kinect frame of the
//! layout, take the true moving-part points (sim labels) in base_link, plan grasps, take the
//! first grasp whose pre-grasp IK + RRT-Connect from home + straight approach succeed (the
//! rendered cloud as the collision world, as plan_bench does), then plan the affordance motion
//! about/along the true axis for the task's goal. Prints one JSON line per task, for the
//! `right_arm_reach` preset and for the default layout.
//!
//! `cargo run --release -p surrogate-planner --example task_reach -- [preset|default|both] [key=value ...]`
//! with keys `dx`, `dy` (robot move from the default stance, m), `torso`, `pan`, `tilt` to try
//! other stances (they start from the preset's values), `home=q1,...,q7` for another start
//! (the preset starts from `PR2_RIGHT_TUCKED`, the default layout from `PR2_RIGHT_HOME`), and
//! layout probes `stem`, `valve_y`, `valve_h`, `soda_x`, `soda_pos`, `depth`, `mid_x` (m), and
//! any numeric preset field by JSON pointer, e.g. `/drawer/joint/upper=0.12` or
//! `/soda_box/placement/xy_m/0=-0.25`.
//! `TASK_REACH_DIAG=1` prints where the home configuration touches the scene.

use std::time::{Duration, Instant};

#[path = "../tests/common/busybox.rs"]
mod busybox;
use busybox::BusyBox;

use nalgebra::{Point3, Unit, Vector3};
use surrogate_planner::affordance::{AffordanceMotion, AffordanceOptions, affordance_path};
use surrogate_planner::grasp::{GraspOptions, Plane, plan_grasps, principal_axes};
use surrogate_planner::ik::IkOptions;
use surrogate_planner::planner::PR2_RIGHT_TUCKED;
use surrogate_planner::robot::RobotModel;
use surrogate_planner::rrt::{RrtOptions, plan};
use surrogate_planner::scene::{WorldOptions, build_world};
use surrogate_planner::{Planner, PlannerConfig};
use surrogate_sim::{BusyBoxParams, HeadPose, Intrinsics, NoiseModel, Renderer, Scene, VirtualKinect};

/// What a task asks of a mechanism.
struct Task {
    name: &'static str,
    mechanism: &'static str,
    /// Parts to grasp (sim part names of the mechanism).
    grasp_parts: &'static [&'static str],
    /// Revolute: the joint change, signed (radians); prismatic: metres, signed along the joint axis.
    joint_delta: f64,
}

const TASKS: [Task; 5] = [
    // Positive flap angles open it (hinge on the far top edge, axis +y).
    Task { name: "open_flap", mechanism: "box_flap", grasp_parts: &["flap"], joint_delta: 0.5 },
    // Lever about +x: positive swings the handle towards the robot's right (-y).
    Task { name: "push_lever", mechanism: "lever", grasp_parts: &["handle"], joint_delta: 0.4 },
    Task { name: "lift_soda_box", mechanism: "soda_box", grasp_parts: &["box"], joint_delta: 0.09 },
    // Valve axis -x (towards the robot): positive turns counter-clockwise as the robot sees it.
    Task { name: "turn_valve", mechanism: "valve", grasp_parts: &["rim"], joint_delta: std::f64::consts::FRAC_PI_2 },
    // Drawer axis -x: positive pulls it out towards the robot.
    Task { name: "pull_drawer", mechanism: "drawer", grasp_parts: &["handle"], joint_delta: 0.08 },
];

struct Layout {
    name: String,
    params: BusyBoxParams,
    head: HeadPose,
}

impl BusyBox {
    fn points_of(&self, mechanism: &str, parts: Option<&[&str]>, moving_only: bool) -> Vec<Point3<f64>> {
        let ids: Vec<u16> = self
            .scene
            .labels()
            .iter()
            .filter(|l| {
                l.mechanism.as_deref() == Some(mechanism)
                    && (!moving_only || l.moving)
                    && parts.is_none_or(|ps| ps.contains(&l.part.as_str()))
            })
            .map(|l| l.id)
            .collect();
        self.points_with_labels(&ids)
    }
}

fn render(layout: &Layout) -> Result<BusyBox, Box<dyn std::error::Error>> {
    let scene = Scene::busy_box(&layout.params)?;
    let kinect = VirtualKinect::pr2_head(layout.head, Intrinsics::KINECT_640X480, NoiseModel::kinect())?;
    Ok(BusyBox::from_scene(scene, kinect, 7))
}

fn run_task(
    planner: &mut Planner,
    r: &BusyBox,
    layout: &str,
    task: &Task,
) -> Result<String, Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let m = r.scene.mechanism(task.mechanism).ok_or("no such mechanism")?;
    let mut seg = r.points_of(task.mechanism, Some(task.grasp_parts), true);
    let moving = r.points_of(task.mechanism, None, true);
    let (axis_origin, axis) = m.axis_in_base();
    if task.mechanism == "valve" && !seg.is_empty() {
        // Grasp the rim where the right hand meets it: a 50 degree arc of the rim, on the side
        // facing the robot's right (-y), so the quarter turn sweeps past the right shoulder.
        let start = Vector3::new(0.0, -1.0, 0.0);
        seg.retain(|p| {
            let r = p - axis_origin;
            let r = r - axis.into_inner() * r.dot(&axis);
            r.normalize().dot(&start) > 25f64.to_radians().cos()
        });
    }
    let visible = seg.len();
    if visible < 30 {
        return Ok(format!(
            "{{\"layout\":\"{layout}\",\"task\":\"{}\",\"error\":\"only {visible} points visible\"}}",
            task.name
        ));
    }
    let normal = if task.mechanism == "soda_box" {
        // The box's top face: grasps from above close across the box's 0.075 m depth
        // (`TASK_REACH_SODA_SIDE=1`: from its end face towards the robot's right instead).
        if std::env::var_os("TASK_REACH_SODA_SIDE").is_some() { -Vector3::y() } else { Vector3::z() }
    } else if task.mechanism == "drawer" {
        // The handle is a bar along the drawer's width: grasp it from the front, along the
        // pull axis (towards the robot), whatever the bar's thin cloud makes of its plane.
        axis.into_inner()
    } else {
        let (c, axes, _) = principal_axes(&seg).ok_or("degenerate segment")?;
        let n = axes[2];
        if n.dot(&(r.camera_in_base - c)) < 0.0 { -n } else { n }
    };
    let support = Plane { normal: Unit::new_normalize(r.table.normal), d: r.table.d };
    let options = GraspOptions { max_grasps: 60, ..GraspOptions::default() };
    let grasps = plan_grasps(&seg, &normal, Some(&support), &options)?;
    let world = build_world(&r.cloud(), Some(&moving), Some(r.table.clone()), &WorldOptions::default());
    planner.set_world(world);
    let home = planner.config.home.clone();
    let ik = IkOptions { budget: None, max_attempts: 200, ..IkOptions::default() };
    let rrt = RrtOptions { budget: Duration::from_secs(5), ..RrtOptions::default() };
    let mut tried = Vec::new();
    let mut first: Option<String> = None;
    for (i, g) in grasps.iter().enumerate() {
        let Ok(q_pre) = planner.solve_ik(&g.base_from_pregrasp, &home, &ik) else {
            tried.push(format!("{i}:ik"));
            continue;
        };
        // The straight approach, as the service's plan_grasp does it.
        let approach_axis = Unit::new_normalize(g.base_from_tool.rotation * Vector3::x());
        let dist = (g.base_from_tool.translation.vector - g.base_from_pregrasp.translation.vector).norm();
        let checker = planner.checker.clone();
        let approach = affordance_path(
            &mut planner.ik,
            Some(&checker),
            &q_pre,
            &g.base_from_pregrasp,
            &approach_axis.into_inner(),
            &AffordanceMotion::Prismatic { axis_in_base: approach_axis, distance_m: dist },
            &AffordanceOptions::default(),
        )?;
        if approach.reachable_fraction < 1.0 {
            tried.push(format!("{i}:approach"));
            continue;
        }
        let q_grasp = approach.waypoints.last().ok_or("empty approach")?.clone();
        let grasp_point = Point3::from(planner.chain.fk(&q_grasp).translation.vector);
        // The force that moves the joint by `joint_delta`: the tangent of the arc or the axis.
        let s = task.joint_delta.signum();
        let (motion, force) = match m.joint.kind {
            surrogate_sim::JointKind::Revolute => (
                AffordanceMotion::Revolute {
                    axis_origin_in_base: axis_origin,
                    axis_in_base: axis,
                    angle_rad: task.joint_delta.abs(),
                },
                axis.cross(&(grasp_point - axis_origin)) * s,
            ),
            surrogate_sim::JointKind::Prismatic => (
                AffordanceMotion::Prismatic { axis_in_base: axis, distance_m: task.joint_delta.abs() },
                axis.into_inner() * s,
            ),
        };
        let aff = planner.affordance(&q_grasp, &grasp_point, &force, &motion, &AffordanceOptions::default(), 0.3);
        let Ok((path, _)) = aff else {
            tried.push(format!("{i}:affordance_error"));
            continue;
        };
        let tp = Instant::now();
        let planned = plan(&planner.checker, &home, &q_pre, &rrt);
        let plan_ms = tp.elapsed().as_secs_f64() * 1e3;
        if let Err(e) = &planned {
            tried.push(format!("{i}:rrt({e})"));
            continue;
        }
        let f = force.normalize();
        let line = format!(
            "{{\"layout\":\"{layout}\",\"task\":\"{}\",\"mechanism\":\"{}\",\"points\":{visible},\"grasps\":{},\
             \"grasp_index\":{i},\"family\":\"{}\",\"quality\":{:.3},\"planning_ms\":{plan_ms:.1},\"approach_ok\":true,\
             \"joint_start\":{:.3},\"joint_delta\":{:.3},\"direction\":{},\
             \"force_dir\":[{:.2},{:.2},{:.2}],\"grasp_point\":[{:.3},{:.3},{:.3}],\
             \"reachable_fraction\":{:.3},\"achieved\":{:.3},\"stop_reason\":\"{}\",\"tried\":{:?},\"total_ms\":{:.0}}}",
            task.name,
            task.mechanism,
            grasps.len(),
            g.family,
            g.quality,
            m.joint.value,
            task.joint_delta,
            path.direction,
            f.x,
            f.y,
            f.z,
            grasp_point.x,
            grasp_point.y,
            grasp_point.z,
            path.reachable_fraction,
            path.achieved,
            path.stop_reason.replace('"', "'"),
            tried,
            t0.elapsed().as_secs_f64() * 1e3
        );
        if path.reachable_fraction >= 1.0 {
            return Ok(match first {
                None => line,
                Some(f) => format!("{f}\n{line}"),
            });
        }
        tried.push(format!("{i}:partial({:.2})", path.reachable_fraction));
        // Report the first plannable grasp, and keep looking for one whose motion is complete.
        if first.is_none() {
            first = Some(line);
        }
    }
    Ok(first.unwrap_or_else(|| {
        format!(
            "{{\"layout\":\"{layout}\",\"task\":\"{}\",\"points\":{visible},\"grasps\":{},\"approach_ok\":false,\
             \"error\":\"no grasp reachable\",\"tried\":{tried:?}}}",
            task.name,
            grasps.len()
        )
    }))
}

/// Moving-part pixels of every mechanism (noise off), to check everything stays in view.
fn in_view(layout: &Layout) -> Result<String, Box<dyn std::error::Error>> {
    let scene = Scene::busy_box(&layout.params)?;
    let kinect = VirtualKinect::pr2_head(layout.head, Intrinsics::KINECT_640X480, NoiseModel::off())?;
    let frame = Renderer::new(kinect).render(&scene, 0, 0.0, 0);
    let counts: Vec<String> = scene
        .mechanisms
        .iter()
        .map(|m| {
            let ids = m.moving_labels();
            format!("\"{}\":{}", m.name, frame.labels.iter().filter(|l| ids.contains(l)).count())
        })
        .collect();
    Ok(format!("{{\"layout\":\"{}\",\"moving_pixels\":{{{}}}}}", layout.name, counts.join(",")))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut which = "both".to_string();
    let mut head = HeadPose::RIGHT_ARM_REACH;
    let [mut dx, mut dy] = BusyBoxParams::RIGHT_ARM_REACH_ROBOT_MOVE_M;
    let mut custom = false;
    let mut home: Option<Vec<f64>> = None;
    let mut edits: Vec<(String, f64)> = Vec::new();
    let mut pointer_edits: Vec<(String, f64)> = Vec::new();
    for a in std::env::args().skip(1) {
        match a.split_once('=') {
            None => which = a,
            Some((k, v)) if k.starts_with('/') => pointer_edits.push((k.to_string(), v.parse()?)),
            Some(("home", v)) => home = Some(v.split(',').map(str::parse).collect::<Result<Vec<f64>, _>>()?),
            Some((k, v)) => {
                custom = true;
                let v: f64 = v.parse()?;
                match k {
                    "dx" => dx = v,
                    "dy" => dy = v,
                    "torso" => head.torso_lift_m = v,
                    "pan" => head.head_pan_rad = v,
                    "tilt" => head.head_tilt_rad = v,
                    "stem" | "valve_y" | "valve_h" | "soda_x" | "depth" | "mid_x" | "soda_pos" => {
                        edits.push((k.to_string(), v))
                    }
                    _ => return Err(format!("unknown key {k}").into()),
                }
            }
        }
    }
    let default_dx = BusyBoxParams::RIGHT_ARM_REACH_ROBOT_MOVE_M;
    let mut preset = BusyBoxParams::right_arm_reach();
    if custom {
        preset = preset.with_robot_moved_by(dx - default_dx[0], dy - default_dx[1]);
    }
    for (k, v) in &edits {
        let v = *v;
        match k.as_str() {
            "stem" => preset.valve.stem_length_m = v,
            "valve_y" => preset.valve.along_panel_m = v,
            "valve_h" => preset.valve.height_m = v,
            "soda_x" => preset.soda_box.size_m[0] = v,
            "depth" => preset.platform.depth_x_m = v,
            "mid_x" => {
                preset.soda_box.placement.xy_m[0] = v;
                preset.box_flap.placement.xy_m[0] = v;
                preset.steering_wheel.placement.xy_m[0] = v;
            }
            _ => preset.soda_box.placement.xy_m[0] = v,
        }
    }
    if !pointer_edits.is_empty() {
        let mut json = serde_json::to_value(&preset)?;
        for (k, v) in &pointer_edits {
            *json.pointer_mut(k).ok_or_else(|| format!("no field {k}"))? = serde_json::json!(v);
        }
        preset = serde_json::from_value(json)?;
    }
    let mut layouts = Vec::new();
    if which != "default" {
        layouts.push(Layout { name: "right_arm_reach".into(), params: preset, head });
    }
    if which != "preset" {
        layouts.push(Layout { name: "default".into(), params: BusyBoxParams::default(), head: HeadPose::DEFAULT });
    }
    for layout in &layouts {
        println!("{}", in_view(layout)?);
        let r = render(layout)?;
        let h = layout.head;
        let mut config = PlannerConfig::pr2_right_arm_with_head(h.torso_lift_m, h.head_pan_rad, h.head_tilt_rad);
        // Standing close, the default home (hand 0.5 m ahead at table height) is inside the
        // drawer: the preset starts from the tucked arm.
        match &home {
            Some(q) => config.home = q.clone(),
            None if layout.name != "default" => config.home = PR2_RIGHT_TUCKED.to_vec(),
            None => {}
        }
        let mut planner = Planner::new(RobotModel::pr2(), config)?;
        if std::env::var_os("TASK_REACH_DIAG").is_some() {
            diag(&mut planner, &r);
        }
        for task in &TASKS {
            println!("{}", run_task(&mut planner, &r, &layout.name, task)?);
        }
    }
    Ok(())
}

/// Where the home configuration's spheres come closest to the scene cloud.
fn diag(planner: &mut Planner, r: &BusyBox) {
    let world = build_world(&r.cloud(), None, Some(r.table.clone()), &WorldOptions::default());
    planner.set_world(world);
    let home = planner.config.home.clone();
    eprintln!(
        "home tool {:?} contact {:?}",
        planner.chain.fk(&home).translation.vector,
        planner.checker.contact(&home)
    );
    let pts = r.cloud();
    for (link, s) in planner.checker.moving_spheres(&home) {
        let d = pts.iter().map(|p| (p - s.center).norm()).fold(f64::MAX, f64::min);
        if d < s.radius_m + 0.05 {
            let Some(i) = (0..r.points.len())
                .filter(|&i| r.points[i].x.is_finite())
                .min_by(|&a, &b| (r.points[a] - s.center).norm().total_cmp(&(r.points[b] - s.center).norm()))
            else {
                continue;
            };
            let p = r.points[i];
            let l = &r.scene.labels()[r.frame.labels[i] as usize];
            eprintln!(
                "{link} sphere {:?} r {:.3} nearest {:.3} at {:?} ({:?} {})",
                s.center, s.radius_m, d, p, l.mechanism, l.part
            );
        }
    }
}
