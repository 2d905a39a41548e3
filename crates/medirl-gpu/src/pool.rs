//! Reusing device buffers across calls: a training loop asks for the same shapes every
//! step, so buffers are kept by size and handed out again instead of reallocated.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Every pooled buffer can be bound as storage, copied out for read-back and written.
pub const TENSOR_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

type Free = Arc<Mutex<HashMap<(u64, wgpu::BufferUsages), Vec<wgpu::Buffer>>>>;

/// Free buffers by (byte size, usage).
#[derive(Clone, Default)]
pub struct BufferPool {
    free: Free,
}

/// A buffer on loan from the pool; it goes back when dropped.
pub struct PooledBuffer {
    buffer: Option<wgpu::Buffer>,
    usage: wgpu::BufferUsages,
    free: Free,
}

impl PooledBuffer {
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buffer.as_ref().expect("buffer present until drop")
    }
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        if let (Some(buffer), Ok(mut free)) = (self.buffer.take(), self.free.lock()) {
            free.entry((buffer.size(), self.usage))
                .or_default()
                .push(buffer);
        }
    }
}

impl BufferPool {
    /// A buffer of exactly `size` bytes with `usage`, reused when one is free.
    pub fn get(
        &self,
        device: &wgpu::Device,
        size: u64,
        usage: wgpu::BufferUsages,
        label: &str,
    ) -> PooledBuffer {
        // wgpu rejects zero-sized bindings; the smallest tensor is one f32.
        let size = size.max(4);
        let reused = self
            .free
            .lock()
            .ok()
            .and_then(|mut free| free.get_mut(&(size, usage)).and_then(Vec::pop));
        let buffer = reused.unwrap_or_else(|| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        });
        PooledBuffer {
            buffer: Some(buffer),
            usage,
            free: self.free.clone(),
        }
    }

    /// Number of buffers waiting to be reused (for tests of the pool).
    pub fn free_buffers(&self) -> usize {
        self.free
            .lock()
            .map(|f| f.values().map(Vec::len).sum())
            .unwrap_or(0)
    }
}
