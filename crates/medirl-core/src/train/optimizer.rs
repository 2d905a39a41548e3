//! The optimiser step: Elastic Net on the conv weights, then Adam or SGD with momentum,
//! all as backend operations so the parameters never leave the device.

use super::config::{OptimizerConfig, OptimizerKind};
use crate::nn::kernels::pointwise::AdamStep;
use crate::nn::{LayerBackend, Network, NnError, ParameterKind};

/// Per-parameter optimiser state (Adam's two moments, or SGD's velocity).
pub struct Optimizer<B: LayerBackend> {
    config: OptimizerConfig,
    steps: u64,
    first: Vec<B::Tensor>,
    second: Vec<B::Tensor>,
}

impl<B: LayerBackend> Optimizer<B> {
    /// Zero state shaped like `network`'s parameters.
    pub fn new(
        backend: &B,
        network: &Network<B>,
        config: OptimizerConfig,
    ) -> Result<Self, NnError> {
        let zeros = || -> Result<Vec<B::Tensor>, NnError> {
            network
                .parameters()
                .iter()
                .map(|(_, p)| backend.zeros(backend.shape(p)))
                .collect()
        };
        let second = match config.kind {
            OptimizerKind::Adam => zeros()?,
            OptimizerKind::Sgd => Vec::new(),
        };
        Ok(Self {
            config,
            steps: 0,
            first: zeros()?,
            second,
        })
    }

    /// The learning rate the next step uses.
    pub fn learning_rate(&self) -> f64 {
        self.config.learning_rate
    }

    /// Sets the learning rate of the following steps (a schedule).
    pub fn set_learning_rate(&mut self, learning_rate: f64) {
        self.config.learning_rate = learning_rate;
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The per-parameter state in [`Network::parameters`] order: the first moments (or
    /// SGD's velocities), then the second moments (empty for SGD).
    pub fn state(&self) -> (&[B::Tensor], &[B::Tensor]) {
        (&self.first, &self.second)
    }

    /// Restores a saved state (a checkpoint's): the step count, the learning rate the next
    /// step uses, and the moments as [`Optimizer::state`] gave them, each checked against
    /// the shapes of a zero state for the same network.
    pub fn restore(
        &mut self,
        backend: &B,
        steps: u64,
        learning_rate: f64,
        first: Vec<B::Tensor>,
        second: Vec<B::Tensor>,
    ) -> Result<(), NnError> {
        for (saved, zero) in [(&first, &self.first), (&second, &self.second)] {
            let fits = saved.len() == zero.len()
                && saved
                    .iter()
                    .zip(zero)
                    .all(|(a, b)| backend.shape(a) == backend.shape(b));
            if !fits {
                return Err(NnError::Weights(format!(
                    "optimiser state of {} tensors does not fit the network's {} parameters",
                    saved.len(),
                    zero.len()
                )));
            }
        }
        self.steps = steps;
        self.config.learning_rate = learning_rate;
        self.first = first;
        self.second = second;
        Ok(())
    }

    /// Adds the Elastic Net gradient to the weights' gradients and updates every parameter.
    pub fn apply(
        &mut self,
        backend: &B,
        network: &mut Network<B>,
        mut gradients: Vec<B::Tensor>,
        l1: f64,
        l2: f64,
    ) -> Result<(), NnError> {
        self.steps += 1;
        let c = &self.config;
        let adam = AdamStep {
            learning_rate: c.learning_rate,
            beta1: c.beta1,
            beta2: c.beta2,
            epsilon: c.epsilon,
            step: self.steps,
        };
        for (i, ((kind, param), grad)) in network
            .parameters_mut()
            .into_iter()
            .zip(gradients.iter_mut())
            .enumerate()
        {
            if kind == ParameterKind::Weight && (l1 > 0.0 || l2 > 0.0) {
                backend.elastic_net(grad, param, l1, l2)?;
            }
            match c.kind {
                OptimizerKind::Adam => {
                    backend.adam(param, grad, &mut self.first[i], &mut self.second[i], adam)?
                }
                OptimizerKind::Sgd => backend.sgd_momentum(
                    param,
                    grad,
                    &mut self.first[i],
                    c.learning_rate,
                    c.momentum,
                )?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::nn::kernels::pointwise::{adam, elastic_net, sgd_momentum, AdamStep};
    use crate::nn::{HostTensor, Shape4};

    fn t(v: &[f64]) -> HostTensor<f64> {
        HostTensor {
            shape: Shape4::vector(v.len()),
            data: v.to_vec(),
        }
    }

    #[test]
    fn updates_follow_their_formulas() {
        // Elastic Net: λ1·sign(w) + 2λ2·w.
        let mut g = t(&[0.5, 0.5, 0.5]);
        elastic_net(&mut g, &t(&[2.0, -1.0, 0.0]), 0.1, 0.25);
        assert_eq!(g.data, vec![0.5 + 0.1 + 1.0, 0.5 - 0.1 - 0.5, 0.5]);
        // SGD with momentum, two steps.
        let (mut w, mut v) = (t(&[1.0]), t(&[0.0]));
        sgd_momentum(&mut w, &t(&[2.0]), &mut v, 0.1, 0.9);
        sgd_momentum(&mut w, &t(&[2.0]), &mut v, 0.1, 0.9);
        assert!((w.data[0] - (1.0 - 0.2 - 0.1 * 3.8)).abs() < 1e-12);
        // Adam's first bias-corrected step moves every weight by about lr against its gradient.
        let (mut w, mut m, mut s) = (t(&[1.0, 1.0]), t(&[0.0, 0.0]), t(&[0.0, 0.0]));
        let step = AdamStep {
            learning_rate: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            step: 1,
        };
        adam(&mut w, &t(&[3.0, -0.001]), &mut m, &mut s, step);
        assert!((w.data[0] - 0.99).abs() < 1e-6 && (w.data[1] - 1.01).abs() < 1e-5);
    }
}
