//! `medirl evaluate`: the paper's evaluation (its Tables I–IV) of trained weights on a
//! dataset shard, side by side with the handcrafted baseline: the demonstrations' NLL, the
//! Modified Hausdorff Distance between each demonstration and paths sampled from the
//! policy, and trajectory classification — demonstrations against artificial collision
//! trajectories (the demonstration shifted along rows and along columns, or the straight
//! line to its goal, wherever the shard's ground truth says they enter a non-traversable
//! cell), scored by the mean cost along them (`metrics::path_cost`) — as the
//! false-negative rate at a false-positive rate of 0.

use crate::infer::{check_trained_channels, read_network, write_map_picture};
use crate::input_error::{input, InputError};
use crate::output::StagedDir;
use crate::select::NetworkBackendArgs;
use crate::{input_bail, with_backend};
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use medirl_core::baseline::{costs, Handcrafted};
use medirl_core::metrics::{
    classify_at_zero_false_positives, collision_trajectories, mean_sampled_mhd, path_cost,
    Classification,
};
use medirl_core::nn::Shape4;
use medirl_core::train::TrainingBackend;
use medirl_core::{score_demonstrations, solve, BackendInfo, MapTask, ProblemSpec};
use medirl_data::training::{known_cells, read_training_set};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvaluateArgs {
    /// Trained weights (`medirl train`).
    #[arg(long, value_name = "W.safetensors")]
    weights: PathBuf,
    /// The held-out samples, e.g. DIR/test.shard from `medirl dataset build`.
    #[arg(long, value_name = "S.shard")]
    shard: PathBuf,
    /// Output directory: summary.json and pictures of the first maps.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// γ of the MDP the demonstrations are scored under (as in training).
    #[arg(long, default_value_t = 0.99)]
    discount: f64,
    /// K: soft value iteration sweeps and forward steps; also the longest sampled path.
    #[arg(long, default_value_t = 150)]
    iterations: usize,
    /// Paths sampled from each policy per demonstration for the MHD (the paper's 10).
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Seed of the sampled paths.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The handcrafted baseline's settings (TOML: variance_threshold_m2,
    /// inflation_radius_m, free_cost, obstacle_cost); defaults otherwise.
    #[arg(long, value_name = "B.toml")]
    baseline: Option<PathBuf>,
    /// Pictures of this many samples: learned and handcrafted cost with the demonstration.
    #[arg(long, default_value_t = 4)]
    pictures: usize,
    #[command(flatten)]
    backend: NetworkBackendArgs,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

/// Costs tried on the handcrafted map for its NLL, as (free cost, obstacle ÷ free): the
/// map says which cells are obstacles, not what a cell costs in the demonstrators' units,
/// so every pair of these is scored and the best reported. Classification does not depend
/// on them (a path's mean cost grows with its share of obstacle cells whatever they cost).
const BASELINE_FREE_COSTS: [f32; 6] = [0.25, 0.5, 1.0, 2.0, 3.0, 5.0];
const BASELINE_OBSTACLE_RATIOS: [f32; 4] = [1.5, 3.0, 10.0, 30.0];
/// Sideways shifts of a demonstration, in cells, that make collision candidates (0.5 m
/// and 1 m at the default 0.25 m cells, either side).
const COLLISION_SHIFTS: [isize; 4] = [-4, -2, 2, 4];
/// Maps evaluated together.
const CHUNK: usize = 8;

#[derive(Serialize)]
struct CostMapScores {
    /// Mean undiscounted NLL of the demonstrations (nats).
    nll: f64,
    /// Mean over demonstrations of the mean MHD to `samples` sampled paths (metres).
    mhd_m: f64,
    /// Null when the shard has no ground truth or no collision trajectory was found.
    classification: Option<Classification>,
}

#[derive(Serialize)]
struct BaselineScores {
    /// The costs that explained the demonstrations best (of BASELINE_FREE_COSTS ×
    /// BASELINE_OBSTACLE_RATIOS).
    free_cost: f32,
    obstacle_cost: f32,
    #[serde(flatten)]
    scores: CostMapScores,
    settings: Handcrafted,
}

#[derive(Serialize)]
struct Summary {
    backend: String,
    adapter: String,
    weights: String,
    shard: String,
    demonstrations: usize,
    discount: f64,
    iterations: usize,
    mhd_samples: usize,
    /// Samples whose shard entry carries ground truth (for the classification).
    with_ground_truth: usize,
    collision_trajectories: usize,
    /// Of the ground truth's traversable cells (samples with ground truth), the share with
    /// a return: the rest the handcrafted map blocks as unseen.
    traversable_cells_seen: Option<f64>,
    /// Of those seen, the share whose height variance passes the baseline's threshold:
    /// drivable cells it takes for obstacles (before inflation).
    seen_traversable_cells_rough: Option<f64>,
    learned: CostMapScores,
    handcrafted: BaselineScores,
}

/// Counts of ground-truth traversable cells: all, seen, and seen but rough.
#[derive(Default)]
struct GroundTally {
    traversable: usize,
    seen: usize,
    rough: usize,
}

impl GroundTally {
    fn share(&self, part: usize, whole: usize) -> Option<f64> {
        (whole > 0).then(|| part as f64 / whole as f64)
    }
}

/// Running per-sample sums.
#[derive(Default)]
struct Sums {
    nll: f64,
    mhd: f64,
}

pub fn run(args: EvaluateArgs) -> Result<()> {
    if args.samples == 0 || args.iterations == 0 {
        input_bail!("--samples and --iterations must be at least 1");
    }
    if !(args.discount > 0.0 && args.discount <= 1.0) {
        input_bail!("--discount {} is not in (0, 1]", args.discount);
    }
    let baseline = match &args.baseline {
        Some(path) => {
            let name = path.display().to_string();
            let text =
                std::fs::read_to_string(path).map_err(input(format!("{name}: cannot read")))?;
            let settings: Handcrafted = toml::from_str(&text).map_err(input(&name))?;
            settings.check().map_err(input(&name))?;
            settings
        }
        None => Handcrafted::default(),
    };
    let backend = args.backend.open()?;
    with_backend!(&backend, |b| evaluate_on(b, &args, baseline))
}

fn evaluate_on<B: TrainingBackend>(
    backend: &B,
    args: &EvaluateArgs,
    baseline: Handcrafted,
) -> Result<()> {
    let (mut network, standardisation) = read_network(backend, &args.weights)?;
    let shard = args.shard.display().to_string();
    let set = read_training_set(&args.shard).map_err(input(&shard))?;
    let data = &set.dataset;
    if data.samples.is_empty() {
        input_bail!("{shard}: the shard holds no samples");
    }
    check_trained_channels(&args.shard, &set.channel_names, standardisation.as_ref())?;
    if data.channels != network.architecture().input_channels {
        input_bail!(
            "{shard}: {} feature channels, but {} expects {}",
            data.channels,
            args.weights.display(),
            network.architecture().input_channels
        );
    }
    let channel = |name: &str| {
        set.channel_names
            .iter()
            .position(|c| c == name)
            .ok_or_else(|| {
                InputError(format!(
                    "{shard}: the handcrafted baseline needs a {name:?} channel; the shard has {:?}",
                    set.channel_names
                ))
            })
    };
    let (variance_channel, visibility_channel) =
        (channel("height_variance")?, channel("visibility")?);
    let shape = data.shape;
    let plane = shape.cells();
    let cell_m = f64::from(set.cell_size_m);
    if !(cell_m.is_finite() && cell_m > 0.0) {
        input_bail!("{shard}: cell_size_m {cell_m} is not a positive length");
    }
    let out = StagedDir::new(&args.out, args.force)?;

    let blocked: Vec<Vec<bool>> = data
        .samples
        .iter()
        .map(|s| {
            let map = &data.maps[s.map];
            let at = |c: usize| &map[c * plane..(c + 1) * plane];
            baseline.blocked(shape, at(variance_channel), at(visibility_channel), cell_m)
        })
        .collect::<Result<_, _>>()
        .map_err(input(&shard))?;
    // The handcrafted map at its settings' costs: what classification and pictures use.
    let handcrafted: Vec<Vec<f32>> = blocked
        .iter()
        .map(|b| costs(b, baseline.free_cost, baseline.obstacle_cost))
        .collect();
    let spec_of = |chunk: &[usize]| {
        let tasks = chunk
            .iter()
            .map(|&i| {
                MapTask::from_demonstration(data.samples[i].demonstration.clone(), args.discount)
            })
            .collect();
        ProblemSpec::new(shape, tasks, args.iterations).map_err(input(&shard))
    };
    let reward_of = |chunk: &[usize], (free, obstacle): (f32, f32)| -> Vec<f32> {
        chunk
            .iter()
            .flat_map(|&i| costs(&blocked[i], -free, -obstacle))
            .collect()
    };
    // Summed over the chunk's demonstrations: the NLL, and the mean MHD to paths sampled
    // from π (one solve gives both).
    let solved_sums = |chunk: &[usize], spec: &ProblemSpec, reward: &[f32]| -> Result<Sums> {
        let solution = solve(backend, spec, reward)?;
        let scores = solution
            .demonstration
            .context("every task carries its demonstration")?
            .scores;
        let mut sums = Sums::default();
        for (k, &i) in chunk.iter().enumerate() {
            sums.nll += scores[k].nll;
            sums.mhd += mean_sampled_mhd(
                shape,
                &solution.policy[k * plane * 8..(k + 1) * plane * 8],
                data.samples[i].demonstration.cells(),
                args.iterations,
                args.samples,
                cell_m,
                args.seed.wrapping_add(i as u64),
            );
        }
        Ok(sums)
    };
    let nll_sum = |spec: &ProblemSpec, reward: &[f32]| -> Result<f64> {
        Ok(score_demonstrations(backend, spec, reward)?
            .iter()
            .map(|s| s.nll)
            .sum())
    };

    let mut learned = Sums::default();
    let pairs: Vec<(f32, f32)> = BASELINE_FREE_COSTS
        .iter()
        .flat_map(|&f| BASELINE_OBSTACLE_RATIOS.iter().map(move |&r| (f, f * r)))
        .collect();
    let mut pair_nll = vec![0.0; pairs.len()];
    let (mut normal_learned, mut normal_handcrafted) = (Vec::new(), Vec::new());
    let (mut collide_learned, mut collide_handcrafted) = (Vec::new(), Vec::new());
    let mut with_truth = 0;
    let mut ground = GroundTally::default();
    let bar = ProgressBar::new(2 * data.samples.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} demonstration passes [{eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let all: Vec<usize> = (0..data.samples.len()).collect();
    // Pass 1: the learned map's NLL and MHD, the handcrafted map's NLL at every cost pair,
    // and the classification scores.
    for chunk in all.chunks(CHUNK) {
        let spec = spec_of(chunk)?;
        // The network sees the features standardised as in training.
        let mut features: Vec<f32> = chunk
            .iter()
            .flat_map(|&i| data.maps[data.samples[i].map].iter().copied())
            .collect();
        if let Some(s) = &standardisation {
            s.apply(&mut features, plane);
        }
        let input_tensor = backend.tensor(
            Shape4::new(chunk.len(), data.channels, shape.height, shape.width),
            &features,
        )?;
        let cost = backend.to_host(&network.cost(backend, input_tensor)?)?;
        let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
        let sums = solved_sums(chunk, &spec, &reward)?;
        learned.nll += sums.nll;
        learned.mhd += sums.mhd;
        for (pair, nll) in pairs.iter().zip(&mut pair_nll) {
            *nll += nll_sum(&spec, &reward_of(chunk, *pair))?;
        }
        for (k, &i) in chunk.iter().enumerate() {
            let cells = data.samples[i].demonstration.cells();
            let own = &cost[k * plane..(k + 1) * plane];
            normal_learned.push(path_cost(own, shape, cells));
            normal_handcrafted.push(path_cost(&handcrafted[i], shape, cells));
            if i < args.pictures {
                let drawn: Vec<(usize, usize)> = cells.iter().map(|c| (c.row, c.col)).collect();
                let (h, w) = (shape.height, shape.width);
                write_map_picture(
                    &out,
                    &format!("learned_{i:03}.png"),
                    own,
                    h,
                    w,
                    Some(&drawn),
                )?;
                let file = format!("handcrafted_{i:03}.png");
                write_map_picture(&out, &file, &handcrafted[i], h, w, Some(&drawn))?;
            }
            let Some(truth) = &set.truth[i] else { continue };
            with_truth += 1;
            let map = &data.maps[data.samples[i].map];
            let mut blocked_truth = vec![false; plane];
            for c in known_cells(truth) {
                blocked_truth[c] = truth.traversable[c] == 0;
                if truth.traversable[c] == 1 {
                    ground.traversable += 1;
                    if map[visibility_channel * plane + c] > 0.0 {
                        ground.seen += 1;
                        if map[variance_channel * plane + c] > baseline.variance_threshold_m2 {
                            ground.rough += 1;
                        }
                    }
                }
            }
            for path in collision_trajectories(shape, cells, &blocked_truth, &COLLISION_SHIFTS) {
                collide_learned.push(path_cost(own, shape, &path));
                collide_handcrafted.push(path_cost(&handcrafted[i], shape, &path));
            }
        }
        bar.inc(chunk.len() as u64);
    }
    let (best, best_nll) = pairs
        .iter()
        .zip(&pair_nll)
        .min_by(|a, b| a.1.total_cmp(b.1))
        .expect("cost pairs are listed");
    // Pass 2: the handcrafted map's MHD at the costs that explained the demonstrations best.
    let mut best_mhd = 0.0;
    for chunk in all.chunks(CHUNK) {
        best_mhd += solved_sums(chunk, &spec_of(chunk)?, &reward_of(chunk, *best))?.mhd;
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();

    let n = data.samples.len() as f64;
    let info: BackendInfo = backend.info();
    let summary = Summary {
        backend: info.backend,
        adapter: info.adapter,
        weights: args.weights.display().to_string(),
        shard,
        demonstrations: data.samples.len(),
        discount: args.discount,
        iterations: args.iterations,
        mhd_samples: args.samples,
        with_ground_truth: with_truth,
        collision_trajectories: collide_learned.len(),
        traversable_cells_seen: ground.share(ground.seen, ground.traversable),
        seen_traversable_cells_rough: ground.share(ground.rough, ground.seen),
        learned: CostMapScores {
            nll: learned.nll / n,
            mhd_m: learned.mhd / n,
            classification: classify_at_zero_false_positives(&normal_learned, &collide_learned),
        },
        handcrafted: BaselineScores {
            free_cost: best.0,
            obstacle_cost: best.1,
            scores: CostMapScores {
                nll: best_nll / n,
                mhd_m: best_mhd / n,
                classification: classify_at_zero_false_positives(
                    &normal_handcrafted,
                    &collide_handcrafted,
                ),
            },
            settings: baseline,
        },
    };
    out.write_json("summary.json", &summary)?;
    let dir = out.commit()?;
    println!("{}", serde_json::to_string(&summary)?);
    eprintln!("wrote {}", dir.display());
    Ok(())
}
