//! Host side of `shaders/nn/batch_norm.wgsl`: batch normalisation in training mode (batch
//! statistics, running statistics updated), in inference mode, and its backward pass.

use super::common::{launch, Grid, Kernel};
use super::{check_shape, GpuBatchStatistics, GpuTensor4};
use crate::backend::GpuBackend;
use bytemuck::{Pod, Zeroable};
use medirl_core::nn::layer_backend::GradientTriple;
use medirl_core::nn::{NnError, Shape4};
use medirl_core::BackendError;

/// Mirrors `BatchNormParams` in batch_norm.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct BatchNormParams {
    pub batch: u32,
    pub channels: u32,
    pub height: u32,
    pub width: u32,
    /// Values the element-wise kernels write.
    pub len: u32,
    /// How far the running statistics move towards the batch's.
    pub momentum: f32,
    pub epsilon: f32,
    /// M / (M − 1) for M values a channel: makes the running variance unbiased.
    pub unbias: f32,
}

impl BatchNormParams {
    fn new(input: Shape4, len: usize, epsilon: f64) -> Self {
        Self {
            batch: input.batch as u32,
            channels: input.channels as u32,
            height: input.height as u32,
            width: input.width as u32,
            len: len as u32,
            epsilon: epsilon as f32,
            ..Self::default()
        }
    }
}

/// The bindings of batch_norm.wgsl.
pub mod binding {
    pub const INPUT: u32 = 1;
    pub const STATISTICS: u32 = 2;
    pub const RUNNING_MEAN: u32 = 3;
    pub const RUNNING_VARIANCE: u32 = 4;
    pub const GAMMA: u32 = 5;
    pub const BETA: u32 = 6;
    pub const OUTPUT: u32 = 7;
    pub const GRAD_OUTPUT: u32 = 8;
    pub const SUMS: u32 = 9;
    pub const GRAD_INPUT: u32 = 10;
}
use binding::*;

pub struct BatchNormKernels {
    statistics: Kernel,
    normalise: Kernel,
    backward_sums: Kernel,
    input_gradient: Kernel,
}

impl BatchNormKernels {
    pub fn new(device: &wgpu::Device, module: &wgpu::ShaderModule) -> Result<Self, BackendError> {
        let kernel = |label, entry| Kernel::new(device, module, label, entry);
        Ok(Self {
            statistics: kernel("batch norm statistics", "statistics_main")?,
            normalise: kernel("batch norm normalise", "normalise_main")?,
            backward_sums: kernel("batch norm backward sums", "backward_sums_main")?,
            input_gradient: kernel("batch norm input gradient", "input_gradient_main")?,
        })
    }
}

fn check_vectors(channels: usize, tensors: [(&str, &GpuTensor4); 4]) -> Result<(), NnError> {
    for (what, t) in tensors {
        check_shape(what, t.shape, Shape4::vector(channels))?;
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(super) fn train(
    backend: &GpuBackend,
    input: &GpuTensor4,
    gamma: &GpuTensor4,
    beta: &GpuTensor4,
    running_mean: &mut GpuTensor4,
    running_variance: &mut GpuTensor4,
    momentum: f64,
    epsilon: f64,
) -> Result<(GpuTensor4, GpuBatchStatistics), NnError> {
    let s = input.shape;
    check_vectors(
        s.channels,
        [
            ("batch norm γ", gamma),
            ("batch norm β", beta),
            ("batch norm running mean", &*running_mean),
            ("batch norm running variance", &*running_variance),
        ],
    )?;
    backend.make_unique(running_mean)?;
    backend.make_unique(running_variance)?;
    let statistics = backend.alloc(Shape4::vector(2 * s.channels), "batch statistics")?;
    let out = backend.alloc(s, "batch norm output")?;
    let count = s.batch * s.plane();
    let unbias = if count > 1 {
        count as f64 / (count - 1) as f64
    } else {
        1.0
    };
    backend.run(|k, session| {
        launch(
            session,
            &k.batch_norm.statistics,
            &BatchNormParams {
                momentum: momentum as f32,
                unbias: unbias as f32,
                ..BatchNormParams::new(s, s.channels, epsilon)
            },
            &[
                (INPUT, &input.data),
                (STATISTICS, &statistics.data),
                (RUNNING_MEAN, &running_mean.data),
                (RUNNING_VARIANCE, &running_variance.data),
            ],
            Grid::Groups(s.channels),
        );
        launch(
            session,
            &k.batch_norm.normalise,
            &BatchNormParams::new(s, s.len(), epsilon),
            &[
                (INPUT, &input.data),
                (GAMMA, &gamma.data),
                (BETA, &beta.data),
                (STATISTICS, &statistics.data),
                (OUTPUT, &out.data),
            ],
            Grid::Values(s.len()),
        );
    })?;
    Ok((
        out,
        GpuBatchStatistics {
            statistics,
            epsilon,
        },
    ))
}

pub(super) fn inference(
    backend: &GpuBackend,
    input: &GpuTensor4,
    gamma: &GpuTensor4,
    beta: &GpuTensor4,
    running_mean: &GpuTensor4,
    running_variance: &GpuTensor4,
    epsilon: f64,
) -> Result<GpuTensor4, NnError> {
    let s = input.shape;
    let c = s.channels;
    check_vectors(
        c,
        [
            ("batch norm γ", gamma),
            ("batch norm β", beta),
            ("batch norm running mean", running_mean),
            ("batch norm running variance", running_variance),
        ],
    )?;
    // The normalise kernel reads [mean | variance] from one array.
    let statistics = backend.alloc(Shape4::vector(2 * c), "running statistics")?;
    backend.copy_ranges(&[
        (running_mean, 0, &statistics, 0, c),
        (running_variance, 0, &statistics, c, c),
    ])?;
    let out = backend.alloc(s, "batch norm output")?;
    backend.run(|k, session| {
        launch(
            session,
            &k.batch_norm.normalise,
            &BatchNormParams::new(s, s.len(), epsilon),
            &[
                (INPUT, &input.data),
                (GAMMA, &gamma.data),
                (BETA, &beta.data),
                (STATISTICS, &statistics.data),
                (OUTPUT, &out.data),
            ],
            Grid::Values(s.len()),
        )
    })?;
    Ok(out)
}

pub(super) fn backward(
    backend: &GpuBackend,
    input: &GpuTensor4,
    gamma: &GpuTensor4,
    stats: &GpuBatchStatistics,
    grad_out: &GpuTensor4,
) -> Result<GradientTriple<GpuTensor4>, NnError> {
    let s = input.shape;
    let c = s.channels;
    check_shape("batch norm output gradient", grad_out.shape, s)?;
    check_shape("batch norm γ", gamma.shape, Shape4::vector(c))?;
    check_shape(
        "batch statistics",
        stats.statistics.shape,
        Shape4::vector(2 * c),
    )?;
    let sums = backend.alloc(Shape4::vector(2 * c), "batch norm backward sums")?;
    let grad_input = backend.alloc(s, "batch norm input gradient")?;
    let epsilon = stats.epsilon;
    backend.run(|k, session| {
        launch(
            session,
            &k.batch_norm.backward_sums,
            &BatchNormParams::new(s, c, epsilon),
            &[
                (GRAD_OUTPUT, &grad_out.data),
                (INPUT, &input.data),
                (STATISTICS, &stats.statistics.data),
                (SUMS, &sums.data),
            ],
            Grid::Groups(c),
        );
        launch(
            session,
            &k.batch_norm.input_gradient,
            &BatchNormParams::new(s, s.len(), epsilon),
            &[
                (GRAD_OUTPUT, &grad_out.data),
                (INPUT, &input.data),
                (STATISTICS, &stats.statistics.data),
                (GAMMA, &gamma.data),
                (SUMS, &sums.data),
                (GRAD_INPUT, &grad_input.data),
            ],
            Grid::Values(s.len()),
        );
    })?;
    let grad_gamma = backend.alloc(Shape4::vector(c), "batch norm γ gradient")?;
    let grad_beta = backend.alloc(Shape4::vector(c), "batch norm β gradient")?;
    backend.copy_ranges(&[(&sums, 0, &grad_gamma, 0, c), (&sums, c, &grad_beta, 0, c)])?;
    Ok((grad_input, grad_gamma, grad_beta))
}
