//! The layer operations every backend implements, so the network and the training loop
//! are written once. Tensors are `[batch][channel][row][col]`; per-channel parameters are
//! `[1][C][1][1]`; a conv weight is `[out][in][k][k]` (PyTorch's layout).

use super::kernels::pointwise::AdamStep;
use super::tensor::Shape4;
use super::NnError;
use crate::collective::Collective;
use crate::mdp::Real;
use num_traits::Zero;

/// A layer's gradients: with respect to its input, then its two parameter tensors
/// (conv: weight, bias; batch norm: γ, β).
pub type GradientTriple<T> = (T, T, T);

/// The network's layers, forward and backward, on one device.
///
/// Operations may assume shapes that the network has already validated (it checks the
/// architecture and the input once); they return errors for device failures.
pub trait LayerBackend {
    /// The float type the layers compute in (f32 on every production backend).
    type Scalar: Real;
    /// A device-resident tensor with its shape.
    type Tensor: Clone + Send + Sync;
    /// What training-mode batch norm keeps for its backward pass.
    type BatchStats: Clone + Send + Sync;

    /// Copies host values in; `data` must hold `shape.len()` values.
    fn tensor(&self, shape: Shape4, data: &[Self::Scalar]) -> Result<Self::Tensor, NnError>;
    /// Copies a tensor out to the host.
    fn to_host(&self, tensor: &Self::Tensor) -> Result<Vec<Self::Scalar>, NnError>;
    fn shape(&self, tensor: &Self::Tensor) -> Shape4;
    fn zeros(&self, shape: Shape4) -> Result<Self::Tensor, NnError> {
        self.tensor(shape, &vec![Self::Scalar::zero(); shape.len()])
    }

    /// k×k convolution, stride 1, zero "same" padding, plus bias.
    fn conv2d(
        &self,
        input: &Self::Tensor,
        weight: &Self::Tensor,
        bias: &Self::Tensor,
    ) -> Result<Self::Tensor, NnError>;
    /// Gradients `(input, weight, bias)` of [`LayerBackend::conv2d`].
    fn conv2d_backward(
        &self,
        input: &Self::Tensor,
        weight: &Self::Tensor,
        grad_out: &Self::Tensor,
    ) -> Result<GradientTriple<Self::Tensor>, NnError>;

    /// `relu(conv2d(…))`, which a backend may fuse.
    fn conv2d_relu(
        &self,
        input: &Self::Tensor,
        weight: &Self::Tensor,
        bias: &Self::Tensor,
    ) -> Result<Self::Tensor, NnError> {
        self.relu(&self.conv2d(input, weight, bias)?)
    }
    /// The gradients `(input, weight, bias)` of [`LayerBackend::conv2d_relu`] from its
    /// output and the gradient there, which a backend may fuse.
    fn conv2d_relu_backward(
        &self,
        input: &Self::Tensor,
        weight: &Self::Tensor,
        relu_output: &Self::Tensor,
        grad_relu_output: &Self::Tensor,
    ) -> Result<GradientTriple<Self::Tensor>, NnError> {
        let grad = self.relu_backward(relu_output, grad_relu_output)?;
        self.conv2d_backward(input, weight, &grad)
    }

    fn relu(&self, input: &Self::Tensor) -> Result<Self::Tensor, NnError>;
    /// ReLU's backward from its output.
    fn relu_backward(
        &self,
        output: &Self::Tensor,
        grad: &Self::Tensor,
    ) -> Result<Self::Tensor, NnError>;

    /// Training-mode BN: normalise with batch statistics and fold them into the running
    /// ones (`momentum` as PyTorch's).
    #[allow(clippy::too_many_arguments)]
    fn batch_norm_train(
        &self,
        input: &Self::Tensor,
        gamma: &Self::Tensor,
        beta: &Self::Tensor,
        running_mean: &mut Self::Tensor,
        running_variance: &mut Self::Tensor,
        momentum: f64,
        epsilon: f64,
    ) -> Result<(Self::Tensor, Self::BatchStats), NnError>;
    /// [`LayerBackend::batch_norm_train`] on this rank's slice of a batch split across the
    /// ranks of `group` (synchronised BN): the statistics, and so the running update, are
    /// the whole batch's. The default runs a group of one only.
    #[allow(clippy::too_many_arguments)]
    fn batch_norm_train_among(
        &self,
        input: &Self::Tensor,
        gamma: &Self::Tensor,
        beta: &Self::Tensor,
        running_mean: &mut Self::Tensor,
        running_variance: &mut Self::Tensor,
        momentum: f64,
        epsilon: f64,
        group: &dyn Collective,
    ) -> Result<(Self::Tensor, Self::BatchStats), NnError> {
        if group.size() > 1 {
            return Err(unsynchronised(group));
        }
        self.batch_norm_train(
            input,
            gamma,
            beta,
            running_mean,
            running_variance,
            momentum,
            epsilon,
        )
    }
    /// Inference-mode BN with the running statistics.
    fn batch_norm_inference(
        &self,
        input: &Self::Tensor,
        gamma: &Self::Tensor,
        beta: &Self::Tensor,
        running_mean: &Self::Tensor,
        running_variance: &Self::Tensor,
        epsilon: f64,
    ) -> Result<Self::Tensor, NnError>;
    /// Gradients `(input, γ, β)` of training-mode BN.
    fn batch_norm_backward(
        &self,
        input: &Self::Tensor,
        gamma: &Self::Tensor,
        stats: &Self::BatchStats,
        grad_out: &Self::Tensor,
    ) -> Result<GradientTriple<Self::Tensor>, NnError>;

    /// [`LayerBackend::batch_norm_backward`] of [`LayerBackend::batch_norm_train_among`]:
    /// the input's gradient takes the whole batch's sums; the γ and β gradients are this
    /// slice's part. The default runs a group of one only.
    fn batch_norm_backward_among(
        &self,
        input: &Self::Tensor,
        gamma: &Self::Tensor,
        stats: &Self::BatchStats,
        grad_out: &Self::Tensor,
        group: &dyn Collective,
    ) -> Result<GradientTriple<Self::Tensor>, NnError> {
        if group.size() > 1 {
            return Err(unsynchronised(group));
        }
        self.batch_norm_backward(input, gamma, stats, grad_out)
    }

    /// 2×2 max pooling; odd sizes give `ceil(n/2)` with a partial last window.
    fn max_pool2(&self, input: &Self::Tensor) -> Result<Self::Tensor, NnError>;
    /// Routes the gradient to each window's first arg-max.
    fn max_pool2_backward(
        &self,
        input: &Self::Tensor,
        grad: &Self::Tensor,
    ) -> Result<Self::Tensor, NnError>;

    /// ×2 nearest upsampling cropped to `height × width`.
    fn upsample2(
        &self,
        input: &Self::Tensor,
        height: usize,
        width: usize,
    ) -> Result<Self::Tensor, NnError>;
    /// Backward of upsampling to the source size `height × width`.
    fn upsample2_backward(
        &self,
        grad: &Self::Tensor,
        height: usize,
        width: usize,
    ) -> Result<Self::Tensor, NnError>;

    /// Channel concatenation in the order given.
    fn concat(&self, parts: &[&Self::Tensor]) -> Result<Self::Tensor, NnError>;
    /// Splits a gradient along channels (concat's backward).
    fn split(&self, grad: &Self::Tensor, channels: &[usize]) -> Result<Vec<Self::Tensor>, NnError>;

    fn softplus(&self, input: &Self::Tensor) -> Result<Self::Tensor, NnError>;
    /// Softplus's backward from its input.
    fn softplus_backward(
        &self,
        input: &Self::Tensor,
        grad: &Self::Tensor,
    ) -> Result<Self::Tensor, NnError>;

    /// `a += b` (gradient accumulation where a tensor feeds two layers).
    fn add_assign(&self, a: &mut Self::Tensor, b: &Self::Tensor) -> Result<(), NnError>;
    /// Adds the Elastic Net gradient `λ1·sign(w) + 2·λ2·w` to `grad`.
    fn elastic_net(
        &self,
        grad: &mut Self::Tensor,
        param: &Self::Tensor,
        l1: f64,
        l2: f64,
    ) -> Result<(), NnError>;
    /// `v ← μ v + g`, `w ← w − lr v`.
    fn sgd_momentum(
        &self,
        param: &mut Self::Tensor,
        grad: &Self::Tensor,
        velocity: &mut Self::Tensor,
        learning_rate: f64,
        momentum: f64,
    ) -> Result<(), NnError>;
    /// One bias-corrected Adam update.
    fn adam(
        &self,
        param: &mut Self::Tensor,
        grad: &Self::Tensor,
        first_moment: &mut Self::Tensor,
        second_moment: &mut Self::Tensor,
        step: AdamStep,
    ) -> Result<(), NnError>;
}

/// A backend without synchronised batch norm, asked to train across ranks.
fn unsynchronised(group: &dyn Collective) -> NnError {
    NnError::Distributed(format!(
        "this backend normalises a batch split across {} ranks only with batch norm \
         synchronised across them, which it does not implement; train across ranks on \
         --backend cpu, or with a network without batch norm",
        group.size()
    ))
}
