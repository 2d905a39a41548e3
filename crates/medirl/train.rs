//! `medirl train`: train a network by MaxEnt deep IRL from a TOML file; the data source
//! is the synthetic world (`[synthetic]`) until the dataset shards exist.

use crate::input_error::{input, InputError};
use crate::output::StagedDir;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::nn::weights;
use medirl_core::train::config::describe_toml_error;
use medirl_core::train::synthetic::{generate, SyntheticConfig};
use medirl_core::train::{evaluate, mean_nll_under_reward, Dataset, TrainConfig, Trainer};
use medirl_core::{Backend, CpuBackend};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training file: `[training]` (every hyper-parameter) and `[synthetic]` (the data).
    #[arg(long, value_name = "T.toml")]
    config: PathBuf,
    /// Output directory: weights.safetensors, history.json, summary.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

/// The training file.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainFile {
    pub training: TrainConfig,
    pub synthetic: SyntheticConfig,
    /// How many of the synthetic maps (the last ones) are held out for evaluation; default
    /// a fifth.
    pub held_out_maps: Option<usize>,
}

#[derive(Serialize)]
struct Summary {
    /// Training runs on the CPU reference (network and MDP) so far.
    backend: String,
    adapter: String,
    architecture: String,
    train_demonstrations: usize,
    held_out_demonstrations: usize,
    steps: u64,
    held_out_nll: f64,
    held_out_nll_true_reward: f64,
}

fn subset(data: &Dataset, keep: impl Fn(usize) -> bool) -> Dataset {
    Dataset {
        samples: data
            .samples
            .iter()
            .filter(|s| keep(s.map))
            .cloned()
            .collect(),
        ..data.clone()
    }
}

pub fn run(args: TrainArgs) -> Result<()> {
    let name = args.config.display().to_string();
    let text =
        std::fs::read_to_string(&args.config).map_err(input(format!("{name}: cannot read")))?;
    let file: TrainFile = toml::from_str(&text)
        .map_err(|e| InputError(format!("{name}: {}", describe_toml_error(&text, &e))))?;
    file.training.check().map_err(input(&name))?;
    let held_out = file
        .held_out_maps
        .unwrap_or((file.synthetic.maps / 5).max(1));
    if held_out == 0 || held_out >= file.synthetic.maps {
        return Err(InputError(format!(
            "{name}: held_out_maps = {held_out} must be between 1 and synthetic.maps − 1 = {}",
            file.synthetic.maps.saturating_sub(1)
        ))
        .into());
    }
    let out = StagedDir::new(&args.out, args.force)?;
    let world = generate(&file.synthetic).map_err(input(format!("{name}: [synthetic]")))?;
    // The last `held_out` maps are never trained on.
    let first_held_out = file.synthetic.maps - held_out;
    let train = subset(&world.dataset, |m| m < first_held_out);
    let test = subset(&world.dataset, |m| m >= first_held_out);
    let config = file.training;
    let cpu = CpuBackend::new();
    let mut trainer = Trainer::new(&cpu, config.clone(), train.channels).map_err(input(&name))?;
    let steps_per_epoch = train.samples.len().div_ceil(config.batch_size);
    let bar = ProgressBar::new((steps_per_epoch * config.epochs) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {msg} [{elapsed} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut history = Vec::new();
    trainer
        .train(&cpu, &train, |report| {
            bar.set_message(format!("NLL {:.3}", report.nll));
            bar.inc(1);
            history.push(report);
        })
        .map_err(input(&name))?;
    bar.finish_and_clear();
    let samples: Vec<usize> = (0..test.samples.len()).collect();
    let (_, nll) = evaluate(
        &cpu,
        &mut trainer.network,
        &test,
        &samples,
        config.discount,
        config.iterations,
    )?;
    let (_, spec) = test.batch(&cpu, &samples, config.discount, config.iterations)?;
    let true_reward: Vec<f32> = test
        .samples
        .iter()
        .flat_map(|s| world.true_cost[s.map].iter().map(|c| -c))
        .collect();
    let true_nll = mean_nll_under_reward(&cpu, &spec, &true_reward)?;
    let bytes = weights::to_safetensors(&cpu, &trainer.network)?;
    let mut w = out.create("weights.safetensors")?;
    w.write_all(&bytes).context("writing weights.safetensors")?;
    w.flush().context("writing weights.safetensors")?;
    drop(w);
    out.write_json("history.json", &history)?;
    let info = cpu.info();
    let summary = Summary {
        backend: info.backend,
        adapter: info.adapter,
        architecture: trainer.network.architecture().name.clone(),
        train_demonstrations: train.samples.len(),
        held_out_demonstrations: test.samples.len(),
        steps: history.len() as u64,
        held_out_nll: nll,
        held_out_nll_true_reward: true_nll,
    };
    out.write_json("summary.json", &summary)?;
    let dir = out.commit()?;
    println!("{}", serde_json::to_string(&summary)?);
    eprintln!("wrote {}", dir.display());
    Ok(())
}
