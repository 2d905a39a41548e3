//! One command encoder for everything the backend does until the host needs a result.
//!
//! Every operation records its launches into the pending encoder; nothing is submitted
//! until a read-back (or [`Recorder::flush`]) needs it, so a training step — network,
//! MDP and optimiser — becomes one submission whatever the depth of the network and K.
//!
//! What a launch needs besides its tensors is made once and kept:
//! - its parameters go into a slot of a persistent uniform arena, slot `i` for the
//!   `i`-th launch of a submission, written to the device with one `write_buffer` per
//!   64 KiB chunk just before the submission;
//! - its bind group is cached by pipeline and bound buffer ranges, so a step that binds
//!   the same buffers as the last one (the pool hands them out again) creates none;
//! - host data uploaded while commands are pending goes through a persistent staging
//!   buffer and a recorded copy, so it lands in order with the recorded work (a direct
//!   `write_buffer` would run before every command already recorded).

use crate::context::GpuContext;
use medirl_core::BackendError;
use std::collections::HashMap;
use std::num::NonZeroU64;
use std::sync::{Mutex, MutexGuard};

/// Bytes of one launch's uniform slot: the largest `min_uniform_buffer_offset_alignment`
/// an adapter may ask for, and room for every parameter struct.
pub const UNIFORM_SLOT: usize = 256;
/// Slots of one uniform chunk (64 KiB).
const CHUNK_SLOTS: usize = 256;
/// Bind groups kept before the cache starts afresh: a bound on its memory should buffers
/// come back from the pool in ever new combinations.
const MAX_BIND_GROUPS: usize = 16_384;

/// A bound buffer range: binding, buffer, offset, size.
type BoundRange = (u32, wgpu::Buffer, u64, Option<NonZeroU64>);
type BindKey = (wgpu::ComputePipeline, Vec<BoundRange>);

#[derive(Default)]
struct State {
    encoder: Option<wgpu::CommandEncoder>,
    /// The uniform arena, [`CHUNK_SLOTS`] slots a chunk; never shrinks.
    uniform_chunks: Vec<wgpu::Buffer>,
    /// The pending submission's slots, in launch order.
    uniform_bytes: Vec<u8>,
    /// Staging for uploads recorded between submissions.
    upload: Option<wgpu::Buffer>,
    upload_bytes: Vec<u8>,
    /// The staging size a submission wanted; it grows to that after the submission.
    upload_wanted: u64,
    bind_groups: HashMap<BindKey, wgpu::BindGroup>,
}

/// The pending encoder and what persists between submissions.
#[derive(Default)]
pub struct Recorder {
    state: Mutex<State>,
}

/// The pending encoder while an operation records into it.
pub struct Session<'a> {
    pub encoder: &'a mut wgpu::CommandEncoder,
    ctx: &'a GpuContext,
    uniform_chunks: &'a mut Vec<wgpu::Buffer>,
    uniform_bytes: &'a mut Vec<u8>,
    bind_groups: &'a mut HashMap<BindKey, wgpu::BindGroup>,
}

impl Session<'_> {
    pub fn limits(&self) -> &wgpu::Limits {
        &self.ctx.limits
    }

    /// The next uniform slot, holding `bytes`, as a binding of its range.
    pub fn uniform(&mut self, bytes: &[u8]) -> (wgpu::Buffer, u64) {
        assert!(
            bytes.len() <= UNIFORM_SLOT,
            "a parameter struct outgrew its uniform slot"
        );
        let slot = self.uniform_bytes.len() / UNIFORM_SLOT;
        let chunk = slot / CHUNK_SLOTS;
        if chunk == self.uniform_chunks.len() {
            self.uniform_chunks
                .push(self.ctx.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("uniform arena"),
                    size: (CHUNK_SLOTS * UNIFORM_SLOT) as u64,
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }));
        }
        self.uniform_bytes.extend_from_slice(bytes);
        self.uniform_bytes.resize((slot + 1) * UNIFORM_SLOT, 0);
        (
            self.uniform_chunks[chunk].clone(),
            ((slot % CHUNK_SLOTS) * UNIFORM_SLOT) as u64,
        )
    }

    /// The bind group of `pipeline`'s group 0 for these `(binding, range)` pairs, made the
    /// first time they are seen and kept.
    pub fn bind(
        &mut self,
        pipeline: &wgpu::ComputePipeline,
        label: &str,
        entries: &[(u32, wgpu::BufferBinding<'_>)],
    ) -> wgpu::BindGroup {
        let ranges: Vec<BoundRange> = entries
            .iter()
            .map(|(binding, range)| (*binding, range.buffer.clone(), range.offset, range.size))
            .collect();
        let key = (pipeline.clone(), ranges);
        if let Some(group) = self.bind_groups.get(&key) {
            return group.clone();
        }
        if self.bind_groups.len() >= MAX_BIND_GROUPS {
            self.bind_groups.clear();
        }
        let resources: Vec<_> = entries
            .iter()
            .map(|(binding, range)| (*binding, wgpu::BindingResource::Buffer(range.clone())))
            .collect();
        let group = self.ctx.bind(pipeline, label, &resources);
        self.bind_groups.insert(key, group.clone());
        group
    }
}

/// The exact range of a uniform slot.
pub fn slot_binding(slot: &(wgpu::Buffer, u64)) -> wgpu::BufferBinding<'_> {
    wgpu::BufferBinding {
        buffer: &slot.0,
        offset: slot.1,
        size: NonZeroU64::new(UNIFORM_SLOT as u64),
    }
}

impl Recorder {
    fn lock(&self) -> Result<MutexGuard<'_, State>, BackendError> {
        self.state
            .lock()
            .map_err(|_| BackendError::Device("recorder poisoned by a panicking thread".into()))
    }

    /// Runs `record` on the pending encoder, opening one if none is pending.
    pub fn record<R>(
        &self,
        ctx: &GpuContext,
        record: impl FnOnce(&mut Session<'_>) -> R,
    ) -> Result<R, BackendError> {
        let mut guard = self.lock()?;
        let State {
            encoder,
            uniform_chunks,
            uniform_bytes,
            bind_groups,
            ..
        } = &mut *guard;
        let encoder = encoder.get_or_insert_with(|| {
            ctx.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("medirl"),
                })
        });
        let mut session = Session {
            encoder,
            ctx,
            uniform_chunks,
            uniform_bytes,
            bind_groups,
        };
        Ok(record(&mut session))
    }

    /// Writes `data` into `destination` at `offset` after everything recorded so far.
    pub fn upload(
        &self,
        ctx: &GpuContext,
        destination: &wgpu::Buffer,
        offset: u64,
        data: &[u8],
    ) -> Result<(), BackendError> {
        if data.is_empty() {
            return Ok(());
        }
        let mut guard = self.lock()?;
        let state = &mut *guard;
        let Some(encoder) = state.encoder.as_mut() else {
            // Nothing pending: the queue's own write runs before the next submission, as
            // it should.
            ctx.queue.write_buffer(destination, offset, data);
            return Ok(());
        };
        let start = state.upload_bytes.len() as u64;
        let end = start + data.len() as u64;
        let fits = state.upload.as_ref().filter(|b| b.size() >= end);
        let Some(staging) = fits else {
            // Staging too small: submit what is pending, then write directly; the staging
            // buffer grows for the next time.
            state.upload_wanted = state.upload_wanted.max(end);
            drop(guard);
            self.flush(ctx)?;
            ctx.queue.write_buffer(destination, offset, data);
            return Ok(());
        };
        encoder.copy_buffer_to_buffer(staging, start, destination, offset, data.len() as u64);
        state.upload_bytes.extend_from_slice(data);
        // Copies start at multiples of 4 bytes; every tensor is made of 4-byte values.
        let aligned = state.upload_bytes.len().next_multiple_of(4);
        state.upload_bytes.resize(aligned, 0);
        Ok(())
    }

    /// Submits the pending encoder, if any, with its uniform slots and staged uploads.
    pub fn flush(&self, ctx: &GpuContext) -> Result<(), BackendError> {
        let mut guard = self.lock()?;
        let state = &mut *guard;
        let Some(encoder) = state.encoder.take() else {
            return Ok(());
        };
        for (chunk, bytes) in state
            .uniform_chunks
            .iter()
            .zip(state.uniform_bytes.chunks(CHUNK_SLOTS * UNIFORM_SLOT))
        {
            ctx.queue.write_buffer(chunk, 0, bytes);
        }
        state.uniform_bytes.clear();
        if let Some(staging) = &state.upload {
            if !state.upload_bytes.is_empty() {
                ctx.queue.write_buffer(staging, 0, &state.upload_bytes);
            }
        }
        state.upload_bytes.clear();
        let result = ctx.submit(encoder.finish());
        let capacity = state.upload.as_ref().map_or(0, wgpu::Buffer::size);
        if state.upload_wanted > capacity {
            state.upload = Some(ctx.create_buffer(&wgpu::BufferDescriptor {
                label: Some("upload staging"),
                size: state.upload_wanted.next_power_of_two(),
                usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        result
    }
}
