//! The simulated busy box as the planner sees it: a rendered Kinect frame unprojected into
//! `base_link` (the simulator's world frame), the table plane from the scene's parameters, and
//! segments by ground-truth label. Shared by tests and examples.
#![allow(dead_code, reason = "shared by test binaries that each use a part of it")]

use nalgebra::{Point3, Vector3};
use surrogate_planner::collision::TablePlane;
use surrogate_planner::grasp::{Plane, principal_axes};
use surrogate_sim::{RenderedFrame, Renderer, Scene, VirtualKinect};

pub struct BusyBox {
    pub scene: Scene,
    pub frame: RenderedFrame,
    /// Every pixel's point in base_link (NaN without depth), row-major.
    pub points: Vec<Point3<f64>>,
    pub camera_in_base: Point3<f64>,
    pub table: TablePlane,
}

impl BusyBox {
    /// Renders frame 0 of the default (None) or a random layout with noise seed `seed`.
    pub fn render(layout: Option<u64>, seed: u64) -> BusyBox {
        let scene = layout.map_or_else(Scene::default_busy_box, Scene::random_busy_box);
        Self::from_scene(scene, VirtualKinect::default_pr2(), seed)
    }

    /// Renders frame 0 of `scene` seen by `kinect`, with noise seed `seed`.
    pub fn from_scene(scene: Scene, kinect: VirtualKinect, seed: u64) -> BusyBox {
        let k = kinect.intrinsics;
        let frame = Renderer::new(kinect).render(&scene, 0, 0.0, seed);
        let base_from_camera = frame.truth.base_from_camera.to_isometry();
        let mut points = Vec::with_capacity(frame.depth_m.len());
        for v in 0..frame.height as usize {
            for u in 0..frame.width as usize {
                let z = f64::from(frame.depth_m[v * frame.width as usize + u]);
                if z.is_finite() && z > 0.0 {
                    let p = Point3::new((u as f64 - k.cx) * z / k.fx, (v as f64 - k.cy) * z / k.fy, z);
                    points.push(base_from_camera * p);
                } else {
                    points.push(Point3::new(f64::NAN, f64::NAN, f64::NAN));
                }
            }
        }
        let t = &scene.params().table;
        let (c, s) = (t.yaw_rad.cos(), t.yaw_rad.sin());
        let centre = Vector3::new(t.near_edge_x_m + t.depth_x_m / 2.0, t.center_y_m, 0.0);
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for (dx, dy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            let (x, y) = (dx * t.depth_x_m / 2.0, dy * t.width_y_m / 2.0);
            let p = [centre.x + c * x - s * y, centre.y + s * x + c * y];
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let table =
            TablePlane { normal: Vector3::z(), d: -t.top_z_m, xy_min: lo, xy_max: hi, thickness_m: t.thickness_m };
        let camera_in_base = Point3::from(base_from_camera.translation.vector);
        BusyBox { scene, frame, points, camera_in_base, table }
    }

    /// Finite points of the whole frame.
    pub fn cloud(&self) -> Vec<Point3<f64>> {
        self.points.iter().filter(|p| p.x.is_finite()).copied().collect()
    }

    /// Finite points of the parts with these labels.
    pub fn points_with_labels(&self, labels: &[u16]) -> Vec<Point3<f64>> {
        self.points
            .iter()
            .zip(&self.frame.labels)
            .filter(|(p, l)| p.x.is_finite() && labels.contains(l))
            .map(|(p, _)| *p)
            .collect()
    }

    /// The natural grasp target of a mechanism (its `planar_graspable` part).
    pub fn graspable_segment(&self, mechanism: &str) -> Vec<Point3<f64>> {
        let labels: Vec<u16> = self
            .scene
            .labels()
            .iter()
            .filter(|l| l.mechanism.as_deref() == Some(mechanism) && l.planar_graspable)
            .map(|l| l.id)
            .collect();
        self.points_with_labels(&labels)
    }

    /// A segment's surface normal: its smallest principal axis, towards the camera.
    pub fn normal_towards_camera(&self, segment: &[Point3<f64>]) -> Vector3<f64> {
        let Some((c, axes, _)) = principal_axes(segment) else { return Vector3::z() };
        let n = axes[2];
        if n.dot(&(self.camera_in_base - c)) < 0.0 { -n } else { n }
    }

    pub fn support_plane(&self) -> Plane {
        Plane { normal: nalgebra::Unit::new_normalize(self.table.normal), d: self.table.d }
    }
}

/// A planning query in the busy box: reach a mechanism's pre-grasp.
pub struct PregraspQuery {
    pub mechanism: String,
    pub world: surrogate_planner::collision::CollisionWorld,
    pub grasp: surrogate_planner::grasp::Grasp,
    pub goal: Vec<f64>,
}

/// For every mechanism with a visible graspable part: the best-ranked grasp whose pre-grasp
/// has a collision-free IK solution, in a world of the cloud, that segment and the table.
/// Returns the queries and the mechanisms without one (with the reason).
pub fn pregrasp_queries(
    bb: &BusyBox,
    planner: &mut surrogate_planner::Planner,
) -> (Vec<PregraspQuery>, Vec<(String, String)>) {
    use surrogate_planner::grasp::{GraspOptions, plan_grasps};
    use surrogate_planner::ik::IkOptions;
    use surrogate_planner::scene::{WorldOptions, build_world};
    let cloud = bb.cloud();
    let home = planner.config.home.clone();
    let mut queries = Vec::new();
    let mut skipped = Vec::new();
    for name in surrogate_sim::MECHANISM_NAMES {
        let seg = bb.graspable_segment(name);
        if seg.len() < 50 {
            skipped.push((name.to_string(), format!("only {} points visible", seg.len())));
            continue;
        }
        let normal = bb.normal_towards_camera(&seg);
        let options = GraspOptions { max_grasps: 50, ..GraspOptions::default() };
        let Ok(grasps) = plan_grasps(&seg, &normal, Some(&bb.support_plane()), &options) else {
            skipped.push((name.to_string(), "grasp planning failed".into()));
            continue;
        };
        let world = build_world(&cloud, Some(&seg), Some(bb.table.clone()), &WorldOptions::default());
        planner.set_world(world.clone());
        let ik = IkOptions { budget: None, max_attempts: 400, ..IkOptions::default() };
        let found = grasps
            .iter()
            .find_map(|g| planner.solve_ik(&g.base_from_pregrasp, &home, &ik).ok().map(|q| (g.clone(), q)));
        match found {
            Some((grasp, goal)) => queries.push(PregraspQuery { mechanism: name.to_string(), world, grasp, goal }),
            None => skipped.push((name.to_string(), format!("no reachable pre-grasp among {} grasps", grasps.len()))),
        }
    }
    (queries, skipped)
}
