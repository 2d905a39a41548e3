//! The CPU implementations of [`LayerBackend`]: the reference [`CpuBackend`] in f32,
//! [`CpuF64Backend`], the same kernels in f64 for gradient checks, and
//! [`FastCpuBackend`], which runs the convolutions as GEMMs (`super::gemm_conv`) and the
//! other layers with the reference kernels.

use super::kernels::{batch_norm, conv, pointwise, resample};
use super::layer_backend::{GradientTriple, LayerBackend};
use super::tensor::{HostTensor, Shape4};
use super::NnError;
use crate::collective::{Collective, Single};
use crate::cpu::{CpuBackend, FastCpuBackend};
use crate::mdp::Real;

/// The convolutions of a host backend: the reference kernels unless a backend has faster
/// ones. The fused forms take the ReLU that follows a conv in a `relu_bn` layer.
trait HostConvolution<T: Real> {
    fn conv2d(&self, x: &HostTensor<T>, w: &HostTensor<T>, b: &HostTensor<T>) -> HostTensor<T> {
        conv::conv2d(x, w, b)
    }

    fn conv2d_relu(
        &self,
        x: &HostTensor<T>,
        w: &HostTensor<T>,
        b: &HostTensor<T>,
    ) -> HostTensor<T> {
        pointwise::relu(&conv::conv2d(x, w, b))
    }

    fn conv2d_backward(
        &self,
        x: &HostTensor<T>,
        w: &HostTensor<T>,
        grad_out: &HostTensor<T>,
        relu_output: Option<&HostTensor<T>>,
    ) -> conv::ConvGradients<T> {
        match relu_output {
            Some(r) => conv::conv2d_backward(x, w, &pointwise::relu_backward(r, grad_out)),
            None => conv::conv2d_backward(x, w, grad_out),
        }
    }
}

impl HostConvolution<f32> for CpuBackend {}
impl HostConvolution<f64> for CpuF64Backend {}

impl HostConvolution<f32> for FastCpuBackend {
    fn conv2d(
        &self,
        x: &HostTensor<f32>,
        w: &HostTensor<f32>,
        b: &HostTensor<f32>,
    ) -> HostTensor<f32> {
        super::gemm_conv::conv2d(x, w, b, false)
    }

    fn conv2d_relu(
        &self,
        x: &HostTensor<f32>,
        w: &HostTensor<f32>,
        b: &HostTensor<f32>,
    ) -> HostTensor<f32> {
        super::gemm_conv::conv2d(x, w, b, true)
    }

    fn conv2d_backward(
        &self,
        x: &HostTensor<f32>,
        w: &HostTensor<f32>,
        grad_out: &HostTensor<f32>,
        relu_output: Option<&HostTensor<f32>>,
    ) -> conv::ConvGradients<f32> {
        super::gemm_conv::conv2d_backward(x, w, grad_out, relu_output)
    }
}

/// The CPU layers in f64: no MDP, used where finite differences need the precision.
#[derive(Clone, Debug, Default)]
pub struct CpuF64Backend;

macro_rules! host_layer_backend {
    ($backend:ty, $scalar:ty) => {
        impl LayerBackend for $backend {
            type Scalar = $scalar;
            type Tensor = HostTensor<$scalar>;
            type BatchStats = batch_norm::BatchStatistics<$scalar>;

            fn tensor(&self, shape: Shape4, data: &[$scalar]) -> Result<Self::Tensor, NnError> {
                if data.len() != shape.len() {
                    return Err(NnError::TensorLength {
                        shape,
                        got: data.len(),
                    });
                }
                Ok(HostTensor {
                    shape,
                    data: data.to_vec(),
                })
            }

            fn to_host(&self, tensor: &Self::Tensor) -> Result<Vec<$scalar>, NnError> {
                Ok(tensor.data.clone())
            }

            fn shape(&self, tensor: &Self::Tensor) -> Shape4 {
                tensor.shape
            }

            fn zeros(&self, shape: Shape4) -> Result<Self::Tensor, NnError> {
                Ok(HostTensor::zeros(shape))
            }

            fn conv2d(
                &self,
                input: &Self::Tensor,
                weight: &Self::Tensor,
                bias: &Self::Tensor,
            ) -> Result<Self::Tensor, NnError> {
                Ok(HostConvolution::conv2d(self, input, weight, bias))
            }

            fn conv2d_relu(
                &self,
                input: &Self::Tensor,
                weight: &Self::Tensor,
                bias: &Self::Tensor,
            ) -> Result<Self::Tensor, NnError> {
                Ok(HostConvolution::conv2d_relu(self, input, weight, bias))
            }

            fn conv2d_backward(
                &self,
                input: &Self::Tensor,
                weight: &Self::Tensor,
                grad_out: &Self::Tensor,
            ) -> Result<GradientTriple<Self::Tensor>, NnError> {
                let g = HostConvolution::conv2d_backward(self, input, weight, grad_out, None);
                Ok((g.input, g.weight, g.bias))
            }

            fn conv2d_relu_backward(
                &self,
                input: &Self::Tensor,
                weight: &Self::Tensor,
                relu_output: &Self::Tensor,
                grad_relu_output: &Self::Tensor,
            ) -> Result<GradientTriple<Self::Tensor>, NnError> {
                let g = HostConvolution::conv2d_backward(
                    self,
                    input,
                    weight,
                    grad_relu_output,
                    Some(relu_output),
                );
                Ok((g.input, g.weight, g.bias))
            }

            fn relu(&self, input: &Self::Tensor) -> Result<Self::Tensor, NnError> {
                Ok(pointwise::relu(input))
            }

            fn relu_backward(
                &self,
                output: &Self::Tensor,
                grad: &Self::Tensor,
            ) -> Result<Self::Tensor, NnError> {
                Ok(pointwise::relu_backward(output, grad))
            }

            fn batch_norm_train(
                &self,
                input: &Self::Tensor,
                gamma: &Self::Tensor,
                beta: &Self::Tensor,
                running_mean: &mut Self::Tensor,
                running_variance: &mut Self::Tensor,
                momentum: f64,
                epsilon: f64,
            ) -> Result<(Self::Tensor, Self::BatchStats), NnError> {
                // A group of one: the sums over the ranks are this batch's own.
                self.batch_norm_train_among(
                    input,
                    gamma,
                    beta,
                    running_mean,
                    running_variance,
                    momentum,
                    epsilon,
                    &Single,
                )
            }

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
                let (out, stats) = batch_norm::batch_norm_train_among(
                    input,
                    &gamma.data,
                    &beta.data,
                    epsilon,
                    |sums: &mut [f64]| group.all_reduce_sum_f64(sums),
                )?;
                batch_norm::update_running(
                    &mut running_mean.data,
                    &mut running_variance.data,
                    &stats,
                    momentum,
                );
                Ok((out, stats))
            }

            fn batch_norm_backward_among(
                &self,
                input: &Self::Tensor,
                gamma: &Self::Tensor,
                stats: &Self::BatchStats,
                grad_out: &Self::Tensor,
                group: &dyn Collective,
            ) -> Result<GradientTriple<Self::Tensor>, NnError> {
                let g = batch_norm::batch_norm_backward_among(
                    input,
                    &gamma.data,
                    stats,
                    grad_out,
                    |sums: &mut [f64]| group.all_reduce_sum_f64(sums),
                )?;
                let vector = Shape4::vector(g.gamma.len());
                Ok((
                    g.input,
                    HostTensor {
                        shape: vector,
                        data: g.gamma,
                    },
                    HostTensor {
                        shape: vector,
                        data: g.beta,
                    },
                ))
            }

            fn batch_norm_inference(
                &self,
                input: &Self::Tensor,
                gamma: &Self::Tensor,
                beta: &Self::Tensor,
                running_mean: &Self::Tensor,
                running_variance: &Self::Tensor,
                epsilon: f64,
            ) -> Result<Self::Tensor, NnError> {
                Ok(batch_norm::batch_norm_inference(
                    input,
                    &gamma.data,
                    &beta.data,
                    &running_mean.data,
                    &running_variance.data,
                    epsilon,
                ))
            }

            fn batch_norm_backward(
                &self,
                input: &Self::Tensor,
                gamma: &Self::Tensor,
                stats: &Self::BatchStats,
                grad_out: &Self::Tensor,
            ) -> Result<GradientTriple<Self::Tensor>, NnError> {
                self.batch_norm_backward_among(input, gamma, stats, grad_out, &Single)
            }

            fn max_pool2(&self, input: &Self::Tensor) -> Result<Self::Tensor, NnError> {
                Ok(resample::max_pool2(input))
            }

            fn max_pool2_backward(
                &self,
                input: &Self::Tensor,
                grad: &Self::Tensor,
            ) -> Result<Self::Tensor, NnError> {
                Ok(resample::max_pool2_backward(input, grad))
            }

            fn upsample2(
                &self,
                input: &Self::Tensor,
                height: usize,
                width: usize,
            ) -> Result<Self::Tensor, NnError> {
                Ok(resample::upsample2(input, height, width))
            }

            fn upsample2_backward(
                &self,
                grad: &Self::Tensor,
                height: usize,
                width: usize,
            ) -> Result<Self::Tensor, NnError> {
                Ok(resample::upsample2_backward(grad, height, width))
            }

            fn concat(&self, parts: &[&Self::Tensor]) -> Result<Self::Tensor, NnError> {
                Ok(resample::concat(parts))
            }

            fn split(
                &self,
                grad: &Self::Tensor,
                channels: &[usize],
            ) -> Result<Vec<Self::Tensor>, NnError> {
                Ok(resample::split(grad, channels))
            }

            fn softplus(&self, input: &Self::Tensor) -> Result<Self::Tensor, NnError> {
                Ok(pointwise::softplus(input))
            }

            fn softplus_backward(
                &self,
                input: &Self::Tensor,
                grad: &Self::Tensor,
            ) -> Result<Self::Tensor, NnError> {
                Ok(pointwise::softplus_backward(input, grad))
            }

            fn add_assign(&self, a: &mut Self::Tensor, b: &Self::Tensor) -> Result<(), NnError> {
                pointwise::add_assign(a, b);
                Ok(())
            }

            fn elastic_net(
                &self,
                grad: &mut Self::Tensor,
                param: &Self::Tensor,
                l1: f64,
                l2: f64,
            ) -> Result<(), NnError> {
                pointwise::elastic_net(grad, param, l1, l2);
                Ok(())
            }

            fn sgd_momentum(
                &self,
                param: &mut Self::Tensor,
                grad: &Self::Tensor,
                velocity: &mut Self::Tensor,
                learning_rate: f64,
                momentum: f64,
            ) -> Result<(), NnError> {
                pointwise::sgd_momentum(param, grad, velocity, learning_rate, momentum);
                Ok(())
            }

            fn adam(
                &self,
                param: &mut Self::Tensor,
                grad: &Self::Tensor,
                first_moment: &mut Self::Tensor,
                second_moment: &mut Self::Tensor,
                step: pointwise::AdamStep,
            ) -> Result<(), NnError> {
                pointwise::adam(param, grad, first_moment, second_moment, step);
                Ok(())
            }
        }
    };
}

host_layer_backend!(CpuBackend, f32);
host_layer_backend!(CpuF64Backend, f64);
host_layer_backend!(FastCpuBackend, f32);
