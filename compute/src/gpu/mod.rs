//! The wgpu backend: the WGSL kernels of `surrogate-shaders` on a GPU (or on
//! lavapipe, Mesa's software Vulkan, in CI).
//!
//! Everything device-side is created once in [`GpuBackend::new`]: shader
//! modules, bind group layouts and pipelines, all derived from the kernel
//! metadata `surrogate-shaders` generates. Buffers come from a pool keyed by
//! size class, usage and label, so steady-state calls allocate nothing.
//!
//! **Blocking.** Every kernel call blocks its thread until the GPU is done
//! (`device.poll` with a bounded wait). Call from a blocking context: a plain
//! thread or tokio's `spawn_blocking`, never an async worker. Calls from
//! several threads at once are fine; each takes its own buffers.
//!
//! **Errors.** Each call runs inside wgpu error scopes: validation,
//! out-of-memory and internal errors become [`ComputeError::Gpu`]. Once the
//! device is lost (driver reset, `destroy`, or a wait past the timeout, which
//! counts as a hang) every call returns [`ComputeError::DeviceLost`] and
//! [`GpuBackend::lost_reason`] says why; the engine then uses the CPU.
//!
//! **Parity.** Inputs go through the same validators as the CPU backend
//! before anything touches the device, so bad input gives the same
//! `InvalidInput`. Per-point arithmetic follows the CPU twins' `f32`
//! operation order; shared host code (`voxel::centroids`, `icp::run`)
//! does the grouping and solving for both.

mod context;
mod pool;
mod registration;
mod uniforms;

use std::time::Duration;

use surrogate_shaders::{BindingKind, Kernel};

use crate::backend::{BackendInfo, BackendKind, Kernels};
use crate::cpu::{self, KF32};
use crate::error::{ComputeError, Result};
use crate::icp::{self, ICP_SUMS_LEN, IcpParams, IcpResult, IcpTarget};
use crate::normals::{NAN3, NormalParams};
use crate::types::{self, Circle3, Cloud, CloudPoint, DepthImage, EdgeMask, EdgePoint, Intrinsics, is_finite};
use crate::voxel;

use context::{Gpu, fold};

/// Bytes per packed point (`[f32; 3]`), the layout every kernel reads.
const POINT_BYTES: u64 = 12;

/// Knobs for [`GpuBackend::with_options`].
#[derive(Debug, Clone, PartialEq)]
pub struct GpuOptions {
    /// Longest wait for one submission; past it the device counts as hung
    /// (lost). Generous: lavapipe runs the kernels on the CPU.
    pub timeout: Duration,
    /// Cap on the bytes of one storage binding, below the device limit;
    /// inputs larger than a binding are processed in chunks. For tests.
    pub max_binding_bytes: Option<u64>,
    /// Cap on the bytes the buffer pool keeps idle between calls.
    pub max_idle_pool_bytes: u64,
    /// Nearest-neighbour ICP uses brute force (`nn_brute.wgsl`) while
    /// source x target pairs stay at or below this (and the target is small);
    /// beyond it the grid (`nn_grid.wgsl`). 0 always takes the grid.
    pub nn_brute_max_pairs: u64,
}

impl Default for GpuOptions {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(300),
            max_binding_bytes: None,
            max_idle_pool_bytes: 512 << 20,
            nn_brute_max_pairs: 1 << 24,
        }
    }
}

/// A compute pipeline with the layout its bind groups use.
#[derive(Debug)]
pub(crate) struct Pipeline {
    kernel: Kernel,
    /// The workgroup size the pipeline was specialised with.
    wg: u32,
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl Pipeline {
    fn constant(&self, name: &str) -> Result<u32> {
        self.kernel.constant(name).ok_or_else(|| ComputeError::Gpu(format!("{} has no const {name}", self.kernel.file)))
    }
}

#[derive(Debug)]
struct Pipelines {
    unproject: Pipeline,
    stride: Pipeline,
    voxel_keys: Pipeline,
    normals: Pipeline,
    icp_reduce: Pipeline,
    nn_brute: Pipeline,
    nn_grid: Pipeline,
    ransac_planes: Pipeline,
    ransac_circles: Pipeline,
}

/// The wgpu backend. See the module docs for threading and error behaviour.
#[derive(Debug)]
pub struct GpuBackend {
    gpu: Gpu,
    pipelines: Pipelines,
    /// Largest storage binding a call may use (device limit or option).
    max_binding: u64,
    max_groups: u32,
    nn_brute_max_pairs: u64,
}

impl GpuBackend {
    /// The default adapter (honouring `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`,
    /// `WGPU_POWER_PREF`), or `GpuUnavailable` when there is none or it
    /// cannot run compute shaders.
    pub fn new() -> Result<Self> {
        Self::with_options(GpuOptions::default())
    }

    pub fn with_options(options: GpuOptions) -> Result<Self> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(select_adapter(&instance))?;
        let info = adapter.get_info();
        let caps = adapter.get_downlevel_capabilities();
        if !caps.flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS) {
            return Err(ComputeError::GpuUnavailable(format!("{} does not support compute shaders", info.name)));
        }
        let limits = adapter.limits();
        let most_storage = surrogate_shaders::KERNELS.iter().map(Kernel::storage_buffers).max().unwrap_or(0);
        if (limits.max_storage_buffers_per_shader_stage as usize) < most_storage {
            return Err(ComputeError::GpuUnavailable(format!(
                "{} allows {} storage buffers per stage; the kernels need {most_storage}",
                info.name, limits.max_storage_buffers_per_shader_stage
            )));
        }
        // The adapter's own limits: large clouds fit in fewer chunks.
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("surrogate.compute"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            memory_hints: wgpu::MemoryHints::Performance,
            ..Default::default()
        }))
        .map_err(|e| ComputeError::GpuUnavailable(format!("{}: {e}", info.name)))?;
        let gpu = Gpu::new(device, queue, info.clone(), options.timeout, options.max_idle_pool_bytes);
        let pipelines = gpu
            .scoped(|| {
                let d = &gpu.device;
                let l = &gpu.limits;
                Ok(Pipelines {
                    unproject: create_pipeline(d, l, surrogate_shaders::UNPROJECT),
                    stride: create_pipeline(d, l, surrogate_shaders::STRIDE),
                    voxel_keys: create_pipeline(d, l, surrogate_shaders::VOXEL_KEYS),
                    normals: create_pipeline(d, l, surrogate_shaders::NORMALS),
                    icp_reduce: create_pipeline(d, l, surrogate_shaders::ICP_REDUCE),
                    nn_brute: create_pipeline(d, l, surrogate_shaders::NN_BRUTE),
                    nn_grid: create_pipeline(d, l, surrogate_shaders::NN_GRID),
                    ransac_planes: create_pipeline(d, l, surrogate_shaders::RANSAC_PLANES),
                    ransac_circles: create_pipeline(d, l, surrogate_shaders::RANSAC_CIRCLES),
                })
            })
            .map_err(|e| ComputeError::GpuUnavailable(format!("{}: building the kernels failed: {e}", info.name)))?;
        if pipelines.icp_reduce.constant("N_SUMS")? as usize != ICP_SUMS_LEN {
            return Err(ComputeError::GpuUnavailable("icp_reduce.wgsl and IcpSums disagree on the layout".into()));
        }
        let device_max = gpu.limits.max_storage_buffer_binding_size.min(gpu.limits.max_buffer_size);
        let max_binding = options.max_binding_bytes.map_or(device_max, |m| m.min(device_max)).max(256);
        let max_groups = gpu.limits.max_compute_workgroups_per_dimension;
        tracing::info!(
            adapter = %info.name,
            backend = ?info.backend,
            device_type = ?info.device_type,
            max_binding,
            "wgpu backend ready"
        );
        Ok(Self { gpu, pipelines, max_binding, max_groups, nn_brute_max_pairs: options.nn_brute_max_pairs })
    }

    /// Why the device was lost, once it was.
    pub fn lost_reason(&self) -> Option<String> {
        self.gpu.lost_reason()
    }

    /// Destroy the device, as a driver reset would lose it, so tests can
    /// exercise the engine's fallback. Every later call returns `DeviceLost`.
    pub fn simulate_device_loss(&self) {
        self.gpu.device.destroy();
        // The lost callback runs from device maintenance.
        let _ = self.gpu.device.poll(wgpu::PollType::Poll);
        self.gpu.mark_lost("Destroyed: simulate_device_loss".into());
        self.gpu.pool.clear();
    }

    /// A software adapter (lavapipe, WARP, SwiftShader): correct, but
    /// usually slower than the CPU backend, so callers may prefer the CPU.
    pub fn is_software(&self) -> bool {
        self.gpu.adapter_info.device_type == wgpu::DeviceType::Cpu
    }

    /// Buffers idle in the pool and their bytes.
    pub fn pooled_buffers(&self) -> (usize, u64) {
        self.gpu.pool.idle()
    }

    /// Items of `bytes_per_item` that fit one binding, and at most
    /// `items_per_group * max_groups²` so the dispatch fits once folded.
    fn chunk_items(&self, bytes_per_item: u64, items_per_group: u64) -> usize {
        let by_binding = self.max_binding / bytes_per_item;
        let by_dispatch = items_per_group * self.max_groups as u64 * self.max_groups as u64;
        by_binding.min(by_dispatch).max(1) as usize
    }

    /// Workgroups for `count` items of a 1D kernel, folded past the limit.
    fn groups(&self, count: usize, items_per_group: u32) -> [u32; 3] {
        fold((count as u64).div_ceil(items_per_group as u64) as u32, self.max_groups)
    }

    /// Unproject (and with a mask, select edge pixels): one `(x, y, z, valid)`
    /// per pixel in row-major order.
    fn lift(&self, depth: &DepthImage, k: &Intrinsics, mask: Option<&[u8]>) -> Result<Vec<[f32; 4]>> {
        let n = k.pixel_count();
        let kf = KF32::from(k);
        let p = &self.pipelines.unproject;
        let chunk = self.chunk_items(16, p.wg as u64);
        let g = &self.gpu;
        g.scoped(|| {
            let mut out = Vec::with_capacity(n);
            for start in (0..n).step_by(chunk) {
                let end = (start + chunk).min(n);
                let count = end - start;
                let u = g.uniform(
                    "surrogate.unproject.params",
                    &uniforms::Unproject {
                        width: k.width,
                        base: start as u32,
                        count: count as u32,
                        use_mask: mask.is_some() as u32,
                        fx: kf.fx,
                        fy: kf.fy,
                        cx: kf.cx,
                        cy: kf.cy,
                    },
                );
                let d = g.upload("surrogate.depth", bytemuck::cast_slice(&depth.depth_m[start..end]));
                let m = g.upload("surrogate.edge_mask", mask.map_or(&[0u8; 4][..], |m| &m[start..end]));
                let o = g.output("surrogate.unproject.out", count as u64 * 16);
                let bg = g.bind_group(p, &[&u, &d, &m, &o]);
                let mut enc = g.encoder("surrogate.unproject");
                dispatch(&mut enc, p, &bg, self.groups(count, p.wg));
                let s = g.stage(&mut enc, &o);
                let bytes = g.submit_and_read(enc, &[&s])?;
                out.extend(bytemuck::pod_collect_to_vec::<u8, [f32; 4]>(&bytes[0]));
                g.pool.recycle_all([u, d, m, o, s]);
            }
            Ok(out)
        })
    }

    /// Inlier counts of `n_hyps` hypotheses (`hyps`, as the kernel reads
    /// them) over `points`, in point chunks that accumulate into one count
    /// buffer.
    fn score(
        &self,
        p: &Pipeline,
        points: &[CloudPoint],
        hyps: &[u8],
        n_hyps: usize,
        threshold_m: f32,
    ) -> Result<Vec<u32>> {
        if n_hyps == 0 {
            return Ok(Vec::new());
        }
        if points.is_empty() {
            return Ok(vec![0; n_hyps]);
        }
        let hb = p.constant("HB")?;
        let ppt = p.constant("PPT")?;
        let hyp_groups = (n_hyps as u32).div_ceil(hb);
        if hyp_groups > self.max_groups || hyps.len() as u64 > self.max_binding {
            return Err(ComputeError::Gpu(format!("{n_hyps} hypotheses exceed one dispatch on this device")));
        }
        let per_group = p.wg * ppt;
        // x only: y already holds the hypothesis blocks.
        let chunk = (self.max_binding / POINT_BYTES).min(per_group as u64 * self.max_groups as u64).max(1) as usize;
        let g = &self.gpu;
        g.scoped(|| {
            let h = g.upload("surrogate.hypotheses", hyps);
            let counts = g.output("surrogate.counts", n_hyps as u64 * 4);
            let mut enc = g.encoder(p.kernel.name);
            enc.clear_buffer(&counts.buffer, 0, None);
            let mut used = Vec::new();
            for start in (0..points.len()).step_by(chunk) {
                let end = (start + chunk).min(points.len());
                let u = g.uniform(
                    "surrogate.score.params",
                    &uniforms::Score {
                        n_points: (end - start) as u32,
                        n_hyps: n_hyps as u32,
                        threshold: threshold_m,
                        _pad: 0,
                    },
                );
                let pts = g.upload("surrogate.points", bytemuck::cast_slice(&points[start..end]));
                let bg = g.bind_group(p, &[&u, &pts, &h, &counts]);
                let x = ((end - start) as u32).div_ceil(per_group);
                dispatch(&mut enc, p, &bg, [x, hyp_groups, 1]);
                used.push(u);
                used.push(pts);
            }
            let s = g.stage(&mut enc, &counts);
            let bytes = g.submit_and_read(enc, &[&s])?;
            let out = bytemuck::pod_collect_to_vec::<u8, u32>(&bytes[0]);
            g.pool.recycle_all(used.into_iter().chain([h, counts, s]));
            Ok(out)
        })
    }
}

/// `WGPU_ADAPTER_NAME` picks by name (without wgpu's panic when nothing
/// matches); otherwise wgpu's default request, honouring `WGPU_POWER_PREF`.
async fn select_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter> {
    if let Ok(want) = std::env::var("WGPU_ADAPTER_NAME") {
        let want = want.to_lowercase();
        return instance
            .enumerate_adapters(wgpu::Backends::all())
            .await
            .into_iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&want))
            .ok_or_else(|| ComputeError::GpuUnavailable(format!("no adapter matches WGPU_ADAPTER_NAME={want:?}")));
    }
    wgpu::util::initialize_adapter_from_env_or_default(instance, None)
        .await
        .map_err(|e| ComputeError::GpuUnavailable(e.to_string()))
}

/// A pipeline and its layout from the kernel's metadata. The workgroup size
/// is the kernel's default, lowered (to a power of two) where the device
/// allows less; the kernels are written for any power of two.
fn create_pipeline(device: &wgpu::Device, limits: &wgpu::Limits, kernel: Kernel) -> Pipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(kernel.file),
        source: wgpu::ShaderSource::Wgsl(kernel.wgsl.into()),
    });
    let entries: Vec<wgpu::BindGroupLayoutEntry> = kernel
        .bindings
        .iter()
        .map(|b| wgpu::BindGroupLayoutEntry {
            binding: b.binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: match b.kind {
                    BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                    BindingKind::StorageRead => wgpu::BufferBindingType::Storage { read_only: true },
                    BindingKind::StorageReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    let layout = device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(kernel.name), entries: &entries });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(kernel.name),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let mut wg = kernel.workgroup_size[0];
    if kernel.workgroup_size_override.is_some() {
        let cap = limits.max_compute_invocations_per_workgroup.min(limits.max_compute_workgroup_size_x);
        while wg > cap.max(1) {
            wg /= 2;
        }
    }
    let constants: Vec<(&str, f64)> =
        kernel.workgroup_size_override.map(|name| (name, wg as f64)).into_iter().collect();
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(kernel.name),
        layout: Some(&pipeline_layout),
        module: &module,
        entry_point: Some(kernel.entry_point),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants: &constants,
            zero_initialize_workgroup_memory: true,
        },
        cache: None,
    });
    Pipeline { kernel, wg, layout, pipeline }
}

fn dispatch(enc: &mut wgpu::CommandEncoder, p: &Pipeline, bg: &wgpu::BindGroup, groups: [u32; 3]) {
    let mut pass =
        enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(p.kernel.name), timestamp_writes: None });
    pass.set_pipeline(&p.pipeline);
    pass.set_bind_group(0, bg, &[]);
    pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
}

fn to_point(v: &[f32; 4]) -> CloudPoint {
    if v[3] != 0.0 { [v[0], v[1], v[2]] } else { NAN3 }
}

impl Kernels for GpuBackend {
    fn info(&self) -> BackendInfo {
        let i = &self.gpu.adapter_info;
        BackendInfo {
            kind: BackendKind::Gpu,
            adapter_name: i.name.clone(),
            driver: format!("{:?} {} {}", i.backend, i.driver, i.driver_info),
            device_type: format!("{:?}", i.device_type),
        }
    }

    fn unproject(&self, depth: &DepthImage, k: &Intrinsics) -> Result<Cloud> {
        depth.validate_against(k)?;
        let lifted = self.lift(depth, k, None)?;
        Ok(Cloud { width: k.width, height: k.height, points: lifted.iter().map(to_point).collect() })
    }

    fn project_edges(&self, edges: &EdgeMask, depth: &DepthImage, k: &Intrinsics) -> Result<Vec<EdgePoint>> {
        cpu::validate_edges(edges, depth, k)?;
        let lifted = self.lift(depth, k, Some(&edges.data))?;
        let w = k.width as usize;
        // Compact in row-major order; a finite depth can still overflow x or
        // y to infinity, which the CPU twin drops too.
        Ok(lifted
            .iter()
            .enumerate()
            .filter_map(|(i, v)| {
                let p = [v[0], v[1], v[2]];
                (v[3] != 0.0 && is_finite(&p)).then_some(EdgePoint { point: p, u: (i % w) as u32, v: (i / w) as u32 })
            })
            .collect())
    }

    fn stride_downsample(&self, cloud: &Cloud, factor: u32) -> Result<Cloud> {
        cpu::validate_stride(cloud, factor)?;
        let (ow, oh) = cpu::stride_shape(cloud, factor);
        let n_out = ow as usize * oh as usize;
        if n_out == 0 {
            return Ok(Cloud { width: ow, height: oh, points: Vec::new() });
        }
        let f = factor as usize;
        // Organised: kept rows of `ow` points, `f * width` apart. Unorganised:
        // each kept point is its own row, `f` apart.
        let (out_w, rows, row_step) = if cloud.is_organized() {
            (ow as usize, oh as usize, f * cloud.width as usize)
        } else {
            (1, ow as usize, f)
        };
        // r output rows starting at row r0 read input [r0 * row_step, + span(r)).
        let span = |r: usize| (r - 1) * row_step + (out_w - 1) * f + 1;
        let p = &self.pipelines.stride;
        let max_items = (self.max_binding / POINT_BYTES) as usize;
        if span(1) > max_items {
            return Err(ComputeError::Gpu(format!(
                "one row of {} points exceeds this device's storage binding",
                cloud.width
            )));
        }
        let by_in = (max_items - span(1)) / row_step + 1;
        let by_out = self.chunk_items(POINT_BYTES, p.wg as u64) / out_w;
        let rows_per_chunk = by_in.min(by_out).max(1);
        let g = &self.gpu;
        let points = g.scoped(|| {
            let mut out: Vec<CloudPoint> = Vec::with_capacity(n_out);
            for r0 in (0..rows).step_by(rows_per_chunk) {
                let r = rows_per_chunk.min(rows - r0);
                let first = r0 * row_step;
                let count = r * out_w;
                let u = g.uniform(
                    "surrogate.stride.params",
                    &uniforms::Stride {
                        row_step: row_step as u32,
                        out_width: out_w as u32,
                        factor,
                        count: count as u32,
                    },
                );
                let src = g.upload("surrogate.points", bytemuck::cast_slice(&cloud.points[first..first + span(r)]));
                let dst = g.output("surrogate.stride.out", count as u64 * POINT_BYTES);
                let bg = g.bind_group(p, &[&u, &src, &dst]);
                let mut enc = g.encoder("surrogate.stride");
                dispatch(&mut enc, p, &bg, self.groups(count, p.wg));
                let s = g.stage(&mut enc, &dst);
                let bytes = g.submit_and_read(enc, &[&s])?;
                out.extend(bytemuck::pod_collect_to_vec::<u8, CloudPoint>(&bytes[0]));
                g.pool.recycle_all([u, src, dst, s]);
            }
            Ok(out)
        })?;
        Ok(Cloud { width: ow, height: oh, points })
    }

    fn voxel_downsample(&self, points: &[CloudPoint], leaf_m: f32) -> Result<Vec<CloudPoint>> {
        voxel::validate_leaf(leaf_m)?;
        types::validate_points(points, "points", true)?;
        if points.is_empty() {
            return voxel::centroids(points, &[]);
        }
        let inv_leaf = 1.0 / leaf_m;
        let p = &self.pipelines.voxel_keys;
        let chunk = self.chunk_items(POINT_BYTES, p.wg as u64);
        let g = &self.gpu;
        let keys = g.scoped(|| {
            let mut keys: Vec<[i32; 3]> = Vec::with_capacity(points.len());
            for start in (0..points.len()).step_by(chunk) {
                let end = (start + chunk).min(points.len());
                let count = end - start;
                let u = g.uniform(
                    "surrogate.voxel_keys.params",
                    &uniforms::VoxelKeys { count: count as u32, inv_leaf, _pad: [0; 2] },
                );
                let src = g.upload("surrogate.points", bytemuck::cast_slice(&points[start..end]));
                let dst = g.output("surrogate.voxel_keys.out", count as u64 * 12);
                let bg = g.bind_group(p, &[&u, &src, &dst]);
                let mut enc = g.encoder("surrogate.voxel_keys");
                dispatch(&mut enc, p, &bg, self.groups(count, p.wg));
                let s = g.stage(&mut enc, &dst);
                let bytes = g.submit_and_read(enc, &[&s])?;
                keys.extend(bytemuck::pod_collect_to_vec::<u8, [i32; 3]>(&bytes[0]));
                g.pool.recycle_all([u, src, dst, s]);
            }
            Ok(keys)
        })?;
        voxel::centroids(points, &keys)
    }

    fn normals_organized(&self, cloud: &Cloud, params: &NormalParams) -> Result<Vec<CloudPoint>> {
        cpu::validate_normals_input(cloud, params)?;
        if cloud.points.is_empty() {
            return Ok(Vec::new());
        }
        let (w, h) = (cloud.width as usize, cloud.height as usize);
        let halo = params.window_radius_px as usize;
        let p = &self.pipelines.normals;
        // Rows per chunk: output rows plus the halo above and below must fit.
        let rows_in = (self.max_binding / (w as u64 * POINT_BYTES)) as usize;
        let rows_out = self.chunk_items(16, p.wg as u64) / w;
        if rows_in <= 2 * halo || rows_out == 0 {
            return Err(ComputeError::Gpu(format!(
                "a {w}-pixel row with a {halo}-row window exceeds this device's storage binding"
            )));
        }
        let rows_per_chunk = (rows_in - 2 * halo).min(rows_out);
        let max_d2 = params.max_distance_m * params.max_distance_m;
        let g = &self.gpu;
        g.scoped(|| {
            let mut out = Vec::with_capacity(cloud.points.len());
            for r0 in (0..h).step_by(rows_per_chunk) {
                let r1 = (r0 + rows_per_chunk).min(h);
                // The band clipped at the image border, so band bounds are image bounds.
                let (b0, b1) = (r0.saturating_sub(halo), (r1 + halo).min(h));
                let count = (r1 - r0) * w;
                let u = g.uniform(
                    "surrogate.normals.params",
                    &uniforms::Normals {
                        width: w as u32,
                        band_height: (b1 - b0) as u32,
                        out_row0: (r0 - b0) as u32,
                        count: count as u32,
                        radius: params.window_radius_px as i32,
                        min_neighbors: params.min_neighbors,
                        max_d2,
                        _pad: 0,
                    },
                );
                let src = g.upload("surrogate.points", bytemuck::cast_slice(&cloud.points[b0 * w..b1 * w]));
                let dst = g.output("surrogate.normals.out", count as u64 * 16);
                let bg = g.bind_group(p, &[&u, &src, &dst]);
                let mut enc = g.encoder("surrogate.normals");
                dispatch(&mut enc, p, &bg, self.groups(count, p.wg));
                let s = g.stage(&mut enc, &dst);
                let bytes = g.submit_and_read(enc, &[&s])?;
                out.extend(bytemuck::pod_collect_to_vec::<u8, [f32; 4]>(&bytes[0]).iter().map(to_point));
                g.pool.recycle_all([u, src, dst, s]);
            }
            Ok(out)
        })
    }

    fn icp(&self, source: &[CloudPoint], target: &IcpTarget<'_>, params: &IcpParams) -> Result<IcpResult> {
        icp::validate(source, target, params)?;
        self.icp_gpu(source, target, params)
    }

    fn score_planes(&self, points: &[CloudPoint], planes: &[[f32; 4]], threshold_m: f32) -> Result<Vec<u32>> {
        cpu::validate_scoring(points, planes.len(), planes.iter().flatten().all(|v| v.is_finite()), threshold_m)?;
        self.score(&self.pipelines.ransac_planes, points, bytemuck::cast_slice(planes), planes.len(), threshold_m)
    }

    fn score_circles(&self, points: &[CloudPoint], circles: &[Circle3], threshold_m: f32) -> Result<Vec<u32>> {
        let finite =
            circles.iter().all(|c| c.center.iter().chain(&c.normal).all(|v| v.is_finite()) && c.radius_m.is_finite());
        cpu::validate_scoring(points, circles.len(), finite, threshold_m)?;
        // The kernel's `Circle`: (centre, radius), (normal, 0).
        let packed: Vec<[f32; 4]> = circles
            .iter()
            .flat_map(|c| {
                [[c.center[0], c.center[1], c.center[2], c.radius_m], [c.normal[0], c.normal[1], c.normal[2], 0.0]]
            })
            .collect();
        self.score(&self.pipelines.ransac_circles, points, bytemuck::cast_slice(&packed), circles.len(), threshold_m)
    }
}
