//! Collision checking and RRT-Connect in the simulated busy box: conservative distance field,
//! table and self-collision detected, seeded plans to pre-grasp poses collision-free (checked
//! densely) and timed within the limits.
#![expect(clippy::unwrap_used, reason = "tests")]

mod common;

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use surrogate_planner::Planner;
use surrogate_planner::collision::{CollisionWorld, Contact, DistanceField};
use surrogate_planner::rrt::RrtOptions;

#[test]
fn distance_field_is_a_lower_bound_and_tight() {
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let pts: Vec<Point3<f64>> = (0..400)
        .map(|_| Point3::new(rng.random_range(0.0..0.5), rng.random_range(0.0..0.5), rng.random_range(0.0..0.3)))
        .collect();
    let lo = Point3::new(-0.3, -0.3, -0.3);
    let hi = Point3::new(0.8, 0.8, 0.6);
    let df = DistanceField::new(&pts, lo, hi, 0.02);
    for _ in 0..2000 {
        let q =
            Point3::new(rng.random_range(-0.29..0.79), rng.random_range(-0.29..0.79), rng.random_range(-0.29..0.59));
        let truth = pts.iter().map(|p| (p - q).norm()).fold(f64::INFINITY, f64::min);
        let lb = df.distance_lower_bound(&q);
        assert!(lb <= truth + 1e-6, "lower bound {lb} above the true distance {truth}");
        // Never more pessimistic than two voxel diagonals.
        assert!(lb >= truth - 2.0 * 0.02 * 3f64.sqrt() - 1e-6, "{lb} vs {truth}");
    }
    assert_eq!(DistanceField::new(&[], lo, hi, 0.02).distance_lower_bound(&Point3::origin()), f64::INFINITY);
}

#[test]
fn home_is_free_and_contacts_are_found() {
    let bb = common::busybox::BusyBox::render(None, 3);
    let mut planner = Planner::pr2_right_arm(0.15).unwrap();
    let home = planner.config.home.clone();
    assert!(planner.checker.is_valid(&home));
    assert!(planner.checker.self_pairs() > 20, "{} self pairs", planner.checker.self_pairs());
    // Arm straight forward at shoulder height with torso 0.15: the tool is at 0.95 m, inside
    // the busy box; with the world it collides, without it it is free.
    let forward = vec![0.0, 0.1, 0.0, -0.2, 0.0, -0.2, 0.0];
    assert!(planner.checker.is_valid(&forward));
    let cloud = bb.cloud();
    planner.set_world(surrogate_planner::scene::build_world(&cloud, None, Some(bb.table.clone()), &Default::default()));
    assert!(matches!(planner.checker.contact(&forward), Some(Contact::Scene { .. } | Contact::Table { .. })));
    // Hand pushed down into the table in front of the robot.
    let down = vec![0.0, 0.45, 0.0, -0.15, 0.0, -0.1, 0.0];
    assert!(planner.checker.contact(&down).is_some(), "hand into the table must collide");
    // Table alone (no cloud) still blocks it: the half-space is explicit.
    planner.set_world(CollisionWorld { table: Some(bb.table.clone()), ..CollisionWorld::default() });
    assert!(
        matches!(planner.checker.contact(&down), Some(Contact::Table { .. })),
        "{:?}",
        planner.checker.contact(&down)
    );
    // Self-collision: the forearm folded back across the torso.
    planner.set_world(CollisionWorld::default());
    let into_torso = vec![0.7, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0];
    assert!(
        matches!(planner.checker.contact(&into_torso), Some(Contact::SelfCollision { .. })),
        "{:?}",
        planner.checker.contact(&into_torso)
    );
}

#[test]
fn seeded_plans_to_pregrasps_are_collision_free_and_within_limits() {
    let bb = common::busybox::BusyBox::render(None, 7);
    // Torso up (0.3 m): top-down pre-grasps over the front row need the height.
    let mut planner = Planner::pr2_right_arm(0.3).unwrap();
    let (queries, skipped) = common::busybox::pregrasp_queries(&bb, &mut planner);
    // The front row (lever, faucet, drawer) is in reach; the back row stands beyond 1 m.
    assert!(queries.len() >= 3, "only {} reachable pre-grasps; skipped {skipped:?}", queries.len());
    let home = planner.config.home.clone();
    let mut solved = 0;
    let mut total = 0;
    for q in &queries {
        planner.set_world(q.world.clone());
        for seed in 0..2 {
            total += 1;
            let opts =
                RrtOptions { rng_seed: seed, budget: std::time::Duration::from_secs(20), ..RrtOptions::default() };
            let Ok(m) = planner.plan_to_configuration(&home, &q.goal, &opts, 1.0) else { continue };
            solved += 1;
            // Dense re-check at 5 mrad, 4x finer than the planner's edge checks, for contact
            // (no margin: the planner's 1 cm margin is what covers its coarser steps).
            let mut checker = planner.checker.clone();
            checker.options.motion_resolution = 0.005;
            checker.options.margin_m = 0.0;
            for w in m.waypoints.windows(2) {
                assert!(checker.motion_valid(&w[0], &w[1]), "{}: path segment in collision", q.mechanism);
            }
            assert_eq!(m.waypoints.first().unwrap(), &home);
            assert_eq!(m.waypoints.last().unwrap(), &q.goal);
            for p in m.trajectory.sampled(0.01) {
                assert!(planner.chain.within_limits(&p.positions));
                for (v, j) in p.velocities.iter().zip(&planner.chain.joints) {
                    assert!(v.abs() <= j.velocity + 1e-9, "{} at {v}", j.name);
                }
            }
        }
    }
    assert_eq!(solved, total, "solved {solved}/{total}");
}

/// Rounded corners (the default) against the same paths left sharp: never slower, and
/// faster over the pre-grasp plans, because the arm does not stop at each corner. (The
/// test above checks the rounded paths for contact.)
#[test]
fn rounded_corners_make_the_same_plans_faster() {
    let bb = common::busybox::BusyBox::render(None, 7);
    let mut planner = Planner::pr2_right_arm(0.3).unwrap();
    let (queries, _) = common::busybox::pregrasp_queries(&bb, &mut planner);
    let home = planner.config.home.clone();
    let (mut rounded_s, mut sharp_s, mut corners) = (0.0, 0.0, 0);
    for q in &queries {
        planner.set_world(q.world.clone());
        let opts = RrtOptions { rng_seed: 1, budget: std::time::Duration::from_secs(20), ..RrtOptions::default() };
        let sharp_opts = RrtOptions { blend_radius: 0.0, ..opts.clone() };
        let (Ok(rounded), Ok(sharp)) = (
            planner.plan_to_configuration(&home, &q.goal, &opts, 1.0),
            planner.plan_to_configuration(&home, &q.goal, &sharp_opts, 1.0),
        ) else {
            continue;
        };
        let (a, b) = (rounded.trajectory.duration_s(), sharp.trajectory.duration_s());
        println!("{}: {} corners, {b:.2} s sharp, {a:.2} s rounded", q.mechanism, sharp.waypoints.len() - 2);
        assert!(a <= b + 1e-6, "{}: rounded {a:.2} s > sharp {b:.2} s", q.mechanism);
        assert_eq!(rounded.waypoints.first(), sharp.waypoints.first());
        assert_eq!(rounded.waypoints.last(), sharp.waypoints.last());
        (rounded_s, sharp_s, corners) = (rounded_s + a, sharp_s + b, corners + sharp.waypoints.len() - 2);
    }
    assert!(corners > 0, "no plan had a corner to round");
    assert!(rounded_s < 0.9 * sharp_s, "rounded {rounded_s:.2} s against sharp {sharp_s:.2} s");
}

#[test]
fn invalid_goals_are_rejected_not_clipped() {
    let planner = Planner::pr2_right_arm(0.15).unwrap();
    let home = planner.config.home.clone();
    let mut goal = home.clone();
    goal[3] = 0.5; // elbow flex upper limit is 0 (soft: -0.15)
    let err = planner.plan_to_configuration(&home, &goal, &RrtOptions::default(), 1.0).unwrap_err();
    assert!(err.to_string().contains("goal.joint_positions[3]"), "{err}");
    goal[3] = f64::NAN;
    assert!(planner.plan_to_configuration(&home, &goal, &RrtOptions::default(), 1.0).is_err());
    assert!(planner.plan_to_configuration(&home, &home[..3], &RrtOptions::default(), 1.0).is_err());
}

#[test]
fn any_urdf_plans_with_the_generic_setup() {
    let path = format!("{}/tests/data/panda.urdf", env!("CARGO_MANIFEST_DIR"));
    let model = surrogate_planner::robot::RobotModel::from_urdf_file(path).unwrap();
    let config = surrogate_planner::PlannerConfig::generic(&model, "panda_link0", "panda_hand_tcp").unwrap();
    let planner = Planner::new(model, config).unwrap();
    let home = planner.config.home.clone();
    let mut goal = home.clone();
    goal[0] += 0.8;
    goal[3] += 0.4;
    let m = planner.plan_to_configuration(&home, &goal, &RrtOptions::default(), 0.5).unwrap();
    assert_eq!(m.trajectory.end_positions(), &goal[..]);
    assert!(m.trajectory.duration_s() > 0.0);
}
