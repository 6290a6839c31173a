//! Time parameterisation of a joint-space polyline within velocity and acceleration limits.
//!
//! The path is followed exactly (straight segments between waypoints). Along each segment the
//! path speed follows a trapezoidal profile whose speed and acceleration keep every joint within
//! `velocity[j]` and `acceleration[j]`. At a waypoint the direction changes at once, so the
//! speed there is capped so that the velocity jump is at most `acceleration[j] * corner_dt`
//! (one control period): smooth paths (IK-tracked arcs) flow through their waypoints, sharp
//! RRT corners are taken almost at rest. Positions between valid waypoints stay inside box
//! joint limits (a segment between two points inside a box stays inside it).

use crate::error::{PlannerError, Result};
use crate::robot::{Chain, JointKind};

/// Default acceleration limits (our choice; the URDF has none): 2 rad/s^2 for revolute joints,
/// 0.5 m/s^2 for prismatic ones.
pub const REVOLUTE_ACCELERATION: f64 = 2.0;
pub const PRISMATIC_ACCELERATION: f64 = 0.5;
/// Control period the corner rule assumes, seconds (the executor's 100 Hz).
pub const CORNER_DT_S: f64 = 0.01;

/// Per-joint limits for parameterisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    pub velocity: Vec<f64>,
    pub acceleration: Vec<f64>,
}

impl Limits {
    /// The chain's URDF velocity limits times `velocity_scale` (in (0, 1]) and the default
    /// accelerations.
    pub fn for_chain(chain: &Chain, velocity_scale: f64) -> Self {
        let s = velocity_scale.clamp(1e-3, 1.0);
        Limits {
            velocity: chain.joints.iter().map(|j| if j.velocity.is_finite() { j.velocity * s } else { 1.0 }).collect(),
            acceleration: chain
                .joints
                .iter()
                .map(|j| if j.kind == JointKind::Prismatic { PRISMATIC_ACCELERATION } else { REVOLUTE_ACCELERATION })
                .collect(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Segment {
    start: Vec<f64>,
    /// Unit direction in joint space.
    dir: Vec<f64>,
    length: f64,
    t0: f64,
    v0: f64,
    vp: f64,
    a: f64,
    t_acc: f64,
    t_cruise: f64,
    t_dec: f64,
}

impl Segment {
    fn duration(&self) -> f64 {
        self.t_acc + self.t_cruise + self.t_dec
    }

    /// Arc length and speed at local time `t`.
    fn s_at(&self, t: f64) -> (f64, f64) {
        let t = t.clamp(0.0, self.duration());
        if t <= self.t_acc {
            (self.v0 * t + 0.5 * self.a * t * t, self.v0 + self.a * t)
        } else if t <= self.t_acc + self.t_cruise {
            let d_acc = self.v0 * self.t_acc + 0.5 * self.a * self.t_acc * self.t_acc;
            (d_acc + self.vp * (t - self.t_acc), self.vp)
        } else {
            let d_acc = self.v0 * self.t_acc + 0.5 * self.a * self.t_acc * self.t_acc;
            let td = t - self.t_acc - self.t_cruise;
            let s = d_acc + self.vp * self.t_cruise + self.vp * td - 0.5 * self.a * td * td;
            (s.min(self.length), (self.vp - self.a * td).max(0.0))
        }
    }
}

/// A timed joint trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    segments: Vec<Segment>,
    end: Vec<f64>,
    duration_s: f64,
}

/// A state on a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryPoint {
    pub time_s: f64,
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

impl Trajectory {
    /// Times `waypoints` (at least one; consecutive duplicates are dropped).
    pub fn from_waypoints(waypoints: &[Vec<f64>], limits: &Limits) -> Result<Self> {
        let Some(first) = waypoints.first() else {
            return Err(PlannerError::invalid("waypoints", "is empty"));
        };
        let n = first.len();
        if limits.velocity.len() != n || limits.acceleration.len() != n {
            return Err(PlannerError::invalid("limits", format!("need {n} velocity and acceleration limits")));
        }
        for (i, w) in waypoints.iter().enumerate() {
            if w.len() != n || w.iter().any(|v| !v.is_finite()) {
                return Err(PlannerError::invalid(format!("waypoints[{i}]"), "wrong length or not finite"));
            }
        }
        if limits.velocity.iter().chain(&limits.acceleration).any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(PlannerError::invalid("limits", "every limit must be finite and > 0"));
        }
        let mut pts: Vec<&Vec<f64>> = vec![first];
        for w in &waypoints[1..] {
            let last = pts[pts.len() - 1];
            if w.iter().zip(last.iter()).any(|(a, b)| (a - b).abs() > 1e-12) {
                pts.push(w);
            }
        }
        let m = pts.len() - 1;
        let mut dirs = Vec::with_capacity(m);
        let mut lens = Vec::with_capacity(m);
        let mut vmax = Vec::with_capacity(m);
        let mut amax = Vec::with_capacity(m);
        for i in 0..m {
            let d: Vec<f64> = pts[i + 1].iter().zip(pts[i].iter()).map(|(b, a)| b - a).collect();
            let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            let u: Vec<f64> = d.iter().map(|x| x / len).collect();
            let mut v = f64::INFINITY;
            let mut a = f64::INFINITY;
            for ((uj, vj), aj) in u.iter().zip(&limits.velocity).zip(&limits.acceleration) {
                if uj.abs() > 1e-12 {
                    v = v.min(vj / uj.abs());
                    a = a.min(aj / uj.abs());
                }
            }
            dirs.push(u);
            lens.push(len);
            vmax.push(v);
            amax.push(a);
        }
        // Speed allowed at each vertex.
        let mut vv = vec![0.0; m + 1];
        for k in 1..m {
            let mut cap = vmax[k - 1].min(vmax[k]);
            for ((now, before), aj) in dirs[k].iter().zip(&dirs[k - 1]).zip(&limits.acceleration) {
                let jump = (now - before).abs();
                if jump > 1e-12 {
                    cap = cap.min(aj * CORNER_DT_S / jump);
                }
            }
            vv[k] = cap;
        }
        for i in 0..m {
            vv[i + 1] = vv[i + 1].min((vv[i] * vv[i] + 2.0 * amax[i] * lens[i]).sqrt());
        }
        for i in (0..m).rev() {
            vv[i] = vv[i].min((vv[i + 1] * vv[i + 1] + 2.0 * amax[i] * lens[i]).sqrt());
        }
        let mut segments = Vec::with_capacity(m);
        let mut t = 0.0;
        for i in 0..m {
            let (v0, v1, a, l) = (vv[i], vv[i + 1], amax[i], lens[i]);
            let vp = vmax[i].min(((2.0 * a * l + v0 * v0 + v1 * v1) / 2.0).sqrt()).max(v0.max(v1));
            let d_acc = (vp * vp - v0 * v0) / (2.0 * a);
            let d_dec = (vp * vp - v1 * v1) / (2.0 * a);
            let d_c = (l - d_acc - d_dec).max(0.0);
            let seg = Segment {
                start: pts[i].clone(),
                dir: dirs[i].clone(),
                length: l,
                t0: t,
                v0,
                vp,
                a,
                t_acc: (vp - v0) / a,
                t_cruise: if vp > 0.0 { d_c / vp } else { 0.0 },
                t_dec: (vp - v1) / a,
            };
            t += seg.duration();
            segments.push(seg);
        }
        Ok(Trajectory { segments, end: pts[m].clone(), duration_s: t })
    }

    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    pub fn dof(&self) -> usize {
        self.end.len()
    }

    pub fn end_positions(&self) -> &[f64] {
        &self.end
    }

    /// The state at time `t` (clamped to [0, duration]).
    pub fn sample(&self, t: f64) -> TrajectoryPoint {
        let t = t.clamp(0.0, self.duration_s);
        let idx = self.segments.partition_point(|s| s.t0 + s.duration() < t);
        match self.segments.get(idx) {
            None => TrajectoryPoint { time_s: t, positions: self.end.clone(), velocities: vec![0.0; self.end.len()] },
            Some(seg) => {
                let (s, v) = seg.s_at(t - seg.t0);
                TrajectoryPoint {
                    time_s: t,
                    positions: seg.start.iter().zip(&seg.dir).map(|(p, u)| p + u * s).collect(),
                    velocities: seg.dir.iter().map(|u| u * v).collect(),
                }
            }
        }
    }

    /// Samples every `dt_s` seconds, plus the final point.
    pub fn sampled(&self, dt_s: f64) -> Vec<TrajectoryPoint> {
        let dt = dt_s.max(1e-4);
        let n = (self.duration_s / dt).floor() as usize;
        let mut out: Vec<TrajectoryPoint> = (0..=n).map(|i| self.sample(i as f64 * dt)).collect();
        if out.last().is_none_or(|p| p.time_s < self.duration_s) {
            out.push(self.sample(self.duration_s));
        }
        out
    }
}

#[cfg(test)]
#[expect(clippy::unwrap_used, reason = "tests")]
mod tests {
    use super::*;

    fn limits(v: f64, a: f64, n: usize) -> Limits {
        Limits { velocity: vec![v; n], acceleration: vec![a; n] }
    }

    #[test]
    fn trapezoid_and_triangle_durations() {
        // 1 rad at 1 rad/s and 2 rad/s^2: 0.5 s up, 0.5 s cruise, 0.5 s down.
        let t = Trajectory::from_waypoints(&[vec![0.0], vec![1.0]], &limits(1.0, 2.0, 1)).unwrap();
        assert!((t.duration_s() - 1.5).abs() < 1e-12, "{}", t.duration_s());
        let mid = t.sample(0.75);
        assert!((mid.positions[0] - 0.5).abs() < 1e-12 && (mid.velocities[0] - 1.0).abs() < 1e-12);
        // 0.1 rad never reaches 1 rad/s: a triangle of 2 * sqrt(0.1 / 2) s.
        let t = Trajectory::from_waypoints(&[vec![0.0], vec![0.1]], &limits(1.0, 2.0, 1)).unwrap();
        assert!((t.duration_s() - 2.0 * (0.05f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_slowest_joint_sets_the_pace_and_corners_slow_down() {
        let t = Trajectory::from_waypoints(&[vec![0.0, 0.0], vec![2.0, 0.5]], &limits(1.0, 10.0, 2)).unwrap();
        let peak = t.sampled(0.01).iter().map(|p| p.velocities[0]).fold(0.0, f64::max);
        assert!((peak - 1.0).abs() < 1e-9, "{peak}");
        // A right-angle corner is taken nearly at rest; a straight one at speed.
        let corner =
            Trajectory::from_waypoints(&[vec![0.0, 0.0], vec![1.0, 0.0], vec![1.0, 1.0]], &limits(1.0, 2.0, 2))
                .unwrap();
        let at_corner = corner.sample(corner.duration_s() / 2.0);
        assert!(at_corner.velocities.iter().map(|v| v.abs()).sum::<f64>() < 0.05, "{at_corner:?}");
        let straight =
            Trajectory::from_waypoints(&[vec![0.0, 0.0], vec![1.0, 0.0], vec![2.0, 0.0]], &limits(1.0, 2.0, 2))
                .unwrap();
        assert!((straight.sample(straight.duration_s() / 2.0).velocities[0] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(Trajectory::from_waypoints(&[], &limits(1.0, 1.0, 1)).is_err());
        assert!(Trajectory::from_waypoints(&[vec![0.0], vec![f64::NAN]], &limits(1.0, 1.0, 1)).is_err());
        assert!(Trajectory::from_waypoints(&[vec![0.0], vec![1.0]], &limits(0.0, 1.0, 1)).is_err());
        assert!(Trajectory::from_waypoints(&[vec![0.0, 1.0]], &limits(1.0, 1.0, 1)).is_err());
        // One waypoint: a zero-length trajectory that holds it.
        let t = Trajectory::from_waypoints(&[vec![0.3]], &limits(1.0, 1.0, 1)).unwrap();
        assert_eq!(t.duration_s(), 0.0);
        assert_eq!(t.sample(1.0).positions, vec![0.3]);
    }
}
