//! Reusing device buffers across calls: a training loop asks for the same shapes every
//! step, so buffers are kept by size and handed out again instead of reallocated.
//!
//! A request gets the oldest free buffer of its size and usage (not the last one freed):
//! which buffer it gets then depends only on which are free, not on the order they came
//! back in, so a step that repeats the last one's requests binds the same buffers and
//! reuses its bind groups.

use crate::context::GpuContext;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

/// Every pooled buffer can be bound as storage, copied out for read-back and written.
pub const TENSOR_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

/// Free buffers by (byte size, usage), each by its creation number; and the next number.
#[derive(Default)]
struct Shelves {
    free: HashMap<(u64, wgpu::BufferUsages), BTreeMap<u64, wgpu::Buffer>>,
    created: u64,
}

type Free = Arc<Mutex<Shelves>>;

/// Free buffers by (byte size, usage).
#[derive(Clone, Default)]
pub struct BufferPool {
    free: Free,
}

/// A buffer on loan from the pool; it goes back when dropped.
pub struct PooledBuffer {
    buffer: Option<wgpu::Buffer>,
    /// Its creation number: the pool hands out the lowest free one first.
    number: u64,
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
        if let (Some(buffer), Ok(mut shelves)) = (self.buffer.take(), self.free.lock()) {
            shelves
                .free
                .entry((buffer.size(), self.usage))
                .or_default()
                .insert(self.number, buffer);
        }
    }
}

impl BufferPool {
    /// A buffer of exactly `size` bytes with `usage`, reused when one is free.
    pub fn get(
        &self,
        ctx: &GpuContext,
        size: u64,
        usage: wgpu::BufferUsages,
        label: &str,
    ) -> PooledBuffer {
        // wgpu rejects zero-sized bindings; the smallest tensor is one f32.
        let size = size.max(4);
        let (reused, number) = match self.free.lock() {
            Ok(mut shelves) => match shelves
                .free
                .get_mut(&(size, usage))
                .and_then(BTreeMap::pop_first)
            {
                Some((number, buffer)) => (Some(buffer), number),
                None => {
                    shelves.created += 1;
                    (None, shelves.created)
                }
            },
            // A poisoned pool still lends buffers; they just never come back.
            Err(_) => (None, u64::MAX),
        };
        let buffer = reused.unwrap_or_else(|| {
            ctx.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        });
        PooledBuffer {
            buffer: Some(buffer),
            number,
            usage,
            free: self.free.clone(),
        }
    }

    /// Number of buffers waiting to be reused (for tests of the pool).
    pub fn free_buffers(&self) -> usize {
        self.free
            .lock()
            .map(|f| f.free.values().map(BTreeMap::len).sum())
            .unwrap_or(0)
    }
}
