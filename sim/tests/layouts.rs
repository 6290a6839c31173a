//! Random layouts are valid, deterministic and keep every mechanism in view.

mod common;

use surrogate_sim::{BusyBoxParams, MECHANISM_NAMES, NoiseModel, Scene, SimError};

fn disjoint(
    a: &(nalgebra::Point3<f64>, nalgebra::Point3<f64>),
    b: &(nalgebra::Point3<f64>, nalgebra::Point3<f64>),
) -> bool {
    (0..3).any(|k| a.1[k] <= b.0[k] || b.1[k] <= a.0[k])
}

#[test]
fn random_layouts_build_and_do_not_overlap() {
    for seed in 0..50 {
        let params = BusyBoxParams::random(seed);
        assert_eq!(params, BusyBoxParams::random(seed), "seed {seed} is not deterministic");
        let scene = Scene::busy_box(&params).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let names: Vec<&str> = scene.mechanisms.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names.len(), 7);
        for n in MECHANISM_NAMES {
            assert!(names.contains(&n), "seed {seed} lacks {n}");
        }
        let bounds: Vec<_> = scene.mechanisms.iter().map(|m| m.bounds_in_base_at(m.joint.value)).collect();
        for i in 0..bounds.len() {
            for j in i + 1..bounds.len() {
                assert!(disjoint(&bounds[i], &bounds[j]), "seed {seed}: {} overlaps {}", names[i], names[j]);
            }
        }
        for m in &scene.mechanisms {
            assert!((m.joint.lower..=m.joint.upper).contains(&m.joint.value), "seed {seed}: {} out of range", m.name);
        }
    }
    assert_ne!(BusyBoxParams::random(1), BusyBoxParams::random(2));
}

#[test]
fn every_moving_part_is_in_view() {
    let scenes = std::iter::once((None, Scene::default_busy_box()))
        .chain((0..=20).map(|s| (Some(s), Scene::random_busy_box(s))));
    let mut least = usize::MAX;
    for (seed, scene) in scenes {
        let frame = common::render(&scene, NoiseModel::off(), 0);
        for m in &scene.mechanisms {
            let n = common::count_labels(&frame, &m.moving_labels());
            least = least.min(n);
            assert!(n >= 400, "seed {seed:?}: {} shows only {n} moving pixels", m.name);
        }
    }
    println!("fewest moving-part pixels over all layouts: {least}");
}

#[test]
fn params_round_trip_and_bad_params_name_the_field() {
    let p = BusyBoxParams::random(9);
    let json = serde_json::to_string(&p).expect("serialise");
    let back: BusyBoxParams = serde_json::from_str(&json).expect("deserialise");
    let value = |p: &BusyBoxParams| serde_json::to_value(p).expect("to value");
    assert!(common::json_close(&value(&back), &value(&p)));
    Scene::busy_box(&back).expect("the parsed layout is valid too");

    let mut bad = BusyBoxParams::default();
    bad.lever.bar_length_m = -0.1;
    assert!(
        matches!(Scene::busy_box(&bad), Err(SimError::InvalidParameter { field, .. }) if field == "lever.bar_length_m")
    );
    let mut bad = BusyBoxParams::default();
    bad.table.top_z_m = f64::NAN;
    assert!(matches!(Scene::busy_box(&bad), Err(SimError::InvalidParameter { field, .. }) if field == "table.top_z_m"));
    let mut bad = BusyBoxParams::default();
    bad.drawer.joint.value = 0.5;
    assert!(matches!(Scene::busy_box(&bad), Err(SimError::JointOutOfRange { .. })));
    let mut bad = BusyBoxParams::default();
    bad.faucet.placement = bad.lever.placement;
    assert!(matches!(Scene::busy_box(&bad), Err(SimError::Overlap { .. })));
}

#[test]
fn right_arm_reach_preset_is_valid_and_in_view() {
    use surrogate_sim::{HeadPose, Intrinsics, Renderer, VirtualKinect};
    assert_eq!(BusyBoxParams::default().with_robot_moved_by(0.0, 0.0), BusyBoxParams::default());
    let params = BusyBoxParams::right_arm_reach();
    let scene = Scene::busy_box(&params).expect("the preset is valid");
    let kinect = VirtualKinect::pr2_head(HeadPose::RIGHT_ARM_REACH, Intrinsics::KINECT_640X480, NoiseModel::off())
        .expect("head pose within limits");
    let frame = Renderer::new(kinect).render(&scene, 0, 0.0, 0);
    for m in &scene.mechanisms {
        let n = common::count_labels(&frame, &m.moving_labels());
        assert!(n >= 400, "{} shows only {n} moving pixels", m.name);
    }
    // Walking further in would put a table leg on the robot's base.
    let too_close = BusyBoxParams::default().with_robot_moved_by(0.3, 0.2);
    assert!(matches!(Scene::busy_box(&too_close), Err(SimError::InvalidParameter { field, .. }) if field == "table"));
}
