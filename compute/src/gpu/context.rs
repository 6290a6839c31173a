//! The device and its queue, with error scopes, device-loss tracking and
//! blocking submit-and-read. Every wait here blocks the calling thread
//! (`device.poll`); callers run kernels on blocking threads.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::error::{ComputeError, Result};

use super::pool::{BufferPool, PooledBuffer};

pub(crate) const LABEL_STAGING: &str = "surrogate.readback";

#[derive(Debug)]
pub(crate) struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter_info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub pool: BufferPool,
    /// Set by the device-lost callback (or a hang); never cleared.
    lost: Arc<Mutex<Option<String>>>,
    timeout: Duration,
}

impl Gpu {
    pub fn new(
        device: wgpu::Device,
        queue: wgpu::Queue,
        adapter_info: wgpu::AdapterInfo,
        timeout: Duration,
        max_idle_bytes: u64,
    ) -> Self {
        let lost = Arc::new(Mutex::new(None));
        let sink = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            let reason = format!("{reason:?}: {message}");
            tracing::error!(%reason, "wgpu device lost");
            if let Ok(mut l) = sink.lock() {
                l.get_or_insert(reason);
            }
        });
        // wgpu's default handler panics; every call runs inside error scopes,
        // so what lands here comes from outside a call (e.g. a drop): log it.
        device.on_uncaptured_error(Arc::new(|e: wgpu::Error| {
            tracing::error!(error = %e, "uncaptured wgpu error");
        }));
        let limits = device.limits();
        let pool = BufferPool::new(max_idle_bytes, limits.max_buffer_size);
        Self { device, queue, adapter_info, limits, pool, lost, timeout }
    }

    pub fn lost_reason(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|l| l.clone())
    }

    pub fn mark_lost(&self, reason: String) {
        if let Ok(mut l) = self.lost.lock() {
            l.get_or_insert(reason);
        }
    }

    pub fn check_lost(&self) -> Result<()> {
        match self.lost_reason() {
            Some(r) => Err(ComputeError::DeviceLost(r)),
            None => Ok(()),
        }
    }

    /// Run `f` inside validation, out-of-memory and internal error scopes;
    /// a captured error becomes `ComputeError::Gpu`, a lost device
    /// `ComputeError::DeviceLost` (which wins: errors on a lost device are
    /// symptoms).
    pub fn scoped<T>(&self, f: impl FnOnce() -> Result<T>) -> Result<T> {
        self.check_lost()?;
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = f();
        // Scopes pop in reverse order of their push.
        let errors =
            [pollster::block_on(validation.pop()), pollster::block_on(oom.pop()), pollster::block_on(internal.pop())];
        if self.lost_reason().is_none() && (result.is_err() || errors.iter().any(Option::is_some)) {
            // Give a pending device-lost callback the chance to run.
            let _ = self.device.poll(wgpu::PollType::Poll);
        }
        self.check_lost()?;
        if let Some(e) = errors.into_iter().flatten().next() {
            return Err(ComputeError::Gpu(e.to_string()));
        }
        result
    }

    pub fn buffer(&self, label: &'static str, len: u64, usage: wgpu::BufferUsages) -> PooledBuffer {
        self.pool.acquire(&self.device, label, len, usage)
    }

    /// A read-only storage buffer holding `bytes` (padded to 4).
    pub fn upload(&self, label: &'static str, bytes: &[u8]) -> PooledBuffer {
        let b = self.buffer(label, bytes.len() as u64, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST);
        self.write(&b, bytes);
        b
    }

    pub fn write(&self, b: &PooledBuffer, bytes: &[u8]) {
        let whole = bytes.len() / 4 * 4;
        if whole > 0 {
            self.queue.write_buffer(&b.buffer, 0, &bytes[..whole]);
        }
        if whole < bytes.len() {
            let mut tail = [0u8; 4];
            tail[..bytes.len() - whole].copy_from_slice(&bytes[whole..]);
            self.queue.write_buffer(&b.buffer, whole as u64, &tail);
        }
    }

    pub fn uniform<T: bytemuck::Pod>(&self, label: &'static str, value: &T) -> PooledBuffer {
        let bytes = bytemuck::bytes_of(value);
        let b = self.buffer(label, bytes.len() as u64, wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST);
        self.queue.write_buffer(&b.buffer, 0, bytes);
        b
    }

    /// A storage buffer a kernel writes and the host reads back.
    pub fn output(&self, label: &'static str, len: u64) -> PooledBuffer {
        self.buffer(
            label,
            len,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
        )
    }

    pub fn staging(&self, len: u64) -> PooledBuffer {
        self.buffer(LABEL_STAGING, len, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST)
    }

    pub fn bind_group(&self, pipeline: &super::Pipeline, buffers: &[&PooledBuffer]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry<'_>> = pipeline
            .kernel
            .bindings
            .iter()
            .zip(buffers)
            .map(|(b, buf)| wgpu::BindGroupEntry { binding: b.binding, resource: buf.binding() })
            .collect();
        debug_assert_eq!(entries.len(), pipeline.kernel.bindings.len(), "{}: binding count", pipeline.kernel.name);
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(pipeline.kernel.name),
            layout: &pipeline.layout,
            entries: &entries,
        })
    }

    /// Submit `encoder`, wait for it, and return the first `len` bytes of
    /// each staging buffer. Blocks the calling thread, bounded by the timeout;
    /// a timeout counts as a lost (hung) device.
    pub fn submit_and_read(&self, encoder: wgpu::CommandEncoder, staging: &[&PooledBuffer]) -> Result<Vec<Vec<u8>>> {
        let index = self.queue.submit([encoder.finish()]);
        let (tx, rx) = mpsc::channel();
        for (i, s) in staging.iter().enumerate() {
            let tx = tx.clone();
            s.buffer.slice(0..read_len(s)).map_async(wgpu::MapMode::Read, move |r| drop(tx.send((i, r))));
        }
        drop(tx);
        let deadline = Instant::now() + self.timeout;
        match self.device.poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: Some(self.timeout) }) {
            Ok(_) => {}
            Err(wgpu::PollError::Timeout) => return Err(self.hung()),
            Err(e) => return Err(ComputeError::Gpu(format!("waiting for the GPU: {e}"))),
        }
        // Another thread's poll may be the one running our callbacks.
        let mut mapped = 0;
        while mapped < staging.len() {
            match rx.recv_timeout(Duration::from_millis(5)) {
                Ok((_, Ok(()))) => mapped += 1,
                Ok((i, Err(e))) => {
                    self.check_lost()?;
                    return Err(ComputeError::Gpu(format!("mapping readback buffer {i}: {e}")));
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if Instant::now() > deadline {
                        return Err(self.hung());
                    }
                    let _ = self.device.poll(wgpu::PollType::Poll);
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    self.check_lost()?;
                    return Err(ComputeError::Gpu("a readback callback was dropped".into()));
                }
            }
        }
        let mut out = Vec::with_capacity(staging.len());
        for s in staging {
            let bytes = {
                let view = s
                    .buffer
                    .slice(0..read_len(s))
                    .get_mapped_range()
                    .map_err(|e| ComputeError::Gpu(format!("reading back: {e}")))?;
                view[..s.len as usize].to_vec()
            };
            s.buffer.unmap();
            out.push(bytes);
        }
        Ok(out)
    }

    fn hung(&self) -> ComputeError {
        let reason = format!("GPU work did not finish within {:?}", self.timeout);
        self.mark_lost(reason.clone());
        ComputeError::DeviceLost(reason)
    }

    /// Encode a copy of `src` into a fresh staging buffer.
    pub fn stage(&self, encoder: &mut wgpu::CommandEncoder, src: &PooledBuffer) -> PooledBuffer {
        let s = self.staging(src.len);
        encoder.copy_buffer_to_buffer(&src.buffer, 0, &s.buffer, 0, read_len(src));
        s
    }

    pub fn encoder(&self, label: &'static str) -> wgpu::CommandEncoder {
        self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) })
    }
}

fn read_len(b: &PooledBuffer) -> u64 {
    b.len.max(4).next_multiple_of(4)
}

/// Workgroup counts for `groups` groups, folded into y past the per-dimension
/// limit (the kernels rebuild the linear group index).
pub(crate) fn fold(groups: u32, max_per_dim: u32) -> [u32; 3] {
    if groups <= max_per_dim { [groups.max(1), 1, 1] } else { [max_per_dim, groups.div_ceil(max_per_dim), 1] }
}
