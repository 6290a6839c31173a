//! Trajectory and script syntax, evaluation and validation.

use surrogate_sim::{JointTrajectory, Scene, Script, SimError};

#[test]
fn trajectories_parse_as_documented() {
    assert_eq!("hold:0.3".parse::<JointTrajectory>().expect("hold"), JointTrajectory::Hold { value: 0.3 });
    assert_eq!(
        "linear:0:0.5:2".parse::<JointTrajectory>().expect("linear"),
        JointTrajectory::Linear { from: 0.0, to: 0.5, start_s: 0.0, duration_s: 2.0 }
    );
    assert_eq!(
        "linear:0.1:-0.2:1.5:3".parse::<JointTrajectory>().expect("linear with start"),
        JointTrajectory::Linear { from: 0.1, to: -0.2, start_s: 3.0, duration_s: 1.5 }
    );
    assert_eq!(
        "sine:0.1:0.05:2".parse::<JointTrajectory>().expect("sine"),
        JointTrajectory::Sine { center: 0.1, amplitude: 0.05, period_s: 2.0 }
    );
    assert_eq!(
        "waypoints:0:0:1:0.5:3:0.2".parse::<JointTrajectory>().expect("waypoints"),
        JointTrajectory::Waypoints { points: vec![(0.0, 0.0), (1.0, 0.5), (3.0, 0.2)] }
    );
}

#[test]
fn bad_trajectory_syntax_is_rejected() {
    for bad in [
        "",
        "hold",
        "hold:x",
        "hold:1:2",
        "hold:NaN",
        "hold:inf",
        "linear:0:1",
        "linear:0:1:-1",
        "sine:0:1:0",
        "sine:0:1",
        "spin:1",
        "waypoints:0",
        "waypoints:0:1:1",
        "waypoints:1:0:0:1",
    ] {
        match bad.parse::<JointTrajectory>() {
            Err(SimError::Parse { input, .. }) => assert_eq!(input, bad),
            other => panic!("`{bad}` should not parse: {other:?}"),
        }
    }
}

#[test]
fn value_at_follows_each_trajectory() {
    let lin = JointTrajectory::Linear { from: 1.0, to: 3.0, start_s: 2.0, duration_s: 4.0 };
    for (t, v) in [(-1.0, 1.0), (2.0, 1.0), (3.0, 1.5), (4.0, 2.0), (6.0, 3.0), (10.0, 3.0)] {
        assert!((lin.value_at(t) - v).abs() < 1e-12, "linear at {t}");
    }
    let instant = JointTrajectory::Linear { from: 1.0, to: 3.0, start_s: 1.0, duration_s: 0.0 };
    assert_eq!((instant.value_at(0.5), instant.value_at(1.5)), (1.0, 3.0));
    let wp = JointTrajectory::Waypoints { points: vec![(1.0, 0.0), (2.0, 1.0), (4.0, -1.0)] };
    for (t, v) in [(0.0, 0.0), (1.0, 0.0), (1.5, 0.5), (2.0, 1.0), (3.0, 0.0), (3.5, -0.5), (9.0, -1.0)] {
        assert!((wp.value_at(t) - v).abs() < 1e-12, "waypoints at {t}");
    }
    let sine = JointTrajectory::Sine { center: 0.1, amplitude: 0.05, period_s: 2.0 };
    for (t, v) in [(0.0, 0.1), (0.5, 0.15), (1.0, 0.1), (1.5, 0.05), (2.0, 0.1)] {
        assert!((sine.value_at(t) - v).abs() < 1e-12, "sine at {t}");
    }
    assert_eq!(JointTrajectory::Hold { value: 0.2 }.value_at(123.0), 0.2);
}

#[test]
fn scripts_parse_validate_and_apply() {
    let mut scene = Scene::default_busy_box();
    let script: Script = "lever=linear:0:0.5:1.0,drawer=sine:0.1:0.05:2".parse().expect("script");
    assert_eq!(script.entries.len(), 2);
    assert_eq!(script.entries[0].0, "lever");
    script.validate(&scene).expect("valid");
    script.apply(&mut scene, 0.5).expect("apply");
    assert!((scene.joint_value("lever").expect("lever") - 0.25).abs() < 1e-12);
    // A quarter period into the sine: its peak.
    assert!((scene.joint_value("drawer").expect("drawer") - 0.15).abs() < 1e-12);
    assert_eq!("".parse::<Script>().expect("empty"), Script::default());

    for bad in ["lever", "=hold:0", "lever=hold:0,", "lever=spin:1", "lever:hold:0"] {
        assert!(matches!(bad.parse::<Script>(), Err(SimError::Parse { .. })), "`{bad}` should not parse");
    }
}

#[test]
fn bad_scripts_fail_up_front() {
    let scene = Scene::default_busy_box();
    let unknown: Script = "lever=hold:0,crank=hold:0".parse().expect("syntax is fine");
    assert!(matches!(unknown.validate(&scene), Err(SimError::UnknownMechanism(n)) if n == "crank"));
    // The lever's limits are [-0.7, 0.7]: a ramp to 1.0 leaves them when it ends at t = 3 s.
    let ramp: Script = "lever=linear:0:1.0:2:1".parse().expect("syntax");
    match ramp.validate(&scene) {
        Err(SimError::TrajectoryOutOfRange { name, t_s, value, .. }) => {
            assert_eq!(name, "lever");
            assert_eq!((t_s, value), (3.0, 1.0));
        }
        other => panic!("expected TrajectoryOutOfRange, got {other:?}"),
    }
    // The drawer's limits are [0, 0.16]: a sine about 0.1 with amplitude 0.1 dips below 0.
    let sine: Script = "drawer=sine:0.1:0.1:2".parse().expect("syntax");
    assert!(matches!(sine.validate(&scene), Err(SimError::TrajectoryOutOfRange { .. })));
    let twice: Script = "lever=hold:0,lever=hold:0.1".parse().expect("syntax");
    assert!(matches!(twice.validate(&scene), Err(SimError::InvalidParameter { .. })));
    let waypoints: Script = "faucet=waypoints:0:0:1:1.4:2:-1.6".parse().expect("syntax");
    assert!(matches!(waypoints.validate(&scene), Err(SimError::TrajectoryOutOfRange { .. })));
}
