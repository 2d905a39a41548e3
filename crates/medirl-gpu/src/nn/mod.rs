//! The network layers on the GPU: `medirl_core::nn::LayerBackend` for [`GpuBackend`],
//! as the WGSL kernels of `shaders/nn/` (one file per family: pointwise, conv,
//! batch_norm, resample), checked against the CPU reference by `tests/gpu_layers.rs`.
//!
//! This file holds what the families share: the `Params` uniform of
//! `shaders/nn/common.wgsl`, the pipelines, the launch of one kernel, and the tensor type.
//! `layers.rs` implements the trait, one operation a submission.
//!
//! [`GpuBackend`]: crate::GpuBackend

mod layers;

use crate::context::GpuContext;
use crate::mdp::maxent_gradient::elementwise_workgroups;
use crate::shaders::{self, NnFamily};
use crate::tensor::GpuTensor;
use bytemuck::{Pod, Zeroable};
use medirl_core::nn::Shape4;
use medirl_core::BackendError;
use std::sync::Arc;
use wgpu::util::DeviceExt;

/// Mirrors `Params` in shaders/nn/common.wgsl (80 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct NnParams {
    pub batch: u32,
    pub channels: u32,
    pub height: u32,
    pub width: u32,
    pub out_channels: u32,
    pub out_height: u32,
    pub out_width: u32,
    pub kernel: u32,
    pub len: u32,
    pub pad: [u32; 3],
    pub a: f32,
    pub b: f32,
    pub c: f32,
    pub d: f32,
    pub e: f32,
    pub pad_f: [f32; 3],
}

impl NnParams {
    /// Params describing `shape` as the input, with `len` values to write.
    pub fn of(shape: Shape4, len: usize) -> Self {
        Self {
            batch: shape.batch as u32,
            channels: shape.channels as u32,
            height: shape.height as u32,
            width: shape.width as u32,
            out_channels: shape.channels as u32,
            out_height: shape.height as u32,
            out_width: shape.width as u32,
            len: len as u32,
            ..Self::default()
        }
    }
}

/// How many invocations a launch needs.
#[derive(Clone, Copy, Debug)]
pub enum Grid {
    /// One invocation per value written, 256 to a workgroup.
    Values(usize),
    /// One 256-invocation workgroup per value reduced.
    Groups(usize),
    /// Workgroups of 256 cells of a plane in x, one row of them per plane in y.
    Planes { cells: usize, planes: usize },
}

/// A tensor of the network on the device: a flat f32 buffer and its shape.
///
/// Cloning shares the buffer; an operation that updates a tensor in place first copies
/// a shared buffer, so a clone never sees another's updates.
#[derive(Clone)]
pub struct GpuTensor4 {
    pub(crate) data: Arc<GpuTensor>,
    pub(crate) shape: Shape4,
}

impl GpuTensor4 {
    pub fn shape(&self) -> Shape4 {
        self.shape
    }

    pub fn tensor(&self) -> &GpuTensor {
        &self.data
    }
}

/// Batch norm's saved statistics: `[mean | biased variance]` per channel, and the ε they
/// were normalised with (the backward pass needs it).
#[derive(Clone)]
pub struct GpuBatchStatistics {
    pub(crate) statistics: GpuTensor4,
    pub(crate) epsilon: f64,
}

/// One entry point of one family.
pub struct Kernel {
    pipeline: wgpu::ComputePipeline,
    label: &'static str,
}

/// Every network-layer pipeline, compiled once, the first time a layer runs.
pub struct NnKernels {
    pub relu: Kernel,
    pub relu_backward: Kernel,
    pub softplus: Kernel,
    pub softplus_backward: Kernel,
    pub scale: Kernel,
    pub add_assign: Kernel,
    pub elastic_net: Kernel,
    pub sgd: Kernel,
    pub adam: Kernel,
    pub conv_pack_by_input: Kernel,
    pub conv_pack_by_output: Kernel,
    pub conv_forward: Kernel,
    pub conv_input_gradient: Kernel,
    pub conv_weight_gradient: Kernel,
    pub conv_bias_gradient: Kernel,
    pub bn_statistics: Kernel,
    pub bn_normalise: Kernel,
    pub bn_backward_sums: Kernel,
    pub bn_input_gradient: Kernel,
    pub pool: Kernel,
    pub pool_backward: Kernel,
    pub upsample: Kernel,
    pub upsample_backward: Kernel,
}

/// Taps one conv weight-gradient workgroup sums (`TAPS` in shaders/nn/conv.wgsl).
pub const CONV_TAPS: usize = 4;
/// Channels one conv invocation accumulates (`BLOCK` in shaders/nn/conv.wgsl).
pub const CONV_BLOCK: usize = 8;

impl NnKernels {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module =
            |family: NnFamily| shaders::compile(device, family.file(), shaders::nn(family));
        let pointwise = module(NnFamily::Pointwise)?;
        let conv = module(NnFamily::Conv)?;
        let batch_norm = module(NnFamily::BatchNorm)?;
        let resample = module(NnFamily::Resample)?;
        let kernel = |module: &wgpu::ShaderModule, label: &'static str, entry: &str| {
            Ok::<_, BackendError>(Kernel {
                pipeline: shaders::pipeline(device, module, label, entry)?,
                label,
            })
        };
        Ok(Self {
            relu: kernel(&pointwise, "relu", "relu_main")?,
            relu_backward: kernel(&pointwise, "relu backward", "relu_backward_main")?,
            softplus: kernel(&pointwise, "softplus", "softplus_main")?,
            softplus_backward: kernel(&pointwise, "softplus backward", "softplus_backward_main")?,
            scale: kernel(&pointwise, "scale", "scale_main")?,
            add_assign: kernel(&pointwise, "add assign", "add_assign_main")?,
            elastic_net: kernel(&pointwise, "elastic net", "elastic_net_main")?,
            sgd: kernel(&pointwise, "sgd momentum", "sgd_main")?,
            adam: kernel(&pointwise, "adam", "adam_main")?,
            conv_pack_by_input: kernel(&conv, "conv pack by input", "pack_by_input_main")?,
            conv_pack_by_output: kernel(&conv, "conv pack by output", "pack_by_output_main")?,
            conv_forward: kernel(&conv, "conv forward", "forward_main")?,
            conv_input_gradient: kernel(&conv, "conv input gradient", "input_gradient_main")?,
            conv_weight_gradient: kernel(&conv, "conv weight gradient", "weight_gradient_main")?,
            conv_bias_gradient: kernel(&conv, "conv bias gradient", "bias_gradient_main")?,
            bn_statistics: kernel(&batch_norm, "batch norm statistics", "statistics_main")?,
            bn_normalise: kernel(&batch_norm, "batch norm normalise", "normalise_main")?,
            bn_backward_sums: kernel(
                &batch_norm,
                "batch norm backward sums",
                "backward_sums_main",
            )?,
            bn_input_gradient: kernel(
                &batch_norm,
                "batch norm input gradient",
                "input_gradient_main",
            )?,
            pool: kernel(&resample, "max pool", "pool_main")?,
            pool_backward: kernel(&resample, "max pool backward", "pool_backward_main")?,
            upsample: kernel(&resample, "upsample", "upsample_main")?,
            upsample_backward: kernel(&resample, "upsample backward", "upsample_backward_main")?,
        })
    }
}

/// Records one launch of `kernel` into `encoder`: `params` at binding 0, then each
/// `(binding, tensor)`.
pub fn launch(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    kernel: &Kernel,
    params: &NnParams,
    tensors: &[(u32, &GpuTensor)],
    grid: Grid,
) {
    let uniform = ctx
        .device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(kernel.label),
            contents: bytemuck::bytes_of(params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
    let mut entries = vec![(0, uniform.as_entire_binding())];
    entries.extend(tensors.iter().map(|(b, t)| (*b, t.binding())));
    let group = ctx.bind(&kernel.pipeline, kernel.label, &entries);
    let max = ctx.limits.max_compute_workgroups_per_dimension;
    let (x, y) = match grid {
        Grid::Values(len) => elementwise_workgroups(len, max),
        Grid::Planes { cells, planes } => ((cells as u32).div_ceil(256).max(1), planes as u32),
        Grid::Groups(count) => {
            let count = count.max(1) as u32;
            if count <= max {
                (count, 1)
            } else {
                (max, count.div_ceil(max))
            }
        }
    };
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some(kernel.label),
        timestamp_writes: None,
    });
    pass.set_pipeline(&kernel.pipeline);
    pass.set_bind_group(0, &group, &[]);
    pass.dispatch_workgroups(x, y, 1);
}
