//! Host side of `shaders/nn/resample.wgsl`: 2×2 max pooling (ceil mode) and ×2 nearest
//! upsampling cropped to a size, with their backward passes.

use super::common::{launch, Grid, Kernel};
use super::{check_shape, GpuTensor4};
use crate::backend::GpuBackend;
use bytemuck::{Pod, Zeroable};
use medirl_core::nn::kernels::resample::pooled;
use medirl_core::nn::{NnError, Shape4};
use medirl_core::BackendError;

/// Mirrors `ResampleParams` in resample.wgsl: `height`/`width` the larger (unpooled)
/// size, `pooled_height`/`pooled_width` the pooled one.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ResampleParams {
    pub height: u32,
    pub width: u32,
    pub pooled_height: u32,
    pub pooled_width: u32,
    /// Values the kernel writes.
    pub len: u32,
    pub pad: [u32; 3],
}

impl ResampleParams {
    fn new(large: Shape4, small: Shape4, len: usize) -> Self {
        Self {
            height: large.height as u32,
            width: large.width as u32,
            pooled_height: small.height as u32,
            pooled_width: small.width as u32,
            len: len as u32,
            pad: [0; 3],
        }
    }
}

/// The bindings of resample.wgsl.
pub mod binding {
    pub const INPUT: u32 = 1;
    pub const OUTPUT: u32 = 2;
    pub const GRAD_OUTPUT: u32 = 3;
    pub const GRAD_INPUT: u32 = 4;
}
use binding::*;

pub struct ResampleKernels {
    pool: Kernel,
    pool_backward: Kernel,
    upsample: Kernel,
    upsample_backward: Kernel,
}

impl ResampleKernels {
    pub fn new(device: &wgpu::Device, module: &wgpu::ShaderModule) -> Result<Self, BackendError> {
        let kernel = |label, entry| Kernel::new(device, module, label, entry);
        Ok(Self {
            pool: kernel("max pool", "pool_main")?,
            pool_backward: kernel("max pool backward", "pool_backward_main")?,
            upsample: kernel("upsample", "upsample_main")?,
            upsample_backward: kernel("upsample backward", "upsample_backward_main")?,
        })
    }
}

/// One launch of the kernel `kernel` picks writing a new tensor of `out_shape`.
fn resample(
    backend: &GpuBackend,
    kernel: fn(&ResampleKernels) -> &Kernel,
    params: ResampleParams,
    inputs: &[(u32, &GpuTensor4)],
    (out_binding, out_shape): (u32, Shape4),
    label: &str,
) -> Result<GpuTensor4, NnError> {
    let out = backend.alloc(out_shape, label)?;
    backend.run(|k, session| {
        let mut bindings: Vec<_> = inputs.iter().map(|(b, t)| (*b, &*t.data)).collect();
        bindings.push((out_binding, &*out.data));
        launch(
            session,
            kernel(&k.resample),
            &params,
            &bindings,
            Grid::Values(out_shape.len()),
        )
    })?;
    Ok(out)
}

pub(super) fn max_pool2(backend: &GpuBackend, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
    let s = input.shape;
    let out_shape = s.with_size(pooled(s.height), pooled(s.width));
    resample(
        backend,
        |k| &k.pool,
        ResampleParams::new(s, out_shape, out_shape.len()),
        &[(INPUT, input)],
        (OUTPUT, out_shape),
        "max pool output",
    )
}

pub(super) fn max_pool2_backward(
    backend: &GpuBackend,
    input: &GpuTensor4,
    grad: &GpuTensor4,
) -> Result<GpuTensor4, NnError> {
    let s = input.shape;
    let pooled_shape = s.with_size(pooled(s.height), pooled(s.width));
    check_shape("max pool gradient", grad.shape, pooled_shape)?;
    resample(
        backend,
        |k| &k.pool_backward,
        ResampleParams::new(s, pooled_shape, s.len()),
        &[(INPUT, input), (GRAD_OUTPUT, grad)],
        (GRAD_INPUT, s),
        "max pool input gradient",
    )
}

pub(super) fn upsample2(
    backend: &GpuBackend,
    input: &GpuTensor4,
    height: usize,
    width: usize,
) -> Result<GpuTensor4, NnError> {
    let s = input.shape;
    let out_shape = s.with_size(height, width);
    check_shape(
        "upsample source",
        s,
        out_shape.with_size(pooled(height), pooled(width)),
    )?;
    resample(
        backend,
        |k| &k.upsample,
        ResampleParams::new(out_shape, s, out_shape.len()),
        &[(INPUT, input)],
        (OUTPUT, out_shape),
        "upsample output",
    )
}

pub(super) fn upsample2_backward(
    backend: &GpuBackend,
    grad: &GpuTensor4,
    height: usize,
    width: usize,
) -> Result<GpuTensor4, NnError> {
    let g = grad.shape;
    let out_shape = g.with_size(height, width);
    check_shape(
        "upsample gradient source",
        out_shape,
        g.with_size(pooled(g.height), pooled(g.width)),
    )?;
    resample(
        backend,
        |k| &k.upsample_backward,
        ResampleParams::new(g, out_shape, out_shape.len()),
        &[(GRAD_OUTPUT, grad)],
        (GRAD_INPUT, out_shape),
        "upsample source gradient",
    )
}
