//! Frame sources. Each one turns its input into [`Frame`](crate::frames::Frame)s
//! and hands them to the one [`FrameStore`](crate::frames::FrameStore):
//! the simulated busy box ([`sim`]), file replay ([`replay`]: PCD, PLY, TUM
//! RGB-D folders and our recordings) and robot push (the PushFrames call,
//! in [`crate::frame_api`]).

pub mod replay;
pub mod sim;

use std::path::PathBuf;

/// What feeds the service.
#[derive(Debug, Clone)]
pub enum SourceConfig {
    /// Nothing: stateless perception calls only.
    None,
    /// A robot-side process pushes frames (PushFrames).
    Push,
    /// The simulated busy box.
    Sim(sim::SimConfig),
    /// Replay of a file or a TUM RGB-D folder.
    Replay(replay::ReplayConfig),
}

impl SourceConfig {
    /// The name GetFrameSource reports and frames carry.
    pub fn name(&self) -> String {
        match self {
            SourceConfig::None => "none".into(),
            SourceConfig::Push => "push".into(),
            SourceConfig::Sim(_) => "sim".into(),
            SourceConfig::Replay(r) => format!("replay:{}", r.path.display()),
        }
    }

    /// Parse `--source`: "none", "push", "sim" or "replay:PATH" (a `.pcd` or
    /// `.ply` file, or a TUM RGB-D folder). Sim and replay settings come from
    /// their own flags; this gives their defaults.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(SourceConfig::None),
            "push" => Ok(SourceConfig::Push),
            "sim" => Ok(SourceConfig::Sim(sim::SimConfig::default())),
            other => match other.strip_prefix("replay:") {
                Some(path) if !path.is_empty() => {
                    Ok(SourceConfig::Replay(replay::ReplayConfig { path: PathBuf::from(path), ..Default::default() }))
                }
                _ => Err(format!("unknown source {other:?}: expected none, push, sim or replay:PATH")),
            },
        }
    }
}

/// True if every depth value is a whole number of millimetres in the
/// canonical conversion, so 16UC1 carries it without loss.
pub fn depth_is_whole_mm(depth_m: &[f32]) -> bool {
    depth_m.iter().all(|&z| {
        if !(z.is_finite() && z > 0.0) {
            return true;
        }
        let mm = (z as f64 * 1000.0).round();
        (1.0..=65535.0).contains(&mm)
            && surrogate_compute::types::metres_from_raw_depth(mm as u16, 1000.0).to_bits() == z.to_bits()
    })
}
