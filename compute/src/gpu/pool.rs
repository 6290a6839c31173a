//! Buffers reused between calls, keyed by (size class, usage, label) like
//! vello's `ResourcePool`. Callers take a buffer out, use it, and give it
//! back only after a successful call: a buffer from a failed call may still
//! be mapped or in flight, so it is dropped instead.

use std::collections::HashMap;
use std::sync::Mutex;

/// Buffers kept per key; more than this and a returned buffer is dropped.
const PER_KEY: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Key {
    size: u64,
    usage: wgpu::BufferUsages,
    label: &'static str,
}

/// A buffer from the pool. `len` is the size the caller asked for; the
/// buffer itself is the size class, which may be larger.
#[derive(Debug)]
pub(crate) struct PooledBuffer {
    pub buffer: wgpu::Buffer,
    pub len: u64,
    label: &'static str,
}

impl PooledBuffer {
    /// Bind exactly `len` bytes (rounded up to 4), not the whole size class,
    /// so a rounded-up buffer never exceeds the binding limit.
    pub fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: &self.buffer,
            offset: 0,
            size: wgpu::BufferSize::new(self.len.max(4).next_multiple_of(4)),
        })
    }
}

#[derive(Debug)]
pub(crate) struct BufferPool {
    free: Mutex<HashMap<Key, Vec<wgpu::Buffer>>>,
    /// Cap on the bytes held idle in the pool.
    max_idle_bytes: u64,
    max_buffer_size: u64,
}

impl BufferPool {
    pub fn new(max_idle_bytes: u64, max_buffer_size: u64) -> Self {
        Self { free: Mutex::new(HashMap::new()), max_idle_bytes, max_buffer_size }
    }

    /// Powers of two from 256 B, so one buffer serves every input of similar
    /// size; exact (4-aligned) when the power of two would exceed the limit.
    fn size_class(&self, len: u64) -> u64 {
        let len = len.max(16).next_multiple_of(4);
        let class = len.next_power_of_two().max(256);
        if class <= self.max_buffer_size { class } else { len }
    }

    pub fn acquire(
        &self,
        device: &wgpu::Device,
        label: &'static str,
        len: u64,
        usage: wgpu::BufferUsages,
    ) -> PooledBuffer {
        let key = Key { size: self.size_class(len), usage, label };
        let reused = self.free.lock().ok().and_then(|mut free| free.get_mut(&key).and_then(Vec::pop));
        let buffer = reused.unwrap_or_else(|| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: key.size,
                usage,
                mapped_at_creation: false,
            })
        });
        PooledBuffer { buffer, len, label }
    }

    pub fn recycle(&self, b: PooledBuffer) {
        let key = Key { size: b.buffer.size(), usage: b.buffer.usage(), label: b.label };
        let Ok(mut free) = self.free.lock() else {
            return;
        };
        let idle: u64 = free.iter().map(|(k, v)| k.size * v.len() as u64).sum();
        if idle + key.size > self.max_idle_bytes {
            return;
        }
        let list = free.entry(key).or_default();
        if list.len() < PER_KEY {
            list.push(b.buffer);
        }
    }

    pub fn recycle_all(&self, bufs: impl IntoIterator<Item = PooledBuffer>) {
        for b in bufs {
            self.recycle(b);
        }
    }

    /// Idle buffers and their bytes, for tests and logs.
    pub fn idle(&self) -> (usize, u64) {
        self.free
            .lock()
            .map(|free| free.iter().fold((0, 0), |(n, bytes), (k, v)| (n + v.len(), bytes + k.size * v.len() as u64)))
            .unwrap_or((0, 0))
    }

    pub fn clear(&self) {
        if let Ok(mut free) = self.free.lock() {
            free.clear();
        }
    }
}
