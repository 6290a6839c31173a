//! Selection and segment suggestions: rectangle semantics on synthetic clouds, and accuracy
//! on the simulated busy box, on every backend.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use surrogate_compute::normals::NormalParams;
use surrogate_compute::{Cloud, CloudPoint, DepthImage, Intrinsics, Kernels, Plane};
use surrogate_perception::segmentation::{
    PixelRect, SegmentationError, SelectOp, Selection, SuggestParams, Suggestion, SuggestionCursor, ViewCamera,
    normals_for_selection, suggest_segments,
};
use surrogate_sim::{MechanismKind, RenderedFrame, Renderer, Scene, VirtualKinect};

// ---------------------------------------------------------------- backends

mod common;
use common::{busy_box_at_random_joints, cpu, gpu, graspable_labels, rough_selection};

/// How big a case is per backend: lavapipe on a 2-core CI machine is slow.
#[derive(Clone, Copy)]
enum Size {
    Full,
    Small,
}

fn size_of(k: &dyn Kernels) -> Size {
    match k.info().kind {
        surrogate_compute::BackendKind::Cpu => Size::Full,
        surrogate_compute::BackendKind::Gpu => Size::Small,
    }
}

// ---------------------------------------------------------------- synthetic clouds

const K_SMALL: Intrinsics = Intrinsics { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 31.5, cy: 23.5 };

/// An organised cloud on `k`'s grid whose pixel (u, v) lies at depth `z(u, v)` on its ray.
fn synthetic_cloud(k: &Intrinsics, z: impl Fn(u32, u32) -> f32) -> Cloud {
    let mut points = Vec::with_capacity(k.pixel_count());
    for v in 0..k.height {
        for u in 0..k.width {
            let d = z(u, v);
            let x = (u as f64 - k.cx) / k.fx * d as f64;
            let y = (v as f64 - k.cy) / k.fy * d as f64;
            points.push([x as f32, y as f32, d]);
        }
    }
    Cloud { width: k.width, height: k.height, points }
}

/// The rectangle covering pixels u0..=u1, v0..=v1.
fn px_rect(u0: u32, v0: u32, u1: u32, v1: u32) -> PixelRect {
    PixelRect { u_min: u0 as f64 - 0.5, v_min: v0 as f64 - 0.5, u_max: u1 as f64 + 0.5, v_max: v1 as f64 + 0.5 }
}

fn pixels_in(k: &Intrinsics, u0: u32, v0: u32, u1: u32, v1: u32) -> Vec<u32> {
    (v0..=v1).flat_map(|v| (u0..=u1).map(move |u| v * k.width + u)).collect()
}

#[test]
fn rectangle_operations_add_intersect_remove_clear() {
    let k = K_SMALL;
    // A hole without depth inside the first rectangle: never selected.
    let mut cloud = synthetic_cloud(&k, |u, v| 1.0 + 0.01 * (u + v) as f32);
    let hole = 12 * k.width + 12;
    cloud.points[hole as usize] = [f32::NAN; 3];
    let view = ViewCamera::sensor(k);
    let mut sel = Selection::for_cloud(&cloud);
    assert!(sel.is_empty());

    sel.apply(SelectOp::Add, &px_rect(10, 10, 19, 19), &view, &cloud).expect("add");
    let mut want: Vec<u32> = pixels_in(&k, 10, 10, 19, 19).into_iter().filter(|&i| i != hole).collect();
    assert_eq!(sel.indices(), want);
    assert_eq!(sel.len(), 99);

    sel.apply(SelectOp::Add, &px_rect(15, 15, 24, 24), &view, &cloud).expect("add");
    want.extend(pixels_in(&k, 15, 15, 24, 24));
    want.sort_unstable();
    want.dedup();
    assert_eq!(sel.indices(), want, "add is the union");

    sel.apply(SelectOp::Intersect, &px_rect(12, 12, 21, 21), &view, &cloud).expect("intersect");
    let inter: Vec<u32> = want.iter().copied().filter(|i| pixels_in(&k, 12, 12, 21, 21).contains(i)).collect();
    assert_eq!(sel.indices(), inter, "intersect keeps what is in both");

    sel.apply(SelectOp::Remove, &px_rect(0, 0, 63, 15), &view, &cloud).expect("remove");
    let rest: Vec<u32> = inter.iter().copied().filter(|&i| i / k.width > 15).collect();
    assert_eq!(sel.indices(), rest, "remove drops what is inside");
    assert_eq!(sel.mask().iter().filter(|&&m| m).count(), rest.len());

    // A rectangle reaching past the image selects up to the image edge only.
    sel.apply(SelectOp::Add, &PixelRect { u_min: 60.2, v_min: -50.0, u_max: 500.0, v_max: 1.4 }, &view, &cloud)
        .expect("add past the edge");
    assert!(sel.contains(63) && sel.contains(k.width + 61) && !sel.contains(k.width + 60));
    assert!(!sel.contains(2 * k.width + 61));

    sel.apply(SelectOp::Clear, &px_rect(0, 0, 1, 1), &view, &cloud).expect("clear");
    assert!(sel.is_empty() && sel.indices().is_empty());
}

#[test]
fn another_view_selects_what_the_equivalent_sensor_rectangle_does() {
    let k = K_SMALL;
    let cloud = synthetic_cloud(&k, |u, v| 0.8 + 0.3 * ((u as f32 * 0.3).sin() + (v as f32 * 0.2).cos()).abs());
    let mut by_sensor = Selection::for_cloud(&cloud);
    by_sensor.apply(SelectOp::Add, &px_rect(8, 5, 30, 40), &ViewCamera::sensor(k), &cloud).expect("sensor");

    // A view rolled 180 degrees about the optical axis at twice the resolution: pixel (u, v)
    // of the sensor is pixel (2 (63 - u) + 0.5, 2 (47 - v) + 0.5) there.
    let k2 = Intrinsics { width: 128, height: 96, fx: 100.0, fy: 100.0, cx: 64.0, cy: 48.0 };
    let view_from_cloud = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    let view = ViewCamera { intrinsics: k2, view_from_cloud };
    let map_u = |u: f64| 2.0 * (2.0 * k.cx - u) + (k2.cx - 2.0 * k.cx);
    let map_v = |v: f64| 2.0 * (2.0 * k.cy - v) + (k2.cy - 2.0 * k.cy);
    let r = px_rect(8, 5, 30, 40);
    let rect = PixelRect { u_min: map_u(r.u_max), u_max: map_u(r.u_min), v_min: map_v(r.v_max), v_max: map_v(r.v_min) };
    let mut by_view = Selection::for_cloud(&cloud);
    by_view.apply(SelectOp::Add, &rect, &view, &cloud).expect("view");
    assert_eq!(by_view.indices(), by_sensor.indices());
    assert_eq!(by_view.len(), 23 * 36);

    // A view translated forward through the cloud: the mirrored projection of the points
    // now behind it would land in the rectangle, but they are never selected.
    let ahead = ViewCamera {
        intrinsics: k,
        view_from_cloud: Isometry3::from_parts(Translation3::new(0.0, 0.0, -1.0), UnitQuaternion::identity()),
    };
    let pts = vec![[0.2, 0.2, 2.0], [-0.2, -0.2, 0.0], [0.2, 0.2, 1.0 - 1e-3], [0.2, 0.2, 3.0]];
    let small = Cloud { width: 2, height: 2, points: pts };
    let mut sel = Selection::for_cloud(&small);
    // (0.2, 0.2, 1) in the view frame is pixel (41.5, 33.5); the point behind at view
    // z = -1 projects naively onto the same pixel.
    sel.apply(SelectOp::Add, &PixelRect { u_min: 40.0, v_min: 32.0, u_max: 43.0, v_max: 35.0 }, &ahead, &small)
        .expect("ahead");
    assert_eq!(sel.indices(), vec![0], "only the point in front of the view camera");
}

fn field_of<T: std::fmt::Debug>(r: Result<T, SegmentationError>) -> &'static str {
    r.expect_err("should be rejected").field().expect("error names a field")
}

#[test]
fn invalid_rectangles_views_and_clouds_name_the_field() {
    let k = K_SMALL;
    let cloud = synthetic_cloud(&k, |_, _| 1.0);
    let view = ViewCamera::sensor(k);
    let mut sel = Selection::for_cloud(&cloud);
    let ok = px_rect(1, 1, 5, 5);
    let bad_rects = [
        (PixelRect { u_min: f64::NAN, ..ok }, "rect.u_min"),
        (PixelRect { v_max: f64::INFINITY, ..ok }, "rect.v_max"),
        (PixelRect { u_min: 5.0, u_max: 5.0, ..ok }, "rect.u_max"),
        (PixelRect { v_min: 9.0, v_max: 2.0, ..ok }, "rect.v_max"),
    ];
    for (rect, field) in bad_rects {
        assert_eq!(field_of(sel.apply(SelectOp::Add, &rect, &view, &cloud)), field, "{rect:?}");
    }
    for bad in [Intrinsics { fx: 0.0, ..k }, Intrinsics { cy: f64::NAN, ..k }, Intrinsics { width: 0, ..k }] {
        let v = ViewCamera { intrinsics: bad, ..view };
        assert_eq!(field_of(sel.apply(SelectOp::Add, &ok, &v, &cloud)), "view.intrinsics");
    }
    let mut nan_pose = view;
    nan_pose.view_from_cloud.translation.vector.x = f64::NAN;
    assert_eq!(field_of(sel.apply(SelectOp::Intersect, &ok, &nan_pose, &cloud)), "view.view_from_cloud");
    let other = synthetic_cloud(&Intrinsics { width: 32, ..k }, |_, _| 1.0);
    assert_eq!(field_of(sel.apply(SelectOp::Add, &ok, &view, &other)), "cloud");
    assert_eq!(field_of(sel.apply(SelectOp::Clear, &PixelRect { u_max: 0.0, ..ok }, &view, &cloud)), "rect.u_max");
    assert!(sel.is_empty(), "a rejected operation changes nothing");

    // Suggestions: empty selection, mismatched normals, bad parameters.
    let normals = cpu().normals_organized(&cloud, &NormalParams::default()).expect("normals");
    let p = SuggestParams::default();
    assert_eq!(field_of(suggest_segments(cpu(), &cloud, &normals, None, &sel, &p)), "selection");
    sel.apply(SelectOp::Add, &ok, &view, &cloud).expect("add");
    assert_eq!(field_of(suggest_segments(cpu(), &cloud, &normals[1..], None, &sel, &p)), "normals");
    for (bad, field) in [
        (SuggestParams { distance_threshold_m: 0.0, ..p }, "distance_threshold_m"),
        (SuggestParams { hypotheses: 0, ..p }, "hypotheses"),
        (SuggestParams { normal_max_angle_rad: f64::NAN, ..p }, "normal_max_angle_rad"),
        (SuggestParams { cluster_gap_px: 0, ..p }, "cluster_gap_px"),
        (SuggestParams { min_cluster_points: 1, ..p }, "min_cluster_points"),
        (SuggestParams { colour_max_angle_rad: -0.1, ..p }, "colour_max_angle_rad"),
        (SuggestParams { absorb_slab_m: f32::NAN, ..p }, "absorb_slab_m"),
    ] {
        assert_eq!(field_of(suggest_segments(cpu(), &cloud, &normals, None, &sel, &bad)), field);
    }
    // A nearly-empty selection gives no suggestion, not an error.
    let s = suggest_segments(cpu(), &cloud, &normals, None, &sel, &p).expect("small selection");
    assert!(s.is_empty(), "25 points are below min_cluster_points");
}

fn fake_suggestion(rank: usize) -> Suggestion {
    Suggestion {
        rank,
        indices: vec![rank as u32],
        plane: Plane { normal: [0.0, 0.0, -1.0], d: 1.0 },
        score: 1.0 / (rank + 1) as f64,
        centroid_m: [0.0, 0.0, 1.0],
        diameter_m: 0.0,
        rms_m: 0.0,
        normal_consistency: 1.0,
        border_fraction: 0.0,
        center_offset: 0.0,
    }
}

#[test]
fn cursor_next_and_previous_wrap() {
    let mut c = SuggestionCursor::new((0..3).map(fake_suggestion).collect());
    assert_eq!(c.current().map(|s| s.rank), Some(0));
    assert_eq!(c.next().map(|s| s.rank), Some(1));
    assert_eq!(c.next().map(|s| s.rank), Some(2));
    assert_eq!(c.next().map(|s| s.rank), Some(0), "next wraps to the best");
    assert_eq!(c.previous().map(|s| s.rank), Some(2), "previous wraps to the last");
    assert_eq!(c.previous().map(|s| s.rank), Some(1));
    let mut empty = SuggestionCursor::new(Vec::new());
    assert!(empty.next().is_none() && empty.previous().is_none() && empty.current().is_none());
}

#[test]
fn two_planes_in_one_selection_come_back_as_two_ranked_suggestions() {
    // A 40x30 px panel 0.2 m in front of a wall filling the rest of the rectangle, pixels
    // 5 mm apart on the wall (well within the cluster distance).
    let k = Intrinsics { fx: 200.0, fy: 200.0, ..K_SMALL };
    let panel = |u: u32, v: u32| (12..52).contains(&u) && (9..39).contains(&v);
    let cloud = synthetic_cloud(&k, |u, v| if panel(u, v) { 0.8 } else { 1.0 });
    let normals = cpu().normals_organized(&cloud, &NormalParams::default()).expect("normals");
    let mut sel = Selection::for_cloud(&cloud);
    sel.apply(SelectOp::Add, &px_rect(2, 2, 61, 45), &ViewCamera::sensor(k), &cloud).expect("add");
    let params = SuggestParams { min_cluster_points: 20, ..SuggestParams::default() };
    let s = suggest_segments(cpu(), &cloud, &normals, None, &sel, &params).expect("suggest");
    assert!(s.len() >= 2, "{} suggestions", s.len());
    let truth: Vec<u32> = (0..cloud.len() as u32).filter(|&i| panel(i % k.width, i / k.width)).collect();
    assert_eq!(iou(&s[0].indices, &truth), 1.0, "the panel ranks first, exactly");
    assert!(s[0].score > s[1].score && s[1].border_fraction > 0.5, "the wall behind is cut by the rectangle");
    assert!((s[0].plane.d - 0.8).abs() < 1e-4 && s[0].rms_m < 1e-4);
    assert!((s[0].diameter_m - 0.8 * (39f64.powi(2) + 29f64.powi(2)).sqrt() / 200.0).abs() < 0.003);
}

#[test]
fn one_plane_of_two_colours_comes_back_as_two_parts() {
    // A flat wall whose left half is green and right half is brown: one plane, two parts
    // (a drawer front flush with its cabinet). Shading of each half by 0.5 in a band must
    // not split it: shading scales a colour, the test compares hue.
    let k = Intrinsics { fx: 200.0, fy: 200.0, ..K_SMALL };
    let cloud = synthetic_cloud(&k, |_, _| 1.0);
    let normals = cpu().normals_organized(&cloud, &NormalParams::default()).expect("normals");
    let mut rgb = Vec::with_capacity(3 * cloud.len());
    let mut rng = Pcg64::seed_from_u64(5);
    for v in 0..k.height {
        for u in 0..k.width {
            let base = if u < 32 { [120.0, 160.0, 90.0] } else { [205.0, 180.0, 135.0] };
            let shade = if (20..28).contains(&v) { 0.5 } else { 1.0 };
            for c in base {
                let noisy: f64 = c * shade + rng.random_range(-3.0..3.0);
                rgb.push(noisy.round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    let mut sel = Selection::for_cloud(&cloud);
    sel.apply(SelectOp::Add, &px_rect(0, 0, 63, 47), &ViewCamera::sensor(k), &cloud).expect("add");
    let params = SuggestParams { min_cluster_points: 20, ..SuggestParams::default() };
    let left: Vec<u32> = (0..cloud.len() as u32).filter(|&i| i % k.width < 32).collect();
    let right: Vec<u32> = (0..cloud.len() as u32).filter(|&i| i % k.width >= 32).collect();
    let s = suggest_segments(cpu(), &cloud, &normals, Some(&rgb), &sel, &params).expect("suggest");
    assert_eq!(s.len(), 2, "two parts: {:?}", s.iter().map(|s| s.indices.len()).collect::<Vec<_>>());
    let best = |truth: &[u32]| s.iter().map(|x| iou(&x.indices, truth)).fold(0.0, f64::max);
    assert!(best(&left) == 1.0 && best(&right) == 1.0, "{} {}", best(&left), best(&right));
    // Without colour, or with the test off, it is one plane and one part.
    let s = suggest_segments(cpu(), &cloud, &normals, None, &sel, &params).expect("suggest");
    assert_eq!(s.len(), 1);
    let off = SuggestParams { colour_max_angle_rad: 0.0, ..params };
    let s = suggest_segments(cpu(), &cloud, &normals, Some(&rgb), &sel, &off).expect("suggest");
    assert_eq!(s.len(), 1);
    // A colour buffer of the wrong size is rejected, naming it.
    assert_eq!(field_of(suggest_segments(cpu(), &cloud, &normals, Some(&rgb[3..]), &sel, &params)), "rgb");
}

#[test]
fn a_wheel_keeps_spokes_of_another_colour_and_a_flush_insert_stays_apart() {
    // A red ring (a wheel's rim) with a grey hub and four grey spokes, all at 1 m, in front
    // of a wall at 1.3 m: the colour split parts hub and spokes from the rim, and being
    // enclosed by it and touching it only at the spokes' ends they join it again.
    let k = Intrinsics { width: 96, height: 96, fx: 200.0, fy: 200.0, cx: 47.5, cy: 47.5 };
    let (c, r_in, r_out, r_hub, half_spoke) = (47.5f64, 30.0, 40.0, 8.0, 2.0);
    let at = |u: u32, v: u32| (u as f64 - c, v as f64 - c);
    let ring = |u, v| {
        let (x, y): (f64, f64) = at(u, v);
        (r_in..=r_out).contains(&x.hypot(y))
    };
    let hub_or_spoke = |u, v| {
        let (x, y): (f64, f64) = at(u, v);
        let r = x.hypot(y);
        r < r_hub || (r < r_in && (x.abs() <= half_spoke || y.abs() <= half_spoke))
    };
    let cloud = synthetic_cloud(&k, |u, v| if ring(u, v) || hub_or_spoke(u, v) { 1.0 } else { 1.3 });
    let normals = cpu().normals_organized(&cloud, &NormalParams::default()).expect("normals");
    let mut rng = Pcg64::seed_from_u64(9);
    let mut paint = |colour: &dyn Fn(u32, u32) -> [f64; 3]| -> Vec<u8> {
        let mut rgb = Vec::with_capacity(3 * cloud.len());
        for v in 0..k.height {
            for u in 0..k.width {
                for ch in colour(u, v) {
                    rgb.push((ch + rng.random_range(-3.0..3.0)).round().clamp(0.0, 255.0) as u8);
                }
            }
        }
        rgb
    };
    let wheel_rgb = paint(&|u, v| {
        if ring(u, v) {
            [170.0, 30.0, 30.0]
        } else if hub_or_spoke(u, v) {
            [150.0, 150.0, 150.0]
        } else {
            [90.0, 70.0, 50.0]
        }
    });
    let wheel: Vec<u32> = (0..cloud.len() as u32)
        .filter(|&i| ring(i % k.width, i / k.width) || hub_or_spoke(i % k.width, i / k.width))
        .collect();
    let mut sel = Selection::for_cloud(&cloud);
    sel.apply(SelectOp::Add, &px_rect(0, 0, 95, 95), &ViewCamera::sensor(k), &cloud).expect("add");
    let params = SuggestParams { min_cluster_points: 20, ..SuggestParams::default() };
    let s = suggest_segments(cpu(), &cloud, &normals, Some(&wheel_rgb), &sel, &params).expect("suggest");
    let best = |s: &[Suggestion], truth: &[u32]| s.iter().map(|x| iou(&x.indices, truth)).fold(0.0, f64::max);
    assert!(best(&s, &wheel) > 0.97, "the whole wheel is one part: best IoU {:.3}", best(&s, &wheel));
    // Switched off, the rim comes back without its hub and spokes.
    let off = SuggestParams { merge_enclosed: false, ..params };
    let s_off = suggest_segments(cpu(), &cloud, &normals, Some(&wheel_rgb), &sel, &off).expect("suggest");
    assert!(best(&s_off, &wheel) < 0.8, "without the merge: best IoU {:.3}", best(&s_off, &wheel));

    // A flat panel at 1 m with a green insert flush in its middle (a drawer front in its
    // cabinet): enclosed too, but bordered by the panel all round, so it stays a part.
    let flat = synthetic_cloud(&k, |_, _| 1.0);
    let flat_normals = cpu().normals_organized(&flat, &NormalParams::default()).expect("normals");
    let insert_at = |u: u32, v: u32| (30..66).contains(&u) && (34..62).contains(&v);
    let panel_rgb = paint(&|u, v| if insert_at(u, v) { [120.0, 160.0, 90.0] } else { [205.0, 180.0, 135.0] });
    let insert: Vec<u32> = (0..flat.len() as u32).filter(|&i| insert_at(i % k.width, i / k.width)).collect();
    let mut sel = Selection::for_cloud(&flat);
    sel.apply(SelectOp::Add, &px_rect(0, 0, 95, 95), &ViewCamera::sensor(k), &flat).expect("add");
    let s = suggest_segments(cpu(), &flat, &flat_normals, Some(&panel_rgb), &sel, &params).expect("suggest");
    assert!(best(&s, &insert) > 0.97, "the insert is a part of its own: best IoU {:.3}", best(&s, &insert));
}

// ---------------------------------------------------------------- the simulated busy box

fn iou(a: &[u32], b: &[u32]) -> f64 {
    let sa: std::collections::HashSet<u32> = a.iter().copied().collect();
    let inter = b.iter().filter(|i| sa.contains(i)).count();
    let union = a.len() + b.len() - inter;
    if union == 0 { 0.0 } else { inter as f64 / union as f64 }
}

struct SimFrame {
    scene: Scene,
    frame: RenderedFrame,
    camera: VirtualKinect,
    cloud: Cloud,
    normals: Vec<CloudPoint>,
}

/// Layout `layout` (0 = the default busy box) with every joint at a random value.
fn sim_frame(k: &dyn Kernels, layout: u64) -> SimFrame {
    render(k, busy_box_at_random_joints(layout, 1000 + layout), VirtualKinect::default_pr2(), 7 + layout)
}

/// The tasks layout at its start values, seen from the stance the tasks use (what the demo
/// and the GUI show).
fn tasks_frame(k: &dyn Kernels) -> SimFrame {
    let scene = Scene::busy_box(&surrogate_sim::BusyBoxParams::right_arm_reach()).expect("tasks layout");
    let pr2 = VirtualKinect::default_pr2();
    let camera = VirtualKinect::pr2_head(surrogate_sim::HeadPose::RIGHT_ARM_REACH, pr2.intrinsics, pr2.noise)
        .expect("tasks stance");
    render(k, scene, camera, 7)
}

fn render(k: &dyn Kernels, scene: Scene, camera: VirtualKinect, seed: u64) -> SimFrame {
    let frame = Renderer::new(camera.clone()).render(&scene, 0, 0.0, seed);
    let depth = DepthImage { width: frame.width, height: frame.height, depth_m: frame.depth_m.clone() };
    let cloud = k.unproject(&depth, &Intrinsics::KINECT_640X480).expect("unproject");
    let normals = k.normals_organized(&cloud, &NormalParams::default()).expect("normals");
    SimFrame { scene, frame, camera, cloud, normals }
}

/// The true surface point and normal (base frame) at each of `pixels`, by casting its ray.
fn true_hits(f: &SimFrame, pixels: &[u32]) -> Vec<Option<(Vector3<f64>, Vector3<f64>)>> {
    let k = &f.camera.intrinsics;
    let base_from_camera = &f.camera.base_from_camera;
    let origin = nalgebra::Point3::from(base_from_camera.translation.vector);
    pixels
        .iter()
        .map(|&i| {
            let (u, v) = ((i % k.width) as f64, (i / k.width) as f64);
            let ray = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            let hit = f.scene.cast_ray(&origin, &(base_from_camera.rotation * ray))?;
            (hit.label == f.frame.labels[i as usize]).then_some((hit.point_in_base.coords, hit.normal_in_base))
        })
        .collect()
}

/// Splits pixels into flat faces (true normals within 10 degrees), largest first; each face
/// with its normal and plane offset (base frame) and every hit of `pixels`.
#[expect(clippy::type_complexity, reason = "a test helper's tuple of faces and hits")]
fn faces_with_planes(f: &SimFrame, pixels: &[u32]) -> (Vec<(Vector3<f64>, f64, Vec<u32>)>, Vec<(u32, Vector3<f64>)>) {
    let hits = true_hits(f, pixels);
    let mut reps: Vec<(Vector3<f64>, f64, Vec<u32>)> = Vec::new();
    let mut points = Vec::new();
    for (&i, h) in pixels.iter().zip(hits) {
        let Some((p, n)) = h else { continue };
        points.push((i, p));
        match reps.iter_mut().find(|r| r.0.dot(&n) > 10f64.to_radians().cos()) {
            Some(r) => {
                r.1 += r.0.dot(&p);
                r.2.push(i)
            }
            None => reps.push((n, n.dot(&p), vec![i])),
        }
    }
    for r in &mut reps {
        r.1 /= r.2.len() as f64;
    }
    reps.sort_by_key(|r| std::cmp::Reverse(r.2.len()));
    (reps, points)
}

fn faces(f: &SimFrame, pixels: &[u32]) -> Vec<Vec<u32>> {
    faces_with_planes(f, pixels).0.into_iter().map(|r| r.2).collect()
}

/// A cuboid part's pixels within this distance of its largest face's plane are that face's
/// slab: all of a plate thinner than this (its edges belong to it), one face of a box.
const SLAB_M: f64 = 0.015;

fn label_pixels(f: &SimFrame, labels: &[u16]) -> Vec<u32> {
    (0..f.frame.labels.len() as u32)
        .filter(|&i| labels.contains(&f.frame.labels[i as usize]) && f.cloud.points[i as usize][2].is_finite())
        .collect()
}

/// The truth set of a mechanism: the pixels with depth of its `planar_graspable` parts;
/// for the wheels (rim, spokes and hub together make the face one grasps) all of them, for
/// the other mechanisms (a cuboid: flap, lever handle, drawer front, soda box, faucet
/// handle) the slab of its largest visible face: the pixels whose true surface point lies
/// within `SLAB_M` of that face's plane. For a plate (flap, handles, drawer front: 6-15 mm
/// thick) that is the whole visible plate, edges included; for the soda box one side, as
/// one plane is one face of a box.
fn truth_set(f: &SimFrame, mechanism: &str, kind: MechanismKind) -> Vec<u32> {
    let pixels = label_pixels(f, &graspable_labels(&f.scene, mechanism));
    match kind {
        MechanismKind::ValveWheel | MechanismKind::SteeringWheel => pixels,
        _ => {
            let (faces, hits) = faces_with_planes(f, &pixels);
            let Some((n, offset, _)) = faces.into_iter().next() else { return Vec::new() };
            hits.into_iter().filter(|(_, p)| (n.dot(p) - offset).abs() <= SLAB_M).map(|(i, _)| i).collect()
        }
    }
}

/// Cases with fewer truth pixels are skipped (an occluded or edge-on part is nothing to
/// select): counted and printed.
const MIN_TRUTH_PIXELS: usize = 150;

fn busy_box_accuracy(k: &dyn Kernels, required_fraction: f64) {
    let layouts: Vec<u64> = match size_of(k) {
        Size::Full => (0..12).collect(),
        Size::Small => vec![0, 5],
    };
    let mut by_kind: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut skipped = 0;
    for &layout in &layouts {
        let f = sim_frame(k, layout);
        for m in &f.scene.mechanisms {
            let truth = truth_set(&f, &m.name, m.kind);
            if truth.len() < MIN_TRUTH_PIXELS {
                skipped += 1;
                continue;
            }
            let sel = rough_selection(&f.cloud, &truth);
            let mut params = SuggestParams { seed: layout, ..SuggestParams::default() };
            if std::env::var("SEG_NO_ABSORB").is_ok() {
                params.absorb_slab_m = 0.0;
            }
            if std::env::var("SEG_NO_SPLIT").is_ok() {
                params.split_by_colour = false;
            }
            if std::env::var("SEG_NO_ENCLOSED").is_ok() {
                params.merge_enclosed = false;
            }
            if std::env::var("SEG_NO_BAND").is_ok() {
                params.edge_band_px = 0;
            }
            let s = suggest_segments(k, &f.cloud, &f.normals, Some(&f.frame.rgb), &sel, &params).expect("suggest");
            let best = s.first().map_or(0.0, |s| iou(&s.indices, &truth));
            // SEG_DEBUG=1 prints every case; SEG_DEBUG_DIR=DIR also writes a PPM per case
            // (green: right, red: missed, blue: extra).
            if std::env::var("SEG_DEBUG").is_ok() {
                let any = s.iter().map(|s| iou(&s.indices, &truth)).fold(0.0, f64::max);
                let first = s.first().map(|s| s.indices.clone()).unwrap_or_default();
                let set: std::collections::HashSet<u32> = truth.iter().copied().collect();
                let inter = first.iter().filter(|i| set.contains(i)).count();
                if let Ok(dir) = std::env::var("SEG_DEBUG_DIR") {
                    let set_s: std::collections::HashSet<u32> = first.iter().copied().collect();
                    let mut img = Vec::with_capacity(f.frame.rgb.len());
                    for i in 0..(f.cloud.width * f.cloud.height) {
                        let (t, g) = (set.contains(&i), set_s.contains(&i));
                        let c = &f.frame.rgb[3 * i as usize..3 * i as usize + 3];
                        img.extend_from_slice(&match (t, g) {
                            (true, true) => [0, 200, 0],
                            (true, false) => [255, 0, 0],
                            (false, true) => [0, 80, 255],
                            _ => [c[0] / 3, c[1] / 3, c[2] / 3],
                        });
                    }
                    let mut out = format!("P6\n{} {}\n255\n", f.cloud.width, f.cloud.height).into_bytes();
                    out.extend_from_slice(&img);
                    std::fs::write(format!("{dir}/{:?}_{layout}.ppm", m.kind), out).expect("write debug image");
                }
                println!(
                    "{:?} layout {layout}: truth {} best {} prec {:.2} rec {:.2} iou {best:.3} any {any:.3}",
                    m.kind,
                    truth.len(),
                    first.len(),
                    inter as f64 / first.len().max(1) as f64,
                    inter as f64 / truth.len() as f64
                );
            }
            by_kind.entry(format!("{:?}", m.kind)).or_default().push(best);
        }
    }
    let all: Vec<f64> = by_kind.values().flatten().copied().collect();
    let pass = all.iter().filter(|&&x| x >= 0.85).count();
    println!("backend {}: {} cases ({} skipped), {} with IoU >= 0.85", k.info().kind, all.len(), skipped, pass);
    for (kind, v) in &by_kind {
        let mut s = v.clone();
        s.sort_by(f64::total_cmp);
        let ok = s.iter().filter(|&&x| x >= 0.85).count();
        let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
        println!(
            "  {kind:14} n={:2} pass={:2} min={:.3} p10={:.3} median={:.3} max={:.3}",
            s.len(),
            ok,
            s[0],
            q(0.1),
            q(0.5),
            q(1.0)
        );
    }
    if let Size::Full = size_of(k) {
        assert!(all.len() >= 60, "only {} cases", all.len());
        assert_eq!(by_kind.len(), 7, "every mechanism kind is tested: {:?}", by_kind.keys());
    }
    assert!(pass as f64 >= required_fraction * all.len() as f64, "{pass} of {} cases reach IoU 0.85", all.len());
}

/// Two visible faces of the soda box never come back in one suggestion.
fn box_faces_never_merge(k: &dyn Kernels) {
    let layouts: &[u64] = match size_of(k) {
        Size::Full => &[0, 3, 8],
        Size::Small => &[0],
    };
    for &layout in layouts {
        let f = sim_frame(k, layout);
        let label = f.scene.label_id(Some("soda_box"), "box").expect("soda box label");
        let pixels = label_pixels(&f, &[label]);
        let faces: Vec<Vec<u32>> = faces(&f, &pixels).into_iter().filter(|f| f.len() >= 200).collect();
        assert!(faces.len() >= 2, "layout {layout}: the box shows {} faces of 200 px", faces.len());
        let sel = rough_selection(&f.cloud, &pixels);
        let s = suggest_segments(k, &f.cloud, &f.normals, Some(&f.frame.rgb), &sel, &SuggestParams::default())
            .expect("suggest");
        let cover = |sug: &Suggestion, face: &[u32]| {
            let set: std::collections::HashSet<u32> = sug.indices.iter().copied().collect();
            face.iter().filter(|i| set.contains(i)).count() as f64 / face.len() as f64
        };
        for sug in &s {
            let covered: Vec<f64> = faces.iter().map(|face| cover(sug, face)).collect();
            let big = covered.iter().filter(|&&c| c > 0.2).count();
            assert!(big <= 1, "layout {layout}: suggestion {} covers faces {covered:?}", sug.rank);
        }
        // And each face is found: the test fails if nothing comes back.
        for (fi, face) in faces.iter().enumerate() {
            let best = s.iter().map(|sug| cover(sug, face)).fold(0.0, f64::max);
            assert!(best > 0.7, "layout {layout}: face {fi} ({} px) best coverage {best:.2}", face.len());
        }
    }
}

/// The same seed gives the same suggestions.
fn suggestions_are_reproducible(k: &dyn Kernels) {
    let f = sim_frame(k, 0);
    let truth = truth_set(&f, "drawer", MechanismKind::Drawer);
    let sel = rough_selection(&f.cloud, &truth);
    let p = SuggestParams { seed: 11, ..SuggestParams::default() };
    let a = suggest_segments(k, &f.cloud, &f.normals, Some(&f.frame.rgb), &sel, &p).expect("a");
    let b = suggest_segments(k, &f.cloud, &f.normals, Some(&f.frame.rgb), &sel, &p).expect("b");
    assert!(!a.is_empty());
    assert_eq!(a, b);
}

/// Normals computed for the selection only equal the full frame's there, NaN elsewhere.
fn selection_normals_match_full_frame(k: &dyn Kernels) {
    let f = sim_frame(k, 0);
    let truth = truth_set(&f, "lever", MechanismKind::Lever);
    let mut sel = rough_selection(&f.cloud, &truth);
    // A second rectangle at the image corner: the crop reaches the border.
    sel.apply(SelectOp::Add, &px_rect(0, 0, 20, 10), &ViewCamera::sensor(Intrinsics::KINECT_640X480), &f.cloud)
        .expect("select");
    let roi = normals_for_selection(k, &f.cloud, &sel, &NormalParams::default()).expect("roi normals");
    assert_eq!(roi.len(), f.normals.len());
    let same = |a: &CloudPoint, b: &CloudPoint| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let mut checked = 0;
    for i in sel.indices() {
        assert!(same(&roi[i as usize], &f.normals[i as usize]), "pixel {i}");
        checked += usize::from(roi[i as usize][0].is_finite());
    }
    assert!(checked > 1000, "{checked} finite normals compared");
    let far = (f.cloud.height - 1) * f.cloud.width + f.cloud.width - 1;
    assert!(roi[far as usize][0].is_nan(), "outside the box stays NaN");
    let empty = Selection::for_cloud(&f.cloud);
    let none = normals_for_selection(k, &f.cloud, &empty, &NormalParams::default()).expect("empty");
    assert!(none.iter().all(|n| n[0].is_nan()));
}

macro_rules! per_backend {
    ($($case:ident),* $(,)?) => {
        mod on_cpu {
            $( #[test] fn $case() { super::$case(super::cpu()) } )*
        }
        mod on_gpu {
            $( #[test] fn $case() { if let Some(b) = super::gpu() { super::$case(b) } } )*
        }
    };
}

per_backend!(
    box_faces_never_merge,
    suggestions_are_reproducible,
    selection_normals_match_full_frame,
    tasks_layout_suggestions_are_whole_parts
);

/// The tasks layout from the tasks' stance (what the demo shows): each part's best
/// suggestion holds it whole. A wheel seen this close shows its rim's shading bands
/// clearly; they are one part, not two faces.
fn tasks_layout_suggestions_are_whole_parts(k: &dyn Kernels) {
    let f = tasks_frame(k);
    let mut checked = 0;
    for m in &f.scene.mechanisms {
        let truth = truth_set(&f, &m.name, m.kind);
        if truth.len() < MIN_TRUTH_PIXELS {
            continue;
        }
        let sel = rough_selection(&f.cloud, &truth);
        let s = suggest_segments(k, &f.cloud, &f.normals, Some(&f.frame.rgb), &sel, &SuggestParams::default())
            .expect("suggest");
        let best = s.first().map_or(0.0, |s| iou(&s.indices, &truth));
        println!("tasks layout, {}: IoU {best:.3}", m.name);
        // The flap starts nearly closed, its top face a sliver from this stance, and the
        // steering wheel runs off the image's right edge: neither is whole to begin with.
        if !matches!(m.kind, MechanismKind::BoxFlap | MechanismKind::SteeringWheel) {
            assert!(best >= 0.9, "{}: the best suggestion's IoU is {best:.3}", m.name);
            // Nothing of the mechanism's static parts (a valve's stem shows through its rim):
            // the tracker would hold on to them.
            let fixed: Vec<u16> = f
                .scene
                .labels()
                .iter()
                .filter(|l| l.mechanism.as_deref() == Some(m.name.as_str()) && !l.moving)
                .map(|l| l.id)
                .collect();
            let first = s.first().map(|s| s.indices.as_slice()).unwrap_or_default();
            let on_fixed = first.iter().filter(|&&i| fixed.contains(&f.frame.labels[i as usize])).count();
            assert!(
                on_fixed as f64 <= 0.01 * first.len() as f64,
                "{}: {on_fixed} of the best suggestion's {} pixels are on its static parts",
                m.name,
                first.len()
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 5, "lever, valve, drawer, soda box and faucet are in view");
}

// The IoU target (docs/perception.md, with the figures): the best suggestion reaches IoU 0.85
// in at least 90% of the seeded cases. The hard cases are a valve hidden behind the soda box
// (whose top ranks first), a flap nearly closed (a sliver, its edge faces apart) and a flap
// opened over a box wall of its colour, whose band below the hinge joins it.
#[test]
fn busy_box_accuracy_cpu() {
    busy_box_accuracy(cpu(), 0.9)
}

#[test]
fn busy_box_accuracy_gpu() {
    if let Some(b) = gpu() {
        busy_box_accuracy(b, 0.9)
    }
}
