//! Affordance trajectories: revolute arcs and prismatic lines by IK, continuous, exact at every
//! waypoint, signed by the force, with the reachable fraction; bad input rejected.
#![expect(clippy::unwrap_used, reason = "tests")]

use nalgebra::{Point3, Unit, Vector3};
use surrogate_planner::Planner;
use surrogate_planner::affordance::{AffordanceMotion, AffordanceOptions};
use surrogate_planner::robot::pose_error;

/// A configuration with the hand in front of the robot at table height, palm forward.
fn grasp_config(p: &mut Planner) -> Vec<f64> {
    let target = nalgebra::Isometry3::translation(0.65, -0.2, 0.85);
    let home = p.config.home.clone();
    p.solve_ik(
        &target,
        &home,
        &surrogate_planner::ik::IkOptions { budget: None, max_attempts: 200, ..Default::default() },
    )
    .unwrap()
}

#[test]
fn revolute_arc_follows_the_axis_in_the_force_direction() {
    let mut p = Planner::pr2_right_arm(0.15).unwrap();
    let q = grasp_config(&mut p);
    let tool = p.chain.fk(&q);
    let grasp = Point3::from(tool.translation.vector);
    // A vertical hinge 0.15 m to the robot's left of the grasp (a door or flap edge).
    let axis_origin = grasp + Vector3::new(0.0, 0.15, 0.0);
    let axis = Vector3::z_axis();
    // Pull towards the robot: the arc's initial tangent must point along -x.
    let force = Vector3::new(-1.0, 0.0, 0.0);
    let motion = AffordanceMotion::Revolute { axis_origin_in_base: axis_origin, axis_in_base: axis, angle_rad: 0.5 };
    let (path, traj) = p.affordance(&q, &grasp, &force, &motion, &AffordanceOptions::default(), 0.3).unwrap();
    assert_eq!(path.reachable_fraction, 1.0, "{}", path.stop_reason);
    assert!((path.achieved - 0.5).abs() < 1e-12);
    let first_move = path.base_from_tool[1].translation.vector - path.base_from_tool[0].translation.vector;
    assert!(first_move.dot(&force) > 0.0, "starts along the force");
    for (w, pose) in path.waypoints.iter().zip(&path.base_from_tool) {
        let e = pose_error(&p.chain.fk(w), pose);
        assert!(e.norm() < 2e-5, "{e}");
        // On the circle about the axis.
        let r = pose.translation.vector - axis_origin.coords;
        assert!(((r - axis.into_inner() * r.dot(&axis)).norm() - 0.15).abs() < 1e-9);
    }
    for s in path.waypoints.windows(2) {
        let jump = s[0].iter().zip(&s[1]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(jump <= AffordanceOptions::default().max_joint_jump);
    }
    for pt in traj.sampled(0.01) {
        assert!(p.chain.within_limits(&pt.positions));
        for (v, j) in pt.velocities.iter().zip(&p.chain.joints) {
            assert!(v.abs() <= 0.3 * j.velocity + 1e-9);
        }
    }
    // The opposite force turns the other way.
    let (back, _) =
        p.affordance(&q, &grasp, &Vector3::new(1.0, 0.0, 0.0), &motion, &AffordanceOptions::default(), 0.3).unwrap();
    assert_eq!(back.direction, -path.direction);
}

#[test]
fn prismatic_line_and_partial_reach() {
    let mut p = Planner::pr2_right_arm(0.15).unwrap();
    let q = grasp_config(&mut p);
    let grasp = Point3::from(p.chain.fk(&q).translation.vector);
    let axis = Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0));
    // Pull 0.08 m towards the robot (a drawer); much further the elbow runs out of range.
    let motion = AffordanceMotion::Prismatic { axis_in_base: axis, distance_m: 0.08 };
    let (path, _) =
        p.affordance(&q, &grasp, &(-axis.into_inner()), &motion, &AffordanceOptions::default(), 0.3).unwrap();
    assert_eq!(path.reachable_fraction, 1.0, "{}", path.stop_reason);
    let end = path.base_from_tool.last().unwrap().translation.vector;
    assert!((end - (grasp.coords - axis.into_inner() * 0.08)).norm() < 1e-9);
    // Pushing 1.5 m away is beyond the arm's reach: a partial path with the reason.
    let far = AffordanceMotion::Prismatic { axis_in_base: axis, distance_m: 1.5 };
    let (path, _) = p.affordance(&q, &grasp, &axis.into_inner(), &far, &AffordanceOptions::default(), 0.3).unwrap();
    assert!(path.reachable_fraction > 0.0 && path.reachable_fraction < 1.0, "{}", path.reachable_fraction);
    assert!(!path.stop_reason.is_empty());
    assert!((path.achieved - 1.5 * path.reachable_fraction).abs() < 1e-9);
}

#[test]
fn bad_affordances_are_rejected() {
    let mut p = Planner::pr2_right_arm(0.15).unwrap();
    let q = grasp_config(&mut p);
    let grasp = Point3::from(p.chain.fk(&q).translation.vector);
    let o = AffordanceOptions::default();
    let on_axis =
        AffordanceMotion::Revolute { axis_origin_in_base: grasp, axis_in_base: Vector3::z_axis(), angle_rad: 0.5 };
    assert!(p.affordance(&q, &grasp, &Vector3::x(), &on_axis, &o, 0.3).is_err());
    let ok = AffordanceMotion::Prismatic { axis_in_base: Vector3::x_axis(), distance_m: 0.1 };
    assert!(
        p.affordance(&q, &grasp, &Vector3::zeros(), &ok, &o, 0.3).unwrap_err().to_string().contains("force_direction")
    );
    let bad = AffordanceMotion::Prismatic { axis_in_base: Vector3::x_axis(), distance_m: -0.1 };
    assert!(p.affordance(&q, &grasp, &Vector3::x(), &bad, &o, 0.3).unwrap_err().to_string().contains("distance_m"));
    let far_point = grasp + Vector3::new(0.1, 0.0, 0.0);
    assert!(p.affordance(&q, &far_point, &Vector3::x(), &ok, &o, 0.3).unwrap_err().to_string().contains("grasp_point"));
    let perpendicular = Vector3::y();
    assert!(p.affordance(&q, &grasp, &perpendicular, &ok, &o, 0.3).is_err());
}
