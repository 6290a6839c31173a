//! Grasps on seeded synthetic parts (boxes, flaps, levers, cylinders with Kinect-like noise,
//! only the faces a head camera sees): the top-ranked grasp is checked analytically against the
//! true solid (no finger or palm inside it, both pads at its surface with the part between
//! them), and on the simulated busy box's graspable parts.
#![expect(clippy::unwrap_used, reason = "tests")]

mod common;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;
use surrogate_planner::grasp::{Grasp, GraspOptions, GripperGeometry, Plane, plan_grasps};

#[derive(Debug, Clone, Copy)]
enum Solid {
    /// Box with half extents, in its own frame.
    Cuboid(Vector3<f64>),
    /// Cylinder along its z, radius and half height.
    Cylinder(f64, f64),
}

impl Solid {
    fn inside(&self, p: &Point3<f64>, shrink: f64) -> bool {
        match *self {
            Solid::Cuboid(h) => p.x.abs() < h.x - shrink && p.y.abs() < h.y - shrink && p.z.abs() < h.z - shrink,
            Solid::Cylinder(r, hz) => (p.x * p.x + p.y * p.y).sqrt() < r - shrink && p.z.abs() < hz - shrink,
        }
    }
    fn distance_outside(&self, p: &Point3<f64>) -> f64 {
        match *self {
            Solid::Cuboid(h) => {
                let d =
                    Vector3::new((p.x.abs() - h.x).max(0.0), (p.y.abs() - h.y).max(0.0), (p.z.abs() - h.z).max(0.0));
                d.norm()
            }
            Solid::Cylinder(r, hz) => {
                let dr = ((p.x * p.x + p.y * p.y).sqrt() - r).max(0.0);
                let dz = (p.z.abs() - hz).max(0.0);
                (dr * dr + dz * dz).sqrt()
            }
        }
    }
    /// Surface samples facing `view_dir_in_solid` (towards the camera).
    fn surface(&self, rng: &mut Pcg64Mcg, n: usize, towards_camera: &Vector3<f64>) -> Vec<(Point3<f64>, Vector3<f64>)> {
        let mut out = Vec::new();
        while out.len() < n {
            let (p, nrm) = match *self {
                Solid::Cuboid(h) => {
                    // Faces drawn in proportion to their area, as a depth camera samples them.
                    let areas = [h.y * h.z, h.x * h.z, h.x * h.y];
                    let r = rng.random_range(0.0..areas.iter().sum::<f64>());
                    let axis = if r < areas[0] {
                        0
                    } else if r < areas[0] + areas[1] {
                        1
                    } else {
                        2
                    };
                    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                    let mut p = Vector3::new(
                        rng.random_range(-h.x..h.x),
                        rng.random_range(-h.y..h.y),
                        rng.random_range(-h.z..h.z),
                    );
                    p[axis] = sign * h[axis];
                    let mut nrm = Vector3::zeros();
                    nrm[axis] = sign;
                    (p, nrm)
                }
                Solid::Cylinder(r, hz) => {
                    if rng.random_range(0.0..1.0) < 0.25 {
                        let (a, rr) =
                            (rng.random_range(0.0..std::f64::consts::TAU), r * rng.random_range(0.0f64..1.0).sqrt());
                        (Vector3::new(rr * a.cos(), rr * a.sin(), hz), Vector3::z())
                    } else {
                        let a = rng.random_range(0.0..std::f64::consts::TAU);
                        (
                            Vector3::new(r * a.cos(), r * a.sin(), rng.random_range(-hz..hz)),
                            Vector3::new(a.cos(), a.sin(), 0.0),
                        )
                    }
                }
            };
            if nrm.dot(towards_camera) > 0.05 {
                out.push((Point3::from(p), nrm));
            }
        }
        out
    }
}

struct Part {
    base_from_solid: Isometry3<f64>,
    solid: Solid,
    points: Vec<Point3<f64>>,
    normal: Vector3<f64>,
    support: Option<Plane>,
}

const CAMERA: [f64; 3] = [-0.15, 0.0, 1.4];

fn make_part(kind: &str, rng: &mut Pcg64Mcg) -> Part {
    let noise = Normal::new(0.0, 0.0015).unwrap();
    let table_z = 0.72;
    let (solid, base_from_solid, on_table) = match kind {
        "box" => {
            // At least one side fits the PR2's 0.09 m opening with room to spare.
            let h =
                Vector3::new(rng.random_range(0.02..0.03), rng.random_range(0.025..0.05), rng.random_range(0.05..0.1));
            let yaw = rng.random_range(-0.6..0.6);
            let pose = Isometry3::from_parts(
                Translation3::new(rng.random_range(0.6..0.8), rng.random_range(-0.3..0.3), table_z + h.z),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            );
            (Solid::Cuboid(h), pose, true)
        }
        "flap" => {
            // Thin plate hinged on a box, opened by 0.3..1.2 rad towards the robot.
            let h = Vector3::new(rng.random_range(0.08..0.12), rng.random_range(0.1..0.14), 0.003);
            let open = rng.random_range(0.3..1.2);
            let pose = Isometry3::from_parts(
                Translation3::new(rng.random_range(0.7..0.9), rng.random_range(-0.3..0.3), table_z + 0.2),
                UnitQuaternion::from_euler_angles(0.0, -open, rng.random_range(-0.3..0.3)),
            );
            (Solid::Cuboid(h), pose, false)
        }
        "lever" => {
            // A bar standing up from its hinge, tilted.
            let h = Vector3::new(rng.random_range(0.015..0.02), 0.006, rng.random_range(0.07..0.1));
            let tilt = rng.random_range(-0.5..0.5);
            let pose = Isometry3::from_parts(
                Translation3::new(rng.random_range(0.6..0.8), rng.random_range(-0.3..0.3), table_z + 0.1),
                UnitQuaternion::from_euler_angles(0.0, tilt, rng.random_range(-0.4..0.4)),
            );
            (Solid::Cuboid(h), pose, false)
        }
        _ => {
            let (r, hz) = (rng.random_range(0.02..0.035), rng.random_range(0.05..0.09));
            let pose = Isometry3::translation(rng.random_range(0.6..0.8), rng.random_range(-0.3..0.3), table_z + hz);
            (Solid::Cylinder(r, hz), pose, true)
        }
    };
    let cam = Point3::from(CAMERA);
    let towards = base_from_solid.inverse() * cam - Point3::origin();
    let samples = solid.surface(rng, 3000, &towards.normalize());
    let points: Vec<Point3<f64>> = samples
        .iter()
        .map(|(p, _)| {
            let q = base_from_solid * p;
            // Noise along the viewing ray, as a depth camera has it.
            let ray = (q - cam).normalize();
            q + ray * noise.sample(rng)
        })
        .collect();
    // The segment's normal: the face most facing the camera (its own best-fit plane).
    let n_solid = match solid {
        Solid::Cuboid(h) => {
            let thin = if h.z <= h.x.min(h.y) {
                2
            } else if h.y <= h.x {
                1
            } else {
                0
            };
            let mut v = Vector3::zeros();
            v[thin] = 1.0;
            v
        }
        Solid::Cylinder(..) => Vector3::new(towards.x, towards.y, 0.0).normalize(),
    };
    let mut normal = base_from_solid.rotation * n_solid;
    if normal.dot(&(cam - Point3::from(base_from_solid.translation.vector))) < 0.0 {
        normal = -normal;
    }
    let support = on_table.then(|| Plane { normal: Vector3::z_axis(), d: -table_z });
    Part { base_from_solid, solid, points, normal, support }
}

/// The independent check: finger and palm volumes outside the solid, each pad within reach of
/// its surface, the part between the pads.
fn grasp_ok(g: &Grasp, part: &Part, geo: &GripperGeometry) -> Result<(), String> {
    let solid_from_tool = part.base_from_solid.inverse() * g.base_from_tool;
    let w = g.opening_m;
    if w > geo.max_opening_m + 1e-12 {
        return Err(format!("opening {w}"));
    }
    let x_back = geo.pad_front_m - geo.finger_length_m;
    let mut boxes = Vec::new();
    for side in [1.0, -1.0] {
        let y0 = side * w / 2.0;
        let y1 = side * (w / 2.0 + geo.finger_thickness_m);
        boxes.push((
            [x_back, geo.pad_front_m],
            [y0.min(y1), y0.max(y1)],
            [-geo.finger_half_height_m, geo.finger_half_height_m],
        ));
    }
    boxes.push((
        [x_back - geo.palm_depth_m, x_back],
        [-geo.palm_half_width_m, geo.palm_half_width_m],
        [-geo.palm_half_height_m, geo.palm_half_height_m],
    ));
    for (bx, by, bz) in &boxes {
        for i in 0..=8 {
            for j in 0..=3 {
                for k in 0..=3 {
                    let p = Point3::new(
                        bx[0] + (bx[1] - bx[0]) * i as f64 / 8.0,
                        by[0] + (by[1] - by[0]) * j as f64 / 3.0,
                        bz[0] + (bz[1] - bz[0]) * k as f64 / 3.0,
                    );
                    // 2 mm allowance for the sensor noise the planner saw.
                    if part.solid.inside(&(solid_from_tool * p), 0.002) {
                        return Err(format!("gripper volume inside the part at {p}"));
                    }
                }
            }
        }
    }
    // Both pads on the part: from each pad, the closing stroke along its front and back
    // (over the front third of the pad) reaches the part, and no pad is far from it.
    let pad_x = geo.pad_front_m - geo.pad_length_m / 2.0;
    for side in [1.0, -1.0] {
        let pad = solid_from_tool * Point3::new(pad_x, side * w / 2.0, 0.0);
        let d = part.solid.distance_outside(&pad);
        if d > 0.025 {
            return Err(format!("pad {side} is {d:.4} m from the part"));
        }
    }
    for x in [geo.pad_front_m - geo.pad_length_m / 3.0, geo.pad_front_m - 0.003] {
        let hit = (0..=40).any(|i| {
            let y = -w / 2.0 + w * i as f64 / 40.0;
            part.solid.inside(&(solid_from_tool * Point3::new(x, y, 0.0)), 0.0)
        });
        if !hit {
            return Err(format!("the pads' stroke at x = {x:.3} misses the part"));
        }
    }
    let between = (0..=20).any(|i| {
        let y = -w / 2.0 + w * i as f64 / 20.0;
        part.solid.inside(&(solid_from_tool * Point3::new(pad_x, y, 0.0)), 0.0)
            || part.solid.inside(&(solid_from_tool * Point3::new(geo.pad_front_m - 0.005, y, 0.0)), 0.0)
    });
    if !between {
        return Err("the part is not between the pads".into());
    }
    Ok(())
}

#[test]
fn top_grasps_on_synthetic_parts_pass_the_analytic_check() {
    let options = GraspOptions::default();
    let (mut ok_all, mut n_all) = (0, 0);
    let mut report = Vec::new();
    let mut failures = Vec::new();
    for kind in ["box", "flap", "lever", "cylinder"] {
        let mut rng = Pcg64Mcg::seed_from_u64(100);
        let n = 30;
        let mut ok = 0;
        for i in 0..n {
            let part = make_part(kind, &mut rng);
            let grasps = plan_grasps(&part.points, &part.normal, part.support.as_ref(), &options).unwrap();
            let Some(top) = grasps.first() else {
                failures.push(format!("{kind} {i}: no grasp"));
                continue;
            };
            assert!((0.0..=1.0).contains(&top.quality) && !top.reason.is_empty());
            assert!(grasps.windows(2).all(|w| w[0].quality >= w[1].quality), "ranked");
            match grasp_ok(top, &part, &options.gripper) {
                Ok(()) => ok += 1,
                Err(e) => failures.push(format!("{kind} {i}: {e} ({})", top.reason)),
            }
        }
        report.push(format!("{kind} {ok}/{n}"));
        assert!(ok as f64 / n as f64 >= 0.85, "{kind}: {ok}/{n}: {failures:#?}");
        ok_all += ok;
        n_all += n;
    }
    eprintln!("top grasps passing the analytic check: {report:?}");
    let rate = ok_all as f64 / n_all as f64;
    assert!(rate >= 0.95, "{ok_all}/{n_all} ({report:?}): {failures:#?}");
}

#[test]
fn busy_box_parts_get_ranked_grasps() {
    let bb = common::busybox::BusyBox::render(None, 5);
    let mut with_grasps = 0;
    for name in surrogate_sim::MECHANISM_NAMES {
        let seg = bb.graspable_segment(name);
        if seg.len() < 50 {
            continue;
        }
        let n = bb.normal_towards_camera(&seg);
        let grasps = plan_grasps(&seg, &n, Some(&bb.support_plane()), &GraspOptions::default()).unwrap();
        for g in &grasps {
            assert!((0.0..=1.0).contains(&g.quality), "{name}: {}", g.quality);
            assert!(g.opening_m <= 0.09 + 1e-12);
            // The pre-grasp is 0.1 m back along the approach.
            let back = g.base_from_tool.translation.vector - g.base_from_pregrasp.translation.vector;
            assert!((back.norm() - 0.1).abs() < 1e-9);
            assert!((back.normalize() - g.base_from_tool.rotation * Vector3::x()).norm() < 1e-9);
        }
        if !grasps.is_empty() {
            with_grasps += 1;
        } else {
            eprintln!("{name}: no grasp on {} points", seg.len());
        }
    }
    assert!(with_grasps >= 5, "only {with_grasps} mechanisms have grasps");
}

#[test]
fn bad_segments_are_rejected() {
    let few = vec![Point3::new(0.0, 0.0, 0.0); 5];
    assert!(plan_grasps(&few, &Vector3::z(), None, &GraspOptions::default()).is_err());
    let mut pts: Vec<Point3<f64>> = (0..100).map(|i| Point3::new(i as f64 * 0.001, 0.0, 0.0)).collect();
    pts[7].y = f64::NAN;
    let err = plan_grasps(&pts, &Vector3::z(), None, &GraspOptions::default()).unwrap_err();
    assert!(err.to_string().contains("segment[7]"), "{err}");
    pts[7].y = 0.0;
    assert!(plan_grasps(&pts, &Vector3::zeros(), None, &GraspOptions::default()).is_err());
}

/// The stretch of a valve wheel's rim about a grasp point at its top, as the session sends it
/// (the rim's seen surface within 6 cm of the point): a thin, curved piece. The hand takes it
/// along the wheel's axis with the fingers either side of the rim, and neither finger stands in
/// the rim's tube.
#[test]
fn a_stretch_of_a_wheel_rim_is_grasped_along_the_wheel_axis() {
    let centre = Vector3::new(0.77, 0.17, 1.12);
    let (major_m, tube_m) = (0.12, 0.01);
    // The wheel faces the robot (-x); the camera is above and behind the hand.
    let camera = Vector3::new(0.0, 0.0, 1.5);
    let noise = Normal::new(0.0, 0.001).unwrap();
    let top = centre + Vector3::new(0.0, 0.0, major_m);
    let mut with_face = 0;
    for seed in 0..10 {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut points = Vec::new();
        while points.len() < 60 {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let b: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let radial = Vector3::new(0.0, a.cos(), a.sin());
            let normal = radial * b.cos() + Vector3::new(-1.0, 0.0, 0.0) * b.sin();
            let p = centre + radial * major_m + normal * tube_m;
            if normal.dot(&(camera - p)) <= 0.0 || (p - top).norm() > 0.06 {
                continue;
            }
            let jitter = Vector3::from_fn(|_, _| noise.sample(&mut rng));
            points.push(Point3::from(p + jitter));
        }
        // As many candidates as the session asks for (edge grasps across the rim rank higher).
        let options = GraspOptions { max_grasps: 60, ..GraspOptions::default() };
        let grasps = plan_grasps(&points, &Vector3::new(-1.0, 0.0, 0.0), None, &options).unwrap();
        let along_axis: Vec<&Grasp> =
            grasps.iter().filter(|g| (g.base_from_tool.rotation * Vector3::x()).x > 0.95).collect();
        with_face += usize::from(!along_axis.is_empty());
        for g in along_axis {
            for side in [-0.5, 0.5] {
                let pad = g.base_from_tool * Point3::new(0.0, side * g.opening_m, 0.0);
                let d = pad.coords - centre;
                let in_plane = Vector3::new(0.0, d.y, d.z);
                let to_tube = (in_plane.norm() - major_m).hypot(d.x);
                assert!(to_tube >= tube_m - 0.002, "seed {seed}: a pad is {to_tube:.4} m from the tube's centre line");
            }
        }
    }
    assert_eq!(with_face, 10, "grasps along the wheel's axis in {with_face} of 10 draws");
}

/// A handle region as the session sends it for the simulated drawer (recorded, see
/// tests/data/README.md): bar, posts and one pixel of the drawer's face that depth noise lifted
/// into the region, 1.8 cm from every other point. Kept, that pixel would grow the part's box
/// over the bar and cost it every grasp across the bar; the grasps must be those of the region
/// without it.
#[test]
fn a_lone_noise_point_does_not_cost_a_handle_its_grasps_across_the_bar() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/drawer_handle_region.txt")).unwrap();
    let mut rows = text.lines().filter(|l| !l.starts_with('#')).map(|l| {
        let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        Vector3::new(v[0], v[1], v[2])
    });
    let normal = rows.next().unwrap();
    let region: Vec<Point3<f64>> = rows.map(Point3::from).collect();
    let nearest = |i: usize| {
        region.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, q)| (q - region[i]).norm()).fold(f64::MAX, f64::min)
    };
    let lone: Vec<usize> = (0..region.len()).filter(|&i| nearest(i) > 0.015).collect();
    assert_eq!(lone.len(), 1, "the recorded region has one point standing apart");
    let clean: Vec<Point3<f64>> =
        region.iter().enumerate().filter(|(i, _)| !lone.contains(i)).map(|(_, p)| *p).collect();
    let options = GraspOptions { max_grasps: 60, ..GraspOptions::default() };
    let across_bar = |points: &[Point3<f64>]| -> Vec<Grasp> {
        plan_grasps(points, &normal, None, &options)
            .unwrap()
            .into_iter()
            // Approaching the face, the fingers closing across the bar (it runs along y).
            .filter(|g| g.family == "face" && (g.base_from_tool.rotation * Vector3::y()).z.abs() > 0.9)
            .collect()
    };
    let (noisy, expected) = (across_bar(&region), across_bar(&clean));
    assert!(!expected.is_empty(), "the clean region has grasps across the bar");
    assert_eq!(noisy.len(), expected.len(), "grasps across the bar with the lone point");
    for (g, e) in noisy.iter().zip(&expected) {
        assert!((g.base_from_tool.translation.vector - e.base_from_tool.translation.vector).norm() < 1e-9);
        assert!(g.base_from_tool.rotation.angle_to(&e.base_from_tool.rotation) < 1e-9);
    }
    // The best one holds the bar's middle (the bar's axis: y = -0.2, z = 0.953).
    let best = expected[0].base_from_tool.translation.vector;
    assert!((best.y + 0.2).abs() < 0.01 && (best.z - 0.953).abs() < 0.005, "best grasp across the bar at {best:?}");
}
