//! The learning test: on a synthetic world whose true cost is a known function of the
//! features, MaxEnt deep IRL recovers it. Held-out demonstrations (on maps never trained
//! on) must be explained within 5 % of the NLL the true reward gives them, and the learned
//! cost must correlate with the true cost (Pearson ≥ 0.9). The figures are printed.

use medirl_core::nn::{Layer, Op};
use medirl_core::train::synthetic::{generate, SyntheticConfig};
use medirl_core::train::{evaluate, mean_nll_under_reward, NetworkConfig, TrainConfig, Trainer};
use medirl_core::CpuBackend;

fn pearson(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().map(|&v| v as f64).sum::<f64>() / n;
    let mb = b.iter().map(|&v| v as f64).sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (dx, dy) = (x as f64 - ma, y as f64 - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    sab / (saa * sbb).sqrt()
}

/// A small conv → ReLU → BN network; the true cost is a per-cell function of the features.
fn layers() -> Vec<Layer> {
    let conv = |name: &str, out_channels, kernel_size, relu_bn| Layer {
        name: name.into(),
        inputs: vec![],
        op: Op::Conv {
            out_channels,
            kernel_size,
            relu_bn,
        },
    };
    vec![
        conv("conv1", 16, 3, true),
        conv("conv2", 16, 1, true),
        conv("out", 1, 1, false),
    ]
}

#[test]
fn training_recovers_the_true_cost() {
    let world_config = SyntheticConfig {
        maps: 80,
        demonstrations_per_map: 4,
        ..SyntheticConfig::default()
    };
    let world = generate(&world_config).unwrap();
    let data = &world.dataset;
    let held_out_from = 64;
    let train = data.subset(|m| m < held_out_from);
    let test = data.subset(|m| m >= held_out_from);
    let config = TrainConfig {
        seed: 3,
        epochs: 30,
        batch_size: 8,
        discount: world_config.discount,
        iterations: world_config.iterations,
        l2: 0.0,
        network: NetworkConfig {
            preset: "small".into(),
            layers: Some(layers()),
            ..NetworkConfig::default()
        },
        ..TrainConfig::default()
    };
    let mut config = config;
    config.optimizer.learning_rate = 0.02;

    let cpu = CpuBackend::new();
    let mut trainer = Trainer::new(&cpu, config.clone(), data.channels).unwrap();
    let test_samples: Vec<usize> = (0..test.samples.len()).collect();
    let (_, spec) = test
        .batch(&cpu, &test_samples, config.discount, config.iterations)
        .unwrap();
    let true_reward: Vec<f32> = test
        .samples
        .iter()
        .flat_map(|s| world.true_cost[s.map].iter().map(|c| -c))
        .collect();
    let true_nll = mean_nll_under_reward(&cpu, &spec, &true_reward).unwrap();
    let (_, initial_nll) = evaluate(
        &cpu,
        &mut trainer.network,
        &test,
        &test_samples,
        config.discount,
        config.iterations,
    )
    .unwrap();
    for epoch in 0..config.epochs {
        let mut losses = Vec::new();
        trainer.epoch(&cpu, &train, |r| losses.push(r.nll)).unwrap();
        if epoch % 5 == 4 {
            let (_, nll) = evaluate(
                &cpu,
                &mut trainer.network,
                &test,
                &test_samples,
                config.discount,
                config.iterations,
            )
            .unwrap();
            let mean = losses.iter().sum::<f64>() / losses.len() as f64;
            println!("epoch {epoch}: train NLL {mean:.3}, held-out NLL {nll:.3}");
        }
    }
    let (cost, learned_nll) = evaluate(
        &cpu,
        &mut trainer.network,
        &test,
        &test_samples,
        config.discount,
        config.iterations,
    )
    .unwrap();
    let true_cost: Vec<f32> = true_reward.iter().map(|r| -r).collect();
    let r = pearson(&cost, &true_cost);
    println!(
        "held-out NLL: initial {initial_nll:.4}, learned {learned_nll:.4}, true reward {true_nll:.4} \
         (ratio {:.4}); Pearson(learned cost, true cost) = {r:.4}; {} train / {} held-out demos",
        learned_nll / true_nll,
        train.samples.len(),
        test.samples.len()
    );
    assert!(
        learned_nll <= 1.05 * true_nll,
        "NLL {learned_nll} vs true {true_nll}"
    );
    assert!(r >= 0.9, "Pearson {r}");
}
