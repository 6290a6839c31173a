//! The backends the perception tests run on, shared by every test file.

use std::sync::OnceLock;

use surrogate_compute::{BackendChoice, Engine, Kernels};

pub fn cpu() -> &'static dyn Kernels {
    static CPU: OnceLock<Engine> = OnceLock::new();
    CPU.get_or_init(Engine::cpu).cpu_backend()
}

/// The GPU backend itself, never the engine (its CPU fallback would hide a broken GPU path);
/// `None` with the reason printed when there is no adapter, unless `SURROGATE_REQUIRE_GPU=1`.
pub fn gpu() -> Option<&'static dyn Kernels> {
    static GPU: OnceLock<Result<Engine, String>> = OnceLock::new();
    match GPU.get_or_init(|| Engine::new(BackendChoice::Gpu).map_err(|e| e.to_string())) {
        Ok(e) => e.gpu_backend().map(|g| g as &dyn Kernels),
        Err(reason) => {
            if std::env::var("SURROGATE_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("SURROGATE_REQUIRE_GPU=1 but the GPU backend is unavailable: {reason}");
            }
            eprintln!("skipping GPU: {reason}");
            None
        }
    }
}
