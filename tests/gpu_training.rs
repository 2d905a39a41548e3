//! The whole MaxEnt deep IRL step and a short training run on the GPU (network and MDP on
//! the device) against the CPU reference, for each of the paper's three presets.
//!
//! Tolerances: the MDP parity suite (backend_parity.rs) bounds the GPU's log-likelihoods
//! to relative 1e-4 and μ_D − E[μ] to 1e-4·(1 + max E[μ]) absolute; the network's layers
//! add only f32 summation error (gpu_layers.rs). The loss is held to the MDP's 1e-4. A
//! parameter gradient is a linear map of the cost gradient, so its error relative to its
//! largest entry is that of the cost gradient, which for these batches (E[μ] ≤ ~3 where
//! the gradient's largest entries are ~0.5) is ≤ 1e-4·4/0.5 ≈ 1e-3: held to 1e-3.

mod common;

use common::gpu;
use medirl_core::nn::{LayerBackend, Network};
use medirl_core::train::negatives::Ranking;
use medirl_core::train::synthetic::{generate, SyntheticConfig};
use medirl_core::train::{
    maxent_step, NetworkConfig, OptimizerKind, StepTerms, TrainConfig, Trainer, TrainingBackend,
};
use medirl_core::{Cell, CpuBackend};

fn world() -> medirl_core::train::synthetic::SyntheticWorld {
    generate(&SyntheticConfig {
        maps: 4,
        height: 13,
        width: 17,
        demonstrations_per_map: 1,
        objects_per_map: 3,
        max_object_side: 4,
        min_distance: 5,
        iterations: 40,
        seed: 9,
        ..SyntheticConfig::default()
    })
    .unwrap()
}

struct Step {
    loss: f64,
    nll: f64,
    gradients: Vec<Vec<f32>>,
}

/// The step, with `ranked` a ranking term whose collision trajectories are the
/// demonstrations moved two rows (a margin no fresh network meets, so every pair is active
/// on both backends and the term's gradient is the same linear map of the cost).
fn step_with<B: TrainingBackend>(backend: &B, preset: &str, ranked: bool) -> Step {
    let world = world();
    let data = &world.dataset;
    let network = NetworkConfig {
        preset: preset.into(),
        initial_cost: Some(3.0),
        ..NetworkConfig::default()
    };
    let mut net =
        Network::initialise(backend, network.architecture(data.channels).unwrap(), 4).unwrap();
    net.set_initial_cost(backend, 3.0).unwrap();
    let (features, spec) = data.batch(backend, &[0, 1, 2], 0.99, 40).unwrap();
    let (demonstrations, _) = data.batch_paths(&[0, 1, 2], None);
    let negatives: Vec<Vec<Vec<Cell>>> = demonstrations
        .iter()
        .map(|d| {
            vec![d
                .iter()
                .map(|c| Cell::new((c.row + 2) % data.shape.height, c.col))
                .collect()]
        })
        .collect();
    let ranking = Ranking {
        shape: data.shape,
        demonstrations: &demonstrations,
        negatives: &negatives,
        weight: 5.0,
        margin: 100.0,
    };
    let outcome = maxent_step(
        backend,
        &mut net,
        features,
        &spec,
        StepTerms {
            ranking: ranked.then_some(&ranking),
            start_mask: None,
        },
    )
    .unwrap();
    Step {
        loss: outcome.loss,
        nll: outcome.nll,
        gradients: outcome
            .gradients
            .iter()
            .map(|g| LayerBackend::to_host(backend, g).unwrap())
            .collect(),
    }
}

#[test]
fn the_maxent_step_matches_the_cpu_for_every_preset() {
    for (preset, ranked) in [
        ("fcn", false),
        ("pool-fcn", false),
        ("ms-fcn", false),
        ("ms-fcn", true),
    ] {
        let on_gpu = step_with(gpu(), preset, ranked);
        let on_cpu = step_with(&CpuBackend::new(), preset, ranked);
        assert!(on_cpu.loss.is_finite(), "{preset}: loss {}", on_cpu.loss);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
        assert!(
            rel(on_gpu.loss, on_cpu.loss) < 1e-4,
            "{preset}: loss {} vs {}",
            on_gpu.loss,
            on_cpu.loss
        );
        assert!(rel(on_gpu.nll, on_cpu.nll) < 1e-4, "{preset}: nll");
        assert_eq!(on_gpu.gradients.len(), on_cpu.gradients.len());
        let mut worst = 0f64;
        for (p, (g, c)) in on_gpu.gradients.iter().zip(&on_cpu.gradients).enumerate() {
            let scale = c.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
            let diff = g
                .iter()
                .zip(c)
                .fold(0f64, |m, (a, b)| m.max((a - b).abs() as f64));
            worst = worst.max(diff / scale.max(f64::MIN_POSITIVE));
            assert!(
                diff <= 1e-3 * scale,
                "{preset}: parameter {p} gradient differs by {diff:e} (largest entry {scale:e})"
            );
        }
        println!(
            "{preset}: loss {:.6} vs {:.6}, worst relative gradient error {worst:.2e}",
            on_gpu.loss, on_cpu.loss
        );
    }
}

/// Losses of each step, and how far each parameter moved.
fn train<B: TrainingBackend>(backend: &B) -> (Vec<f64>, Vec<Vec<f32>>) {
    let world = world();
    let mut config = TrainConfig {
        seed: 2,
        epochs: 2,
        batch_size: 2,
        iterations: 40,
        network: NetworkConfig {
            preset: "pool-fcn".into(),
            initial_cost: Some(3.0),
            ..NetworkConfig::default()
        },
        ..TrainConfig::default()
    };
    // SGD, whose update is linear in the gradient. Adam divides by √v, which turns the
    // rounding noise of a gradient entry near 0 into a step of ±lr either way.
    config.optimizer.kind = OptimizerKind::Sgd;
    config.optimizer.learning_rate = 0.01;
    config.optimizer.momentum = 0.9;
    let mut trainer = Trainer::new(backend, config, world.dataset.channels).unwrap();
    let host = |trainer: &Trainer<B>| -> Vec<Vec<f32>> {
        trainer
            .network
            .parameters()
            .iter()
            .map(|(_, t)| LayerBackend::to_host(backend, t).unwrap())
            .collect()
    };
    let before = host(&trainer);
    let mut losses = Vec::new();
    trainer
        .train(backend, &world.dataset, |r| losses.push(r.loss))
        .unwrap();
    let moved = host(&trainer)
        .iter()
        .zip(&before)
        .map(|(after, before)| after.iter().zip(before).map(|(a, b)| a - b).collect())
        .collect();
    (losses, moved)
}

#[test]
fn training_on_the_gpu_follows_the_cpu() {
    let (gpu_losses, gpu_weights) = train(gpu());
    let (cpu_losses, cpu_weights) = train(&CpuBackend::new());
    assert_eq!(gpu_losses.len(), 4);
    // Four Adam steps: each moves a weight by at most lr = 0.01, so weights agree to a small
    // fraction of that; the losses as the step's.
    for (step, (g, c)) in gpu_losses.iter().zip(&cpu_losses).enumerate() {
        assert!(
            (g - c).abs() < 1e-4 * c.abs(),
            "step {step}: loss {g} vs {c}"
        );
    }
    for (p, (g, c)) in gpu_weights.iter().zip(&cpu_weights).enumerate() {
        for (a, b) in g.iter().zip(c) {
            assert!(
                (a - b).abs() < 1e-3 * 0.01 * 4.0 + 1e-6,
                "parameter {p}: {a} vs {b}"
            );
        }
    }
    assert!(
        gpu_losses.last() < gpu_losses.first(),
        "the GPU run learns: {gpu_losses:?}"
    );
}

/// What one training step asks of the device once warm, from the backend's own counters:
/// `preset` at K = `iterations`, four maps a step, each step waited for as
/// `bench train-step` does.
fn steady_step(preset: &str, iterations: usize) -> medirl_gpu::GpuCounters {
    // Its own device, so that tests running beside it do not move its counters.
    let backend =
        medirl_gpu::GpuBackend::new(&medirl_gpu::AdapterChoice::from_flag_or_env(None)).unwrap();
    let world = world();
    let config = TrainConfig {
        seed: 3,
        epochs: 1,
        batch_size: world.dataset.samples.len(),
        iterations,
        network: NetworkConfig {
            preset: preset.into(),
            initial_cost: Some(3.0),
            ..NetworkConfig::default()
        },
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(&backend, config, world.dataset.channels).unwrap();
    let mut step = || {
        // One epoch over one batch is one step.
        trainer.epoch(&backend, &world.dataset, |_| {}).unwrap();
        backend.wait_idle().unwrap();
    };
    for _ in 0..3 {
        step();
    }
    let before = backend.counters();
    step();
    step();
    let two = backend.counters().since(&before);
    medirl_gpu::GpuCounters {
        submissions: two.submissions / 2,
        buffers_created: two.buffers_created / 2,
        bind_groups_created: two.bind_groups_created / 2,
        bytes_read_back: two.bytes_read_back / 2,
    }
}

#[test]
fn a_warm_gpu_step_submits_a_fixed_number_of_times_and_creates_nothing() {
    let maps = world().dataset.samples.len() as u64;
    let fcn = steady_step("fcn", 40);
    for (what, other) in [
        ("K = 80", steady_step("fcn", 80)),
        ("ms-fcn", steady_step("ms-fcn", 40)),
    ] {
        assert_eq!(other, fcn, "{what} against fcn at K = 40");
    }
    // The scores' read-back and the wait for the backward pass and the optimiser.
    assert_eq!(fcn.submissions, 2, "{fcn:?}");
    assert_eq!(fcn.buffers_created, 0, "{fcn:?}");
    assert_eq!(fcn.bind_groups_created, 0, "{fcn:?}");
    // Three f32 scores a map and the reward check's two-word flag.
    assert_eq!(fcn.bytes_read_back, maps * 3 * 4 + 8, "{fcn:?}");
}

#[test]
fn a_non_finite_reward_is_named_by_the_device_check() {
    let backend = gpu();
    let world = world();
    let (_, spec) = world.dataset.batch(backend, &[0, 1], 0.99, 40).unwrap();
    let cells = spec.shape().cells();
    let mut reward = vec![-1.0f32; spec.grid_len()];
    // The first failing value in raster order is named: map 1's cell 5 before map 1's 7.
    reward[cells + 7] = f32::NAN;
    reward[cells + 5] = -2e15;
    let reward = medirl_core::Backend::upload(backend, &reward).unwrap();
    backend.check_step_reward(&spec, &reward).unwrap();
    let problem = medirl_core::Backend::prepare(backend, &spec).unwrap();
    let values = medirl_core::Backend::soft_value_iteration(backend, &problem, &reward).unwrap();
    let error = backend
        .step_scores(&problem, &reward, &values)
        .expect_err("the check fails");
    let cell = spec.shape().cell(5);
    assert_eq!(
        error.to_string(),
        medirl_core::problem::ProblemError::RewardTooLarge {
            map: 1,
            cell,
            value: -2e15f32 as f64
        }
        .to_string()
    );
}
