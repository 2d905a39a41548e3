//! The training step against a finite difference of the discounted log-likelihood through
//! the network, the loop's determinism, and runs resumed from checkpoints.

use super::checkpoint::{read_info, STATE_KEY};
use super::config::{NetworkConfig, OptimizerKind, TrainConfig};
use super::dataset::{Dataset, Sample};
use super::step::{maxent_step, StepTerms};
use super::trainer::{EpochReport, Trainer};
use crate::cpu::CpuBackend;
use crate::grid::{Cell, GridShape};
use crate::mdp;
use crate::nn::{Architecture, CpuF64Backend, HostTensor, Layer, Mode, Network, Op, Shape4};
use crate::problem::Demonstration;
use std::collections::BTreeMap;

/// The two-channel network of `tiny_layers`.
fn tiny_architecture() -> Architecture {
    Architecture {
        name: "tiny".into(),
        input_channels: 2,
        layers: tiny_layers(),
    }
}

/// conv3 → pool → conv3 → upsample → conv1: every layer kind, BN included, on a 5×6 grid.
fn tiny_layers() -> Vec<Layer> {
    let layer = |name: &str, op| Layer {
        name: name.into(),
        inputs: vec![],
        op,
    };
    let conv = |out_channels, kernel_size, relu_bn| Op::Conv {
        out_channels,
        kernel_size,
        relu_bn,
    };
    vec![
        layer("a", conv(4, 3, true)),
        layer("pool", Op::MaxPool2),
        layer("b", conv(4, 3, true)),
        layer("up", Op::Upsample2 { size_of: None }),
        Layer {
            name: "cat".into(),
            inputs: vec!["up".into(), "a".into()],
            op: Op::Concat,
        },
        layer("out", conv(1, 1, false)),
    ]
}

fn tiny_dataset() -> Dataset {
    let shape = GridShape::new(5, 6);
    let maps = (0..2)
        .map(|m| {
            (0..2 * 30)
                .map(|i| ((i * 7 + m * 13) as f32 * 0.61).sin())
                .collect()
        })
        .collect();
    let path = |cells: &[(usize, usize)]| {
        Demonstration::from_cells(shape, cells.iter().map(|&(r, c)| Cell::new(r, c)).collect())
            .unwrap()
    };
    Dataset {
        shape,
        channels: 2,
        maps,
        samples: vec![
            Sample {
                map: 0,
                demonstration: path(&[(0, 0), (1, 1), (1, 2), (2, 3), (3, 4), (4, 5)]),
                negatives: Vec::new(),
            },
            Sample {
                map: 1,
                demonstration: path(&[(4, 0), (3, 0), (2, 1), (1, 2), (1, 3), (0, 4)]),
                negatives: Vec::new(),
            },
        ],
    }
}

/// `−mean L` computed entirely in f64 through the network in training mode.
fn loss_f64(
    net: &mut Network<CpuF64Backend>,
    data: &Dataset,
    discount: f64,
    iterations: usize,
) -> f64 {
    let b = CpuF64Backend;
    let shape = data.shape;
    let features: Vec<f64> = data
        .samples
        .iter()
        .flat_map(|s| data.maps[s.map].iter().map(|&v| v as f64))
        .collect();
    let x = HostTensor {
        shape: Shape4::new(data.samples.len(), 2, shape.height, shape.width),
        data: features,
    };
    let tape = net.forward(&b, x, Mode::Train).unwrap();
    let z = tape.output();
    let mut total = 0.0;
    for (n, sample) in data.samples.iter().enumerate() {
        let cells = shape.cells();
        let reward: Vec<f64> = z.data[n * cells..(n + 1) * cells]
            .iter()
            .map(|&v| -(v.max(0.0) + (-v.abs()).exp().ln_1p()))
            .collect();
        let demo = &sample.demonstration;
        let goal = shape.state(demo.end());
        let (mut values, mut scratch) = (vec![0.0; cells], vec![0.0; cells]);
        mdp::soft_value_iteration(
            shape,
            &reward,
            goal,
            discount,
            iterations,
            &mut values,
            &mut scratch,
        );
        total +=
            mdp::demonstration_score(shape, &reward, &values, goal, demo, discount).log_likelihood;
    }
    -total / data.samples.len() as f64
}

#[test]
fn maxent_step_matches_finite_differences_of_the_log_likelihood() {
    let data = tiny_dataset();
    let (discount, iterations) = (0.9, 200);
    let arch = tiny_architecture();
    let cpu = CpuBackend::new();
    let mut net = Network::initialise(&cpu, arch.clone(), 3).unwrap();
    let (features, spec) = data.batch(&cpu, &[0, 1], discount, iterations).unwrap();
    let outcome = maxent_step(&cpu, &mut net, features, &spec, StepTerms::default()).unwrap();

    let f64b = CpuF64Backend;
    let mut reference = Network::initialise(&f64b, arch, 0).unwrap();
    for ((_, dst), (_, src)) in reference.parameters_mut().into_iter().zip(net.parameters()) {
        dst.data = src.data.iter().map(|&v| v as f64).collect();
    }
    let base = loss_f64(&mut reference, &data, discount, iterations);
    assert!(
        (base - outcome.loss).abs() < 1e-4 * base.abs(),
        "{base} vs {}",
        outcome.loss
    );
    let h = 1e-5;
    let count = reference.parameters().len();
    for p in 0..count {
        let analytic = &outcome.gradients[p].data;
        let scale = analytic.iter().fold(0.0f32, |m, g| m.max(g.abs())) as f64;
        for i in (0..analytic.len()).step_by((analytic.len() / 8).max(1)) {
            let at = |delta: f64| {
                let mut copy =
                    Network::initialise(&f64b, reference.architecture().clone(), 0).unwrap();
                for ((_, dst), (_, src)) in copy
                    .parameters_mut()
                    .into_iter()
                    .zip(reference.parameters())
                {
                    *dst = src.clone();
                }
                copy.parameters_mut()[p].1.data[i] += delta;
                loss_f64(&mut copy, &data, discount, iterations)
            };
            let numeric = (at(h) - at(-h)) / (2.0 * h);
            let a = analytic[i] as f64;
            assert!(
                (a - numeric).abs() <= 1e-3 * scale.max(numeric.abs()) + 1e-7,
                "parameter {p}[{i}]: step gives {a}, finite difference {numeric}"
            );
        }
    }
}

fn tiny_config(seed: u64, kind: OptimizerKind) -> TrainConfig {
    let mut config = TrainConfig {
        seed,
        epochs: 2,
        batch_size: 1,
        iterations: 30,
        network: NetworkConfig {
            preset: "tiny".into(),
            layers: Some(tiny_layers()),
            ..NetworkConfig::default()
        },
        ..TrainConfig::default()
    };
    config.optimizer.kind = kind;
    config.optimizer.learning_rate = 0.05;
    config
}

fn trained_weights(config: TrainConfig) -> (Vec<Vec<f32>>, Vec<f64>) {
    let cpu = CpuBackend::new();
    let data = tiny_dataset();
    let mut trainer = Trainer::new(&cpu, config, 2).unwrap();
    let mut losses = Vec::new();
    trainer.train(&cpu, &data, |r| losses.push(r.loss)).unwrap();
    let weights = trainer
        .network
        .parameters()
        .iter()
        .map(|(_, t)| t.data.clone())
        .collect();
    (weights, losses)
}

#[test]
fn training_is_deterministic_given_the_seed() {
    for kind in [OptimizerKind::Adam, OptimizerKind::Sgd] {
        let (a, la) = trained_weights(tiny_config(5, kind));
        let (b, lb) = trained_weights(tiny_config(5, kind));
        let (c, _) = trained_weights(tiny_config(6, kind));
        assert_eq!(la.len(), 4);
        assert_eq!(a, b);
        assert_eq!(la, lb);
        assert_ne!(a, c);
    }
}

#[test]
fn a_dataset_of_the_wrong_width_is_refused() {
    let cpu = CpuBackend::new();
    let mut data = tiny_dataset();
    data.channels = 3;
    let mut trainer = Trainer::new(&cpu, tiny_config(1, OptimizerKind::Adam), 2).unwrap();
    assert!(trainer.train(&cpu, &data, |_| {}).is_err());
}

/// The tiny dataset four times over, each copy's demonstrations reflected as augmentation
/// would (so the validation split differs from the training one).
fn larger_dataset() -> Dataset {
    use super::augment::Dihedral;
    let base = tiny_dataset();
    let mut data = base.clone();
    for k in 1..4 {
        let d = Dihedral::from_index(k);
        for s in &base.samples {
            let cells = d.path(base.shape, s.demonstration.cells());
            data.maps.push(d.map(base.shape, &base.maps[s.map]));
            data.samples.push(Sample {
                map: data.maps.len() - 1,
                demonstration: Demonstration::from_cells(base.shape, cells).unwrap(),
                negatives: Vec::new(),
            });
        }
    }
    data
}

#[test]
fn the_validation_split_is_seeded_and_disjoint() {
    let data = larger_dataset();
    let (kept, held) = data.split_validation(25.0, 3);
    assert_eq!((kept.samples.len(), held.samples.len()), (6, 2));
    let again = data.split_validation(25.0, 3);
    assert_eq!(
        (again.0.samples, again.1.samples),
        (kept.samples.clone(), held.samples.clone())
    );
    for s in &held.samples {
        assert!(!kept.samples.contains(s));
    }
    assert_eq!(data.split_validation(0.0, 3).1.samples.len(), 0);
    // A split of a single sample keeps it for training.
    let one = Dataset {
        samples: data.samples[..1].to_vec(),
        ..data.clone()
    };
    assert_eq!(one.split_validation(50.0, 3).1.samples.len(), 0);
}

#[test]
fn early_stopping_keeps_the_best_epochs_weights_and_the_schedule_decays() {
    let cpu = CpuBackend::new();
    let data = larger_dataset();
    let (train, validation) = data.split_validation(25.0, 1);
    let mut config = tiny_config(2, OptimizerKind::Adam);
    config.epochs = 6;
    config.validation_percent = 25.0;
    config.patience = 2;
    config.learning_rate_decay = 0.5;
    // A large rate so that the validation NLL does not fall every epoch.
    config.optimizer.learning_rate = 0.3;
    let mut trainer = Trainer::new(&cpu, config, 2).unwrap();
    let mut epochs_seen = 0;
    let reports = trainer
        .fit(
            &cpu,
            &train,
            Some(&validation),
            |_| {},
            |_| epochs_seen += 1,
        )
        .unwrap();
    assert_eq!(epochs_seen, reports.len());
    let best = reports.last().unwrap().best_epoch.unwrap();
    let best_nll = reports[best].validation_nll.unwrap();
    for r in &reports {
        assert!(r.validation_nll.unwrap() >= best_nll, "{reports:?}");
    }
    // Stopped `patience` epochs after the best, or ran out of epochs.
    assert!(
        reports.len() == 6 || reports.len() == best + 3,
        "{reports:?}"
    );
    for (k, r) in reports.iter().enumerate() {
        assert!((r.learning_rate - 0.3 * 0.5f64.powi(k as i32)).abs() < 1e-12);
        assert!(r.samples_per_s > 0.0 && r.steps == 6 * (k as u64 + 1));
    }
    // The kept network is the best epoch's: its validation NLL is the best one reported.
    let kept = trainer.mean_nll(&cpu, &validation).unwrap();
    assert!(
        (kept - best_nll).abs() < 1e-9 * best_nll,
        "{kept} vs {best_nll}"
    );
}

#[test]
fn augmented_training_is_deterministic_and_differs_from_plain() {
    let cpu = CpuBackend::new();
    let data = larger_dataset();
    let run = |augment: bool| {
        let mut config = tiny_config(4, OptimizerKind::Adam);
        config.augment = augment;
        let mut trainer = Trainer::new(&cpu, config, 2).unwrap();
        let mut losses = Vec::new();
        trainer.train(&cpu, &data, |r| losses.push(r.loss)).unwrap();
        losses
    };
    assert_eq!(run(true), run(true));
    assert_ne!(run(true), run(false));
}

/// Runs `trainer` to the end of its run, as `fit` does.
fn run_to_end(
    cpu: &CpuBackend,
    trainer: &mut Trainer<CpuBackend>,
    train: &Dataset,
    validation: &Dataset,
) {
    while trainer
        .advance(cpu, train, Some(validation))
        .unwrap()
        .is_some()
    {}
    trainer.finish(cpu).unwrap();
}

#[test]
fn a_run_resumed_from_any_step_ends_as_the_uninterrupted_run() {
    let cpu = CpuBackend::new();
    let data = larger_dataset();
    let (train, validation) = data.split_validation(25.0, 1);
    for kind in [OptimizerKind::Adam, OptimizerKind::Sgd] {
        // Every piece of state: augmentation, a partial last batch, decay, early stopping.
        let mut config = tiny_config(5, kind);
        config.epochs = 5;
        config.batch_size = 4;
        config.augment = true;
        config.validation_percent = 25.0;
        config.patience = 2;
        config.learning_rate_decay = 0.7;
        config.optimizer.learning_rate = 0.2;
        let mut whole = Trainer::new(&cpu, config.clone(), 2).unwrap();
        run_to_end(&cpu, &mut whole, &train, &validation);
        let expected = crate::nn::weights::to_safetensors(&cpu, &whole.network).unwrap();
        let total = whole.steps();
        assert!(total >= 4, "{total} steps");
        let metadata = BTreeMap::from([("caller.note".to_string(), "kept".to_string())]);
        for stop in 0..=total {
            let mut first = Trainer::new(&cpu, config.clone(), 2).unwrap();
            while first.steps() < stop && !first.is_done() {
                first.advance(&cpu, &train, Some(&validation)).unwrap();
            }
            let bytes = first.checkpoint(&cpu, &metadata).unwrap();
            assert_eq!(first.checkpoint(&cpu, &metadata).unwrap(), bytes);
            let info = read_info(&bytes).unwrap();
            assert_eq!(
                (info.steps, &info.config, &info.metadata),
                (first.steps(), &config, &metadata)
            );
            let mut resumed = Trainer::resume(&cpu, &bytes).unwrap();
            assert_eq!(resumed.checkpoint(&cpu, &metadata).unwrap(), bytes);
            run_to_end(&cpu, &mut resumed, &train, &validation);
            let got = crate::nn::weights::to_safetensors(&cpu, &resumed.network).unwrap();
            assert!(got == expected, "{kind:?}: resumed after step {stop}");
            assert_eq!(resumed.step_reports(), whole.step_reports());
            let without_timing = |t: &Trainer<CpuBackend>| -> Vec<EpochReport> {
                t.epoch_reports()
                    .iter()
                    .map(|r| EpochReport {
                        samples_per_s: 0.0,
                        ..*r
                    })
                    .collect()
            };
            assert_eq!(without_timing(&resumed), without_timing(&whole));
        }
    }
}

#[test]
fn bad_checkpoints_are_errors() {
    let cpu = CpuBackend::new();
    let trainer = Trainer::new(&cpu, tiny_config(1, OptimizerKind::Adam), 2).unwrap();
    let bytes = trainer.checkpoint(&cpu, &BTreeMap::new()).unwrap();
    for cut in [0, 7, 100, bytes.len() - 1] {
        let message = Trainer::resume(&cpu, &bytes[..cut])
            .err()
            .unwrap()
            .to_string();
        assert!(message.starts_with("checkpoint:"), "{message}");
    }
    // The caller's entries may not shadow the checkpoint's own.
    let own = BTreeMap::from([(STATE_KEY.to_string(), "{}".to_string())]);
    assert!(trainer.checkpoint(&cpu, &own).is_err());
    // A weights file is not a checkpoint.
    let weights = crate::nn::weights::to_safetensors(&cpu, &trainer.network).unwrap();
    let message = read_info(&weights).unwrap_err().to_string();
    assert!(message.contains(STATE_KEY), "{message}");
}

#[test]
fn the_ranking_term_adds_its_value_and_gradient_to_the_step() {
    use crate::train::negatives::Ranking;
    let data = tiny_dataset();
    let arch = tiny_architecture();
    let cpu = CpuBackend::new();
    let (demonstrations, _) = data.batch_paths(&[0, 1], None);
    // Each map's collision: its demonstration moved one row (kept on the grid).
    let negatives: Vec<Vec<Vec<Cell>>> = demonstrations
        .iter()
        .map(|d| {
            vec![d
                .iter()
                .map(|c| Cell::new((c.row + 1) % data.shape.height, c.col))
                .collect()]
        })
        .collect();
    let step = |weight: f64| {
        let mut net = Network::initialise(&cpu, arch.clone(), 3).unwrap();
        let (features, spec) = data.batch(&cpu, &[0, 1], 0.9, 50).unwrap();
        let ranking = Ranking {
            shape: data.shape,
            demonstrations: &demonstrations,
            negatives: &negatives,
            weight,
            // A margin no fresh network meets: every pair is active.
            margin: 100.0,
        };
        maxent_step(
            &cpu,
            &mut net,
            features,
            &spec,
            StepTerms {
                ranking: Some(&ranking),
                start_mask: None,
            },
        )
        .unwrap()
    };
    let plain = {
        let mut net = Network::initialise(&cpu, arch.clone(), 3).unwrap();
        let (features, spec) = data.batch(&cpu, &[0, 1], 0.9, 50).unwrap();
        maxent_step(&cpu, &mut net, features, &spec, StepTerms::default()).unwrap()
    };
    let idle = step(0.0);
    assert_eq!(idle.loss, plain.loss);
    assert_eq!(idle.ranking, Some(0.0));
    for (a, b) in idle.gradients.iter().zip(&plain.gradients) {
        assert_eq!(a.data, b.data);
    }
    let ranked = step(2.0);
    let term = ranked.ranking.unwrap();
    // Every pair active: the term is 2 · (100 + mean demonstration − mean collision score).
    assert!(term > 150.0, "{term}");
    assert!((ranked.loss - plain.loss - term).abs() < 1e-9 * term);
    assert_eq!(ranked.nll, plain.nll);
    assert!(ranked
        .gradients
        .iter()
        .zip(&plain.gradients)
        .any(|(a, b)| a.data != b.data));
}

#[test]
fn the_start_mask_removes_maxents_gradient_around_the_starts() {
    let data = tiny_dataset();
    let arch = tiny_architecture();
    let cpu = CpuBackend::new();
    let step = |start_mask: Option<usize>| {
        let mut net = Network::initialise(&cpu, arch.clone(), 3).unwrap();
        let (features, spec) = data.batch(&cpu, &[0, 1], 0.9, 50).unwrap();
        let terms = StepTerms {
            ranking: None,
            start_mask,
        };
        maxent_step(&cpu, &mut net, features, &spec, terms).unwrap()
    };
    let plain = step(None);
    // A mask over the whole 5 × 6 grid leaves no gradient; the loss is still the NLL's.
    let all = step(Some(6));
    assert_eq!(all.loss, plain.loss);
    assert!(all
        .gradients
        .iter()
        .all(|g| g.data.iter().all(|&v| v == 0.0)));
    // One cell round each start: some gradient left, not MaxEnt's whole one.
    let near = step(Some(1));
    assert!(near
        .gradients
        .iter()
        .any(|g| g.data.iter().any(|&v| v != 0.0)));
    assert!(near
        .gradients
        .iter()
        .zip(&plain.gradients)
        .any(|(a, b)| a.data != b.data));
}

/// Ranks as threads of one process, for tests of training across ranks without MPI: each
/// all-reduce puts every rank's values in its slot and sums the slots in rank order.
struct Threads {
    rank: usize,
    size: usize,
    slots: std::sync::Arc<(std::sync::Mutex<Vec<Vec<f64>>>, std::sync::Barrier)>,
}

impl Threads {
    fn group(size: usize) -> Vec<Threads> {
        let slots = std::sync::Arc::new((
            std::sync::Mutex::new(vec![Vec::new(); size]),
            std::sync::Barrier::new(size),
        ));
        (0..size)
            .map(|rank| Threads {
                rank,
                size,
                slots: slots.clone(),
            })
            .collect()
    }
}

impl crate::collective::Collective for Threads {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn all_reduce_sum_f64(
        &self,
        values: &mut [f64],
    ) -> Result<(), crate::collective::CollectiveError> {
        let (slots, barrier) = &*self.slots;
        slots.lock().unwrap()[self.rank] = values.to_vec();
        barrier.wait();
        {
            let slots = slots.lock().unwrap();
            for (i, v) in values.iter_mut().enumerate() {
                *v = slots.iter().map(|s| s[i]).sum();
            }
        }
        barrier.wait();
        Ok(())
    }

    fn all_reduce_sum_f32(
        &self,
        values: &mut [f32],
    ) -> Result<(), crate::collective::CollectiveError> {
        // Summed in f32 as MPI_SUM over MPI_FLOAT does.
        let mut wide: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
        let (slots, barrier) = &*self.slots;
        slots.lock().unwrap()[self.rank] = std::mem::take(&mut wide);
        barrier.wait();
        {
            let slots = slots.lock().unwrap();
            for (i, v) in values.iter_mut().enumerate() {
                *v = slots.iter().fold(0f32, |acc, s| acc + s[i] as f32);
            }
        }
        barrier.wait();
        Ok(())
    }
}

/// Every parameter and running statistic of a network, one after another.
fn state(network: &Network<CpuBackend>) -> Vec<f32> {
    let mut out = Vec::new();
    for (_, p) in network.conv_layers() {
        out.extend(&p.weight.data);
        out.extend(&p.bias.data);
        if let Some(bn) = &p.batch_norm {
            for t in [&bn.gamma, &bn.beta, &bn.running_mean, &bn.running_variance] {
                out.extend(&t.data);
            }
        }
    }
    out
}

/// Trains `config` on `data` to the end as each of `ranks` ranks (threads); returns each
/// rank's final state and step losses.
fn trained_among(config: &TrainConfig, data: &Dataset, ranks: usize) -> Vec<(Vec<f32>, Vec<f64>)> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = Threads::group(ranks)
            .into_iter()
            .map(|group| {
                scope.spawn(move || {
                    let cpu = CpuBackend::new();
                    let mut trainer = Trainer::new(&cpu, config.clone(), 2).unwrap();
                    while trainer
                        .advance_among(&cpu, data, None, &group)
                        .unwrap()
                        .is_some()
                    {}
                    let losses = trainer.step_reports().iter().map(|r| r.loss).collect();
                    (state(&trainer.network), losses)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

/// Two ranks with half batches of 4 against one process with the whole batches of 8, BN
/// and augmentation on: the same weights up to the order of the sums (a few f32 ulps a
/// step; 2.2e-5 relative at most after 5 steps, measured), and every rank holds the same ones.
/// A group of one is the plain loop to the bit.
#[test]
fn two_ranks_on_half_batches_train_the_weights_of_one_process_on_whole_ones() {
    let mut data = larger_dataset();
    // 8 samples: one batch of 8 an epoch.
    data.samples.truncate(8);
    let mut config = tiny_config(9, OptimizerKind::Sgd);
    config.batch_size = 8;
    config.epochs = 5;
    config.augment = true;
    config.optimizer.momentum = 0.9;
    let alone = trained_among(&config, &data, 1);
    let cpu = CpuBackend::new();
    let mut plain = Trainer::new(&cpu, config.clone(), 2).unwrap();
    while plain.advance(&cpu, &data, None).unwrap().is_some() {}
    assert_eq!(
        alone[0].0,
        state(&plain.network),
        "a group of one is the plain loop"
    );
    let two = trained_among(&config, &data, 2);
    assert_eq!(two[0], two[1], "the ranks hold the same weights");
    let worst = two[0]
        .0
        .iter()
        .zip(&alone[0].0)
        .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
        .fold(0f32, f32::max);
    eprintln!("2 ranks × 4 against 1 × 8 after 5 steps: largest relative difference {worst:e}");
    assert!(worst < 1e-4, "largest relative difference {worst:e}");
    for (a, b) in two[0].1.iter().zip(&alone[0].1) {
        // The first step's loss is the same up to the f64 sum's order; later ones follow
        // weights a few ulps apart.
        assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "loss {a} vs {b}");
    }
    let moved = alone[0]
        .0
        .iter()
        .zip(
            &trained_among(
                &TrainConfig {
                    epochs: 1,
                    ..config.clone()
                },
                &data,
                1,
            )[0]
            .0,
        )
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(moved > 1e-2, "training moved the weights by {moved:e} only");
}

#[test]
fn a_batch_the_ranks_cannot_split_is_refused_before_a_step() {
    let mut data = larger_dataset();
    data.samples.truncate(8);
    let mut config = tiny_config(9, OptimizerKind::Sgd);
    config.batch_size = 3;
    let errors: Vec<String> = std::thread::scope(|scope| {
        let handles: Vec<_> = Threads::group(2)
            .into_iter()
            .map(|group| {
                let (config, data) = (&config, &data);
                scope.spawn(move || {
                    let cpu = CpuBackend::new();
                    let mut trainer = Trainer::new(&cpu, config.clone(), 2).unwrap();
                    let e = trainer.advance_among(&cpu, data, None, &group).unwrap_err();
                    assert_eq!(trainer.steps(), 0);
                    e.to_string()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(errors[0].contains("batch_size = 3"), "{}", errors[0]);
}
