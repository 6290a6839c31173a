//! The approve level: the robot prepares everything; the supervisor checks, corrects and
//! approves.

use anyhow::{Context as _, bail};
use nalgebra::{Point3, Vector3};
use surrogate_proto::v1::command_request::Action;
use surrogate_proto::v1::{self as pb, JointKind, TaskPhase};

use super::report::{angle_deg, distance_to_axis};
use super::session::{Truth, last_event};
use super::view::{View, nearest_part_point};
use super::{Attempt, PLAN_SHARE, Supervisor, Task, TaskReport};

/// The rough rectangle: the part's image box grown by this factor.
const ROUGH_RECT_SCALE: f64 = 1.5;

impl Supervisor {
    /// The rough rectangle around the part's pixels, grown 1.5x.
    fn rough_rect(view: &View, labels: &[u16], scale: f64) -> anyhow::Result<pb::PixelRect> {
        let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0, 0);
        for v in 0..view.height {
            for u in 0..view.width {
                if labels.contains(&view.label(u, v)) {
                    (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
                }
            }
        }
        if u1 < u0 {
            bail!("the part is not in view");
        }
        let (cu, cv) = (f64::from(u0 + u1) / 2.0, f64::from(v0 + v1) / 2.0);
        let (hu, hv) = (f64::from(u1 - u0 + 1) * scale / 2.0, f64::from(v1 - v0 + 1) * scale / 2.0);
        let (w, h) = (f64::from(view.width), f64::from(view.height));
        Ok(pb::PixelRect {
            u_min: (cu - hu).max(0.0),
            v_min: (cv - hv).max(0.0),
            u_max: (cu + hu).min(w),
            v_max: (cv + hv).min(h),
        })
    }

    /// The direction the part's grasp point should first move for the task.
    pub(super) fn intended_direction(task: &Task, truth: &Truth, at: &Point3<f64>) -> Vector3<f64> {
        let axis =
            Vector3::from(truth.state.axis_direction_in_base.unwrap_or_default()).normalize() * task.goal.signum();
        match truth.state.joint_kind() {
            JointKind::Revolute => {
                let o = Vector3::from(truth.state.axis_origin_in_base.unwrap_or_default());
                let r = at.coords - o;
                let t = axis.cross(&r);
                if t.norm() > 1e-9 { t.normalize() } else { axis }
            }
            _ => axis,
        }
    }

    /// The approve level: one rough rectangle; the robot proposes; the supervisor checks
    /// the segment, the joint type and the direction, corrects what is wrong, sets the
    /// goal and approves.
    pub(super) async fn approve(&mut self, at: Attempt<'_>, report: &mut TaskReport) -> anyhow::Result<()> {
        self.prepare_approved(at, report).await?;
        let s = self.act(Action::Execute(pb::Empty {}), true).await?;
        if !matches!(s.phase(), TaskPhase::Executing | TaskPhase::Succeeded) {
            bail!("execution did not start (phase {:?}): {}", s.phase(), last_event(&s));
        }
        Ok(())
    }

    /// The approve level up to the plan the supervisor would approve.
    pub(super) async fn prepare_approved(
        &mut self,
        at: Attempt<'_>,
        report: &mut TaskReport,
    ) -> anyhow::Result<pb::WorldState> {
        let Attempt { task, truth, view } = at;
        let rect = Self::rough_rect(view, &truth.target_labels, ROUGH_RECT_SCALE)?;
        let mut s = self
            .act(Action::Select(pb::SelectionStep { op: pb::SelectOp::Add as i32, rect: Some(rect), view: None }), true)
            .await?;
        // Wrong segment on screen: step through the suggestions (back to where the robot
        // stopped, it redoes the rest by itself).
        let on_part = |s: &pb::WorldState, view: &View| -> bool {
            let Some(i) = s.current_suggestion else { return false };
            let Some(g) = s.suggestions.get(i as usize) else { return false };
            let c = Point3::from(Vector3::from(g.centroid.unwrap_or_default()));
            view.pixel_of(&c).is_some_and(|(u, v)| {
                (-3i32..=3).any(|du| {
                    (-3i32..=3).any(|dv| {
                        let (u, v) = ((u as i32 + du).max(0) as u32, (v as i32 + dv).max(0) as u32);
                        truth.moving_labels.contains(&view.label(u, v))
                    })
                })
            })
        };
        if s.suggestions.is_empty() {
            bail!("no segment suggestions: {}", last_event(&s));
        }
        let mut steps = 0;
        while !on_part(&s, view) {
            steps += 1;
            if steps >= s.suggestions.len() {
                bail!("none of the {} suggestions is on the part", s.suggestions.len());
            }
            s = self.act(Action::NextSuggestion(pb::Empty {}), true).await?;
        }
        // Joint type: the fitted model must be the task's kind, else another hypothesis; with
        // none, he sets the joint by hand (and the robot goes on from there).
        let want = truth.state.joint_kind();
        let kind_of = |a: &pb::Affordance| a.joint();
        let fitted = s.affordance.filter(|a| kind_of(a) == want);
        if fitted.is_none() {
            match s.hypotheses.iter().position(|h| h.affordance.as_ref().is_some_and(|a| kind_of(a) == want)) {
                Some(i) => s = self.act(Action::ChooseHypothesis(i as u32), true).await?,
                None => {
                    let (a, _) = Self::hand_affordance(at, report)?;
                    report.reason = format!("no {want:?} model fitted ({}): axis set by hand", last_event(&s));
                    s = self.act(Action::SetAffordance(a), true).await?;
                }
            }
        }
        let a = s.affordance.context("no affordance")?;
        report.hypothesis =
            s.chosen_hypothesis.and_then(|i| s.hypotheses.get(i as usize)).map(|h| h.description.clone());
        let axis = Vector3::from(a.axis_direction_in_base.unwrap_or_default());
        report.axis_error_deg =
            Some(angle_deg(&axis, &Vector3::from(truth.state.axis_direction_in_base.unwrap_or_default())));
        if want == JointKind::Revolute {
            report.axis_offset_m = Some(distance_to_axis(
                &Vector3::from(a.axis_point_in_base.unwrap_or_default()),
                &Vector3::from(truth.state.axis_origin_in_base.unwrap_or_default()),
                &Vector3::from(truth.state.axis_direction_in_base.unwrap_or_default()),
            ));
        }
        // Grasp point and direction: he drags the grasp point where he wants the hand and
        // flips the force if it points the wrong way (one adjustment for both).
        let proposed = Point3::from(Vector3::from(a.grasp_point_in_base.unwrap_or_default()));
        let grasp = match task.grasp_hint_m.filter(|_| task.approve_moves_grasp) {
            Some(h) => nearest_part_point(view, &truth.target_labels, &Point3::from(h)).unwrap_or(proposed),
            None => proposed,
        };
        let force = Vector3::from(a.force_direction_in_base.unwrap_or_default());
        let intended = Self::intended_direction(task, truth, &grasp);
        let moved = (grasp - proposed).norm() > 0.01;
        let flip = force.dot(&intended) < 0.0;
        if moved || flip {
            // Dragging the point keeps the force's sense; at the new point, along the motion.
            let force = if moved { intended } else { -force };
            s = self
                .act(
                    Action::AdjustGrasp(pb::AdjustGrasp {
                        grasp_point_in_base: Some(grasp.coords.into()),
                        force_direction_in_base: Some(force.into()),
                    }),
                    true,
                )
                .await?;
        }
        let asked = (report.goal_value - report.start_value).abs();
        let current_goal = s.affordance.as_ref().map_or(0.0, |a| a.goal);
        if (current_goal - asked).abs() > 1e-9 {
            s = self.act(Action::SetGoal(asked), true).await?;
        }
        if s.phase() != TaskPhase::Previewed {
            bail!("no plan to approve (phase {:?}): {}", s.phase(), last_event(&s));
        }
        report.grasp_quality = s.chosen_grasp.and_then(|i| s.grasps.get(i as usize)).map(|g| g.quality);
        if s.plan.as_ref().is_some_and(|p| p.reachable_fraction < PLAN_SHARE) {
            bail!(
                "the plan reaches only {:.0}% of the goal",
                s.plan.as_ref().map_or(0.0, |p| p.reachable_fraction) * 100.0
            );
        }
        Ok(s)
    }
}
