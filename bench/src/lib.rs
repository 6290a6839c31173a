//! Benchmarks of Surrogate's compute kernels: deterministic inputs
//! ([`inputs`]), the exchange format with the Open3D side ([`export`]), and
//! the timed suite ([`suite`]), a stage-by-stage
//! breakdown of the CPU backend ([`profile`]) behind the `surrogate-bench` binary and the
//! criterion benches.

pub mod export;
pub mod inputs;
pub mod params;
pub mod profile;
pub mod stats;
pub mod suite;
