//! The simulated busy box's stand-in for contact physics: the mechanism under the closing
//! fingers is coupled to the arm with its true joint. A real robot (or a replayed scene) has
//! none: the part moves by itself when pushed.

use std::sync::{Arc, Mutex};

use nalgebra::Point3 as NPoint3;

use super::planner::HeldMechanism;
use crate::sources::sim::SimHandle;

/// A simulated mechanism as held now: its true joint, value and limits.
fn held_now(m: &surrogate_sim::Mechanism) -> HeldMechanism {
    let (origin, axis) = m.axis_in_base();
    HeldMechanism {
        name: m.name.clone(),
        initial_value: m.joint.value,
        lower: m.joint.lower,
        upper: m.joint.upper,
        joint_axis_origin: origin,
        joint_axis_direction: axis.into_inner(),
        joint_revolute: m.joint.kind == surrogate_sim::JointKind::Revolute,
    }
}

/// A simulated grasp holds the mechanism whose moving part is this close to the tool centre.
const CONTACT_RADIUS_M: f64 = 0.03;

/// The simulated busy box behind the frames; cheap to clone.
#[derive(Debug, Clone)]
pub struct SimContact {
    sim: Arc<SimHandle>,
    /// The mechanism a teleoperated grasp holds, while it holds.
    teleop_held: Arc<Mutex<Option<String>>>,
}

impl SimContact {
    pub fn new(sim: Arc<SimHandle>) -> Self {
        Self { sim, teleop_held: Arc::default() }
    }

    fn teleop_held(&self) -> std::sync::MutexGuard<'_, Option<String>> {
        // Replaced whole: a panic elsewhere leaves nothing half-written.
        self.teleop_held.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The mechanism the fingers would hold at `tool_centre`, with its true joint.
    pub fn at(&self, tool_centre: &NPoint3<f64>) -> Option<HeldMechanism> {
        let (scene, _, _) = self.sim.snapshot();
        let m = scene
            .mechanisms
            .iter()
            .map(|m| (m, m.moving_parts_distance_m(tool_centre)))
            .filter(|(_, d)| *d <= CONTACT_RADIUS_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        Some(held_now(m))
    }

    /// The mechanism a teleoperated grasp holds: found at the first held step, kept while
    /// the operator keeps holding (the part moves away from where he first closed the hand).
    pub fn teleop(&self, holding_at: Option<[f64; 3]>) -> Option<HeldMechanism> {
        let Some(p) = holding_at else {
            *self.teleop_held() = None;
            return None;
        };
        let name = self.teleop_held().clone();
        let held = match name {
            Some(name) => {
                let (scene, _, _) = self.sim.snapshot();
                scene.mechanism(&name).map(held_now)
            }
            None => self.at(&NPoint3::from(p)),
        };
        *self.teleop_held() = held.as_ref().map(|h| h.name.clone());
        held
    }
}
