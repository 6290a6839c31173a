//! The manual level: the supervisor paints the part and sets segment, axis and grasp
//! himself.

use anyhow::{Context as _, bail};
use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::{self as pb, JointKind, TaskPhase};

use super::report::{angle_deg, distance_to_axis};
use super::session::last_event;
use super::view::{View, nearest_part_point, part_centre};
use super::{Attempt, PLAN_SHARE, Supervisor, TaskReport};

/// Grasps the manual supervisor previews before he gives up.
const MANUAL_MAX_GRASP_TRIES: usize = 30;
/// Manual tiles: the supervisor paints the part with squares this big (pixels), each at
/// least this share on the part.
const TILE_PX: u32 = 8;
const TILE_ON_PART: f64 = 0.7;
/// The face he paints: the part's surface within this of his grasp point, and the band
/// around its plane that belongs to it.
const FACE_RADIUS_M: f64 = 0.03;
const FACE_BAND_M: f64 = 0.01;

impl Supervisor {
    /// The manual level: the supervisor paints the part with small rectangles, sets the axis,
    /// grasp point and force by hand, picks a grasp and approves.
    pub(super) async fn manual(&mut self, at: Attempt<'_>, report: &mut TaskReport) -> anyhow::Result<()> {
        let Attempt { task, truth, view } = at;
        // He paints the face where the hand goes (all of the part without a preference).
        let face = task
            .grasp_hint_m
            .and_then(|h| nearest_part_point(view, &truth.target_labels, &Point3::from(h)))
            .and_then(|p| local_face(view, &truth.target_labels, &p));
        let tiles = part_tiles(view, &truth.target_labels, face);
        if tiles.is_empty() {
            bail!("the part is not in view");
        }
        for r in &tiles {
            self.act(
                Action::Select(pb::SelectionStep { op: pb::SelectOp::Add as i32, rect: Some(*r), view: None }),
                true,
            )
            .await?;
        }
        let s = self.act(Action::AcceptSegment(pb::Empty {}), true).await?;
        if s.phase() != TaskPhase::SegmentAccepted {
            bail!("segment not accepted: {}", last_event(&s));
        }
        let (affordance, grasp) = Self::hand_affordance(at, report)?;
        self.act(Action::SetAffordance(affordance), true).await?;
        let s = self.act(Action::PlanGrasps(pb::Empty {}), true).await?;
        if s.grasps.is_empty() {
            bail!("no grasp candidates: {}", last_event(&s));
        }
        // He picks the best-looking grasp near his grasp point; when the robot cannot
        // reach it, the next one, through every candidate shown as reachable (the flag
        // leaves out the free motion to the pre-grasp, and the motion itself).
        let mut order: Vec<(usize, f64)> = s
            .grasps
            .iter()
            .enumerate()
            // The view greys out what the arm cannot reach.
            .filter(|(_, g)| g.reachable)
            .map(|(i, g)| {
                (i, g.quality - 4.0 * (Vector3::from(g.position_in_base.unwrap_or_default()) - grasp.coords).norm())
            })
            .collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut last_try = match s.grasps.iter().find(|g| !g.reachable) {
            Some(g) if order.is_empty() => format!("no reachable candidate; the best: {}", g.unreachable_reason),
            _ => String::from("no reachable candidate"),
        };
        for &(i, _) in order.iter().take(MANUAL_MAX_GRASP_TRIES) {
            self.act(Action::ChooseGrasp(pb::ChooseGrasp { index: Some(i as u32) }), true).await?;
            let s = self.act(Action::Preview(pb::Empty {}), true).await?;
            last_try = format!("grasp {i}: {}", last_event(&s));
            if s.phase() == TaskPhase::Previewed && s.plan.as_ref().is_some_and(|p| p.reachable_fraction >= PLAN_SHARE)
            {
                report.grasp_quality = Some(s.grasps[i].quality);
                let s = self.act(Action::Execute(pb::Empty {}), true).await?;
                if !matches!(s.phase(), TaskPhase::Executing | TaskPhase::Succeeded) {
                    bail!("execution did not start: {}", last_event(&s));
                }
                return Ok(());
            }
        }
        bail!("none of the grasps he tried gives a full plan (of {} reachable; last, {last_try})", order.len())
    }

    /// The affordance as the supervisor sets it by hand: he clicks the grasp point on the
    /// part (the middle of its pixels, on the depth) and places the axis with the 3D handles,
    /// which we model as the true axis off by a hand's 2 degrees and 5 mm.
    pub(super) fn hand_affordance(
        at: Attempt<'_>,
        report: &mut TaskReport,
    ) -> anyhow::Result<(pb::Affordance, Point3<f64>)> {
        let Attempt { task, truth, view } = at;
        let grasp = match task.grasp_hint_m {
            Some(h) => nearest_part_point(view, &truth.target_labels, &Point3::from(h)),
            None => part_centre(view, &truth.target_labels),
        }
        .context("no depth on the part")?;
        let axis_true = Vector3::from(truth.state.axis_direction_in_base.unwrap_or_default()).normalize();
        let tilt = Unit::new_normalize(axis_true.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize());
        let axis = UnitQuaternion::from_axis_angle(&tilt, 2f64.to_radians()) * axis_true;
        let origin = Vector3::from(truth.state.axis_origin_in_base.unwrap_or_default()) + tilt.into_inner() * 0.005;
        let force = Self::intended_direction(task, truth, &grasp);
        let joint = truth.state.joint_kind();
        report.axis_error_deg = Some(angle_deg(&axis, &axis_true));
        if joint == JointKind::Revolute {
            report.axis_offset_m = Some(distance_to_axis(
                &origin,
                &Vector3::from(truth.state.axis_origin_in_base.unwrap_or_default()),
                &axis_true,
            ));
        }
        let asked = (report.goal_value - report.start_value).abs();
        let affordance = pb::Affordance {
            joint: joint as i32,
            axis_point_in_base: Some(origin.into()),
            axis_direction_in_base: Some(axis.into()),
            grasp_point_in_base: Some(grasp.coords.into()),
            force_direction_in_base: Some(force.into()),
            goal: asked,
        };
        Ok((affordance, grasp))
    }
}

/// Squares on the part that the manual supervisor adds one by one.
/// With `face`, only the part's pixels on that plane (point, unit normal) count: he paints
/// the face he wants the hand on, not every side of the part.
fn part_tiles(view: &View, labels: &[u16], face: Option<(Point3<f64>, Vector3<f64>)>) -> Vec<pb::PixelRect> {
    let on_face = |u: u32, v: u32| match &face {
        None => true,
        Some((p0, n)) => view.point_in_base(u, v).is_some_and(|p| (p - p0).dot(n).abs() <= FACE_BAND_M),
    };
    let mut out = Vec::new();
    for tv in 0..view.height / TILE_PX {
        for tu in 0..view.width / TILE_PX {
            let mut on = 0;
            for v in tv * TILE_PX..(tv + 1) * TILE_PX {
                for u in tu * TILE_PX..(tu + 1) * TILE_PX {
                    on += u32::from(labels.contains(&view.label(u, v)) && on_face(u, v));
                }
            }
            if f64::from(on) >= TILE_ON_PART * f64::from(TILE_PX * TILE_PX) {
                out.push(pb::PixelRect {
                    u_min: f64::from(tu * TILE_PX),
                    v_min: f64::from(tv * TILE_PX),
                    u_max: f64::from((tu + 1) * TILE_PX),
                    v_max: f64::from((tv + 1) * TILE_PX),
                });
            }
        }
    }
    merge_rows(out)
}

/// The plane of the part's surface around `p` (its points within [`FACE_RADIUS_M`]).
fn local_face(view: &View, labels: &[u16], p: &Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)> {
    let mut pts = Vec::new();
    for v in 0..view.height {
        for u in 0..view.width {
            if labels.contains(&view.label(u, v))
                && let Some(q) = view.point_in_base(u, v)
                && (q - p).norm() <= FACE_RADIUS_M
            {
                pts.push(q.coords);
            }
        }
    }
    if pts.len() < 10 {
        return None;
    }
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let cov = pts.iter().fold(nalgebra::Matrix3::zeros(), |a, q| a + (q - c) * (q - c).transpose());
    let e = cov.symmetric_eigen();
    let n = e.eigenvectors.column(e.eigenvalues.imin()).into_owned();
    Some((Point3::from(c), n.normalize()))
}

/// Neighbouring tiles in a row become one rectangle: fewer strokes, same pixels.
fn merge_rows(tiles: Vec<pb::PixelRect>) -> Vec<pb::PixelRect> {
    let mut out: Vec<pb::PixelRect> = Vec::new();
    for t in tiles {
        match out.last_mut() {
            Some(l) if l.v_min == t.v_min && l.u_max == t.u_min => l.u_max = t.u_max,
            _ => out.push(t),
        }
    }
    out
}
