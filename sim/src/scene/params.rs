//! The seed-free description of a busy box: every size, pose, colour and joint.
//!
//! Frames: the platform frame has its origin at the centre of the platform's top surface, x
//! pointing away from the robot, y left, z up. A mechanism's frame sits on the platform top at
//! its placement (the valve's on the back panel's front face), x away from the robot: a
//! mechanism's front faces -x, towards the robot.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// An 8-bit RGB colour.
pub type Rgb = [u8; 3];

/// A joint's value and limits (radians for revolute, metres for prismatic joints).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointParams {
    pub value: f64,
    pub lower: f64,
    pub upper: f64,
}

/// Where a mechanism stands on the platform (platform frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Position of the mechanism frame's origin on the platform top, metres.
    pub xy_m: [f64; 2],
    /// Rotation about the platform's z axis, radians.
    pub yaw_rad: f64,
}

/// The table in front of the robot (`base_link` frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableParams {
    /// x of the table edge nearest the robot, metres (along the table's centre line).
    pub near_edge_x_m: f64,
    pub center_y_m: f64,
    /// Rotation about base z around the table's centre, radians.
    pub yaw_rad: f64,
    /// Height of the table top surface, metres.
    pub top_z_m: f64,
    /// Extent along the table's x (away from the robot), metres.
    pub depth_x_m: f64,
    /// Extent along the table's y, metres.
    pub width_y_m: f64,
    pub thickness_m: f64,
    /// Side of the square legs, metres.
    pub leg_width_m: f64,
    pub color: Rgb,
    pub leg_color: Rgb,
}

/// The board on the table that carries the mechanisms, with a vertical back panel for the valve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlatformParams {
    /// Centre of the platform relative to the table top's centre (table frame), metres.
    pub offset_xy_m: [f64; 2],
    pub depth_x_m: f64,
    pub width_y_m: f64,
    pub thickness_m: f64,
    /// Height of the back panel above the platform top, metres.
    pub back_panel_height_m: f64,
    pub back_panel_thickness_m: f64,
    pub color: Rgb,
    pub back_panel_color: Rgb,
}

/// A lever: pivot block, flat bar handle and knob; the bar swings sideways about the x axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeverParams {
    pub placement: Placement,
    /// Pivot block extents (x, y, z), metres.
    pub pivot_size_m: [f64; 3],
    pub bar_length_m: f64,
    pub bar_width_m: f64,
    pub bar_thickness_m: f64,
    pub knob_radius_m: f64,
    pub pivot_color: Rgb,
    pub bar_color: Rgb,
    pub knob_color: Rgb,
    pub joint: JointParams,
}

/// A valve wheel on the back panel, facing the robot; turns about its own axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValveParams {
    /// Position along the back panel (platform y), metres.
    pub along_panel_m: f64,
    /// Height of the wheel's centre above the platform top, metres.
    pub height_m: f64,
    /// Distance of the wheel from the panel along the stem, metres.
    pub stem_length_m: f64,
    pub stem_radius_m: f64,
    pub rim_radius_m: f64,
    pub tube_radius_m: f64,
    pub spoke_count: u32,
    pub spoke_radius_m: f64,
    pub hub_radius_m: f64,
    pub rim_color: Rgb,
    pub spoke_color: Rgb,
    pub stem_color: Rgb,
    pub joint: JointParams,
}

/// A steering wheel on a column, its axis tilted from vertical towards the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteeringWheelParams {
    pub placement: Placement,
    /// Height of the wheel's centre above the platform top, metres.
    pub column_height_m: f64,
    pub column_radius_m: f64,
    /// Tilt of the wheel's axis from vertical towards the robot (-x), radians.
    pub tilt_rad: f64,
    pub rim_radius_m: f64,
    pub tube_radius_m: f64,
    pub spoke_count: u32,
    pub spoke_radius_m: f64,
    pub hub_radius_m: f64,
    pub rim_color: Rgb,
    pub spoke_color: Rgb,
    pub column_color: Rgb,
    pub joint: JointParams,
}

/// An open-top cardboard box with a flap hinged on its far top edge (0 = closed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxFlapParams {
    pub placement: Placement,
    /// Outer extents (x, y, z), metres.
    pub size_m: [f64; 3],
    pub wall_thickness_m: f64,
    pub color: Rgb,
    pub flap_color: Rgb,
    pub joint: JointParams,
}

/// A cabinet with a drawer sliding out towards the robot (0 = closed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawerParams {
    pub placement: Placement,
    /// Cabinet extents (x, y, z), metres.
    pub cabinet_size_m: [f64; 3],
    pub front_thickness_m: f64,
    pub handle_length_m: f64,
    pub handle_radius_m: f64,
    pub cabinet_color: Rgb,
    pub front_color: Rgb,
    pub handle_color: Rgb,
    pub joint: JointParams,
}

/// A soda box on a mat that lifts straight up (0 = resting on the mat).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SodaBoxParams {
    pub placement: Placement,
    /// Box extents (x, y, z), metres.
    pub size_m: [f64; 3],
    pub color: Rgb,
    pub mat_color: Rgb,
    pub joint: JointParams,
}

/// A faucet: base, stem and spout, with a flat handle turning about the stem (0 = handle
/// pointing at the robot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaucetParams {
    pub placement: Placement,
    /// Base block extents (x, y, z), metres.
    pub base_size_m: [f64; 3],
    pub stem_radius_m: f64,
    pub stem_height_m: f64,
    pub spout_length_m: f64,
    pub handle_length_m: f64,
    pub handle_width_m: f64,
    pub handle_thickness_m: f64,
    pub body_color: Rgb,
    pub handle_color: Rgb,
    pub joint: JointParams,
}

/// Everything that defines a busy box scene, in the PR2's `base_link` frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BusyBoxParams {
    /// Height of the floor plane, metres (PR2: -0.051, base_link sits above the floor).
    pub floor_z_m: f64,
    /// x of the back wall plane, metres.
    pub wall_x_m: f64,
    pub floor_color: Rgb,
    pub wall_color: Rgb,
    pub table: TableParams,
    pub platform: PlatformParams,
    pub lever: LeverParams,
    pub valve: ValveParams,
    pub steering_wheel: SteeringWheelParams,
    pub box_flap: BoxFlapParams,
    pub drawer: DrawerParams,
    pub soda_box: SodaBoxParams,
    pub faucet: FaucetParams,
}

// Layout rows on the platform: low mechanisms and the drawer (which slides towards the robot)
// in front, taller ones behind; the valve hangs on the back panel behind the soda box.
const FRONT_ROW_X_M: f64 = -0.22;
const MID_ROW_X_M: f64 = 0.1;
const COLUMNS_Y_M: [f64; 3] = [0.37, 0.0, -0.37];

fn at(x: f64, y: f64) -> Placement {
    Placement { xy_m: [x, y], yaw_rad: 0.0 }
}

fn joint(value: f64, lower: f64, upper: f64) -> JointParams {
    JointParams { value, lower, upper }
}

impl Default for BusyBoxParams {
    fn default() -> Self {
        BusyBoxParams {
            floor_z_m: -0.051,
            wall_x_m: 4.5,
            floor_color: [110, 110, 115],
            wall_color: [205, 200, 190],
            table: TableParams {
                near_edge_x_m: 0.6,
                center_y_m: 0.0,
                yaw_rad: 0.0,
                top_z_m: 0.72,
                depth_x_m: 0.8,
                width_y_m: 1.2,
                thickness_m: 0.03,
                leg_width_m: 0.05,
                color: [150, 105, 65],
                leg_color: [90, 90, 95],
            },
            platform: PlatformParams {
                offset_xy_m: [0.02, 0.0],
                depth_x_m: 0.72,
                width_y_m: 1.14,
                thickness_m: 0.02,
                back_panel_height_m: 0.45,
                back_panel_thickness_m: 0.02,
                color: [205, 180, 135],
                back_panel_color: [185, 165, 125],
            },
            lever: LeverParams {
                placement: at(FRONT_ROW_X_M, COLUMNS_Y_M[0]),
                pivot_size_m: [0.06, 0.09, 0.05],
                bar_length_m: 0.18,
                bar_width_m: 0.035,
                bar_thickness_m: 0.012,
                knob_radius_m: 0.02,
                pivot_color: [70, 70, 75],
                bar_color: [225, 185, 40],
                knob_color: [30, 30, 30],
                joint: joint(0.2, -0.7, 0.7),
            },
            valve: ValveParams {
                along_panel_m: 0.37,
                height_m: 0.28,
                stem_length_m: 0.07,
                stem_radius_m: 0.012,
                rim_radius_m: 0.12,
                tube_radius_m: 0.013,
                spoke_count: 4,
                spoke_radius_m: 0.007,
                hub_radius_m: 0.025,
                rim_color: [200, 30, 30],
                spoke_color: [170, 25, 25],
                stem_color: [150, 150, 155],
                joint: joint(0.0, -6.0, 6.0),
            },
            steering_wheel: SteeringWheelParams {
                placement: at(MID_ROW_X_M, COLUMNS_Y_M[1]),
                column_height_m: 0.16,
                column_radius_m: 0.02,
                tilt_rad: 0.7,
                rim_radius_m: 0.17,
                tube_radius_m: 0.015,
                spoke_count: 3,
                spoke_radius_m: 0.009,
                hub_radius_m: 0.03,
                rim_color: [45, 45, 50],
                spoke_color: [160, 160, 165],
                column_color: [100, 100, 105],
                joint: joint(0.0, -6.2, 6.2),
            },
            box_flap: BoxFlapParams {
                placement: at(MID_ROW_X_M, COLUMNS_Y_M[2]),
                size_m: [0.22, 0.28, 0.16],
                wall_thickness_m: 0.006,
                color: [170, 125, 80],
                flap_color: [190, 145, 95],
                joint: joint(0.6, 0.0, 1.6),
            },
            drawer: DrawerParams {
                placement: at(FRONT_ROW_X_M, COLUMNS_Y_M[2]),
                cabinet_size_m: [0.24, 0.28, 0.16],
                front_thickness_m: 0.015,
                handle_length_m: 0.12,
                handle_radius_m: 0.007,
                cabinet_color: [225, 225, 215],
                front_color: [120, 160, 90],
                handle_color: [170, 170, 175],
                joint: joint(0.05, 0.0, 0.16),
            },
            soda_box: SodaBoxParams {
                placement: at(MID_ROW_X_M, COLUMNS_Y_M[0]),
                size_m: [0.12, 0.24, 0.11],
                color: [30, 80, 190],
                mat_color: [60, 60, 60],
                joint: joint(0.0, 0.0, 0.25),
            },
            faucet: FaucetParams {
                placement: at(FRONT_ROW_X_M, COLUMNS_Y_M[1]),
                base_size_m: [0.08, 0.10, 0.03],
                stem_radius_m: 0.012,
                stem_height_m: 0.06,
                spout_length_m: 0.1,
                handle_length_m: 0.13,
                handle_width_m: 0.035,
                handle_thickness_m: 0.01,
                body_color: [185, 185, 190],
                handle_color: [60, 120, 200],
                joint: joint(0.3, -1.5, 1.5),
            },
        }
    }
}

/// Uniform in [-a, a].
fn jitter(rng: &mut Pcg64Mcg, a: f64) -> f64 {
    rng.random_range(-a..=a)
}

fn scale(rng: &mut Pcg64Mcg, v: f64, rel: f64) -> f64 {
    v * (1.0 + jitter(rng, rel))
}

fn tint(rng: &mut Pcg64Mcg, c: Rgb) -> Rgb {
    c.map(|v| (f64::from(v) + jitter(rng, 12.0)).round().clamp(0.0, 255.0) as u8)
}

fn value_in(rng: &mut Pcg64Mcg, j: &mut JointParams) {
    j.value = rng.random_range(j.lower..=j.upper);
}

/// The PR2's base footprint: a square of this half side about the `base_link` origin, metres.
pub const PR2_BASE_HALF_SIDE_M: f64 = 0.334;
/// Height of the PR2's base above the floor, metres: a table top may overhang the base above
/// this, its legs may not stand on the footprint.
pub const PR2_BASE_HEIGHT_M: f64 = 0.3;

impl BusyBoxParams {
    /// The same busy box with the robot stepped by (`dx_m`, `dy_m`) in its own base frame,
    /// without turning. Everything here is given in `base_link`, so this moves the table (and
    /// with it the platform, every mechanism and the back wall) by (-`dx_m`, -`dy_m`); the
    /// floor and the joint values stay. Positive `dx_m` walks towards the table, positive `dy_m`
    /// steps to the robot's left. Works for any table yaw (the table moves rigidly).
    pub fn with_robot_moved_by(mut self, dx_m: f64, dy_m: f64) -> Self {
        self.table.near_edge_x_m -= dx_m;
        self.table.center_y_m -= dy_m;
        self.wall_x_m -= dx_m;
        self
    }

    /// Where [`BusyBoxParams::right_arm_reach`] puts the robot relative to the default layout:
    /// (dx, dy) for [`BusyBoxParams::with_robot_moved_by`], metres.
    pub const RIGHT_ARM_REACH_ROBOT_MOVE_M: [f64; 2] = [0.25, 0.2];

    /// The default busy box with the PR2 standing where its right arm reaches the box flap,
    /// lever, soda box, valve wheel and drawer over the motions the tasks ask for, seen by the
    /// Kinect at [`crate::HeadPose::RIGHT_ARM_REACH`] (the planner's torso must be
    /// [`crate::HeadPose::RIGHT_ARM_REACH`]'s `torso_lift_m`).
    ///
    /// The robot stands [`BusyBoxParams::RIGHT_ARM_REACH_ROBOT_MOVE_M`] from the default stance
    /// (closer to the table and to the left, so the right shoulder sits between the box's
    /// columns). One layout change: the valve wheel, which hangs on the back panel out of any
    /// reach, sits on a longer stem, closer to the robot (see the body).
    pub fn right_arm_reach() -> Self {
        let [dx, dy] = Self::RIGHT_ARM_REACH_ROBOT_MOVE_M;
        let mut p = BusyBoxParams::default().with_robot_moved_by(dx, dy);
        // The soda box is 0.12 m deep: too wide for the PR2 gripper (0.09 m). A slimmer box
        // (0.075 m) is grasped from above across its depth.
        p.soda_box.size_m[0] = 0.075;
        // The valve on the back panel is ~1.1 m ahead of the shoulder (the arm reaches ~0.95 m
        // at full stretch). It stands off the panel on a long stem instead, hanging over the
        // soda box: high enough to clear the box lifted to its (now lower) limit.
        p.soda_box.joint.upper = 0.12;
        p.valve.stem_length_m = 0.33;
        p.valve.height_m = 0.38;
        p.platform.back_panel_height_m = 0.6;
        // Rearranged so every task's part lies within the right arm's reach. Front row: the
        // lever (left, unchanged), the soda box straight ahead of the right shoulder (centre,
        // grasped from above across its depth) and the box with the flap (right). Mid row: the
        // faucet under the over-hanging valve (left), the drawer (centre) and the steering
        // wheel (right, no task). The drawer sits behind the soda box: a tall cabinet lifts its
        // handle well above the box, so the hand comes in over it, and its stroke stops short
        // of the box.
        p.soda_box.placement = at(FRONT_ROW_X_M, COLUMNS_Y_M[1]);
        p.box_flap.placement = at(FRONT_ROW_X_M, COLUMNS_Y_M[2]);
        p.faucet.placement = at(MID_ROW_X_M, COLUMNS_Y_M[0]);
        p.drawer.placement = at(0.11, COLUMNS_Y_M[1]);
        p.drawer.cabinet_size_m[2] = 0.4;
        p.drawer.joint = joint(0.0, 0.0, 0.09);
        p.steering_wheel.placement = at(MID_ROW_X_M, COLUMNS_Y_M[2]);
        // The flap starts nearly closed, so its free edge stays low and near while it opens.
        p.box_flap.joint = joint(0.1, 0.0, 1.6);
        p
    }

    /// A random but valid layout: table pose and height, which mechanism stands in which column
    /// of its row, positions, yaws, sizes, colours and joint values, all within realistic
    /// ranges. Draws are repeated (deterministically) until [`crate::Scene::busy_box`] accepts
    /// the layout, so mechanisms never touch anywhere along their joint ranges.
    pub fn random(seed: u64) -> Self {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        for _ in 0..256 {
            let p = BusyBoxParams::draw(&mut rng);
            if crate::Scene::busy_box(&p).is_ok() {
                return p;
            }
        }
        // Practically unreachable (a draw is accepted most of the time); the default is valid.
        BusyBoxParams::default()
    }

    fn draw(r: &mut Pcg64Mcg) -> Self {
        let mut p = BusyBoxParams::default();

        p.table.near_edge_x_m = r.random_range(0.56..=0.64);
        p.table.center_y_m = jitter(r, 0.04);
        p.table.yaw_rad = jitter(r, 0.05);
        p.table.top_z_m = r.random_range(0.70..=0.75);
        p.table.depth_x_m = r.random_range(0.78..=0.84);
        p.table.width_y_m = r.random_range(1.16..=1.3);
        p.table.color = tint(r, p.table.color);
        p.platform.offset_xy_m = [jitter(r, 0.015) + 0.02, jitter(r, 0.01)];
        p.platform.color = tint(r, p.platform.color);
        p.platform.back_panel_color = tint(r, p.platform.back_panel_color);
        p.floor_color = tint(r, p.floor_color);
        p.wall_color = tint(r, p.wall_color);
        p.wall_x_m = r.random_range(4.3..=5.0);

        // Which column each mechanism of a row takes.
        let mut front = [0usize, 1, 2];
        let mut mid = [0usize, 1, 2];
        shuffle(r, &mut front);
        shuffle(r, &mut mid);
        let spot = |r: &mut Pcg64Mcg, row_x: f64, col: usize, yaw: f64| Placement {
            xy_m: [row_x + jitter(r, 0.015), COLUMNS_Y_M[col] + jitter(r, 0.02)],
            yaw_rad: jitter(r, yaw),
        };

        let l = &mut p.lever;
        l.placement = spot(r, FRONT_ROW_X_M, front[0], 0.2);
        l.bar_length_m = scale(r, l.bar_length_m, 0.12);
        l.bar_width_m = scale(r, l.bar_width_m, 0.12);
        l.knob_radius_m = scale(r, l.knob_radius_m, 0.15);
        l.bar_color = tint(r, l.bar_color);
        l.pivot_color = tint(r, l.pivot_color);
        value_in(r, &mut l.joint);

        let f = &mut p.faucet;
        f.placement = spot(r, FRONT_ROW_X_M, front[1], 0.2);
        f.handle_length_m = scale(r, f.handle_length_m, 0.1);
        f.handle_width_m = scale(r, f.handle_width_m, 0.1);
        f.stem_height_m = scale(r, f.stem_height_m, 0.2);
        f.handle_color = tint(r, f.handle_color);
        f.body_color = tint(r, f.body_color);
        value_in(r, &mut f.joint);

        let d = &mut p.drawer;
        d.placement = spot(r, FRONT_ROW_X_M, front[2], 0.1);
        d.cabinet_size_m = [
            scale(r, d.cabinet_size_m[0], 0.06),
            scale(r, d.cabinet_size_m[1], 0.06),
            scale(r, d.cabinet_size_m[2], 0.1),
        ];
        d.front_color = tint(r, d.front_color);
        d.cabinet_color = tint(r, d.cabinet_color);
        value_in(r, &mut d.joint);

        let s = &mut p.soda_box;
        s.placement = spot(r, MID_ROW_X_M, mid[0], 0.2);
        s.size_m = [scale(r, s.size_m[0], 0.1), scale(r, s.size_m[1], 0.1), scale(r, s.size_m[2], 0.1)];
        s.color = tint(r, s.color);
        value_in(r, &mut s.joint);

        let w = &mut p.steering_wheel;
        w.placement = spot(r, MID_ROW_X_M, mid[1], 0.2);
        w.rim_radius_m = r.random_range(0.15..=0.18);
        w.tube_radius_m = r.random_range(0.012..=0.018);
        w.tilt_rad = r.random_range(0.6..=0.8);
        w.rim_color = tint(r, w.rim_color);
        value_in(r, &mut w.joint);

        let b = &mut p.box_flap;
        b.placement = spot(r, MID_ROW_X_M, mid[2], 0.2);
        b.size_m = [scale(r, b.size_m[0], 0.08), scale(r, b.size_m[1], 0.08), scale(r, b.size_m[2], 0.1)];
        b.color = tint(r, b.color);
        b.flap_color = tint(r, b.flap_color);
        value_in(r, &mut b.joint);

        // The valve hangs behind the soda box, the one low mechanism of the middle row.
        let v = &mut p.valve;
        v.along_panel_m = COLUMNS_Y_M[mid[0]] + jitter(r, 0.04);
        v.height_m = r.random_range(0.27..=0.3);
        v.rim_radius_m = r.random_range(0.10..=0.13);
        v.tube_radius_m = r.random_range(0.010..=0.015);
        v.spoke_count = r.random_range(3..=5);
        v.rim_color = tint(r, v.rim_color);
        value_in(r, &mut v.joint);

        p
    }
}

fn shuffle(rng: &mut Pcg64Mcg, a: &mut [usize; 3]) {
    // Fisher-Yates, written out so the layout depends only on rand's integer sampling.
    for i in (1..a.len()).rev() {
        let j = rng.random_range(0..=i);
        a.swap(i, j);
    }
}
