//! The MDP kernels' host side: the `Params`/`Task` structs that mirror
//! `shaders/mdp/grid.wgsl`, and a problem uploaded once per batch.

pub mod demonstration;
pub mod expected_visitation;
pub mod maxent_gradient;
pub mod reward_check;
pub mod soft_value_iteration;

use crate::backend::GpuBackend;
use crate::pool::PooledBuffer;
use crate::tensor::GpuTensor;
use bytemuck::{Pod, Zeroable};
use medirl_core::{BackendError, ProblemSpec};

/// Workgroup shape of the per-cell kernels (x = column, y = row); must match the WGSL.
pub const TILE: u32 = 16;
/// Cells of a row one sweep or forward-step invocation updates (`STRIP` in grid.wgsl):
/// neighbouring cells share loads.
pub const STRIP: u32 = 4;
/// Invocations per workgroup of the strip kernels (their `@workgroup_size`).
pub const STRIP_WORKGROUP: u32 = 64;

/// Mirrors `Params` in grid.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Params {
    pub height: u32,
    pub width: u32,
    pub maps: u32,
    pub cells: u32,
}

/// Mirrors `Task` in grid.wgsl (32 bytes, so the storage array stride is the same on
/// every backend).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Task {
    pub start: u32,
    pub goal: u32,
    pub discount: f32,
    pub demo_offset: u32,
    pub demo_moves: u32,
    pub pad: [u32; 3],
}

/// A batch's shapes, tasks and demonstrations, resident on the device in pooled buffers
/// (a training loop prepares a problem every step and creates no buffer for it).
pub struct GpuProblem {
    pub spec: ProblemSpec,
    pub params: PooledBuffer,
    pub tasks: PooledBuffer,
    /// s_i of every demonstration, concatenated (one zero when there are none); the
    /// buffer is rounded up to a power of two entries, so that batches of demonstrations
    /// of different lengths share buffers. Kernels read it through the task table.
    pub demo_states: PooledBuffer,
    /// a_i of every demonstration, concatenated, in a buffer as large as `demo_states`'.
    pub demo_moves: PooledBuffer,
}

impl GpuProblem {
    pub fn new(backend: &GpuBackend, spec: &ProblemSpec) -> Result<Self, BackendError> {
        let limits = &backend.context().limits;
        let shape = spec.shape();
        let maps = spec.maps() as u64;
        let policy_bytes = spec.grid_len() as u64 * 8 * 4;
        if policy_bytes > limits.max_storage_buffer_binding_size
            || policy_bytes > limits.max_buffer_size
        {
            return Err(BackendError::OutOfMemory(format!(
                "a policy of {maps} maps of {}×{} needs {policy_bytes} bytes; this adapter binds at most {}",
                shape.height, shape.width, limits.max_storage_buffer_binding_size
            )));
        }
        if maps > limits.max_compute_workgroups_per_dimension as u64 {
            return Err(BackendError::Device(format!(
                "{maps} maps exceed the adapter's {} workgroups per dimension",
                limits.max_compute_workgroups_per_dimension
            )));
        }
        let params = Params {
            height: shape.height as u32,
            width: shape.width as u32,
            maps: maps as u32,
            cells: shape.cells() as u32,
        };
        let mut states = Vec::new();
        let mut moves = Vec::new();
        let tasks: Vec<Task> = spec
            .tasks()
            .iter()
            .map(|t| {
                let offset = states.len() as u32;
                if let Some(demo) = &t.demonstration {
                    for (cell, mv) in demo.cells().iter().zip(demo.moves()) {
                        states.push(shape.state(*cell) as u32);
                        moves.push(mv.index() as u32);
                    }
                }
                Task {
                    start: shape.state(t.start) as u32,
                    goal: shape.state(t.goal) as u32,
                    discount: t.discount as f32,
                    demo_offset: offset,
                    demo_moves: states.len() as u32 - offset,
                    pad: [0; 3],
                }
            })
            .collect();
        if states.is_empty() {
            // Storage bindings must not be empty.
            states.push(0);
            moves.push(0);
        }
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let demo_bytes = (states.len().next_power_of_two().max(64) * 4) as u64;
        let problem = Self {
            spec: spec.clone(),
            params: backend.buffer(
                std::mem::size_of::<Params>() as u64,
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                "mdp params",
            )?,
            tasks: backend.buffer(
                (tasks.len() * std::mem::size_of::<Task>()) as u64,
                storage,
                "mdp tasks",
            )?,
            demo_states: backend.buffer(demo_bytes, storage, "demonstration states")?,
            demo_moves: backend.buffer(demo_bytes, storage, "demonstration moves")?,
        };
        backend.write(problem.params.buffer(), bytemuck::bytes_of(&params))?;
        backend.write(problem.tasks.buffer(), bytemuck::cast_slice(&tasks))?;
        backend.write(problem.demo_states.buffer(), bytemuck::cast_slice(&states))?;
        backend.write(problem.demo_moves.buffer(), bytemuck::cast_slice(&moves))?;
        Ok(problem)
    }

    /// Workgroups covering every cell of every map.
    pub fn cell_workgroups(&self) -> (u32, u32, u32) {
        let shape = self.spec.shape();
        (
            (shape.width as u32).div_ceil(TILE),
            (shape.height as u32).div_ceil(TILE),
            self.spec.maps() as u32,
        )
    }

    /// Workgroups covering every strip of [`STRIP`] cells of every row (x, flattened
    /// `[row][strip]`) of every map (y): the dispatch of the sweep and forward step.
    pub fn strip_workgroups(&self) -> (u32, u32) {
        let shape = self.spec.shape();
        let strips = (shape.width as u32).div_ceil(STRIP) * shape.height as u32;
        (strips.div_ceil(STRIP_WORKGROUP), self.spec.maps() as u32)
    }

    pub fn check_grid(&self, what: &'static str, tensor: &GpuTensor) -> Result<(), BackendError> {
        tensor.check_len(what, self.spec.grid_len())
    }
}
