//! Joints, limits, ground-truth axes and the PR2 head chain.

mod common;

use nalgebra::{Point3, Vector3};
use surrogate_sim::{
    FrameTruth, HeadPose, JointKind, MECHANISM_NAMES, Pose, Scene, SimError, VirtualKinect,
    camera::pr2_base_from_kinect_optical,
};

#[test]
fn set_joint_rejects_bad_values_without_clipping() {
    let mut scene = Scene::default_busy_box();
    let before = scene.joint_value("lever").expect("lever");
    let (lo, hi) = {
        let j = &scene.mechanism("lever").expect("lever").joint;
        (j.lower, j.upper)
    };
    match scene.set_joint("lever", hi + 0.01) {
        Err(SimError::JointOutOfRange { name, value, lower, upper }) => {
            assert_eq!(name, "lever");
            assert_eq!((value, lower, upper), (hi + 0.01, lo, hi));
        }
        other => panic!("expected JointOutOfRange, got {other:?}"),
    }
    assert!(matches!(scene.set_joint("lever", lo - 1.0), Err(SimError::JointOutOfRange { .. })));
    for bad in [f64::NAN, f64::INFINITY] {
        match scene.set_joint("lever", bad) {
            Err(SimError::InvalidParameter { field, .. }) => assert!(field.contains("lever")),
            other => panic!("expected InvalidParameter, got {other:?}"),
        }
    }
    assert!(matches!(scene.set_joint("lover", 0.0), Err(SimError::UnknownMechanism(n)) if n == "lover"));
    assert_eq!(scene.joint_value("lever"), Some(before), "a rejected value must not change the joint");
    scene.set_joint("lever", hi).expect("the limit itself is allowed");
    assert_eq!(scene.joint_value("lever"), Some(hi));
}

/// A point fixed to the moving part, in base, for a given truth.
fn moving_point(t: &surrogate_sim::MechanismTruth) -> Point3<f64> {
    t.base_from_moving.to_isometry() * Point3::new(0.05, -0.03, 0.08)
}

#[test]
fn truth_axes_describe_the_motion() {
    let mut scene = Scene::random_busy_box(7);
    let cam = VirtualKinect::default_pr2();
    for name in MECHANISM_NAMES {
        let (lo, hi) = {
            let j = &scene.mechanism(name).expect(name).joint;
            (j.lower, j.upper)
        };
        let (q1, q2) = (lo + 0.2 * (hi - lo), lo + 0.7 * (hi - lo));
        scene.set_joint(name, q1).expect("in range");
        let t1 =
            scene.truth(0, 0.0, &cam.base_from_camera).mechanisms.into_iter().find(|m| m.name == name).expect(name);
        scene.set_joint(name, q2).expect("in range");
        let t2 =
            scene.truth(1, 0.1, &cam.base_from_camera).mechanisms.into_iter().find(|m| m.name == name).expect(name);
        assert_eq!((t1.joint_value, t2.joint_value), (q1, q2));
        assert_eq!(t1.axis_direction_in_base, t2.axis_direction_in_base, "{name}: the axis is fixed");
        let axis = Vector3::from(t1.axis_direction_in_base);
        assert!((axis.norm() - 1.0).abs() < 1e-12);
        let origin = Point3::from(t1.axis_origin_in_base);
        let (p1, p2) = (moving_point(&t1), moving_point(&t2));
        match t1.joint_kind {
            JointKind::Prismatic => {
                let moved = p2 - p1;
                assert!((moved - axis * (q2 - q1)).norm() < 1e-12, "{name}: moved {moved:?}");
            }
            JointKind::Revolute => {
                let perp = |p: Point3<f64>| {
                    let r = p - origin;
                    r - axis * r.dot(&axis)
                };
                let (r1, r2) = (perp(p1), perp(p2));
                assert!((r1.norm() - r2.norm()).abs() < 1e-12, "{name}: distance to the axis changed");
                assert!(
                    ((p1 - origin).dot(&axis) - (p2 - origin).dot(&axis)).abs() < 1e-12,
                    "{name}: slid along the axis"
                );
                // Signed angle from r1 to r2 about the axis equals the joint change.
                let angle = r1.cross(&r2).dot(&axis).atan2(r1.dot(&r2));
                let dq = q2 - q1;
                let wrapped = (dq + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                assert!((angle - wrapped).abs() < 1e-9, "{name}: angle {angle} vs dq {dq}");
            }
        }
    }
}

#[test]
fn truth_round_trips_through_json_and_pose() {
    let scene = Scene::default_busy_box();
    let cam = VirtualKinect::default_pr2();
    let truth = scene.truth(12, 0.4, &cam.base_from_camera);
    assert_eq!(truth.mechanisms.len(), 7);
    let json = serde_json::to_string(&truth).expect("serialise");
    assert!(json.contains("\"kind\":\"valve_wheel\"") && json.contains("\"joint_kind\":\"prismatic\""));
    let back: FrameTruth = serde_json::from_str(&json).expect("deserialise");
    let value = |t: &FrameTruth| serde_json::to_value(t).expect("to value");
    assert!(common::json_close(&value(&back), &value(&truth)));
    let iso = Pose::from(&cam.base_from_camera).to_isometry();
    assert!((iso.translation.vector - cam.base_from_camera.translation.vector).norm() < 1e-15);
    assert!(iso.rotation.angle_to(&cam.base_from_camera.rotation) < 1e-12);
    for m in &truth.mechanisms {
        let mech = scene.mechanism(&m.name).expect("mechanism");
        let (o, a) = mech.axis_in_base();
        assert_eq!(m.axis_origin_in_base, [o.x, o.y, o.z]);
        assert_eq!(m.axis_direction_in_base, [a.x, a.y, a.z]);
    }
}

#[test]
fn pr2_head_chain_matches_the_urdf() {
    let zero = HeadPose { torso_lift_m: 0.0, head_pan_rad: 0.0, head_tilt_rad: 0.0 };
    let t = pr2_base_from_kinect_optical(zero);
    let p = t.translation.vector;
    assert!((p - Vector3::new(-0.146137, -0.0175, 1.413078)).norm() < 1e-9, "optical origin {p:?}");
    let r = t.rotation;
    assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12, "optical z must be base +x");
    assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12, "optical x (right) must be base -y");
    assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-12, "optical y (down) must be base -z");
    // Torso lift raises, positive tilt looks down, positive pan looks left.
    let up = pr2_base_from_kinect_optical(HeadPose { torso_lift_m: 0.2, ..zero });
    assert!((up.translation.vector - p - Vector3::new(0.0, 0.0, 0.2)).norm() < 1e-12);
    let down = pr2_base_from_kinect_optical(HeadPose { head_tilt_rad: 0.5, ..zero });
    assert!((down.rotation * Vector3::z()).z < -0.4);
    let left = pr2_base_from_kinect_optical(HeadPose { head_pan_rad: 0.5, ..zero });
    assert!((left.rotation * Vector3::z()).y > 0.4);
    // The default camera looks down at the table.
    let cam = VirtualKinect::default_pr2();
    let view = cam.base_from_camera.rotation * Vector3::z();
    assert!(view.x > 0.6 && view.z < -0.5, "default view direction {view:?}");
    assert!(
        VirtualKinect::pr2_head(
            HeadPose { head_tilt_rad: f64::NAN, ..HeadPose::DEFAULT },
            cam.intrinsics,
            cam.noise.clone()
        )
        .is_err()
    );
    assert!(
        VirtualKinect::pr2_head(HeadPose { torso_lift_m: 0.5, ..HeadPose::DEFAULT }, cam.intrinsics, cam.noise.clone())
            .is_err()
    );
}
