//! Depth against analytic geometry, and the Kinect error model's statistics and dropouts.

mod common;

use nalgebra::{Point3, Vector3};
use surrogate_sim::{NoiseModel, Scene, VirtualKinect};

/// Depth of pixel (u, v) where its ray meets the plane n . p = c (base frame), if in front.
fn plane_depth(cam: &VirtualKinect, u: u32, v: u32, n: &Vector3<f64>, c: f64) -> Option<f64> {
    let (o, d) = common::pixel_ray(cam, u, v);
    let t = (c - n.dot(&o.coords)) / n.dot(&d);
    (t > 0.0).then_some(t)
}

#[test]
fn noise_off_depth_matches_analytic_planes() {
    let scene = Scene::default_busy_box();
    let cam = common::camera(NoiseModel::off());
    let frame = common::render(&scene, NoiseModel::off(), 0);
    let p = scene.params();
    let top = common::label(&scene, None, "table_top");
    let floor = common::label(&scene, None, "floor");
    let platform = common::label(&scene, None, "platform");
    let plat_top_z = p.table.top_z_m + p.platform.thickness_m;
    let (mut checked, mut worst) = ([0usize; 3], 0.0f64);
    for v in 0..frame.height {
        for u in 0..frame.width {
            let i = (v * frame.width + u) as usize;
            let (k, z_plane) = match frame.labels[i] {
                l if l == top => (0, p.table.top_z_m),
                l if l == floor => (1, p.floor_z_m),
                l if l == platform => (2, plat_top_z),
                _ => continue,
            };
            let Some(t) = plane_depth(&cam, u, v, &Vector3::z(), z_plane) else { continue };
            // Only pixels whose ray meets the top face inside its outline (the slabs' side
            // faces carry the same label).
            let (o, dir) = common::pixel_ray(&cam, u, v);
            let hit = o + dir * t;
            let (yaw_c, yaw_s) = (p.table.yaw_rad.cos(), p.table.yaw_rad.sin());
            let (dx, dy) = (hit.x - (p.table.near_edge_x_m + p.table.depth_x_m / 2.0), hit.y - p.table.center_y_m);
            let (tx, ty) = (yaw_c * dx + yaw_s * dy, -yaw_s * dx + yaw_c * dy);
            let inside = |cx: f64, cy: f64, sx: f64, sy: f64| {
                (tx - cx).abs() < sx / 2.0 - 0.003 && (ty - cy).abs() < sy / 2.0 - 0.003
            };
            let on_face = match k {
                0 => inside(0.0, 0.0, p.table.depth_x_m, p.table.width_y_m),
                2 => inside(
                    p.platform.offset_xy_m[0],
                    p.platform.offset_xy_m[1],
                    p.platform.depth_x_m,
                    p.platform.width_y_m,
                ),
                _ => true,
            };
            if !on_face {
                continue;
            }
            let depth = f64::from(frame.depth_m[i]);
            let rel = (depth - t).abs() / t;
            worst = worst.max(rel);
            assert!(rel < 1e-5, "pixel ({u}, {v}) label {}: depth {depth} vs analytic {t}", frame.labels[i]);
            checked[k] += 1;
        }
    }
    assert!(checked.iter().all(|&n| n > 1000), "too few pixels checked: {checked:?}");
    println!("table/floor/platform pixels checked {checked:?}, worst relative error {worst:.2e}");
}

#[test]
fn noise_off_depth_matches_the_drawer_front_face() {
    let scene = Scene::default_busy_box();
    let cam = common::camera(NoiseModel::off());
    let frame = common::render(&scene, NoiseModel::off(), 0);
    let d = &scene.params().drawer;
    let drawer = scene.mechanism("drawer").expect("drawer");
    let front = common::label(&scene, Some("drawer"), "front");
    let [cx, cy, cz] = d.cabinet_size_m;
    // Outer face of the front panel, in the moving frame: x = -cx/2 - thickness, normal -x.
    let base_from_moving = drawer.base_from_moving();
    let n = base_from_moving.rotation * -Vector3::x();
    let face_point = base_from_moving * Point3::new(-cx / 2.0 - d.front_thickness_m, 0.0, cz / 2.0);
    let moving_from_base = base_from_moving.inverse();
    let mut checked = 0;
    for v in 0..frame.height {
        for u in 0..frame.width {
            let i = (v * frame.width + u) as usize;
            if frame.labels[i] != front {
                continue;
            }
            let Some(t) = plane_depth(&cam, u, v, &n, n.dot(&face_point.coords)) else { continue };
            let (o, dir) = common::pixel_ray(&cam, u, v);
            let local = moving_from_base * (o + dir * t);
            // Inside the face, clear of its border (a pixel there may see the panel's rim).
            if local.y.abs() > (cy - 0.03) / 2.0 - 0.003 || (local.z - cz / 2.0).abs() > (cz - 0.03) / 2.0 - 0.003 {
                continue;
            }
            let depth = f64::from(frame.depth_m[i]);
            assert!((depth - t).abs() / t < 1e-5, "pixel ({u}, {v}): depth {depth} vs analytic {t}");
            checked += 1;
        }
    }
    assert!(checked > 500, "only {checked} drawer front pixels checked");
}

/// Platform pixels near 1 m: residual spread against the model's own prediction, which
/// includes the disparity and millimetre quantisation variance (step^2 / 12 each).
#[test]
fn kinect_noise_spread_matches_the_model() {
    let scene = Scene::default_busy_box();
    let noise = NoiseModel { edge_band_px: 0, grazing_start_rad: 1.6, grazing_end_rad: 1.6, ..NoiseModel::kinect() };
    let cam = common::camera(noise.clone());
    let truth = common::render(&scene, NoiseModel::off(), 0);
    let noisy = common::render(&scene, noise.clone(), 5);
    let platform = common::label(&scene, None, "platform");
    let fx = cam.intrinsics.fx;
    let (mut sum, mut sum2, mut expected_var, mut n) = (0.0, 0.0, 0.0, 0usize);
    for v in 0..truth.height {
        for u in 0..truth.width {
            let i = (v * truth.width + u) as usize;
            let z = f64::from(truth.depth_m[i]);
            if truth.labels[i] != platform || !(0.9..=1.1).contains(&z) || noisy.depth_m[i].is_nan() {
                continue;
            }
            let (_, d) = common::pixel_ray(&cam, u, v);
            let theta = (d.z.abs() / d.norm()).acos(); // platform normal = base +z
            let r = f64::from(noisy.depth_m[i]) - z;
            sum += r;
            sum2 += r * r;
            let step = noise.depth_step_m(z, fx);
            expected_var += noise.depth_sigma_m(z, theta).powi(2) + step * step / 12.0 + 1e-6 / 12.0;
            n += 1;
        }
    }
    assert!(n > 5000, "only {n} platform pixels near 1 m");
    let nf = n as f64;
    let mean = sum / nf;
    let std = (sum2 / nf - mean * mean).sqrt();
    let expected = (expected_var / nf).sqrt();
    println!("{n} pixels: residual mean {:.3} mm, std {:.3} mm, model {:.3} mm", mean * 1e3, std * 1e3, expected * 1e3);
    assert!((std / expected - 1.0).abs() < 0.25, "std {std} vs model {expected}");
    assert!(mean.abs() < 0.3e-3, "biased by {mean} m");
}

#[test]
fn quantised_depth_uses_the_canonical_millimetre_conversion() {
    let scene = Scene::default_busy_box();
    let frame = common::render(&scene, NoiseModel::kinect(), 3);
    let mut n = 0;
    for &d in frame.depth_m.iter().filter(|d| !d.is_nan()) {
        let mm = (f64::from(d) * 1000.0).round() as i64;
        assert_eq!(d.to_bits(), ((mm as f64 / 1000.0) as f32).to_bits(), "{d} is not a whole millimetre");
        n += 1;
    }
    assert!(n > 200_000);
}

#[test]
fn far_pixels_are_missing_and_the_missing_fraction_is_realistic() {
    let scene = Scene::default_busy_box();
    let truth = common::render(&scene, NoiseModel::off(), 0);
    let kinect = common::render(&scene, NoiseModel::kinect(), 0);
    let far: Vec<usize> = (0..truth.depth_m.len()).filter(|&i| truth.depth_m[i] > 4.0).collect();
    assert!(far.len() > 1000, "the default view should see beyond 4 m (the wall)");
    assert!(far.iter().all(|&i| kinect.depth_m[i].is_nan()), "a pixel beyond max range has depth");
    let missing = kinect.missing_depth_fraction();
    println!(
        "missing depth in the default frame: {:.1}% ({:.1}% beyond range)",
        100.0 * missing,
        100.0 * far.len() as f64 / truth.depth_m.len() as f64
    );
    assert!((0.01..=0.25).contains(&missing), "missing fraction {missing}");

    // Ranges are parameters: a 1 m minimum range drops everything nearer.
    let near_cut = NoiseModel { min_range_m: 1.0, ..NoiseModel::kinect() };
    let f = common::render(&scene, near_cut, 0);
    let near = (0..truth.depth_m.len()).filter(|&i| truth.depth_m[i] < 1.0).count();
    assert!(near > 10_000);
    assert!((0..truth.depth_m.len()).filter(|&i| truth.depth_m[i] < 1.0).all(|i| f.depth_m[i].is_nan()));
}

#[test]
fn every_dropout_effect_switches_off() {
    let scene = Scene::default_busy_box();
    let truth = common::render(&scene, NoiseModel::off(), 0);
    let beyond = truth.depth_m.iter().filter(|&&d| !(0.5..=4.0).contains(&d)).count();
    let base = NoiseModel {
        grazing_start_rad: 1.6,
        grazing_end_rad: 1.6,
        projector_shadows: false,
        edge_band_px: 0,
        ..NoiseModel::kinect()
    };
    let f = common::render(&scene, base.clone(), 0);
    let missing = f.depth_m.iter().filter(|d| d.is_nan()).count();
    assert_eq!(missing, beyond, "only the range limits should drop pixels");
    // Each effect on its own adds dropouts.
    for (name, model) in [
        (
            "grazing",
            NoiseModel {
                grazing_start_rad: NoiseModel::kinect().grazing_start_rad,
                grazing_end_rad: NoiseModel::kinect().grazing_end_rad,
                ..base.clone()
            },
        ),
        ("shadows", NoiseModel { projector_shadows: true, ..base.clone() }),
        ("edges", NoiseModel { edge_band_px: 1, ..base.clone() }),
    ] {
        let n = common::render(&scene, model, 0).depth_m.iter().filter(|d| d.is_nan()).count();
        println!("{name}: +{} missing pixels", n - missing);
        assert!(n > missing + 500, "{name} adds only {} dropouts", n - missing);
    }
}

/// With the projector on the camera's right (+x), the shadow band lies left of near edges:
/// right of every run of shadowed pixels is the nearer (occluding) surface. Mirrored for a
/// projector on the left.
#[test]
fn projector_shadows_fall_on_the_far_side_of_near_edges() {
    let scene = Scene::default_busy_box();
    let truth = common::render(&scene, NoiseModel::off(), 0);
    for baseline_m in [0.075, -0.075] {
        let model = NoiseModel { projector_shadows: true, baseline_m, ..NoiseModel::off() };
        let f = common::render(&scene, model, 0);
        let w = f.width as usize;
        let (mut right_nearer, mut runs, mut shadowed) = (0, 0, 0);
        for row in 0..f.height as usize {
            let z = &truth.depth_m[row * w..(row + 1) * w];
            let d = &f.depth_m[row * w..(row + 1) * w];
            let mut u = 0;
            while u < w {
                if !d[u].is_nan() {
                    u += 1;
                    continue;
                }
                let start = u;
                while u < w && d[u].is_nan() {
                    u += 1;
                }
                shadowed += u - start;
                if start == 0 || u == w {
                    continue;
                }
                runs += 1;
                if z[u] < z[start - 1] {
                    right_nearer += 1;
                }
            }
        }
        let frac = f64::from(right_nearer) / f64::from(runs);
        println!(
            "baseline {baseline_m}: {shadowed} shadowed pixels in {runs} runs, occluder on the right in {:.1}%",
            100.0 * frac
        );
        assert!(shadowed > 1000 && runs > 100);
        if baseline_m > 0.0 {
            assert!(frac > 0.9, "shadows should lie left of occluders");
        } else {
            assert!(frac < 0.1, "shadows should lie right of occluders");
        }
    }
}
