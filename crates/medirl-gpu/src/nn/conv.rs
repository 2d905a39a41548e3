//! Host side of `shaders/nn/conv.wgsl`: the k×k "same" convolution with bias, forward and
//! its three gradients, each a packing launch and gathers or per-workgroup reductions.

use super::common::{launch, Grid, Kernel};
use super::{check_shape, GpuTensor4};
use crate::backend::GpuBackend;
use bytemuck::{Pod, Zeroable};
use medirl_core::nn::layer_backend::GradientTriple;
use medirl_core::nn::{NnError, Shape4};
use medirl_core::BackendError;

/// Taps one conv weight-gradient workgroup sums (`TAPS` in conv.wgsl).
pub const CONV_TAPS: usize = 4;
/// Channels one conv invocation accumulates (`BLOCK` in conv.wgsl).
pub const CONV_BLOCK: usize = 8;

/// Mirrors `ConvParams` in conv.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ConvParams {
    pub batch: u32,
    /// Input channels.
    pub channels: u32,
    pub height: u32,
    pub width: u32,
    pub out_channels: u32,
    /// The square kernel's side.
    pub kernel: u32,
    /// Values the kernel writes (the packing kernels: vec4s).
    pub len: u32,
    pub pad: u32,
}

impl ConvParams {
    /// A convolution of `input` by `weight` (`[out][in][k][k]`) writing `len` values.
    fn new(input: Shape4, weight: Shape4, len: usize) -> Self {
        Self {
            batch: input.batch as u32,
            channels: input.channels as u32,
            height: input.height as u32,
            width: input.width as u32,
            out_channels: weight.batch as u32,
            kernel: weight.height as u32,
            len: len as u32,
            pad: 0,
        }
    }
}

/// The bindings of conv.wgsl.
pub mod binding {
    pub const INPUT: u32 = 1;
    pub const WEIGHT: u32 = 2;
    pub const BIAS: u32 = 3;
    pub const OUTPUT: u32 = 4;
    pub const PACKED: u32 = 5;
    pub const GRAD_OUTPUT: u32 = 6;
    pub const GRAD_INPUT: u32 = 7;
    pub const GRAD_WEIGHT: u32 = 8;
    pub const GRAD_BIAS: u32 = 9;
}
use binding::*;

pub struct ConvKernels {
    pack_by_input: Kernel,
    pack_by_output: Kernel,
    forward: Kernel,
    input_gradient: Kernel,
    weight_gradient: Kernel,
    bias_gradient: Kernel,
}

impl ConvKernels {
    pub fn new(device: &wgpu::Device, module: &wgpu::ShaderModule) -> Result<Self, BackendError> {
        let kernel = |label, entry| Kernel::new(device, module, label, entry);
        Ok(Self {
            pack_by_input: kernel("conv pack by input", "pack_by_input_main")?,
            pack_by_output: kernel("conv pack by output", "pack_by_output_main")?,
            forward: kernel("conv forward", "forward_main")?,
            input_gradient: kernel("conv input gradient", "input_gradient_main")?,
            weight_gradient: kernel("conv weight gradient", "weight_gradient_main")?,
            bias_gradient: kernel("conv bias gradient", "bias_gradient_main")?,
        })
    }
}

fn check_conv(input: Shape4, weight: Shape4) -> Result<(), NnError> {
    if weight.channels != input.channels
        || weight.height != weight.width
        || weight.height.is_multiple_of(2)
    {
        return Err(NnError::Shape(format!(
            "conv weight {weight} does not fit input {input} (needs [out][{}][k][k], k odd)",
            input.channels
        )));
    }
    Ok(())
}

/// Whether a conv over `input` fits one dispatch of `planes` rows of 256-cell groups.
fn check_planes(backend: &GpuBackend, input: Shape4, planes: usize) -> Result<(), NnError> {
    let max = backend
        .context()
        .limits
        .max_compute_workgroups_per_dimension as usize;
    if input.plane().div_ceil(256) > max || planes > max {
        return Err(NnError::Shape(format!(
            "a convolution over {input} needs more than this adapter's {max} workgroups per dimension"
        )));
    }
    Ok(())
}

pub(super) fn forward(
    backend: &GpuBackend,
    input: &GpuTensor4,
    weight: &GpuTensor4,
    bias: &GpuTensor4,
) -> Result<GpuTensor4, NnError> {
    let (s, w) = (input.shape, weight.shape);
    check_conv(s, w)?;
    check_shape("conv bias", bias.shape, Shape4::vector(w.batch))?;
    let out_shape = s.with_channels(w.batch);
    let planes = s.batch * w.batch.div_ceil(CONV_BLOCK);
    check_planes(backend, s, planes)?;
    let out = backend.alloc(out_shape, "conv output")?;
    let packed_len = w.channels * w.height * w.width * w.batch.next_multiple_of(CONV_BLOCK);
    let packed = backend.alloc(Shape4::vector(packed_len), "conv weights packed by input")?;
    backend.run(|k, session| {
        launch(
            session,
            &k.conv.pack_by_input,
            &ConvParams::new(s, w, packed_len / 4),
            &[(WEIGHT, &weight.data), (PACKED, &packed.data)],
            Grid::Values(packed_len / 4),
        );
        launch(
            session,
            &k.conv.forward,
            &ConvParams::new(s, w, out_shape.len()),
            &[
                (INPUT, &input.data),
                (PACKED, &packed.data),
                (BIAS, &bias.data),
                (OUTPUT, &out.data),
            ],
            Grid::Planes {
                cells: s.plane(),
                planes,
            },
        );
    })?;
    Ok(out)
}

pub(super) fn backward(
    backend: &GpuBackend,
    input: &GpuTensor4,
    weight: &GpuTensor4,
    grad_out: &GpuTensor4,
) -> Result<GradientTriple<GpuTensor4>, NnError> {
    let (s, w) = (input.shape, weight.shape);
    check_conv(s, w)?;
    check_shape(
        "conv output gradient",
        grad_out.shape,
        s.with_channels(w.batch),
    )?;
    let grad_input = backend.alloc(s, "conv input gradient")?;
    let grad_weight = backend.alloc(w, "conv weight gradient")?;
    let grad_bias = backend.alloc(Shape4::vector(w.batch), "conv bias gradient")?;
    let chunks = (w.height * w.width).div_ceil(CONV_TAPS);
    let planes = s.batch * s.channels.div_ceil(CONV_BLOCK);
    check_planes(backend, s, planes)?;
    let packed_len = w.batch * w.height * w.width * w.channels.next_multiple_of(CONV_BLOCK);
    let packed = backend.alloc(Shape4::vector(packed_len), "conv weights packed by output")?;
    backend.run(|k, session| {
        launch(
            session,
            &k.conv.pack_by_output,
            &ConvParams::new(s, w, packed_len / 4),
            &[(WEIGHT, &weight.data), (PACKED, &packed.data)],
            Grid::Values(packed_len / 4),
        );
        launch(
            session,
            &k.conv.input_gradient,
            &ConvParams::new(s, w, s.len()),
            &[
                (PACKED, &packed.data),
                (GRAD_OUTPUT, &grad_out.data),
                (GRAD_INPUT, &grad_input.data),
            ],
            Grid::Planes {
                cells: s.plane(),
                planes,
            },
        );
        launch(
            session,
            &k.conv.weight_gradient,
            &ConvParams::new(s, w, w.len()),
            &[
                (INPUT, &input.data),
                (GRAD_OUTPUT, &grad_out.data),
                (GRAD_WEIGHT, &grad_weight.data),
            ],
            Grid::Groups(w.batch.div_ceil(CONV_BLOCK) * w.channels * chunks),
        );
        launch(
            session,
            &k.conv.bias_gradient,
            &ConvParams::new(s, w, w.batch),
            &[(GRAD_OUTPUT, &grad_out.data), (GRAD_BIAS, &grad_bias.data)],
            Grid::Groups(w.batch),
        );
    })?;
    Ok((grad_input, grad_weight, grad_bias))
}
