//! Finite-difference helpers, and the whole-network gradient checks of every preset in f64
//! on a small non-square batch.

use super::cpu_layers::CpuF64Backend;
use super::tensor::{HostTensor, Shape4};
use super::{Architecture, Mode, Network, PRESETS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Uniform values in [−1, 1), fixed by `seed`.
pub(crate) fn random_tensor(shape: Shape4, seed: u64) -> HostTensor<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    HostTensor {
        shape,
        data: (0..shape.len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
    }
}

/// `Σ a·b`: a scalar loss whose gradient with respect to `a` is `b`.
pub(crate) fn weighted_sum(a: &HostTensor<f64>, b: &HostTensor<f64>) -> f64 {
    assert_eq!(a.shape, b.shape);
    a.data.iter().zip(&b.data).map(|(x, y)| x * y).sum()
}

/// Checks up to 40 entries of `analytic` against central differences of `loss` at `at`.
pub(crate) fn assert_gradient(
    what: &str,
    at: &HostTensor<f64>,
    analytic: &HostTensor<f64>,
    loss: impl Fn(&HostTensor<f64>) -> f64,
) {
    assert_eq!(at.shape, analytic.shape, "{what}: gradient shape");
    let h = 1e-6;
    let stride = (at.data.len() / 40).max(1);
    for i in (0..at.data.len()).step_by(stride) {
        let mut plus = at.clone();
        plus.data[i] += h;
        let mut minus = at.clone();
        minus.data[i] -= h;
        let numeric = (loss(&plus) - loss(&minus)) / (2.0 * h);
        let a = analytic.data[i];
        let tolerance = 1e-6 * (1.0 + a.abs().max(numeric.abs()));
        assert!(
            (a - numeric).abs() <= tolerance,
            "{what}[{i}]: analytic {a}, finite difference {numeric}"
        );
    }
}

#[test]
fn every_preset_backpropagates_exactly() {
    let b = CpuF64Backend;
    let shape = Shape4::new(2, 3, 7, 10);
    let x = random_tensor(shape, 30);
    let r = random_tensor(shape.with_channels(1), 31);
    for name in PRESETS {
        let arch = Architecture::preset(name, 3).unwrap();
        let mut net = Network::initialise(&b, arch, 32).unwrap();
        let tape = net.forward(&b, x.clone(), Mode::Train).unwrap();
        let grads = net.backward(&b, &tape, &r).unwrap();
        assert_eq!(tape.output().shape, shape.with_channels(1), "{name}");
        // Loss through the training-mode forward of a copy with perturbed parameters.
        let loss_with = |net: &mut Network<CpuF64Backend>, input: &HostTensor<f64>| {
            weighted_sum(
                net.forward(&b, input.clone(), Mode::Train)
                    .unwrap()
                    .output(),
                &r,
            )
        };
        assert_gradient(&format!("{name} input"), &x, &grads.input, |t| {
            loss_with(&mut clone_network(&b, &net), t)
        });
        let count = net.parameters().len();
        assert_eq!(grads.parameters.len(), count);
        for p in 0..count {
            let at = net.parameters()[p].1.clone();
            assert_gradient(
                &format!("{name} parameter {p}"),
                &at,
                &grads.parameters[p],
                |t| {
                    let mut copy = clone_network(&b, &net);
                    *copy.parameters_mut()[p].1 = t.clone();
                    loss_with(&mut copy, &x)
                },
            );
        }
    }
}

fn clone_network(b: &CpuF64Backend, net: &Network<CpuF64Backend>) -> Network<CpuF64Backend> {
    let mut copy = Network::initialise(b, net.architecture().clone(), 0).unwrap();
    copy.layers = net.layers.clone();
    copy
}

#[test]
fn receptive_fields_hold_under_perturbation() {
    // Positive weights and inputs keep every ReLU open, so a large bump at an input cell
    // changes an output cell exactly when the cell is in its receptive field.
    let b = CpuF64Backend;
    for name in PRESETS {
        let arch = Architecture::preset(name, 1).unwrap();
        let graph = arch.graph().unwrap();
        let mut net = Network::initialise(&b, arch, 40).unwrap();
        for (_, p) in net.parameters_mut() {
            for v in &mut p.data {
                *v = v.abs() + 0.01;
            }
        }
        let (h, w) = (29, 30);
        let base = HostTensor {
            shape: Shape4::new(1, 1, h, w),
            data: vec![1.0; h * w],
        };
        let out0 = net.cost(&b, base.clone()).unwrap();
        for (row, col) in [(14usize, 15usize), (15, 14)] {
            let (rlo, rhi) = graph.receptive_interval(row as i64);
            let (clo, chi) = graph.receptive_interval(col as i64);
            let (r, c) = (row as i64, col as i64);
            // Just inside and just outside each edge and corner of the computed box.
            let probes = [
                (rlo, c, true),
                (rlo - 1, c, false),
                (rhi, c, true),
                (rhi + 1, c, false),
                (r, clo, true),
                (r, clo - 1, false),
                (r, chi, true),
                (r, chi + 1, false),
                (rlo, clo, true),
                (rlo - 1, clo - 1, false),
                (rhi, chi, true),
                (rhi + 1, chi + 1, false),
                (rlo, chi + 1, false),
            ];
            for (y, x, inside) in probes {
                assert!(y >= 0 && x >= 0 && y < h as i64 && x < w as i64);
                let mut bumped = base.clone();
                bumped.data[y as usize * w + x as usize] = 100.0;
                let out = net.cost(&b, bumped).unwrap();
                let changed = out.data[row * w + col] != out0.data[row * w + col];
                assert_eq!(
                    changed, inside,
                    "{name}: output ({row},{col}), input ({y},{x})"
                );
            }
        }
    }
}
