//! Surrogate's compute engine.
//!
//! One API ([`Kernels`]) with two backends: [`gpu::GpuBackend`] runs the WGSL
//! kernels of `surrogate-shaders` through wgpu, [`cpu::CpuBackend`] runs their
//! CPU twins with rayon. [`Engine`] picks one at start-up and falls back to
//! the CPU if the GPU device is lost. Algorithms that are the same for both
//! (RANSAC sampling and refit, the ICP solver) sit above the kernels in
//! [`ransac`] and [`icp`], so the backends agree by construction wherever the
//! hardware does not differ.

#![expect(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "`!(x > 0.0)` is deliberate throughout: it rejects NaN, which `x <= 0.0` would let through"
)]
#![expect(clippy::needless_range_loop, reason = "index loops keep the CPU twins comparable, line by line, to the WGSL")]

pub mod backend;
pub mod cpu;
pub mod engine;
pub mod error;
pub mod gpu;
pub mod icp;
pub mod normals;
pub mod ransac;
pub mod types;
pub mod voxel;

pub use backend::{BackendChoice, BackendInfo, BackendKind, Kernels};
pub use engine::{Engine, EngineStatus};
pub use error::{ComputeError, Result};
pub use types::{Circle3, Cloud, CloudPoint, DepthImage, EdgeMask, EdgePoint, Intrinsics, Plane, check_intrinsics};
