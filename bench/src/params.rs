//! Every kernel parameter of the benchmark, in one place. They travel in
//! `meta.json`, so the Open3D side reads the same numbers instead of
//! restating them.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpBenchParams {
    /// Both sides: pairs farther apart are ignored.
    pub max_correspondence_distance_m: f32,
    /// Both sides: iteration cap of the converging run.
    pub max_iterations: u32,
    /// Open3D `ICPConvergenceCriteria.relative_fitness` (no counterpart here).
    pub relative_fitness: f64,
    /// Open3D `relative_rmse`; ours `relative_rmse_epsilon` gets the same number.
    pub relative_rmse: f64,
    /// Ours only: step-size convergence test (library default, PCL's setting).
    pub surrogate_translation_epsilon_m: f64,
    pub surrogate_rotation_epsilon_rad: f64,
    /// Both sides, all convergence tests off: the same number of iterations,
    /// so per-iteration cost is compared independent of when each stops.
    pub fixed_iterations: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RansacBenchParams {
    pub distance_threshold_m: f32,
    pub hypotheses: u32,
    /// Points per hypothesis (a plane: 3), Open3D's `ransac_n`.
    pub ransac_n: u32,
    /// Repeat `i` uses seed `seed + i` on both sides.
    pub seed: u64,
    /// Open3D's early-exit probability; 1.0 makes it run every iteration,
    /// like ours (which never exits early).
    pub open3d_probability: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchParams {
    pub stride_factor: u32,
    pub voxel_leaves_m: Vec<f32>,
    pub icp: IcpBenchParams,
    pub ransac: RansacBenchParams,
}

impl Default for BenchParams {
    fn default() -> Self {
        Self {
            stride_factor: 4,
            voxel_leaves_m: vec![0.01, 0.02],
            icp: IcpBenchParams {
                max_correspondence_distance_m: 0.05,
                max_iterations: 50,
                relative_fitness: 1e-6,
                relative_rmse: 1e-6,
                surrogate_translation_epsilon_m: 1e-4,
                surrogate_rotation_epsilon_rad: 1e-4,
                fixed_iterations: 30,
            },
            ransac: RansacBenchParams {
                distance_threshold_m: 0.01,
                hypotheses: 1000,
                ransac_n: 3,
                seed: 0,
                open3d_probability: 1.0,
            },
        }
    }
}

/// The key of a voxel result: the leaf printed the same way on both sides.
pub fn leaf_key(leaf_m: f32) -> String {
    format!("{leaf_m:.3}")
}
