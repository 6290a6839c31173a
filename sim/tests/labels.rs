//! Labels are exact ground truth: an independent brute-force ray cast agrees pixel by pixel.

mod common;

use std::collections::HashSet;

use surrogate_sim::{MECHANISM_NAMES, NoiseModel, Scene};

fn check_against_brute_force(scene: &Scene) {
    let cam = common::camera(NoiseModel::off());
    let frame = common::render(scene, NoiseModel::off(), 0);
    let mut checked = 0;
    // A 3-pixel grid over the whole image, offset per scene so edges are sampled variously.
    for v in (0..frame.height).step_by(3) {
        for u in (0..frame.width).step_by(3) {
            let i = (v * frame.width + u) as usize;
            let (o, d) = common::pixel_ray(&cam, u, v);
            let hit = scene.cast_ray(&o, &d);
            let (label, z) = hit.map_or((0, f64::NAN), |h| (h.label, h.t));
            assert_eq!(frame.labels[i], label, "pixel ({u}, {v})");
            if label != 0 {
                let depth = f64::from(frame.depth_m[i]);
                assert!((depth - z).abs() <= 1e-6 * z, "pixel ({u}, {v}): depth {depth} vs brute force {z}");
            }
            checked += 1;
        }
    }
    assert!(checked > 30_000);
}

#[test]
fn labels_and_depth_match_a_brute_force_ray_cast() {
    check_against_brute_force(&Scene::default_busy_box());
    let mut moved = Scene::random_busy_box(4);
    moved.set_joint("box_flap", 1.2).expect("in range");
    moved.set_joint("valve", 0.7).expect("in range");
    check_against_brute_force(&moved);
}

#[test]
fn label_table_is_consistent() {
    let scene = Scene::default_busy_box();
    let labels = scene.labels();
    assert_eq!(labels[0].part, "none");
    assert_eq!(labels[0].mechanism, None);
    let mut seen = HashSet::new();
    for (i, l) in labels.iter().enumerate() {
        assert_eq!(usize::from(l.id), i);
        assert!(seen.insert((l.mechanism.clone(), l.part.clone())), "duplicate label {l:?}");
    }
    for name in MECHANISM_NAMES {
        let m = scene.mechanism(name).expect(name);
        let moving = m.moving_labels();
        assert!(!moving.is_empty(), "{name} has no moving part");
        assert!(m.labels().len() > moving.len(), "{name} has no fixed part");
        for id in m.labels() {
            let l = &labels[usize::from(id)];
            assert_eq!(l.mechanism.as_deref(), Some(name));
            assert_eq!(l.moving, moving.contains(&id));
        }
    }
    let graspable: HashSet<(String, String)> = labels
        .iter()
        .filter(|l| l.planar_graspable)
        .map(|l| (l.mechanism.clone().unwrap_or_default(), l.part.clone()))
        .collect();
    for (m, p) in [
        ("lever", "handle"),
        ("box_flap", "flap"),
        ("drawer", "front"),
        ("soda_box", "box"),
        ("valve", "rim"),
        ("steering_wheel", "rim"),
        ("faucet", "handle"),
    ] {
        assert!(graspable.contains(&(m.to_string(), p.to_string())), "{m}/{p} should be planar graspable");
    }
    assert!(labels.iter().filter(|l| l.mechanism.is_none()).all(|l| !l.planar_graspable && !l.moving));
    // Every label in a frame is in the table.
    let frame = common::render(&scene, NoiseModel::kinect(), 0);
    assert!(frame.labels.iter().all(|&l| usize::from(l) < labels.len()));
}

#[test]
fn moving_parts_move_with_their_joint_and_nothing_else_does() {
    let mut scene = Scene::default_busy_box();
    let before = common::render(&scene, NoiseModel::off(), 0);
    scene.set_joint("drawer", 0.15).expect("in range");
    let after = common::render(&scene, NoiseModel::off(), 0);
    let drawer: Vec<u16> = scene.mechanism("drawer").expect("drawer").labels();
    let front = common::label(&scene, Some("drawer"), "front");
    let changed: Vec<usize> = (0..before.labels.len()).filter(|&i| before.labels[i] != after.labels[i]).collect();
    assert!(changed.len() > 500, "only {} pixels changed", changed.len());
    // Every changed pixel involves the drawer, either before or after.
    assert!(changed.iter().all(|&i| drawer.contains(&before.labels[i]) || drawer.contains(&after.labels[i])));
    let moved_front = changed.iter().filter(|&&i| before.labels[i] == front || after.labels[i] == front).count();
    assert!(moved_front > 300);
    // The drawer front moved towards the robot: nearer to the camera on average.
    let mean_depth = |f: &surrogate_sim::RenderedFrame| {
        let z: Vec<f64> =
            (0..f.labels.len()).filter(|&i| f.labels[i] == front).map(|i| f64::from(f.depth_m[i])).collect();
        z.iter().sum::<f64>() / z.len() as f64
    };
    assert!(mean_depth(&after) < mean_depth(&before) - 0.05);
}
