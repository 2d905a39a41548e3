//! The network layers on the GPU: `medirl_core::nn::LayerBackend` for [`GpuBackend`],
//! as the WGSL kernels of `shaders/nn/`, checked against the CPU reference by
//! `tests/gpu_layers.rs`. Each shader family has its host file of the same name — its
//! `#[repr(C)]` parameter struct, its named bindings, its pipelines and its launches:
//! [`common`], [`pointwise`], [`conv`], [`batch_norm`], [`resample`]. This file holds the
//! tensor types, the trait implementations (which hand each operation to its family) and
//! the copies that need no shader (concat, split, copy on write).
//!
//! Every operation records into the backend's pending encoder (see
//! [`crate::recorder`]); nothing runs until a read-back submits it.
//!
//! [`GpuBackend`]: crate::GpuBackend

pub mod batch_norm;
pub mod common;
pub mod conv;
pub mod pointwise;
pub mod resample;

use crate::backend::GpuBackend;
use crate::recorder::Session;
use crate::shaders::{self, NnFamily};
use crate::tensor::GpuTensor;
use medirl_core::mdp::DemonstrationScore;
use medirl_core::nn::kernels::pointwise::AdamStep;
use medirl_core::nn::layer_backend::GradientTriple;
use medirl_core::nn::{LayerBackend, NnError, Shape4};
use medirl_core::train::{TrainError, TrainingBackend};
use medirl_core::{Backend, BackendError, ProblemSpec};
use std::sync::Arc;

pub use conv::{CONV_BLOCK, CONV_TAPS};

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

/// Every network-layer pipeline, by family, compiled once, the first time a layer runs.
pub struct NnKernels {
    pub pointwise: pointwise::PointwiseKernels,
    pub conv: conv::ConvKernels,
    pub batch_norm: batch_norm::BatchNormKernels,
    pub resample: resample::ResampleKernels,
}

impl NnKernels {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module =
            |family: NnFamily| shaders::compile(device, family.file(), shaders::nn(family));
        Ok(Self {
            pointwise: pointwise::PointwiseKernels::new(device, &module(NnFamily::Pointwise)?)?,
            conv: conv::ConvKernels::new(device, &module(NnFamily::Conv)?)?,
            batch_norm: batch_norm::BatchNormKernels::new(device, &module(NnFamily::BatchNorm)?)?,
            resample: resample::ResampleKernels::new(device, &module(NnFamily::Resample)?)?,
        })
    }
}

fn device(e: BackendError) -> NnError {
    NnError::Device(e.to_string())
}

fn check_shape(what: &str, got: Shape4, expected: Shape4) -> Result<(), NnError> {
    if got == expected {
        Ok(())
    } else {
        Err(NnError::Shape(format!(
            "{what} has shape {got}, expected {expected}"
        )))
    }
}

impl GpuBackend {
    /// A pooled tensor of `shape` with undefined contents.
    fn alloc(&self, shape: Shape4, label: &str) -> Result<GpuTensor4, NnError> {
        Ok(GpuTensor4 {
            data: Arc::new(self.tensor(shape.len(), label).map_err(device)?),
            shape,
        })
    }

    /// Makes `tensor` the only owner of its buffer, copying a shared one.
    fn make_unique(&self, tensor: &mut GpuTensor4) -> Result<(), NnError> {
        if Arc::get_mut(&mut tensor.data).is_some() {
            return Ok(());
        }
        let copy = self.alloc(tensor.shape, "copy on write")?;
        self.copy_ranges(&[(tensor, 0, &copy, 0, tensor.shape.len())])?;
        *tensor = copy;
        Ok(())
    }

    /// Records what `record` launches into the pending encoder.
    fn run(&self, record: impl FnOnce(&NnKernels, &mut Session<'_>)) -> Result<(), NnError> {
        let kernels = self.nn_kernels().map_err(device)?;
        self.record(|session| record(kernels, session))
            .map_err(device)
    }

    /// Records the copies `(source, source offset, destination, destination offset,
    /// values)`.
    fn copy_ranges(
        &self,
        copies: &[(&GpuTensor4, usize, &GpuTensor4, usize, usize)],
    ) -> Result<(), NnError> {
        self.record(|session| {
            for (source, from, destination, to, values) in copies {
                if *values > 0 {
                    session.encoder.copy_buffer_to_buffer(
                        source.data.buffer(),
                        *from as u64 * 4,
                        destination.data.buffer(),
                        *to as u64 * 4,
                        *values as u64 * 4,
                    );
                }
            }
        })
        .map_err(device)
    }
}

impl LayerBackend for GpuBackend {
    type Scalar = f32;
    type Tensor = GpuTensor4;
    type BatchStats = GpuBatchStatistics;

    fn tensor(&self, shape: Shape4, data: &[f32]) -> Result<GpuTensor4, NnError> {
        if data.len() != shape.len() {
            return Err(NnError::TensorLength {
                shape,
                got: data.len(),
            });
        }
        Ok(GpuTensor4 {
            data: Arc::new(self.upload(data).map_err(device)?),
            shape,
        })
    }

    fn to_host(&self, tensor: &GpuTensor4) -> Result<Vec<f32>, NnError> {
        self.download(&tensor.data).map_err(device)
    }

    fn shape(&self, tensor: &GpuTensor4) -> Shape4 {
        tensor.shape
    }

    fn zeros(&self, shape: Shape4) -> Result<GpuTensor4, NnError> {
        let out = self.alloc(shape, "zeros")?;
        self.record(|session| {
            session
                .encoder
                .clear_buffer(out.data.buffer(), 0, Some(shape.len().max(1) as u64 * 4))
        })
        .map_err(device)?;
        Ok(out)
    }

    fn conv2d(
        &self,
        input: &GpuTensor4,
        weight: &GpuTensor4,
        bias: &GpuTensor4,
    ) -> Result<GpuTensor4, NnError> {
        conv::forward(self, input, weight, bias)
    }

    fn conv2d_backward(
        &self,
        input: &GpuTensor4,
        weight: &GpuTensor4,
        grad_out: &GpuTensor4,
    ) -> Result<GradientTriple<GpuTensor4>, NnError> {
        conv::backward(self, input, weight, grad_out)
    }

    fn relu(&self, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        pointwise::relu(self, input)
    }

    fn relu_backward(&self, output: &GpuTensor4, grad: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        pointwise::relu_backward(self, output, grad)
    }

    fn softplus(&self, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        pointwise::softplus(self, input)
    }

    fn softplus_backward(
        &self,
        input: &GpuTensor4,
        grad: &GpuTensor4,
    ) -> Result<GpuTensor4, NnError> {
        pointwise::softplus_backward(self, input, grad)
    }

    fn add_assign(&self, a: &mut GpuTensor4, b: &GpuTensor4) -> Result<(), NnError> {
        pointwise::add_assign(self, a, b)
    }

    fn elastic_net(
        &self,
        grad: &mut GpuTensor4,
        param: &GpuTensor4,
        l1: f64,
        l2: f64,
    ) -> Result<(), NnError> {
        pointwise::elastic_net(self, grad, param, l1, l2)
    }

    fn sgd_momentum(
        &self,
        param: &mut GpuTensor4,
        grad: &GpuTensor4,
        velocity: &mut GpuTensor4,
        learning_rate: f64,
        momentum: f64,
    ) -> Result<(), NnError> {
        pointwise::sgd_momentum(self, param, grad, velocity, learning_rate, momentum)
    }

    fn adam(
        &self,
        param: &mut GpuTensor4,
        grad: &GpuTensor4,
        first_moment: &mut GpuTensor4,
        second_moment: &mut GpuTensor4,
        step: AdamStep,
    ) -> Result<(), NnError> {
        pointwise::adam(self, param, grad, first_moment, second_moment, step)
    }

    fn batch_norm_train(
        &self,
        input: &GpuTensor4,
        gamma: &GpuTensor4,
        beta: &GpuTensor4,
        running_mean: &mut GpuTensor4,
        running_variance: &mut GpuTensor4,
        momentum: f64,
        epsilon: f64,
    ) -> Result<(GpuTensor4, GpuBatchStatistics), NnError> {
        batch_norm::train(
            self,
            input,
            gamma,
            beta,
            running_mean,
            running_variance,
            momentum,
            epsilon,
        )
    }

    fn batch_norm_inference(
        &self,
        input: &GpuTensor4,
        gamma: &GpuTensor4,
        beta: &GpuTensor4,
        running_mean: &GpuTensor4,
        running_variance: &GpuTensor4,
        epsilon: f64,
    ) -> Result<GpuTensor4, NnError> {
        batch_norm::inference(
            self,
            input,
            gamma,
            beta,
            running_mean,
            running_variance,
            epsilon,
        )
    }

    fn batch_norm_backward(
        &self,
        input: &GpuTensor4,
        gamma: &GpuTensor4,
        stats: &GpuBatchStatistics,
        grad_out: &GpuTensor4,
    ) -> Result<GradientTriple<GpuTensor4>, NnError> {
        batch_norm::backward(self, input, gamma, stats, grad_out)
    }

    fn max_pool2(&self, input: &GpuTensor4) -> Result<GpuTensor4, NnError> {
        resample::max_pool2(self, input)
    }

    fn max_pool2_backward(
        &self,
        input: &GpuTensor4,
        grad: &GpuTensor4,
    ) -> Result<GpuTensor4, NnError> {
        resample::max_pool2_backward(self, input, grad)
    }

    fn upsample2(
        &self,
        input: &GpuTensor4,
        height: usize,
        width: usize,
    ) -> Result<GpuTensor4, NnError> {
        resample::upsample2(self, input, height, width)
    }

    fn upsample2_backward(
        &self,
        grad: &GpuTensor4,
        height: usize,
        width: usize,
    ) -> Result<GpuTensor4, NnError> {
        resample::upsample2_backward(self, grad, height, width)
    }

    fn concat(&self, parts: &[&GpuTensor4]) -> Result<GpuTensor4, NnError> {
        let first = parts
            .first()
            .ok_or_else(|| NnError::Shape("concat of no tensors".into()))?
            .shape;
        let channels = parts.iter().map(|p| p.shape.channels).sum();
        let shape = first.with_channels(channels);
        for p in parts {
            check_shape("concat part", p.shape.with_channels(channels), shape)?;
        }
        let out = self.alloc(shape, "concat")?;
        let item = channels * shape.plane();
        let mut copies = Vec::new();
        for n in 0..shape.batch {
            let mut offset = n * item;
            for p in parts {
                let len = p.shape.channels * shape.plane();
                copies.push((*p, n * len, &out, offset, len));
                offset += len;
            }
        }
        self.copy_ranges(&copies)?;
        Ok(out)
    }

    fn split(&self, grad: &GpuTensor4, channels: &[usize]) -> Result<Vec<GpuTensor4>, NnError> {
        let s = grad.shape;
        if channels.iter().sum::<usize>() != s.channels {
            return Err(NnError::Shape(format!(
                "split of {s} into channels {channels:?}"
            )));
        }
        let parts = channels
            .iter()
            .map(|&c| self.alloc(s.with_channels(c), "split"))
            .collect::<Result<Vec<_>, _>>()?;
        let mut copies = Vec::new();
        let mut offset = 0;
        for n in 0..s.batch {
            for (part, &c) in parts.iter().zip(channels) {
                let len = c * s.plane();
                copies.push((grad, offset, part, n * len, len));
                offset += len;
            }
        }
        self.copy_ranges(&copies)?;
        Ok(parts)
    }
}

/// The MaxEnt step's hand-overs between the network and the MDP, by the `scale` kernel of
/// shaders/nn/pointwise.wgsl (the reward `−cost` and the batch-mean cost gradient), and
/// the step's reward check on the device, read back with the scores.
impl TrainingBackend for GpuBackend {
    fn reward_of_cost(&self, cost: &GpuTensor4) -> Result<GpuTensor, BackendError> {
        let len = cost.shape.len();
        let reward = self.tensor(len, "reward")?;
        pointwise::scaled(self, &cost.data, &reward, len, -1.0)?;
        Ok(reward)
    }

    fn layer_of_grid(
        &self,
        grid: &GpuTensor,
        shape: Shape4,
        scale: f32,
    ) -> Result<GpuTensor4, BackendError> {
        grid.check_len("grid", shape.len())?;
        let out = self.tensor(shape.len(), "grid as a layer tensor")?;
        pointwise::scaled(self, grid, &out, shape.len(), scale)?;
        Ok(GpuTensor4 {
            data: Arc::new(out),
            shape,
        })
    }

    /// Records the check (`shaders/mdp/reward_check.wgsl`); [`Self::step_scores`] reads
    /// its flag back with the scores and reports a failure.
    fn check_step_reward(&self, spec: &ProblemSpec, reward: &GpuTensor) -> Result<(), TrainError> {
        reward.check_len("reward", spec.grid_len())?;
        let flag = self.tensor(crate::mdp::reward_check::FLAG_LEN, "reward check flag")?;
        self.record(|session| self.reward_check.record(session, reward, &flag))?;
        self.reward_flags
            .lock()
            .map_err(|_| BackendError::Device("reward flags poisoned".into()))?
            .insert(reward.buffer().clone(), flag);
        Ok(())
    }

    fn step_scores(
        &self,
        problem: &crate::GpuProblem,
        reward: &GpuTensor,
        values: &GpuTensor,
    ) -> Result<Vec<DemonstrationScore>, BackendError> {
        let flag = self
            .reward_flags
            .lock()
            .map_err(|_| BackendError::Device("reward flags poisoned".into()))?
            .remove(reward.buffer());
        let (scores, flag) = self.scores_and_flag(problem, reward, values, flag.as_ref())?;
        match flag.and_then(|f| crate::mdp::reward_check::flag_error(&problem.spec, f)) {
            Some(e) => Err(e.into()),
            None => Ok(scores),
        }
    }

    fn wait_idle(&self) -> Result<(), BackendError> {
        self.finish()
    }
}
