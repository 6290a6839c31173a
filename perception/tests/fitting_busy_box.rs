//! Joint models fitted from Canny edges on the simulated busy box, through the whole
//! pipeline the service runs: rough rectangle, best segment suggestion, edges near it lifted
//! into 3D, chains, fits. The targets (docs/perception.md): for wheels and
//! valves at about 1 m with at least 60 degrees of rim visible, median radius error at most
//! 5 mm and median axis error at most 3 degrees; lever and flap hinge axes within 5 degrees.
//!
//! The radius is compared with the rim's nearer silhouette circle: Canny finds the tube's
//! outer and inner outlines (rim radius plus or minus the tube radius), not its centreline.

use nalgebra::Vector3;
use surrogate_compute::normals::NormalParams;
use surrogate_compute::{DepthImage, EdgeMask, Intrinsics, Kernels};
use surrogate_imgproc::{CannyParams, canny_rgb8};
use surrogate_perception::fitting::{
    EdgeLiftParams, JointKind, LinkParams, ModelFitParams, SegmentEdgesInput, fit_segment,
};
use surrogate_perception::segmentation::{SuggestParams, normals_for_selection, suggest_segments};
use surrogate_sim::{MechanismKind, Renderer, Scene, VirtualKinect};

mod common;
use common::{busy_box_at_random_joints, cpu, gpu, graspable_labels, rough_selection};

#[derive(Debug, Default)]
struct Figures {
    wheel_axis_deg: Vec<f64>,
    wheel_radius_mm: Vec<f64>,
    /// How far the fitted centre lies from the true axis.
    wheel_offset_mm: Vec<f64>,
    wheel_no_model: usize,
    hinge_axis_deg: Vec<f64>,
    lever_axis_deg: Vec<f64>,
    flap_axis_deg: Vec<f64>,
    hinge_no_model: usize,
    /// Lids seen more than 75 degrees from face-on (a sliver, edge-on): how many, and how
    /// many got no model rather than an axis.
    flaps_edge_on: usize,
    flaps_edge_on_no_model: usize,
    /// How far the hinge line lies from the true axis, for the cases whose direction is
    /// within 5 degrees.
    hinge_offset_mm: Vec<f64>,
    skipped: usize,
    /// Cases whose best suggestion lies mostly off the part (a segmentation miss, which the
    /// supervisor corrects by stepping to the next): there is nothing of the part to fit.
    off_part: usize,
}

impl Figures {
    /// A case that got no model, wherever in the pipeline it stopped.
    fn no_model(&mut self, wheel: bool, edge_on: bool) {
        if wheel {
            self.wheel_no_model += 1
        } else {
            self.hinge_no_model += 1;
            self.flaps_edge_on_no_model += usize::from(edge_on);
        }
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() { f64::NAN } else { s[s.len() / 2] }
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b).abs() / (a.norm() * b.norm())).min(1.0).acos().to_degrees()
}

fn run(k: &dyn Kernels, layouts: &[u64]) -> Figures {
    let mut fig = Figures::default();
    let camera = VirtualKinect::default_pr2();
    let camera_from_base = camera.base_from_camera.inverse();
    let intr = Intrinsics::KINECT_640X480;
    for &layout in layouts {
        let scene = busy_box_at_random_joints(layout, 2000 + layout);
        let frame = Renderer::new(camera.clone()).render(&scene, 0, 0.0, 11 + layout);
        let depth = DepthImage { width: frame.width, height: frame.height, depth_m: frame.depth_m.clone() };
        let cloud = k.unproject(&depth, &intr).expect("unproject");
        let edges: EdgeMask =
            canny_rgb8(&frame.rgb, frame.width, frame.height, &CannyParams::default()).expect("canny");
        for m in &scene.mechanisms {
            let wheel = matches!(m.kind, MechanismKind::ValveWheel | MechanismKind::SteeringWheel);
            let hinge = matches!(m.kind, MechanismKind::Lever | MechanismKind::BoxFlap);
            if !(wheel || hinge) {
                continue;
            }
            let labels = graspable_labels(&scene, &m.name);
            let truth: Vec<u32> =
                (0..frame.labels.len() as u32).filter(|&i| labels.contains(&frame.labels[i as usize])).collect();
            let (origin, axis) = m.axis_in_base();
            let axis_cam = camera_from_base.rotation * axis.into_inner();
            let origin_cam = camera_from_base * origin;
            // Wheels: about 1 m away and at least 60 degrees of rim in view.
            if truth.len() < 150
                || (wheel && (origin_cam.coords.norm() > 1.6 || rim_visible_deg(&frame, &scene, m) < 60.0))
            {
                fig.skipped += 1;
                continue;
            }
            // How obliquely a lid is seen: the sensor returns a sliver of one seen edge-on.
            let edge_on = m.kind == MechanismKind::BoxFlap && {
                let camera_from_lid = camera_from_base * m.base_from_moving();
                let lid_centre = camera_from_lid * nalgebra::Point3::new(0.0, 0.0, scene.params().box_flap.size_m[2]);
                let lid_normal = camera_from_lid.rotation * Vector3::z();
                angle_deg(&lid_normal, &lid_centre.coords) > 75.0
            };
            fig.flaps_edge_on += usize::from(edge_on);
            let sel = rough_selection(&cloud, &truth);
            let normals = normals_for_selection(k, &cloud, &sel, &NormalParams::default()).expect("normals");
            let params = SuggestParams { seed: layout, ..SuggestParams::default() };
            let s = suggest_segments(k, &cloud, &normals, Some(&frame.rgb), &sel, &params).expect("suggest");
            let Some(best) = s.first() else {
                fig.no_model(wheel, edge_on);
                continue;
            };
            let on_part = best.indices.iter().filter(|i| truth.contains(i)).count();
            if 2 * on_part < best.indices.len() {
                println!(
                    "{:?} layout {layout}: the best suggestion is off the part ({on_part} of {} pixels on it)",
                    m.kind,
                    best.indices.len()
                );
                fig.off_part += 1;
                continue;
            }
            let input = SegmentEdgesInput {
                cloud: &cloud,
                depth: &depth,
                intrinsics: &intr,
                edges: &edges,
                segment: &best.indices,
                diameter_m: Some(best.diameter_m),
                up_in_camera: Some(camera_from_base.rotation * Vector3::z()),
            };
            let fit =
                fit_segment(k, &input, &EdgeLiftParams::default(), &LinkParams::default(), &ModelFitParams::default())
                    .expect("fit");
            // The best-ranked revolute hypothesis (the supervisor toggles through the rest).
            let revolute = fit.result.hypotheses.iter().find_map(|h| match &h.kind {
                JointKind::Revolute { axis_direction, axis_point_m } => {
                    Some((axis_direction, axis_point_m, h.evidence.radius_m, h.description.as_str()))
                }
                JointKind::Prismatic { .. } => None,
            });
            let Some((dir, point, radius, description)) = revolute else {
                println!(
                    "{:?} layout {layout}: no revolute model ({:?}, {} chains{})",
                    m.kind,
                    fit.result.no_model,
                    fit.chains,
                    if edge_on { ", seen edge-on" } else { "" }
                );
                fig.no_model(wheel, edge_on);
                continue;
            };
            let axis_err = angle_deg(dir, &axis_cam);
            if wheel {
                let p = scene.params();
                let (rim, tube) = match m.kind {
                    MechanismKind::ValveWheel => (p.valve.rim_radius_m, p.valve.tube_radius_m),
                    _ => (p.steering_wheel.rim_radius_m, p.steering_wheel.tube_radius_m),
                };
                let r = radius.unwrap_or(f64::NAN);
                let radius_err = (r - (rim + tube)).abs().min((r - (rim - tube)).abs()) * 1e3;
                let offset_mm = off_axis_mm(point, &origin_cam.coords, &axis_cam);
                println!(
                    "{:?} layout {layout}: axis {axis_err:.2} deg, {offset_mm:.1} mm off it, radius {:.1} mm (rim {:.0} +- {:.0} mm): err {radius_err:.1} mm, {} chains; {}",
                    m.kind,
                    r * 1e3,
                    rim * 1e3,
                    tube * 1e3,
                    fit.chains,
                    description.rsplit("; ").next().unwrap_or("")
                );
                fig.wheel_axis_deg.push(axis_err);
                fig.wheel_radius_mm.push(radius_err);
                fig.wheel_offset_mm.push(offset_mm);
            } else {
                // Where the line lies is not one of the target figures, but an arc about the
                // wrong edge fails however well its direction agrees.
                let offset_mm = off_axis_mm(point, &origin_cam.coords, &axis_cam);
                println!(
                    "{:?} layout {layout}: hinge axis {axis_err:.2} deg, {offset_mm:.0} mm from the true axis, {} chains{}",
                    m.kind,
                    fit.chains,
                    if edge_on { ", seen edge-on" } else { "" }
                );
                fig.hinge_axis_deg.push(axis_err);
                if axis_err <= 5.0 {
                    fig.hinge_offset_mm.push(offset_mm);
                }
                if m.kind == MechanismKind::Lever {
                    fig.lever_axis_deg.push(axis_err);
                } else {
                    fig.flap_axis_deg.push(axis_err);
                }
            }
        }
    }
    println!(
        "backend {}: wheels n={} (no model {}) median axis {:.2} deg, median radius {:.1} mm, median centre {:.1} mm off the axis; hinges n={} (no model {}, of them {} of {} lids seen edge-on) median {:.2} deg (levers {:.2}, flaps {:.2}) max {:.2}; skipped {}, best suggestion off the part {}",
        k.info().kind,
        fig.wheel_axis_deg.len(),
        fig.wheel_no_model,
        median(&fig.wheel_axis_deg),
        median(&fig.wheel_radius_mm),
        median(&fig.wheel_offset_mm),
        fig.hinge_axis_deg.len(),
        fig.hinge_no_model,
        fig.flaps_edge_on_no_model,
        fig.flaps_edge_on,
        median(&fig.hinge_axis_deg),
        median(&fig.lever_axis_deg),
        median(&fig.flap_axis_deg),
        fig.hinge_axis_deg.iter().copied().fold(0.0, f64::max),
        fig.skipped,
        fig.off_part
    );
    fig
}

/// The distance of `point` from the line through `origin` along `axis`, millimetres.
fn off_axis_mm(point: &Vector3<f64>, origin: &Vector3<f64>, axis: &Vector3<f64>) -> f64 {
    let (d, a) = (point - origin, axis.normalize());
    (d - a * d.dot(&a)).norm() * 1e3
}

/// Degrees of the rim's circle covered by its visible pixels, around the wheel's projected
/// centre (10-degree bins).
fn rim_visible_deg(frame: &surrogate_sim::RenderedFrame, scene: &Scene, m: &surrogate_sim::Mechanism) -> f64 {
    let Some(rim) = scene.label_id(Some(m.name.as_str()), "rim") else { return 0.0 };
    let px: Vec<(f64, f64)> = (0..frame.labels.len())
        .filter(|&i| frame.labels[i] == rim)
        .map(|i| ((i % frame.width as usize) as f64, (i / frame.width as usize) as f64))
        .collect();
    if px.is_empty() {
        return 0.0;
    }
    let n = px.len() as f64;
    let (cu, cv) = (px.iter().map(|p| p.0).sum::<f64>() / n, px.iter().map(|p| p.1).sum::<f64>() / n);
    let mut bins = [false; 36];
    for (u, v) in px {
        let a = (v - cv).atan2(u - cu).to_degrees().rem_euclid(360.0);
        bins[((a / 10.0) as usize).min(35)] = true;
    }
    bins.iter().filter(|&&b| b).count() as f64 * 10.0
}

#[test]
fn wheels_and_hinges_from_edges_cpu() {
    let fig = run(cpu(), &(0..24).collect::<Vec<_>>());
    // A best suggestion on a face of another part (layout 10's valve) is segmentation's
    // miss, not fitting's: counted apart, and only a few allowed.
    assert!(fig.off_part <= 2, "{} best suggestions off the part", fig.off_part);
    assert!(fig.wheel_axis_deg.len() >= 32, "only {} wheel cases", fig.wheel_axis_deg.len());
    assert!(median(&fig.wheel_axis_deg) <= 3.0, "median wheel axis error {:.2} deg", median(&fig.wheel_axis_deg));
    assert!(median(&fig.wheel_radius_mm) <= 5.0, "median wheel radius error {:.1} mm", median(&fig.wheel_radius_mm));
    // Every wheel's best revolute hypothesis is a circle, not a straight edge taken for a hinge.
    assert!(fig.wheel_radius_mm.iter().all(|r| r.is_finite()), "a wheel fitted without a circle");
    // Not one of the target figures, but a wheel turned about a centre off its axis falls
    // short of its goal (the figures are in docs/perception.md).
    assert!(
        median(&fig.wheel_offset_mm) <= 3.0,
        "median wheel centre {:.1} mm off the axis",
        median(&fig.wheel_offset_mm)
    );
    assert!(fig.hinge_axis_deg.len() >= 32, "only {} hinge cases", fig.hinge_axis_deg.len());
    assert!(median(&fig.lever_axis_deg) <= 5.0, "median lever axis error {:.2} deg", median(&fig.lever_axis_deg));
    assert!(median(&fig.flap_axis_deg) <= 5.0, "median flap axis error {:.2} deg", median(&fig.flap_axis_deg));
    // Each case, not only the median: every lever, and every lid seen within 75 degrees of
    // face-on, within 5 degrees (a supervisor sees one case, not a median).
    let seen = fig.hinge_axis_deg.len() + fig.hinge_no_model - fig.flaps_edge_on;
    let within = fig.hinge_axis_deg.iter().filter(|&&e| e <= 5.0).count();
    assert_eq!(within, seen, "hinge axes within 5 deg in {within} of {seen} cases seen within 75 deg of face-on");
    // A lid seen edge-on is a sliver along its free edge: its hinge, behind the sliver along
    // the line of sight, is not seen. No model, which the supervisor sees, rather than an
    // axis that looks as good as a right one (a sliver's own plane is decided by noise, and
    // may pass it for a lever bar).
    assert!(fig.flaps_edge_on >= 4, "only {} lids seen edge-on", fig.flaps_edge_on);
    assert_eq!(
        fig.flaps_edge_on_no_model,
        fig.flaps_edge_on,
        "{} of {} lids seen edge-on got an axis",
        fig.flaps_edge_on - fig.flaps_edge_on_no_model,
        fig.flaps_edge_on
    );
    // And on the hinge, not on the free edge (the busy box's flaps show no hinge edge, so the
    // segment's far side stands in). The bound leaves room for a lid opened near 90 degrees,
    // one plane with the box's back wall, whose top the segment takes in.
    let worst = fig.hinge_offset_mm.iter().copied().fold(0.0, f64::max);
    assert!(worst <= 40.0, "a hinge line {worst:.0} mm from the true axis");
}

#[test]
fn wheels_and_hinges_from_edges_gpu() {
    let Some(k) = gpu() else { return };
    // Layout 8's lid is seen edge-on.
    let fig = run(k, &[2, 7, 8]);
    assert!(!fig.wheel_axis_deg.is_empty() && !fig.hinge_axis_deg.is_empty());
    assert_eq!((fig.flaps_edge_on, fig.flaps_edge_on_no_model), (1, 1));
    assert!(median(&fig.wheel_axis_deg) <= 3.0, "median wheel axis error {:.2} deg", median(&fig.wheel_axis_deg));
    assert!(median(&fig.hinge_axis_deg) <= 5.0, "median hinge axis error {:.2} deg", median(&fig.hinge_axis_deg));
}
