//! Host side of `shaders/nn/pointwise.wgsl`: the element-wise layers (ReLU, softplus and
//! their backward passes), `add_assign`, the reward/gradient scaling of the MaxEnt step,
//! and the optimiser updates (Elastic Net, SGD with momentum, Adam).

use super::common::{launch, Grid, Kernel};
use super::{check_shape, GpuTensor4};
use crate::backend::GpuBackend;
use crate::tensor::GpuTensor;
use bytemuck::{Pod, Zeroable};
use medirl_core::nn::kernels::pointwise::AdamStep;
use medirl_core::nn::NnError;
use medirl_core::BackendError;

/// Mirrors `PointwiseParams` in pointwise.wgsl; each kernel reads `len` and its own
/// scalars, the others stay zero.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct PointwiseParams {
    /// Values the kernel writes.
    pub len: u32,
    /// `scale`: output = factor · input.
    pub factor: f32,
    /// Elastic Net: grad += l1 · sign(param) + two_l2 · param.
    pub l1: f32,
    pub two_l2: f32,
    /// SGD: the step; Adam: the step over its bias correction, lr / (1 − β1^t).
    pub learning_rate: f32,
    /// SGD's momentum μ.
    pub momentum: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub epsilon: f32,
    /// Adam's second-moment bias correction √(1 − β2^t).
    pub second_correction: f32,
    pub pad: [u32; 2],
}

impl PointwiseParams {
    fn over(len: usize) -> Self {
        Self {
            len: len as u32,
            ..Self::default()
        }
    }
}

/// The bindings of pointwise.wgsl.
pub mod binding {
    pub const INPUT: u32 = 1;
    pub const OUTPUT: u32 = 2;
    pub const GRAD: u32 = 3;
    pub const GRAD_INPUT: u32 = 4;
    pub const RELU_OUTPUT: u32 = 5;
    pub const ACCUMULATOR: u32 = 6;
    pub const ADDEND: u32 = 7;
    pub const PARAM: u32 = 8;
    pub const VELOCITY: u32 = 9;
    pub const FIRST_MOMENT: u32 = 10;
    pub const SECOND_MOMENT: u32 = 11;
}
use binding::*;

pub struct PointwiseKernels {
    relu: Kernel,
    relu_backward: Kernel,
    softplus: Kernel,
    softplus_backward: Kernel,
    scale: Kernel,
    add_assign: Kernel,
    elastic_net: Kernel,
    sgd: Kernel,
    adam: Kernel,
}

impl PointwiseKernels {
    pub fn new(device: &wgpu::Device, module: &wgpu::ShaderModule) -> Result<Self, BackendError> {
        let kernel = |label, entry| Kernel::new(device, module, label, entry);
        Ok(Self {
            relu: kernel("relu", "relu_main")?,
            relu_backward: kernel("relu backward", "relu_backward_main")?,
            softplus: kernel("softplus", "softplus_main")?,
            softplus_backward: kernel("softplus backward", "softplus_backward_main")?,
            scale: kernel("scale", "scale_main")?,
            add_assign: kernel("add assign", "add_assign_main")?,
            elastic_net: kernel("elastic net", "elastic_net_main")?,
            sgd: kernel("sgd momentum", "sgd_main")?,
            adam: kernel("adam", "adam_main")?,
        })
    }
}

/// A new tensor of `x`'s shape from one element-wise launch: `x` at `x_binding`, `grad`
/// (same shape) at [`GRAD`] when given, the result at `out_binding`.
fn elementwise(
    backend: &GpuBackend,
    kernel: fn(&PointwiseKernels) -> &Kernel,
    x: (u32, &GpuTensor4),
    grad: Option<&GpuTensor4>,
    out_binding: u32,
) -> Result<GpuTensor4, NnError> {
    let (x_binding, x) = x;
    let shape = x.shape;
    if let Some(grad) = grad {
        check_shape("element-wise gradient", grad.shape, shape)?;
    }
    let out = backend.alloc(shape, "element-wise")?;
    backend.run(|k, session| {
        let mut bindings = vec![(x_binding, &*x.data), (out_binding, &*out.data)];
        if let Some(grad) = grad {
            bindings.push((GRAD, &*grad.data));
        }
        launch(
            session,
            kernel(&k.pointwise),
            &PointwiseParams::over(shape.len()),
            &bindings,
            Grid::Values(shape.len()),
        );
    })?;
    Ok(out)
}

pub(super) fn relu(backend: &GpuBackend, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
    elementwise(backend, |k| &k.relu, (INPUT, input), None, OUTPUT)
}

pub(super) fn relu_backward(
    backend: &GpuBackend,
    output: &GpuTensor4,
    grad: &GpuTensor4,
) -> Result<GpuTensor4, NnError> {
    elementwise(
        backend,
        |k| &k.relu_backward,
        (RELU_OUTPUT, output),
        Some(grad),
        GRAD_INPUT,
    )
}

pub(super) fn softplus(backend: &GpuBackend, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
    elementwise(backend, |k| &k.softplus, (INPUT, input), None, OUTPUT)
}

pub(super) fn softplus_backward(
    backend: &GpuBackend,
    input: &GpuTensor4,
    grad: &GpuTensor4,
) -> Result<GpuTensor4, NnError> {
    elementwise(
        backend,
        |k| &k.softplus_backward,
        (INPUT, input),
        Some(grad),
        GRAD_INPUT,
    )
}

pub(super) fn add_assign(
    backend: &GpuBackend,
    accumulator: &mut GpuTensor4,
    addend: &GpuTensor4,
) -> Result<(), NnError> {
    check_shape("added tensor", addend.shape, accumulator.shape)?;
    backend.make_unique(accumulator)?;
    let len = accumulator.shape.len();
    backend.run(|k, session| {
        launch(
            session,
            &k.pointwise.add_assign,
            &PointwiseParams::over(len),
            &[(ACCUMULATOR, &accumulator.data), (ADDEND, &addend.data)],
            Grid::Values(len),
        )
    })
}

pub(super) fn elastic_net(
    backend: &GpuBackend,
    grad: &mut GpuTensor4,
    param: &GpuTensor4,
    l1: f64,
    l2: f64,
) -> Result<(), NnError> {
    check_shape("elastic net parameter", param.shape, grad.shape)?;
    backend.make_unique(grad)?;
    let len = grad.shape.len();
    let params = PointwiseParams {
        l1: l1 as f32,
        two_l2: (2.0 * l2) as f32,
        ..PointwiseParams::over(len)
    };
    backend.run(|k, session| {
        launch(
            session,
            &k.pointwise.elastic_net,
            &params,
            &[(GRAD, &grad.data), (PARAM, &param.data)],
            Grid::Values(len),
        )
    })
}

pub(super) fn sgd_momentum(
    backend: &GpuBackend,
    param: &mut GpuTensor4,
    grad: &GpuTensor4,
    velocity: &mut GpuTensor4,
    learning_rate: f64,
    momentum: f64,
) -> Result<(), NnError> {
    check_shape("sgd gradient", grad.shape, param.shape)?;
    check_shape("sgd velocity", velocity.shape, param.shape)?;
    backend.make_unique(param)?;
    backend.make_unique(velocity)?;
    let len = param.shape.len();
    let params = PointwiseParams {
        learning_rate: learning_rate as f32,
        momentum: momentum as f32,
        ..PointwiseParams::over(len)
    };
    backend.run(|k, session| {
        launch(
            session,
            &k.pointwise.sgd,
            &params,
            &[
                (PARAM, &param.data),
                (GRAD, &grad.data),
                (VELOCITY, &velocity.data),
            ],
            Grid::Values(len),
        )
    })
}

pub(super) fn adam(
    backend: &GpuBackend,
    param: &mut GpuTensor4,
    grad: &GpuTensor4,
    first_moment: &mut GpuTensor4,
    second_moment: &mut GpuTensor4,
    step: AdamStep,
) -> Result<(), NnError> {
    check_shape("adam gradient", grad.shape, param.shape)?;
    check_shape("adam first moment", first_moment.shape, param.shape)?;
    check_shape("adam second moment", second_moment.shape, param.shape)?;
    backend.make_unique(param)?;
    backend.make_unique(first_moment)?;
    backend.make_unique(second_moment)?;
    // As the CPU reference: the bias corrections in f64, folded into lr and √c2.
    let c1 = 1.0 - step.beta1.powi(step.step as i32);
    let c2 = 1.0 - step.beta2.powi(step.step as i32);
    let len = param.shape.len();
    let params = PointwiseParams {
        learning_rate: (step.learning_rate / c1) as f32,
        beta1: step.beta1 as f32,
        beta2: step.beta2 as f32,
        epsilon: step.epsilon as f32,
        second_correction: c2.sqrt() as f32,
        ..PointwiseParams::over(len)
    };
    backend.run(|k, session| {
        launch(
            session,
            &k.pointwise.adam,
            &params,
            &[
                (PARAM, &param.data),
                (GRAD, &grad.data),
                (FIRST_MOMENT, &first_moment.data),
                (SECOND_MOMENT, &second_moment.data),
            ],
            Grid::Values(len),
        )
    })
}

/// `output = factor · input` over `len` values.
pub(super) fn scaled(
    backend: &GpuBackend,
    input: &GpuTensor,
    output: &GpuTensor,
    len: usize,
    factor: f32,
) -> Result<(), BackendError> {
    let kernels = backend.nn_kernels()?;
    let params = PointwiseParams {
        factor,
        ..PointwiseParams::over(len)
    };
    backend.record(|session| {
        launch(
            session,
            &kernels.pointwise.scale,
            &params,
            &[(INPUT, input), (OUTPUT, output)],
            Grid::Values(len),
        )
    })
}
