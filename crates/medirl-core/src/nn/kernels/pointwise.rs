//! Element-wise layers (ReLU, softplus) and the optimiser updates.

use crate::mdp::Real;
use crate::nn::tensor::HostTensor;
use rayon::prelude::*;

fn map<T: Real>(x: &HostTensor<T>, f: impl Fn(T) -> T + Sync) -> HostTensor<T> {
    HostTensor {
        shape: x.shape,
        data: x.data.par_iter().map(|&v| f(v)).collect(),
    }
}

fn zip_map<T: Real>(
    a: &HostTensor<T>,
    b: &HostTensor<T>,
    f: impl Fn(T, T) -> T + Sync,
) -> HostTensor<T> {
    assert_eq!(a.shape, b.shape, "element-wise operands differ in shape");
    HostTensor {
        shape: a.shape,
        data: a
            .data
            .par_iter()
            .zip(&b.data)
            .map(|(&x, &y)| f(x, y))
            .collect(),
    }
}

pub fn relu<T: Real>(x: &HostTensor<T>) -> HostTensor<T> {
    map(x, |v| v.max(T::zero()))
}

/// From the ReLU's output: the gradient passes where the output is positive.
pub fn relu_backward<T: Real>(output: &HostTensor<T>, grad: &HostTensor<T>) -> HostTensor<T> {
    zip_map(
        output,
        grad,
        |y, g| if y > T::zero() { g } else { T::zero() },
    )
}

/// `ln(1 + eˣ)` in the stable form `max(x, 0) + ln(1 + e^−|x|)`.
pub fn softplus<T: Real>(x: &HostTensor<T>) -> HostTensor<T> {
    map(x, |v| v.max(T::zero()) + (-v.abs()).exp().ln_1p())
}

/// `d softplus / dx = σ(x)`.
pub fn softplus_backward<T: Real>(input: &HostTensor<T>, grad: &HostTensor<T>) -> HostTensor<T> {
    zip_map(input, grad, |x, g| g / (T::one() + (-x).exp()))
}

/// `a += b`.
pub fn add_assign<T: Real>(a: &mut HostTensor<T>, b: &HostTensor<T>) {
    assert_eq!(a.shape, b.shape, "added tensors differ in shape");
    a.data
        .par_iter_mut()
        .zip(&b.data)
        .for_each(|(x, &y)| *x = *x + y);
}

/// Adds the Elastic Net penalty's gradient `λ1·sign(w) + 2·λ2·w` to `grad`.
pub fn elastic_net<T: Real>(grad: &mut HostTensor<T>, param: &HostTensor<T>, l1: f64, l2: f64) {
    let (l1, l2) = (T::of(l1), T::of(2.0 * l2));
    grad.data
        .par_iter_mut()
        .zip(&param.data)
        .for_each(|(g, &w)| {
            let sign = if w > T::zero() {
                T::one()
            } else if w < T::zero() {
                -T::one()
            } else {
                T::zero()
            };
            *g = *g + l1 * sign + l2 * w;
        });
}

/// SGD with (PyTorch-style) momentum: `v ← μ v + g`, `w ← w − lr v`.
pub fn sgd_momentum<T: Real>(
    param: &mut HostTensor<T>,
    grad: &HostTensor<T>,
    velocity: &mut HostTensor<T>,
    learning_rate: f64,
    momentum: f64,
) {
    let (lr, mu) = (T::of(learning_rate), T::of(momentum));
    param
        .data
        .par_iter_mut()
        .zip(&grad.data)
        .zip(velocity.data.par_iter_mut())
        .for_each(|((w, &g), v)| {
            *v = mu * *v + g;
            *w = *w - lr * *v;
        });
}

/// The hyper-parameters of one Adam update; `step` counts from 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamStep {
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    pub step: u64,
}

/// Adam (Kingma & Ba) with bias correction.
pub fn adam<T: Real>(
    param: &mut HostTensor<T>,
    grad: &HostTensor<T>,
    first: &mut HostTensor<T>,
    second: &mut HostTensor<T>,
    h: AdamStep,
) {
    let c1 = 1.0 - h.beta1.powi(h.step as i32);
    let c2 = 1.0 - h.beta2.powi(h.step as i32);
    let (b1, b2) = (T::of(h.beta1), T::of(h.beta2));
    let (lr, eps) = (T::of(h.learning_rate / c1), T::of(h.epsilon));
    let c2_sqrt = T::of(c2.sqrt());
    param
        .data
        .par_iter_mut()
        .zip(&grad.data)
        .zip(first.data.par_iter_mut().zip(second.data.par_iter_mut()))
        .for_each(|((w, &g), (m, v))| {
            *m = b1 * *m + (T::one() - b1) * g;
            *v = b2 * *v + (T::one() - b2) * g * g;
            *w = *w - lr * *m / ((*v).sqrt() / c2_sqrt + eps);
        });
}
