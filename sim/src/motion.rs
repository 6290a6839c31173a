//! Scripted joint motion: trajectories per mechanism, with a small CLI syntax.
//!
//! Trajectory syntax (`JointTrajectory::from_str`), values in radians or metres, times in seconds:
//! - `hold:V`: stay at V;
//! - `linear:FROM:TO:DURATION_S[:START_S]`: hold FROM until START_S (default 0), move linearly
//!   to TO over DURATION_S, then hold TO;
//! - `sine:CENTER:AMPLITUDE:PERIOD_S`: CENTER + AMPLITUDE * sin(2 pi t / PERIOD_S);
//! - `waypoints:T0:V0:T1:V1...`: piecewise linear through (t, value) pairs with increasing
//!   times, held outside.
//!
//! Script syntax (`Script::from_str`): `NAME=TRAJ[,NAME=TRAJ...]`, e.g.
//! `lever=linear:0:0.5:1.0,drawer=sine:0.1:0.05:2`.

use std::f64::consts::TAU;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::scene::Scene;

/// A joint value as a function of time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum JointTrajectory {
    Hold {
        value: f64,
    },
    Linear {
        from: f64,
        to: f64,
        start_s: f64,
        duration_s: f64,
    },
    /// (t_s, value) pairs, times strictly increasing; piecewise linear, held outside.
    Waypoints {
        points: Vec<(f64, f64)>,
    },
    Sine {
        center: f64,
        amplitude: f64,
        period_s: f64,
    },
}

impl JointTrajectory {
    pub fn value_at(&self, t_s: f64) -> f64 {
        match self {
            JointTrajectory::Hold { value } => *value,
            JointTrajectory::Linear { from, to, start_s, duration_s } => {
                if t_s <= *start_s {
                    *from
                } else if *duration_s <= 0.0 || t_s >= start_s + duration_s {
                    *to
                } else {
                    from + (to - from) * (t_s - start_s) / duration_s
                }
            }
            JointTrajectory::Waypoints { points } => {
                let (Some(first), Some(last)) = (points.first(), points.last()) else { return 0.0 };
                if t_s <= first.0 {
                    return first.1;
                }
                if t_s >= last.0 {
                    return last.1;
                }
                // First waypoint at or after t_s; it exists and is not the first one here.
                let i = points.partition_point(|p| p.0 < t_s);
                let (t0, v0) = points[i - 1];
                let (t1, v1) = points[i];
                v0 + (v1 - v0) * (t_s - t0) / (t1 - t0)
            }
            JointTrajectory::Sine { center, amplitude, period_s } => center + amplitude * (TAU * t_s / period_s).sin(),
        }
    }

    /// Rejects non-finite numbers, negative durations, zero periods and unordered waypoints.
    pub fn validate(&self) -> Result<(), SimError> {
        let fin = |field: &str, v: f64| crate::error::finite(field, v).map(|_| ());
        match self {
            JointTrajectory::Hold { value } => fin("hold.value", *value),
            JointTrajectory::Linear { from, to, start_s, duration_s } => {
                fin("linear.from", *from)?;
                fin("linear.to", *to)?;
                fin("linear.start_s", *start_s)?;
                fin("linear.duration_s", *duration_s)?;
                if *duration_s < 0.0 {
                    return Err(SimError::invalid("linear.duration_s", "must be >= 0"));
                }
                Ok(())
            }
            JointTrajectory::Waypoints { points } => {
                if points.is_empty() {
                    return Err(SimError::invalid("waypoints.points", "needs at least one point"));
                }
                for (i, (t, v)) in points.iter().enumerate() {
                    fin(&format!("waypoints.points[{i}].t_s"), *t)?;
                    fin(&format!("waypoints.points[{i}].value"), *v)?;
                    if i > 0 && *t <= points[i - 1].0 {
                        return Err(SimError::invalid(format!("waypoints.points[{i}].t_s"), "times must increase"));
                    }
                }
                Ok(())
            }
            JointTrajectory::Sine { center, amplitude, period_s } => {
                fin("sine.center", *center)?;
                fin("sine.amplitude", *amplitude)?;
                crate::error::positive("sine.period_s", *period_s).map(|_| ())
            }
        }
    }

    /// Extreme values and a time where each is reached: (min, t_min, max, t_max).
    fn extremes(&self) -> (f64, f64, f64, f64) {
        let mut samples: Vec<(f64, f64)> = match self {
            JointTrajectory::Hold { value } => vec![(0.0, *value)],
            JointTrajectory::Linear { from, to, start_s, duration_s } => {
                vec![(*start_s, *from), (start_s + duration_s, *to)]
            }
            JointTrajectory::Waypoints { points } => points.iter().map(|&(t, v)| (t, v)).collect(),
            JointTrajectory::Sine { period_s, .. } => {
                // Sampled, plus the exact quarter-period extremes.
                let mut s: Vec<(f64, f64)> =
                    (0..=64).map(|k| period_s * f64::from(k) / 64.0).map(|t| (t, self.value_at(t))).collect();
                for t in [period_s / 4.0, 3.0 * period_s / 4.0] {
                    s.push((t, self.value_at(t)));
                }
                s
            }
        };
        samples.sort_by(|a, b| a.1.total_cmp(&b.1));
        let lo = samples.first().copied().unwrap_or((0.0, 0.0));
        let hi = samples.last().copied().unwrap_or((0.0, 0.0));
        (lo.1, lo.0, hi.1, hi.0)
    }
}

fn num(input: &str, field: &str, s: &str) -> Result<f64, SimError> {
    let v: f64 = s.trim().parse().map_err(|_| SimError::parse(input, format!("{field}: `{s}` is not a number")))?;
    if !v.is_finite() {
        return Err(SimError::parse(input, format!("{field}: `{s}` is not finite")));
    }
    Ok(v)
}

impl FromStr for JointTrajectory {
    type Err = SimError;

    /// See the module documentation for the syntax.
    fn from_str(s: &str) -> Result<Self, SimError> {
        let parts: Vec<&str> = s.trim().split(':').collect();
        let n = |i: usize, field: &str| num(s, field, parts[i]);
        let traj = match (parts[0], parts.len()) {
            ("hold", 2) => JointTrajectory::Hold { value: n(1, "V")? },
            ("linear", 4 | 5) => JointTrajectory::Linear {
                from: n(1, "FROM")?,
                to: n(2, "TO")?,
                duration_s: n(3, "DURATION_S")?,
                start_s: if parts.len() == 5 { n(4, "START_S")? } else { 0.0 },
            },
            ("sine", 4) => JointTrajectory::Sine {
                center: n(1, "CENTER")?,
                amplitude: n(2, "AMPLITUDE")?,
                period_s: n(3, "PERIOD_S")?,
            },
            ("waypoints", k) if k >= 3 && k % 2 == 1 => {
                let points =
                    (1..k).step_by(2).map(|i| Ok((n(i, "T")?, n(i + 1, "V")?))).collect::<Result<_, SimError>>()?;
                JointTrajectory::Waypoints { points }
            }
            ("hold" | "linear" | "sine" | "waypoints", _) => {
                return Err(SimError::parse(s, format!("wrong number of fields for `{}`", parts[0])));
            }
            (other, _) => {
                return Err(SimError::parse(
                    s,
                    format!("unknown trajectory `{other}` (hold, linear, sine, waypoints)"),
                ));
            }
        };
        traj.validate().map_err(|e| SimError::parse(s, e.to_string()))?;
        Ok(traj)
    }
}

/// Trajectories for some of the scene's mechanisms; the others keep their joint values.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Script {
    pub entries: Vec<(String, JointTrajectory)>,
}

impl Script {
    /// Sets every scripted joint to its value at `t_s`.
    pub fn apply(&self, scene: &mut Scene, t_s: f64) -> Result<(), SimError> {
        for (name, traj) in &self.entries {
            scene.set_joint(name, traj.value_at(t_s))?;
        }
        Ok(())
    }

    /// Checks up front that every name exists, appears once, and that each trajectory stays
    /// within its joint's limits at all times (extremes are exact for hold, linear and
    /// waypoints; sine is checked at its peaks).
    pub fn validate(&self, scene: &Scene) -> Result<(), SimError> {
        for (i, (name, traj)) in self.entries.iter().enumerate() {
            let m = scene.mechanism(name).ok_or_else(|| SimError::UnknownMechanism(name.clone()))?;
            if self.entries[..i].iter().any(|(n, _)| n == name) {
                return Err(SimError::invalid(format!("script.{name}"), "mechanism scripted twice"));
            }
            traj.validate().map_err(|e| SimError::invalid(format!("script.{name}"), e.to_string()))?;
            let (lo, t_lo, hi, t_hi) = traj.extremes();
            let (lower, upper) = (m.joint.lower, m.joint.upper);
            for (v, t) in [(lo, t_lo), (hi, t_hi)] {
                if v < lower || v > upper {
                    return Err(SimError::TrajectoryOutOfRange { name: name.clone(), t_s: t, value: v, lower, upper });
                }
            }
        }
        Ok(())
    }
}

impl FromStr for Script {
    type Err = SimError;

    /// `NAME=TRAJ[,NAME=TRAJ...]`; an empty string is the empty script.
    fn from_str(s: &str) -> Result<Self, SimError> {
        let mut entries = Vec::new();
        if s.trim().is_empty() {
            return Ok(Script { entries });
        }
        for item in s.split(',') {
            let (name, traj) = item.split_once('=').ok_or_else(|| SimError::parse(item, "expected NAME=TRAJECTORY"))?;
            let name = name.trim();
            if name.is_empty() {
                return Err(SimError::parse(item, "empty mechanism name"));
            }
            entries.push((name.to_string(), traj.parse()?));
        }
        Ok(Script { entries })
    }
}
