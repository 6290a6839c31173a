//! Backends and data shared by the conformance tests. Every case is written
//! once, taking `&dyn Kernels`, and instantiated for each backend.

#![allow(dead_code, reason = "shared by test binaries that each use a part of it")]

use std::sync::OnceLock;

use surrogate_compute::{BackendChoice, CloudPoint, Engine, Kernels};

pub fn data(name: &str) -> String {
    format!("{}/../tests/data/clouds/{name}", env!("CARGO_MANIFEST_DIR"))
}

pub fn xyz(name: &str) -> Vec<CloudPoint> {
    surrogate_formats::read_pcd(data(name)).and_then(|c| c.xyz()).unwrap_or_else(|e| panic!("reading {name}: {e}"))
}

pub fn cpu() -> &'static dyn Kernels {
    static CPU: OnceLock<Engine> = OnceLock::new();
    CPU.get_or_init(Engine::cpu).cpu_backend()
}

/// The GPU backend itself, never the engine: the engine's CPU fallback would
/// let a broken GPU path pass. `None` (with the reason printed) when there is
/// no adapter, unless `SURROGATE_REQUIRE_GPU=1`, where that is a failure.
pub fn gpu() -> Option<&'static dyn Kernels> {
    static GPU: OnceLock<Result<Engine, String>> = OnceLock::new();
    let engine = GPU.get_or_init(|| Engine::new(BackendChoice::Gpu).map_err(|e| e.to_string()));
    match engine {
        Ok(e) => e.gpu_backend().map(|g| g as &dyn Kernels),
        Err(reason) => {
            if std::env::var("SURROGATE_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("SURROGATE_REQUIRE_GPU=1 but the GPU backend is unavailable: {reason}");
            }
            eprintln!("skipping GPU test: {reason}");
            None
        }
    }
}

/// Deterministic pseudo-random numbers for test inputs (no extra crates).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next_f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / ((1u64 << 24) as f32)
    }
    /// Roughly normal, from the sum of uniforms.
    pub fn gauss(&mut self) -> f32 {
        (0..12).map(|_| self.next_f32()).sum::<f32>() - 6.0
    }
}
