//! medirl-gpu: the wgpu backend. The MDP of `MDP.md` as WGSL compute kernels
//! (`shaders/mdp/*.wgsl`, mirrored by `src/mdp/*.rs`) over device-resident buffers,
//! running on any Vulkan, Metal, DX12 or GL adapter, Mesa's software one included.

pub mod backend;
pub mod context;
pub mod mdp;
pub mod nn;
pub mod pool;
pub mod recorder;
pub mod shaders;
pub mod tensor;

pub use backend::{GpuBackend, MdpGpuTimes};
pub use context::{AdapterChoice, GpuContext, GpuCounters};
pub use mdp::GpuProblem;
pub use nn::{GpuBatchStatistics, GpuTensor4};
pub use tensor::GpuTensor;
