//! A device-resident f32 array on loan from the buffer pool.

use crate::pool::PooledBuffer;
use medirl_core::BackendError;
use std::num::NonZeroU64;

/// A flat f32 array on the device. Its buffer may be larger than `len` floats only if the
/// pool says so; bindings always use the exact range.
pub struct GpuTensor {
    pub(crate) buffer: PooledBuffer,
    pub(crate) len: usize,
}

impl GpuTensor {
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buffer.buffer()
    }

    /// The exact `len`-float range, so that `arrayLength` in a shader is the tensor's length.
    pub fn binding(&self) -> wgpu::BufferBinding<'_> {
        wgpu::BufferBinding {
            buffer: self.buffer(),
            offset: 0,
            size: NonZeroU64::new((self.len.max(1) * 4) as u64),
        }
    }

    pub fn check_len(&self, what: &'static str, expected: usize) -> Result<(), BackendError> {
        if self.len == expected {
            Ok(())
        } else {
            Err(BackendError::Length {
                what,
                got: self.len,
                expected,
            })
        }
    }
}
