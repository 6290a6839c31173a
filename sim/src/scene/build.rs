//! Turns [`BusyBoxParams`] into primitives, labels and joints, validating as it goes.

use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::params::{BusyBoxParams, JointParams, PR2_BASE_HALF_SIDE_M, Placement, Rgb};
use super::{Joint, JointKind, LabelInfo, Mechanism, MechanismKind, Part, Scene};
use crate::error::{SimError, finite, positive};
use crate::geometry::Shape;

struct Labels(Vec<LabelInfo>);

impl Labels {
    /// The id of (mechanism, part), created on first use.
    fn id(&mut self, mechanism: Option<&str>, part: &str, moving: bool, planar_graspable: bool) -> u16 {
        if let Some(l) = self.0.iter().find(|l| l.mechanism.as_deref() == mechanism && l.part == part) {
            return l.id;
        }
        let id = self.0.len() as u16;
        self.0.push(LabelInfo {
            id,
            mechanism: mechanism.map(str::to_string),
            part: part.to_string(),
            moving,
            planar_graspable,
        });
        id
    }
}

fn color(c: Rgb) -> [f32; 3] {
    c.map(|v| f32::from(v) / 255.0)
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

/// A pose at `centre` whose local z axis points along `dir`.
fn along(centre: Vector3<f64>, dir: Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &dir)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    Isometry3::from_parts(Translation3::from(centre), rot)
}

fn cuboid(size: [f64; 3]) -> Shape {
    Shape::Cuboid { half_m: Vector3::new(size[0], size[1], size[2]) / 2.0 }
}

fn cylinder(radius_m: f64, length_m: f64) -> Shape {
    Shape::Cylinder { radius_m, half_length_m: length_m / 2.0 }
}

/// Collects one mechanism's parts with their labels.
struct MechBuilder<'a> {
    name: &'static str,
    labels: &'a mut Labels,
    parts: Vec<Part>,
}

impl MechBuilder<'_> {
    fn add(&mut self, part: &str, shape: Shape, pose: Isometry3<f64>, moving: bool, graspable: bool, c: Rgb) {
        let label = self.labels.id(Some(self.name), part, moving, graspable);
        self.parts.push(Part { shape, owner_from_part: pose, moving, label, color: color(c) });
    }
}

fn check_positive(prefix: &str, fields: &[(&str, f64)]) -> Result<(), SimError> {
    for (name, v) in fields {
        positive(&format!("{prefix}.{name}"), *v)?;
    }
    Ok(())
}

fn check_joint(prefix: &str, j: &JointParams) -> Result<(), SimError> {
    finite(&format!("{prefix}.joint.lower"), j.lower)?;
    finite(&format!("{prefix}.joint.upper"), j.upper)?;
    finite(&format!("{prefix}.joint.value"), j.value)?;
    if j.lower >= j.upper {
        return Err(SimError::invalid(format!("{prefix}.joint.upper"), "must be > lower"));
    }
    if j.value < j.lower || j.value > j.upper {
        return Err(SimError::JointOutOfRange {
            name: prefix.to_string(),
            value: j.value,
            lower: j.lower,
            upper: j.upper,
        });
    }
    Ok(())
}

fn joint(kind: JointKind, origin: Point3<f64>, axis: Vector3<f64>, j: &JointParams) -> Joint {
    Joint {
        kind,
        origin_in_mechanism: origin,
        axis_in_mechanism: Unit::new_normalize(axis),
        lower: j.lower,
        upper: j.upper,
        value: j.value,
    }
}

pub(super) fn busy_box(p: &BusyBoxParams) -> Result<Scene, SimError> {
    finite("floor_z_m", p.floor_z_m)?;
    finite("wall_x_m", p.wall_x_m)?;
    let t = &p.table;
    finite("table.near_edge_x_m", t.near_edge_x_m)?;
    finite("table.center_y_m", t.center_y_m)?;
    finite("table.yaw_rad", t.yaw_rad)?;
    finite("table.top_z_m", t.top_z_m)?;
    check_positive(
        "table",
        &[
            ("depth_x_m", t.depth_x_m),
            ("width_y_m", t.width_y_m),
            ("thickness_m", t.thickness_m),
            ("leg_width_m", t.leg_width_m),
        ],
    )?;
    if t.top_z_m - t.thickness_m <= p.floor_z_m {
        return Err(SimError::invalid("table.top_z_m", "table top must be above the floor"));
    }
    if p.wall_x_m <= t.near_edge_x_m + t.depth_x_m + 0.1 {
        return Err(SimError::invalid("wall_x_m", "the wall must stand behind the table"));
    }
    let pl = &p.platform;
    finite("platform.offset_xy_m[0]", pl.offset_xy_m[0])?;
    finite("platform.offset_xy_m[1]", pl.offset_xy_m[1])?;
    check_positive(
        "platform",
        &[
            ("depth_x_m", pl.depth_x_m),
            ("width_y_m", pl.width_y_m),
            ("thickness_m", pl.thickness_m),
            ("back_panel_height_m", pl.back_panel_height_m),
            ("back_panel_thickness_m", pl.back_panel_thickness_m),
        ],
    )?;

    let mut labels = Labels(Vec::new());
    labels.id(None, "none", false, false);
    let mut statics = Vec::new();
    let mut add_static = |labels: &mut Labels, part: &str, shape: Shape, pose: Isometry3<f64>, c: Rgb| {
        let label = labels.id(None, part, false, false);
        statics.push(Part { shape, owner_from_part: pose, moving: false, label, color: color(c) });
    };

    add_static(&mut labels, "floor", Shape::Plane, at(0.0, 0.0, p.floor_z_m), p.floor_color);
    add_static(
        &mut labels,
        "wall",
        Shape::Plane,
        along(Vector3::new(p.wall_x_m, 0.0, 0.0), -Vector3::x()),
        p.wall_color,
    );

    let base_from_table = Isometry3::from_parts(
        Translation3::new(t.near_edge_x_m + t.depth_x_m / 2.0, t.center_y_m, t.top_z_m),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t.yaw_rad),
    );
    add_static(
        &mut labels,
        "table_top",
        cuboid([t.depth_x_m, t.width_y_m, t.thickness_m]),
        base_from_table * at(0.0, 0.0, -t.thickness_m / 2.0),
        t.color,
    );
    let leg_h = t.top_z_m - t.thickness_m - p.floor_z_m;
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        let x = sx * (t.depth_x_m / 2.0 - t.leg_width_m / 2.0 - 0.03);
        let y = sy * (t.width_y_m / 2.0 - t.leg_width_m / 2.0 - 0.03);
        let pose = base_from_table * at(x, y, -t.thickness_m - leg_h / 2.0);
        // The legs stand on the floor: none may stand on the PR2's base (the top may overhang it).
        let half = t.leg_width_m / 2.0 * (t.yaw_rad.cos().abs() + t.yaw_rad.sin().abs());
        let c = pose.translation.vector;
        if c.x.abs() - half < PR2_BASE_HALF_SIDE_M && c.y.abs() - half < PR2_BASE_HALF_SIDE_M {
            return Err(SimError::invalid("table", "a table leg stands on the robot's base"));
        }
        add_static(&mut labels, "table_leg", cuboid([t.leg_width_m, t.leg_width_m, leg_h]), pose, t.leg_color);
    }
    if pl.offset_xy_m[0].abs() + pl.depth_x_m / 2.0 > t.depth_x_m / 2.0 + 1e-9
        || pl.offset_xy_m[1].abs() + pl.width_y_m / 2.0 > t.width_y_m / 2.0 + 1e-9
    {
        return Err(SimError::invalid("platform", "the platform must lie on the table top"));
    }
    let base_from_platform = base_from_table * at(pl.offset_xy_m[0], pl.offset_xy_m[1], pl.thickness_m);
    add_static(
        &mut labels,
        "platform",
        cuboid([pl.depth_x_m, pl.width_y_m, pl.thickness_m]),
        base_from_platform * at(0.0, 0.0, -pl.thickness_m / 2.0),
        pl.color,
    );
    let panel_front_x = pl.depth_x_m / 2.0 - pl.back_panel_thickness_m;
    add_static(
        &mut labels,
        "back_panel",
        cuboid([pl.back_panel_thickness_m, pl.width_y_m, pl.back_panel_height_m]),
        base_from_platform * at(panel_front_x + pl.back_panel_thickness_m / 2.0, 0.0, pl.back_panel_height_m / 2.0),
        pl.back_panel_color,
    );

    let on_platform = |field: &str, pl_at: &Placement| -> Result<Isometry3<f64>, SimError> {
        let [x, y] = pl_at.xy_m;
        finite(&format!("{field}.placement.xy_m[0]"), x)?;
        finite(&format!("{field}.placement.xy_m[1]"), y)?;
        finite(&format!("{field}.placement.yaw_rad"), pl_at.yaw_rad)?;
        if x.abs() > pl.depth_x_m / 2.0 || y.abs() > pl.width_y_m / 2.0 {
            return Err(SimError::invalid(format!("{field}.placement.xy_m"), "outside the platform"));
        }
        Ok(base_from_platform * at(x, y, 0.0) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pl_at.yaw_rad))
    };

    let mut mechanisms = Vec::with_capacity(7);

    // Lever: the flat bar faces the robot and swings sideways about the x axis, so it never
    // points at the camera.
    {
        let l = &p.lever;
        check_positive(
            "lever",
            &[
                ("pivot_size_m[0]", l.pivot_size_m[0]),
                ("pivot_size_m[1]", l.pivot_size_m[1]),
                ("pivot_size_m[2]", l.pivot_size_m[2]),
                ("bar_length_m", l.bar_length_m),
                ("bar_width_m", l.bar_width_m),
                ("bar_thickness_m", l.bar_thickness_m),
                ("knob_radius_m", l.knob_radius_m),
            ],
        )?;
        check_joint("lever", &l.joint)?;
        let base_from_mechanism = on_platform("lever", &l.placement)?;
        let mut b = MechBuilder { name: "lever", labels: &mut labels, parts: Vec::new() };
        let pz = l.pivot_size_m[2];
        let hinge_z = pz - 0.015_f64.min(pz / 2.0);
        b.add("pivot", cuboid(l.pivot_size_m), at(0.0, 0.0, pz / 2.0), false, false, l.pivot_color);
        b.add(
            "handle",
            cuboid([l.bar_thickness_m, l.bar_width_m, l.bar_length_m]),
            at(0.0, 0.0, hinge_z + l.bar_length_m / 2.0),
            true,
            true,
            l.bar_color,
        );
        b.add(
            "knob",
            Shape::Sphere { radius_m: l.knob_radius_m },
            at(0.0, 0.0, hinge_z + l.bar_length_m + 0.6 * l.knob_radius_m),
            true,
            false,
            l.knob_color,
        );
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "lever".into(),
            kind: MechanismKind::Lever,
            base_from_mechanism,
            joint: joint(JointKind::Revolute, Point3::new(0.0, 0.0, hinge_z), Vector3::x(), &l.joint),
            parts,
        });
    }

    // Valve: on the back panel's front face; the mechanism frame's x points into the panel.
    {
        let v = &p.valve;
        finite("valve.along_panel_m", v.along_panel_m)?;
        check_positive(
            "valve",
            &[
                ("height_m", v.height_m),
                ("stem_length_m", v.stem_length_m),
                ("stem_radius_m", v.stem_radius_m),
                ("rim_radius_m", v.rim_radius_m),
                ("tube_radius_m", v.tube_radius_m),
                ("spoke_radius_m", v.spoke_radius_m),
                ("hub_radius_m", v.hub_radius_m),
            ],
        )?;
        check_joint("valve", &v.joint)?;
        if v.spoke_count == 0 || v.spoke_count > 12 {
            return Err(SimError::invalid("valve.spoke_count", format!("{} not in 1..=12", v.spoke_count)));
        }
        if v.tube_radius_m >= v.rim_radius_m / 2.0 || v.hub_radius_m >= v.rim_radius_m {
            return Err(SimError::invalid("valve.tube_radius_m", "tube and hub must be smaller than the rim"));
        }
        let reach = v.rim_radius_m + v.tube_radius_m;
        if v.height_m - reach < 0.005 {
            return Err(SimError::invalid("valve.height_m", "the wheel would touch the platform"));
        }
        if v.along_panel_m.abs() + reach > pl.width_y_m / 2.0 {
            return Err(SimError::invalid("valve.along_panel_m", "the wheel would leave the back panel"));
        }
        let base_from_mechanism = base_from_platform * at(panel_front_x, v.along_panel_m, v.height_m);
        let mut b = MechBuilder { name: "valve", labels: &mut labels, parts: Vec::new() };
        let c = Vector3::new(-v.stem_length_m, 0.0, 0.0);
        b.add(
            "stem",
            cylinder(v.stem_radius_m, v.stem_length_m),
            along(c / 2.0, Vector3::x()),
            false,
            false,
            v.stem_color,
        );
        b.add("hub", cylinder(v.hub_radius_m, 0.04), along(c, Vector3::x()), true, true, v.spoke_color);
        b.add(
            "rim",
            Shape::Torus { major_m: v.rim_radius_m, minor_m: v.tube_radius_m },
            along(c, Vector3::x()),
            true,
            true,
            v.rim_color,
        );
        for k in 0..v.spoke_count {
            let phi = FRAC_PI_2 + TAU * f64::from(k) / f64::from(v.spoke_count);
            let e = Vector3::new(0.0, phi.cos(), phi.sin());
            b.add(
                "spoke",
                cylinder(v.spoke_radius_m, v.rim_radius_m),
                along(c + e * v.rim_radius_m / 2.0, e),
                true,
                true,
                v.spoke_color,
            );
        }
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "valve".into(),
            kind: MechanismKind::ValveWheel,
            base_from_mechanism,
            joint: joint(JointKind::Revolute, Point3::from(c), -Vector3::x(), &v.joint),
            parts,
        });
    }

    // Steering wheel: wheel on a column, its axis tilted up and towards the robot.
    {
        let w = &p.steering_wheel;
        check_positive(
            "steering_wheel",
            &[
                ("column_height_m", w.column_height_m),
                ("column_radius_m", w.column_radius_m),
                ("rim_radius_m", w.rim_radius_m),
                ("tube_radius_m", w.tube_radius_m),
                ("spoke_radius_m", w.spoke_radius_m),
                ("hub_radius_m", w.hub_radius_m),
            ],
        )?;
        finite("steering_wheel.tilt_rad", w.tilt_rad)?;
        check_joint("steering_wheel", &w.joint)?;
        if !(0.0..=1.2).contains(&w.tilt_rad) {
            return Err(SimError::invalid("steering_wheel.tilt_rad", format!("{} not in [0, 1.2]", w.tilt_rad)));
        }
        if w.spoke_count == 0 || w.spoke_count > 12 {
            return Err(SimError::invalid("steering_wheel.spoke_count", format!("{} not in 1..=12", w.spoke_count)));
        }
        if w.tube_radius_m >= w.rim_radius_m / 2.0 || w.hub_radius_m >= w.rim_radius_m {
            return Err(SimError::invalid("steering_wheel.tube_radius_m", "tube and hub must be smaller than the rim"));
        }
        if w.column_height_m - w.rim_radius_m * w.tilt_rad.sin() - w.tube_radius_m < 0.02 {
            return Err(SimError::invalid(
                "steering_wheel.column_height_m",
                "the tilted wheel would touch the platform",
            ));
        }
        let base_from_mechanism = on_platform("steering_wheel", &w.placement)?;
        let mut b = MechBuilder { name: "steering_wheel", labels: &mut labels, parts: Vec::new() };
        let plate = 0.012;
        b.add("base", cuboid([0.14, 0.14, plate]), at(0.0, 0.0, plate / 2.0), false, false, w.column_color);
        let col_len = w.column_height_m - plate;
        b.add(
            "column",
            cylinder(w.column_radius_m, col_len),
            at(0.0, 0.0, plate + col_len / 2.0),
            false,
            false,
            w.column_color,
        );
        let a = Vector3::new(-w.tilt_rad.sin(), 0.0, w.tilt_rad.cos());
        let e1 = Vector3::new(w.tilt_rad.cos(), 0.0, w.tilt_rad.sin());
        let e2 = Vector3::y();
        let c = Vector3::new(0.0, 0.0, w.column_height_m);
        b.add("hub", cylinder(w.hub_radius_m, 0.05), along(c, a), true, true, w.spoke_color);
        b.add(
            "rim",
            Shape::Torus { major_m: w.rim_radius_m, minor_m: w.tube_radius_m },
            along(c, a),
            true,
            true,
            w.rim_color,
        );
        for k in 0..w.spoke_count {
            let phi = -FRAC_PI_2 + TAU * f64::from(k) / f64::from(w.spoke_count);
            let e = e1 * phi.cos() + e2 * phi.sin();
            b.add(
                "spoke",
                cylinder(w.spoke_radius_m, w.rim_radius_m),
                along(c + e * w.rim_radius_m / 2.0, e),
                true,
                true,
                w.spoke_color,
            );
        }
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "steering_wheel".into(),
            kind: MechanismKind::SteeringWheel,
            base_from_mechanism,
            joint: joint(JointKind::Revolute, Point3::from(c), a, &w.joint),
            parts,
        });
    }

    // Box with flap: hinge on the far top edge, positive angles open it.
    {
        let bx = &p.box_flap;
        let [sx, sy, sz] = bx.size_m;
        let th = bx.wall_thickness_m;
        check_positive(
            "box_flap",
            &[("size_m[0]", sx), ("size_m[1]", sy), ("size_m[2]", sz), ("wall_thickness_m", th)],
        )?;
        if 4.0 * th >= sx.min(sy).min(sz) {
            return Err(SimError::invalid("box_flap.wall_thickness_m", "too thick for the box"));
        }
        check_joint("box_flap", &bx.joint)?;
        let base_from_mechanism = on_platform("box_flap", &bx.placement)?;
        let mut b = MechBuilder { name: "box_flap", labels: &mut labels, parts: Vec::new() };
        let wall_h = sz - th;
        b.add("box", cuboid([sx, sy, th]), at(0.0, 0.0, th / 2.0), false, false, bx.color);
        for s in [-1.0, 1.0] {
            b.add(
                "box",
                cuboid([th, sy, wall_h]),
                at(s * (sx - th) / 2.0, 0.0, th + wall_h / 2.0),
                false,
                false,
                bx.color,
            );
            b.add(
                "box",
                cuboid([sx - 2.0 * th, th, wall_h]),
                at(0.0, s * (sy - th) / 2.0, th + wall_h / 2.0),
                false,
                false,
                bx.color,
            );
        }
        b.add("flap", cuboid([sx, sy, th]), at(0.0, 0.0, sz + th / 2.0), true, true, bx.flap_color);
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "box_flap".into(),
            kind: MechanismKind::BoxFlap,
            base_from_mechanism,
            joint: joint(JointKind::Revolute, Point3::new(sx / 2.0, 0.0, sz), Vector3::y(), &bx.joint),
            parts,
        });
    }

    // Drawer: a solid cabinet; the tray hidden inside it slides out towards the robot (-x).
    {
        let d = &p.drawer;
        let [cx, cy, cz] = d.cabinet_size_m;
        check_positive(
            "drawer",
            &[
                ("cabinet_size_m[0]", cx),
                ("cabinet_size_m[1]", cy),
                ("cabinet_size_m[2]", cz),
                ("front_thickness_m", d.front_thickness_m),
                ("handle_length_m", d.handle_length_m),
                ("handle_radius_m", d.handle_radius_m),
            ],
        )?;
        if cx.min(cy).min(cz) < 0.1 || d.handle_length_m > cy - 0.04 {
            return Err(SimError::invalid("drawer.cabinet_size_m", "cabinet under 0.1 m or narrower than the handle"));
        }
        check_joint("drawer", &d.joint)?;
        if d.joint.lower < 0.0 || d.joint.upper > cx - 0.03 {
            return Err(SimError::invalid(
                "drawer.joint.upper",
                "the stroke must lie within [0, cabinet depth - 0.03]",
            ));
        }
        let base_from_mechanism = on_platform("drawer", &d.placement)?;
        let mut b = MechBuilder { name: "drawer", labels: &mut labels, parts: Vec::new() };
        b.add("cabinet", cuboid([cx, cy, cz]), at(0.0, 0.0, cz / 2.0), false, false, d.cabinet_color);
        let ft = d.front_thickness_m;
        let front_x = -cx / 2.0 - ft / 2.0;
        b.add("front", cuboid([ft, cy - 0.03, cz - 0.03]), at(front_x, 0.0, cz / 2.0), true, true, d.front_color);
        let standoff = 0.03;
        let hz = cz / 2.0 + 0.01;
        b.add(
            "handle",
            cylinder(d.handle_radius_m, d.handle_length_m),
            along(Vector3::new(-cx / 2.0 - ft - standoff, 0.0, hz), Vector3::y()),
            true,
            false,
            d.handle_color,
        );
        for s in [-1.0, 1.0] {
            b.add(
                "handle",
                cylinder(d.handle_radius_m * 0.8, standoff),
                along(
                    Vector3::new(-cx / 2.0 - ft - standoff / 2.0, s * (d.handle_length_m / 2.0 - 0.01), hz),
                    Vector3::x(),
                ),
                true,
                false,
                d.handle_color,
            );
        }
        // The tray: bottom, two sides and a back, inside the cabinet when closed.
        let (tx0, tx1) = (-cx / 2.0, cx / 2.0 - 0.02);
        let (ty, tz0, tz1, tw) = (cy / 2.0 - 0.025, 0.02, cz - 0.035, 0.008);
        let tray = d.front_color.map(|v| (f32::from(v) * 0.8) as u8);
        b.add("tray", cuboid([tx1 - tx0, 2.0 * ty, tw]), at((tx0 + tx1) / 2.0, 0.0, tz0 + tw / 2.0), true, false, tray);
        for s in [-1.0, 1.0] {
            b.add(
                "tray",
                cuboid([tx1 - tx0, tw, tz1 - tz0]),
                at((tx0 + tx1) / 2.0, s * (ty - tw / 2.0), (tz0 + tz1) / 2.0),
                true,
                false,
                tray,
            );
        }
        b.add("tray", cuboid([tw, 2.0 * ty, tz1 - tz0]), at(tx1 - tw / 2.0, 0.0, (tz0 + tz1) / 2.0), true, false, tray);
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "drawer".into(),
            kind: MechanismKind::Drawer,
            base_from_mechanism,
            joint: joint(JointKind::Prismatic, Point3::new(front_x, 0.0, cz / 2.0), -Vector3::x(), &d.joint),
            parts,
        });
    }

    // Soda box: lifts straight up off its mat.
    {
        let s = &p.soda_box;
        let [sx, sy, sz] = s.size_m;
        check_positive("soda_box", &[("size_m[0]", sx), ("size_m[1]", sy), ("size_m[2]", sz)])?;
        check_joint("soda_box", &s.joint)?;
        if s.joint.lower < 0.0 {
            return Err(SimError::invalid("soda_box.joint.lower", "the box cannot sink into its mat"));
        }
        let base_from_mechanism = on_platform("soda_box", &s.placement)?;
        let mut b = MechBuilder { name: "soda_box", labels: &mut labels, parts: Vec::new() };
        let mat = 0.004;
        b.add("mat", cuboid([sx + 0.04, sy + 0.04, mat]), at(0.0, 0.0, mat / 2.0), false, false, s.mat_color);
        b.add("box", cuboid([sx, sy, sz]), at(0.0, 0.0, mat + sz / 2.0), true, true, s.color);
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "soda_box".into(),
            kind: MechanismKind::SodaBox,
            base_from_mechanism,
            joint: joint(JointKind::Prismatic, Point3::new(0.0, 0.0, mat + sz / 2.0), Vector3::z(), &s.joint),
            parts,
        });
    }

    // Faucet: the flat handle turns about the vertical stem; the spout points away.
    {
        let f = &p.faucet;
        let [bx, by, bz] = f.base_size_m;
        check_positive(
            "faucet",
            &[
                ("base_size_m[0]", bx),
                ("base_size_m[1]", by),
                ("base_size_m[2]", bz),
                ("stem_radius_m", f.stem_radius_m),
                ("stem_height_m", f.stem_height_m),
                ("spout_length_m", f.spout_length_m),
                ("handle_length_m", f.handle_length_m),
                ("handle_width_m", f.handle_width_m),
                ("handle_thickness_m", f.handle_thickness_m),
            ],
        )?;
        check_joint("faucet", &f.joint)?;
        let base_from_mechanism = on_platform("faucet", &f.placement)?;
        let mut b = MechBuilder { name: "faucet", labels: &mut labels, parts: Vec::new() };
        let r = f.stem_radius_m;
        b.add("base", cuboid(f.base_size_m), at(0.0, 0.0, bz / 2.0), false, false, f.body_color);
        b.add(
            "stem",
            cylinder(r, f.stem_height_m),
            at(0.0, 0.0, bz + f.stem_height_m / 2.0),
            false,
            false,
            f.body_color,
        );
        b.add(
            "spout",
            cylinder(0.8 * r, f.spout_length_m),
            along(Vector3::new(f.spout_length_m / 2.0, 0.0, bz + 0.4 * f.stem_height_m), Vector3::x()),
            false,
            false,
            f.body_color,
        );
        let hub_h = 0.025;
        let hz = bz + f.stem_height_m + hub_h / 2.0;
        // The hub is moulded with the handle (same colour, its top 7.5 mm above the handle's):
        // one rigid part to grasp and track.
        b.add("hub", cylinder(1.6 * r, hub_h), at(0.0, 0.0, hz), true, true, f.handle_color);
        b.add(
            "handle",
            cuboid([f.handle_length_m, f.handle_width_m, f.handle_thickness_m]),
            at(-f.handle_length_m / 2.0, 0.0, hz),
            true,
            true,
            f.handle_color,
        );
        let parts = b.parts;
        mechanisms.push(Mechanism {
            name: "faucet".into(),
            kind: MechanismKind::Faucet,
            base_from_mechanism,
            joint: joint(JointKind::Revolute, Point3::origin(), Vector3::z(), &f.joint),
            parts,
        });
    }

    // Mechanisms must stay clear of each other over their whole joint ranges.
    let swept: Vec<_> = mechanisms.iter().map(Mechanism::swept_bounds_in_base).collect();
    for i in 0..mechanisms.len() {
        for j in i + 1..mechanisms.len() {
            let (a0, a1) = &swept[i];
            let (b0, b1) = &swept[j];
            let disjoint = (0..3).any(|k| a1[k] <= b0[k] || b1[k] <= a0[k]);
            if !disjoint {
                return Err(SimError::Overlap { a: mechanisms[i].name.clone(), b: mechanisms[j].name.clone() });
            }
        }
    }

    Ok(Scene { mechanisms, statics, labels: labels.0, params: p.clone() })
}
