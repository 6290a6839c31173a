//! The engine: the backend chosen at start-up behind the one [`Kernels`]
//! API, with fallback to the CPU when the GPU device is lost.

use std::sync::{Arc, Mutex};

use crate::backend::{BackendChoice, BackendInfo, BackendKind, Kernels};
use crate::cpu::CpuBackend;
use crate::error::{ComputeError, Result};
use crate::gpu::GpuBackend;
use crate::icp::{IcpParams, IcpResult, IcpTarget};
use crate::normals::NormalParams;
use crate::types::{Circle3, Cloud, CloudPoint, DepthImage, EdgeMask, EdgePoint, Intrinsics};

/// What the engine runs on now and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EngineStatus {
    pub choice: BackendChoice,
    pub active: BackendInfo,
    /// Set once the GPU was lost and the engine switched to the CPU.
    pub gpu_lost_reason: Option<String>,
    /// Why `auto` did not pick a GPU, if it did not.
    pub no_gpu_reason: Option<String>,
}

/// Cheap to clone; all clones share the backends.
#[derive(Clone)]
pub struct Engine {
    choice: BackendChoice,
    cpu: Arc<CpuBackend>,
    gpu: Option<Arc<GpuBackend>>,
    state: Arc<Mutex<State>>,
}

#[derive(Default)]
struct State {
    gpu_lost_reason: Option<String>,
    no_gpu_reason: Option<String>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine").field("status", &self.status()).finish()
    }
}

impl Engine {
    /// `Auto` takes a hardware GPU adapter if one works, else the CPU; `Gpu`
    /// takes any adapter, software ones included, and fails with
    /// `GpuUnavailable` when there is none.
    pub fn new(choice: BackendChoice) -> Result<Self> {
        let cpu = Arc::new(CpuBackend::new());
        let mut state = State::default();
        let gpu = match choice {
            BackendChoice::Cpu => None,
            BackendChoice::Gpu => Some(Arc::new(GpuBackend::new()?)),
            BackendChoice::Auto => match GpuBackend::new() {
                // A software rasteriser (lavapipe) is a correct GPU backend but
                // much slower than the CPU backend: `auto` means "fastest",
                // so it takes the CPU; `--backend gpu` still runs on it.
                Ok(g) if g.is_software() => {
                    let reason = format!("only a software adapter ({}) was found", g.info().adapter_name);
                    tracing::info!("{reason}; using the CPU backend");
                    state.no_gpu_reason = Some(reason);
                    None
                }
                Ok(g) => Some(Arc::new(g)),
                Err(e) => {
                    tracing::info!("no GPU backend ({e}); using the CPU backend");
                    state.no_gpu_reason = Some(e.to_string());
                    None
                }
            },
        };
        let engine = Self { choice, cpu, gpu, state: Arc::new(Mutex::new(state)) };
        tracing::info!(backend = %engine.active_info().kind, adapter = %engine.active_info().adapter_name, "compute engine ready");
        Ok(engine)
    }

    pub fn cpu() -> Self {
        Self {
            choice: BackendChoice::Cpu,
            cpu: Arc::new(CpuBackend::new()),
            gpu: None,
            state: Arc::new(Mutex::new(State::default())),
        }
    }

    fn lost_reason(&self) -> Option<String> {
        self.state.lock().map(|s| s.gpu_lost_reason.clone()).unwrap_or(None)
    }

    fn active_gpu(&self) -> Option<&GpuBackend> {
        let g = self.gpu.as_deref()?;
        if self.lost_reason().is_some() {
            return None;
        }
        if let Some(reason) = g.lost_reason() {
            self.mark_lost(reason);
            return None;
        }
        Some(g)
    }

    fn mark_lost(&self, reason: String) {
        if let Ok(mut s) = self.state.lock()
            && s.gpu_lost_reason.is_none()
        {
            tracing::error!(%reason, "GPU device lost; falling back to the CPU backend");
            s.gpu_lost_reason = Some(reason);
        }
    }

    pub fn active_kind(&self) -> BackendKind {
        if self.active_gpu().is_some() { BackendKind::Gpu } else { BackendKind::Cpu }
    }

    pub fn active_info(&self) -> BackendInfo {
        match self.active_gpu() {
            Some(g) => g.info(),
            None => self.cpu.info(),
        }
    }

    pub fn status(&self) -> EngineStatus {
        let active = self.active_info();
        let s = self.state.lock().ok();
        EngineStatus {
            choice: self.choice,
            active,
            gpu_lost_reason: s.as_ref().and_then(|s| s.gpu_lost_reason.clone()),
            no_gpu_reason: s.as_ref().and_then(|s| s.no_gpu_reason.clone()),
        }
    }

    /// The GPU backend, if the engine has one (lost or not): for tests that
    /// compare backends and for simulating device loss.
    pub fn gpu_backend(&self) -> Option<&GpuBackend> {
        self.gpu.as_deref()
    }

    pub fn cpu_backend(&self) -> &CpuBackend {
        &self.cpu
    }

    /// Run on the GPU when active; on device loss, report it and run the
    /// same call on the CPU.
    fn run<T>(&self, f: impl Fn(&dyn Kernels) -> Result<T>) -> Result<T> {
        if let Some(g) = self.active_gpu() {
            match f(g) {
                Err(ComputeError::DeviceLost(reason)) => self.mark_lost(reason),
                other => return other,
            }
        }
        f(&*self.cpu)
    }
}

impl Kernels for Engine {
    fn info(&self) -> BackendInfo {
        self.active_info()
    }
    fn unproject(&self, depth: &DepthImage, k: &Intrinsics) -> Result<Cloud> {
        self.run(|b| b.unproject(depth, k))
    }
    fn project_edges(&self, edges: &EdgeMask, depth: &DepthImage, k: &Intrinsics) -> Result<Vec<EdgePoint>> {
        self.run(|b| b.project_edges(edges, depth, k))
    }
    fn stride_downsample(&self, cloud: &Cloud, factor: u32) -> Result<Cloud> {
        self.run(|b| b.stride_downsample(cloud, factor))
    }
    fn voxel_downsample(&self, points: &[CloudPoint], leaf_m: f32) -> Result<Vec<CloudPoint>> {
        self.run(|b| b.voxel_downsample(points, leaf_m))
    }
    fn normals_organized(&self, cloud: &Cloud, params: &NormalParams) -> Result<Vec<CloudPoint>> {
        self.run(|b| b.normals_organized(cloud, params))
    }
    fn icp(&self, source: &[CloudPoint], target: &IcpTarget<'_>, params: &IcpParams) -> Result<IcpResult> {
        self.run(|b| b.icp(source, target, params))
    }
    fn score_planes(&self, points: &[CloudPoint], planes: &[[f32; 4]], threshold_m: f32) -> Result<Vec<u32>> {
        self.run(|b| b.score_planes(points, planes, threshold_m))
    }
    fn score_circles(&self, points: &[CloudPoint], circles: &[Circle3], threshold_m: f32) -> Result<Vec<u32>> {
        self.run(|b| b.score_circles(points, circles, threshold_m))
    }
}
