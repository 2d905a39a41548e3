//! The paper's evaluation of cost maps on held-out demonstrations, as one library call
//! returning a typed report: the learned map (when a network is given), the best constant
//! cost, the handcrafted baseline and, with ground truth, the oracle and the ground-truth
//! figures.
//!
//! Per cost map ([`CostMapScores`]): the demonstrations' mean NLL; the Modified Hausdorff
//! Distance between each demonstration and paths sampled from the map's policy; the
//! paper's trajectory classification — the demonstrations (the positives: traversable)
//! against artificial collision trajectories (the negatives: the demonstration shifted by
//! [`COLLISION_SHIFTS`] cells along rows and along columns, and the straight line to its
//! goal, wherever the ground truth says they enter a non-traversable cell), scored by the
//! mean cost along them ([`path_cost`]) — as the share of demonstrations refused when no
//! collision trajectory passes (FNR at FPR 0) or up to 5 % pass, and the ROC AUC of the two
//! scores ([`TrajectoryFigures`]); and, beyond the paper, the AUC of the cost for
//! non-traversable against traversable cells among the seen in-world cells, and the mean
//! per-sample Spearman rank correlation with the hidden cost over the in-world cells.
//!
//! Every learned figure stands beside its references: the best constant cost, the
//! handcrafted map, and with ground truth the oracle at its fitted price and capped at the
//! obstacle price the demonstrations determine ([`super::obstacle_price`]).

use super::obstacle_price::{capped_cost, obstacle_price, ObstaclePrice};
use super::reference::{
    best_constant_cost, handcrafted_costs, oracle, relative_hidden_cost, ConstantReference,
    HandcraftedReference, HeldOut, OracleReference, ReferenceError, SearchOptions,
};
use crate::backend::{score_demonstrations, solve, BackendError, BackendInfo};
use crate::baseline::{costs, BaselineError, Handcrafted};
use crate::grid::{Cell, GridShape};
use crate::metrics::{
    area_under_curve, collision_trajectories, mean_sampled_mhd, path_cost, rank_correlation,
    TrajectoryFigures,
};
use crate::nn::model::input_planes;
use crate::nn::weights::Standardisation;
use crate::nn::{LayerBackend, Network, NnError, Shape4};
use crate::problem::{MapTask, ProblemError, ProblemSpec};
use crate::train::dataset::select_planes;
use crate::train::{Dataset, TrainingBackend};
use serde::{Deserialize, Serialize};

/// Traversability of a cell outside the world (inside: 0 or 1), as the shards store it.
pub const UNKNOWN_TRAVERSABILITY: u8 = 255;
pub use crate::metrics::{COLLISION_SHIFTS, TOLERATED_FALSE_POSITIVE_RATE};

/// One sample's ground truth: per cell `[row][col]`, traversability (0, 1 or
/// [`UNKNOWN_TRAVERSABILITY`]) and the hidden cost (non-finite outside the world).
#[derive(Clone, Copy, Debug)]
pub struct TruthView<'a> {
    pub traversable: &'a [u8],
    pub hidden_cost: &'a [f32],
}

impl TruthView<'_> {
    /// Whether cell `i` is inside the world (its hidden cost known).
    pub fn known(&self, i: usize) -> bool {
        self.traversable[i] != UNKNOWN_TRAVERSABILITY && self.hidden_cost[i].is_finite()
    }
}

/// What is evaluated: raw (unstandardised) features, one map per sample or shared.
pub struct EvaluationData<'a> {
    pub dataset: &'a Dataset,
    pub channel_names: &'a [String],
    pub cell_size_m: f64,
    /// Per sample (same order as `dataset.samples`), when the data carry it.
    pub truth: Vec<Option<TruthView<'a>>>,
}

/// How the evaluation runs.
#[derive(Clone, Debug, Serialize)]
pub struct EvaluationOptions {
    /// γ and K of the MDP the demonstrations are scored under (as in training); K is also
    /// the longest sampled path.
    pub discount: f64,
    pub iterations: usize,
    /// Paths sampled per demonstration for the MHD (the paper's 10); 0 skips the MHD.
    pub mhd_samples: usize,
    pub seed: u64,
    /// Maps solved together.
    pub chunk: usize,
    /// The handcrafted baseline's rule, or None to leave it out (it needs
    /// `height_variance` and `visibility` channels).
    pub handcrafted: Option<Handcrafted>,
    /// Fit the oracle (the hidden cost's best affine fit), when every sample has ground truth.
    pub oracle: bool,
    pub search: SearchOptions,
    /// Cost maps of this many samples come back as pictures.
    pub pictures: usize,
    /// The reference fits of an earlier evaluation of the same split (another network's):
    /// each is checked by one NLL evaluation instead of found again by its search.
    #[serde(skip)]
    pub references: Option<FittedReferences>,
}

/// The best constant cost, the handcrafted map's two costs and the oracle's fit as an
/// evaluation of a split found them, with what they were fitted under. They depend on the
/// split's demonstrations, the MDP and the handcrafted rule, not on the network: the
/// evaluations of several networks on one split can share them (`medirl evaluate
/// --references`), which saves the ~170 NLL evaluations of the three searches.
#[derive(Clone, Debug, PartialEq)]
pub struct FittedReferences {
    pub constant: ConstantReference,
    pub handcrafted: Option<HandcraftedReference>,
    pub oracle: Option<OracleReference>,
    pub demonstrations: usize,
    pub collision_trajectories: usize,
    pub discount: f64,
    pub iterations: usize,
    /// The rule the handcrafted costs were fitted for.
    pub rule: Option<Handcrafted>,
}

impl FittedReferences {
    /// The references `report` holds.
    pub fn of(report: &EvaluationReport) -> Self {
        let c = &report.best_constant;
        Self {
            constant: ConstantReference {
                cost: c.cost,
                nll: c.nll,
                evaluations: c.evaluations,
                at_bound: c.at_bound,
            },
            handcrafted: report.handcrafted.as_ref().map(|h| HandcraftedReference {
                nll: h.scores.nll,
                free_cost: h.free_cost,
                obstacle_cost: h.obstacle_cost,
                evaluations: h.search_evaluations,
                // Not reported; a shared fit is the search's result either way.
                converged: true,
            }),
            oracle: report.oracle.as_ref().map(|o| OracleReference {
                nll: o.scores.nll,
                a: o.a,
                s: o.s,
                evaluations: o.evaluations,
                converged: o.converged,
            }),
            demonstrations: report.demonstrations,
            collision_trajectories: report.collision_trajectories,
            discount: report.discount,
            iterations: report.iterations,
            rule: report.handcrafted.as_ref().map(|h| h.settings.clone()),
        }
    }
}

/// A shared reference's NLL as fitted against the NLL this evaluation computes at the same
/// costs. The same split under the same MDP gives the same mean to rounding (f32 sums of
/// another backend or chunking differ by ~1e-6 relative); one demonstration more, fewer or
/// different moves a mean over tens of demonstrations of ~40 nats by far more than 1e-4.
fn check_shared(what: &str, fitted: f64, here: f64) -> Result<(), EvaluationError> {
    if (fitted - here).abs() <= 1e-4 * fitted.abs().max(1.0) {
        Ok(())
    } else {
        Err(EvaluationError::References(format!(
            "{what}: NLL {fitted} where it was fitted, {here} on this split"
        )))
    }
}

impl Default for EvaluationOptions {
    fn default() -> Self {
        Self {
            discount: 0.99,
            iterations: 150,
            mhd_samples: 10,
            seed: 1,
            chunk: 8,
            handcrafted: Some(Handcrafted::default()),
            oracle: true,
            search: SearchOptions::default(),
            pictures: 0,
            references: None,
        }
    }
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvaluationError {
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error(transparent)]
    Problem(#[from] ProblemError),
    #[error(transparent)]
    Network(#[from] NnError),
    #[error("handcrafted baseline: {0}")]
    Baseline(#[from] BaselineError),
    #[error("the handcrafted baseline needs a {name:?} channel; the data have {channels:?}")]
    MissingChannel {
        name: &'static str,
        channels: Vec<String>,
    },
    #[error("{0}")]
    Data(String),
    /// Shared references (`EvaluationOptions::references`) that another split, MDP or rule
    /// gave.
    #[error("the references were fitted to other data: {0}")]
    References(String),
}

/// The scores of one cost map.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CostMapScores {
    /// Mean undiscounted NLL of the demonstrations (nats).
    pub nll: f64,
    /// Mean over demonstrations of the mean MHD to the sampled paths (metres); null when
    /// no paths were sampled.
    pub mhd_m: Option<f64>,
    /// The trajectory classification (`fnr`, `fnr_at_fpr5`, `trajectory_auc`,
    /// `collision_miss_rate` and the two operating points); null without ground truth or
    /// collision trajectories.
    #[serde(flatten)]
    pub trajectories: TrajectoryFigures,
    /// AUC of the cost for non-traversable (positive) against traversable cells, pooled
    /// over the seen in-world cells of every sample with ground truth; 0.5 is chance.
    pub auc_not_traversable: Option<f64>,
    /// Mean over samples with ground truth of the Spearman rank correlation between the
    /// cost and the hidden cost on the in-world cells.
    pub rank_correlation: Option<f64>,
    /// Mean cost on the in-world cells the ground truth calls traversable, and on those it
    /// calls not traversable.
    pub mean_cost_traversable: Option<f64>,
    pub mean_cost_not_traversable: Option<f64>,
}

/// The best constant cost: the reference every learned NLL is set beside.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstantScores {
    pub cost: f64,
    pub nll: f64,
    pub mhd_m: Option<f64>,
    /// Its trajectory classification: every path scores alike, so every demonstration is
    /// refused (FNR 1) and the AUC is 0.5; the floor a learned map must clear.
    #[serde(flatten, default)]
    pub trajectories: TrajectoryFigures,
    /// NLL evaluations of the 1-D search.
    pub evaluations: usize,
    /// The best cost lies at an end of the searched bracket.
    pub at_bound: bool,
}

/// The handcrafted map: its NLL and MHD at the two costs that explain the demonstrations
/// best (a 2-D search), its classification, AUC and rank correlation from its blocked
/// mask (they depend only on which cells are blocked while obstacle > free).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandcraftedScores {
    pub free_cost: f64,
    pub obstacle_cost: f64,
    pub search_evaluations: usize,
    #[serde(flatten)]
    pub scores: CostMapScores,
    pub settings: Handcrafted,
}

/// The hidden cost at its best affine fit `a + s·(H − min H)`: its NLL and, scored like
/// every other map, its classification, AUC and rank correlation (what a map that priced
/// every cell as the drivers do would reach on these figures; no MHD is sampled for it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleScores {
    #[serde(flatten)]
    pub scores: CostMapScores,
    pub a: f64,
    pub s: f64,
    pub evaluations: usize,
    pub converged: bool,
    /// `(best-constant NLL − oracle NLL) / best-constant NLL`: how much the drivers' own
    /// cost explains beyond distance.
    pub margin: f64,
}

/// The oracle with every known non-traversable cell capped at the obstacle price the
/// held-out demonstrations determine (the cheapest cap from which a dearer one explains
/// them no better): what a map that knows every cell reaches when it prices obstacles as
/// high as these demonstrations ask and no higher.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CappedOracleScores {
    /// The cap, in the oracle's fitted units; None when only the uncapped oracle explains
    /// the demonstrations best (then these are the oracle's own figures).
    pub price: Option<f64>,
    #[serde(flatten)]
    pub scores: CostMapScores,
    /// The whole ladder of caps.
    pub ladder: ObstaclePrice,
}

/// Figures of the data's ground truth, independent of any cost map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthFigures {
    /// In-world cells of the samples with ground truth, and how many a scan saw.
    pub in_world_cells: usize,
    pub in_world_cells_seen: usize,
    /// Of the seen in-world cells, the share that is not traversable.
    pub not_traversable_share_seen: Option<f64>,
    /// Of the traversable cells, the share with a return: the rest the handcrafted map
    /// blocks as unseen.
    pub traversable_cells_seen: Option<f64>,
    /// Of those seen, the share whose height variance passes the baseline's threshold:
    /// drivable cells it takes for obstacles (before inflation).
    pub seen_traversable_cells_rough: Option<f64>,
}

/// Everything one evaluation measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationReport {
    pub backend: String,
    pub adapter: String,
    pub demonstrations: usize,
    /// Samples carrying ground truth (for the classification and the ground-truth figures).
    pub with_ground_truth: usize,
    pub discount: f64,
    pub iterations: usize,
    pub mhd_samples: usize,
    pub collision_trajectories: usize,
    pub learned: Option<CostMapScores>,
    pub best_constant: ConstantScores,
    /// `learned.nll − best_constant.nll`: negative when the learned map explains the
    /// demonstrations better than distance alone.
    pub learned_nll_minus_constant: Option<f64>,
    /// `(best-constant NLL − learned NLL) / (best-constant NLL − oracle NLL)`: the share
    /// of the oracle's margin the learned map achieves (1: as good as the drivers' cost).
    pub learned_share_of_oracle_margin: Option<f64>,
    pub handcrafted: Option<HandcraftedScores>,
    /// Null unless every sample carries ground truth.
    pub oracle: Option<OracleScores>,
    /// The oracle capped at the determined obstacle price; null without an oracle or
    /// without obstacle cells.
    #[serde(default)]
    pub oracle_capped: Option<CappedOracleScores>,
    pub ground_truth: Option<GroundTruthFigures>,
}

/// A cost map to draw, with its demonstration.
#[derive(Clone, Debug)]
pub struct Picture {
    /// File name, e.g. `learned_000.png`.
    pub name: String,
    /// The held-out sample (its index in the split).
    pub sample: usize,
    pub map: PictureMap,
    pub cost: Vec<f32>,
    pub demonstration: Vec<(usize, usize)>,
}

/// Which map a [`Picture`] shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PictureMap {
    Learned,
    /// At the fitted costs its NLL and MHD are scored with.
    Handcrafted {
        free_cost: f64,
        obstacle_cost: f64,
    },
}

/// The report and the pictures.
pub struct Evaluation {
    pub report: EvaluationReport,
    pub pictures: Vec<Picture>,
}

/// A network and the standardisation its inputs had in training.
pub struct Learned<'a, B: LayerBackend> {
    pub network: &'a mut Network<B>,
    pub standardisation: Option<&'a Standardisation>,
}

/// Which stage of the evaluation is running, and how far it is.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    pub stage: &'static str,
    pub done: usize,
    pub total: usize,
}

/// The costs the classification and the ground-truth figures look at, gathered per map.
#[derive(Default)]
struct Tally {
    demonstrations: Vec<f32>,
    collisions: Vec<f32>,
    not_traversable: Vec<f32>,
    traversable: Vec<f32>,
    correlation_sum: f64,
    correlation_count: usize,
    mean_on: (f64, usize),
    mean_off: (f64, usize),
}

impl Tally {
    fn add(&mut self, cost: &[f32], shape: GridShape, map: &MapTruth) {
        let Some(truth) = &map.truth else { return };
        let demonstration = &map.demonstration;
        self.demonstrations
            .push(path_cost(cost, shape, demonstration));
        for path in &map.collisions {
            self.collisions.push(path_cost(cost, shape, path));
        }
        let known: Vec<usize> = (0..shape.cells()).filter(|&i| truth.known(i)).collect();
        for &i in &known {
            let c = f64::from(cost[i]);
            if truth.traversable[i] == 1 {
                self.mean_on.0 += c;
                self.mean_on.1 += 1;
            } else {
                self.mean_off.0 += c;
                self.mean_off.1 += 1;
            }
            if map.seen[i] {
                if truth.traversable[i] == 1 {
                    self.traversable.push(cost[i]);
                } else {
                    self.not_traversable.push(cost[i]);
                }
            }
        }
        let pick = |v: &[f32]| known.iter().map(|&i| v[i]).collect::<Vec<f32>>();
        if let Some(r) = rank_correlation(&pick(cost), &pick(truth.hidden_cost)) {
            self.correlation_sum += r;
            self.correlation_count += 1;
        }
    }

    fn scores(&self, nll: f64, mhd_m: Option<f64>) -> CostMapScores {
        let mean = |(sum, n): (f64, usize)| (n > 0).then(|| sum / n as f64);
        CostMapScores {
            nll,
            mhd_m,
            trajectories: TrajectoryFigures::of(&self.demonstrations, &self.collisions),
            auc_not_traversable: area_under_curve(&self.not_traversable, &self.traversable),
            rank_correlation: (self.correlation_count > 0)
                .then(|| self.correlation_sum / self.correlation_count as f64),
            mean_cost_traversable: mean(self.mean_on),
            mean_cost_not_traversable: mean(self.mean_off),
        }
    }
}

/// Per sample: its demonstration, ground truth, seen cells and collision trajectories.
struct MapTruth<'a> {
    demonstration: Vec<Cell>,
    truth: Option<TruthView<'a>>,
    seen: Vec<bool>,
    collisions: Vec<Vec<Cell>>,
}

/// Evaluates `learned` (when given) and the references on `data`.
pub fn evaluate<B: TrainingBackend>(
    backend: &B,
    mut learned: Option<Learned<'_, B>>,
    data: &EvaluationData<'_>,
    options: &EvaluationOptions,
    mut progress: impl FnMut(Progress),
) -> Result<Evaluation, EvaluationError> {
    let set = data.dataset;
    let shape = set.shape;
    let plane = shape.cells();
    set.check()
        .map_err(|e| EvaluationError::Data(e.to_string()))?;
    if set.samples.is_empty() {
        return Err(ReferenceError::Empty.into());
    }
    if data.truth.len() != set.samples.len() {
        return Err(EvaluationError::Data(format!(
            "{} ground truths for {} samples",
            data.truth.len(),
            set.samples.len()
        )));
    }
    if data.channel_names.len() != set.channels {
        return Err(EvaluationError::Data(format!(
            "{} channel names for {} channels",
            data.channel_names.len(),
            set.channels
        )));
    }
    for (i, t) in data.truth.iter().enumerate() {
        if let Some(t) = t {
            if t.traversable.len() != plane || t.hidden_cost.len() != plane {
                return Err(EvaluationError::Data(format!(
                    "ground truth of sample {i} has {} / {} cells, expected {plane}",
                    t.traversable.len(),
                    t.hidden_cost.len()
                )));
            }
        }
    }
    // The planes the network reads: those its weights were trained on when they name them
    // (a network may read some of the data's channels; the handcrafted map needs others).
    let mut planes = Vec::new();
    if let Some(l) = &learned {
        planes = input_planes(l.standardisation, data.channel_names).map_err(|m| {
            EvaluationError::Data(format!(
                "the network was trained on channel {m:?}; the data have {:?}",
                data.channel_names
            ))
        })?;
        let expected = l.network.architecture().input_channels;
        if expected != planes.len() {
            return Err(EvaluationError::Data(format!(
                "the data have {} feature channels, the network expects {expected}",
                planes.len()
            )));
        }
    }
    let channel = |name: &'static str| {
        data.channel_names
            .iter()
            .position(|c| c == name)
            .ok_or_else(|| EvaluationError::MissingChannel {
                name,
                channels: data.channel_names.to_vec(),
            })
    };
    let visibility = data.channel_names.iter().position(|c| c == "visibility");
    let feature = |i: usize, c: usize| &set.maps[set.samples[i].map][c * plane..(c + 1) * plane];

    // The handcrafted map's blocked cells per sample.
    let blocked: Option<Vec<Vec<bool>>> = match &options.handcrafted {
        Some(rule) => {
            rule.check()?;
            let (variance, visibility) = (channel("height_variance")?, channel("visibility")?);
            Some(
                (0..set.samples.len())
                    .map(|i| {
                        rule.blocked(
                            shape,
                            feature(i, variance),
                            feature(i, visibility),
                            data.cell_size_m,
                        )
                    })
                    .collect::<Result<_, _>>()?,
            )
        }
        None => None,
    };
    let maps: Vec<MapTruth> = (0..set.samples.len())
        .map(|i| {
            let demonstration = set.samples[i].demonstration.cells().to_vec();
            let truth = data.truth[i];
            let seen = match visibility {
                Some(v) => feature(i, v).iter().map(|&x| x > 0.0).collect(),
                None => vec![true; plane],
            };
            let collisions = match &truth {
                Some(t) => {
                    let blocked: Vec<bool> = (0..plane)
                        .map(|c| t.known(c) && t.traversable[c] == 0)
                        .collect();
                    collision_trajectories(shape, &demonstration, &blocked, &COLLISION_SHIFTS)
                }
                None => Vec::new(),
            };
            MapTruth {
                demonstration,
                truth,
                seen,
                collisions,
            }
        })
        .collect();
    let with_truth = maps.iter().filter(|m| m.truth.is_some()).count();

    let all: Vec<usize> = (0..set.samples.len()).collect();
    let chunks: Vec<&[usize]> = all.chunks(options.chunk.max(1)).collect();
    let spec_of = |chunk: &[usize]| {
        let tasks = chunk
            .iter()
            .map(|&i| {
                MapTask::from_demonstration(set.samples[i].demonstration.clone(), options.discount)
            })
            .collect();
        ProblemSpec::new(shape, tasks, options.iterations)
    };
    // NLL and MHD sums of a chunk under a cost map (one solve gives both).
    let nll_and_mhd = |chunk: &[usize], cost: &[f32]| -> Result<(f64, f64), EvaluationError> {
        let spec = spec_of(chunk)?;
        let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
        if options.mhd_samples == 0 {
            let scores = score_demonstrations(backend, &spec, &reward)?;
            return Ok((scores.iter().map(|s| s.nll).sum(), 0.0));
        }
        let solution = solve(backend, &spec, &reward)?;
        let scores = solution
            .demonstration
            .ok_or(BackendError::NoDemonstration("evaluation"))?
            .scores;
        let mut mhd = 0.0;
        for (k, &i) in chunk.iter().enumerate() {
            mhd += mean_sampled_mhd(
                shape,
                &solution.policy[k * plane * 8..(k + 1) * plane * 8],
                &maps[i].demonstration,
                options.iterations,
                options.mhd_samples,
                data.cell_size_m,
                options.seed.wrapping_add(i as u64),
            );
        }
        Ok((scores.iter().map(|s| s.nll).sum(), mhd))
    };
    let n = set.samples.len() as f64;
    let mhd_of = |sum: f64| (options.mhd_samples > 0).then_some(sum / n);
    let mut pictures = Vec::new();
    let drawn = |i: usize| {
        maps[i]
            .demonstration
            .iter()
            .map(|c| (c.row, c.col))
            .collect()
    };

    // The learned map.
    let learned_scores = match &mut learned {
        Some(l) => {
            let (mut nll, mut mhd, mut tally) = (0.0, 0.0, Tally::default());
            for (k, chunk) in chunks.iter().enumerate() {
                progress(Progress {
                    stage: "learned cost",
                    done: k,
                    total: chunks.len(),
                });
                let mut features: Vec<f32> = chunk
                    .iter()
                    .flat_map(|&i| {
                        select_planes(&set.maps[set.samples[i].map], set.channels, plane, &planes)
                    })
                    .collect();
                let channels = planes.len();
                if let Some(s) = l.standardisation {
                    if s.mean.len() != channels || s.std.len() != channels {
                        return Err(EvaluationError::Data(format!(
                            "the standardisation has {} channels, the data {channels}",
                            s.mean.len(),
                        )));
                    }
                    s.apply(&mut features, plane);
                }
                let input = backend.tensor(
                    Shape4::new(chunk.len(), channels, shape.height, shape.width),
                    &features,
                )?;
                let cost = backend.to_host(&l.network.cost(backend, input)?)?;
                let (a, b) = nll_and_mhd(chunk, &cost)?;
                nll += a;
                mhd += b;
                for (k, &i) in chunk.iter().enumerate() {
                    let own = &cost[k * plane..(k + 1) * plane];
                    tally.add(own, shape, &maps[i]);
                    if i < options.pictures {
                        pictures.push(Picture {
                            name: format!("learned_{i:03}.png"),
                            sample: i,
                            map: PictureMap::Learned,
                            cost: own.to_vec(),
                            demonstration: drawn(i),
                        });
                    }
                }
            }
            Some(tally.scores(nll / n, mhd_of(mhd)))
        }
        None => None,
    };

    // The best constant cost.
    progress(Progress {
        stage: "best constant cost",
        done: 0,
        total: 1,
    });
    let held_out = HeldOut::new(
        shape,
        set.samples
            .iter()
            .map(|s| s.demonstration.clone())
            .collect(),
        options.discount,
        options.iterations,
        options.chunk,
    )?;
    let shared = options.references.as_ref();
    if let Some(r) = shared {
        let here = (
            set.samples.len(),
            maps.iter().map(|m| m.collisions.len()).sum::<usize>(),
            options.discount,
            options.iterations,
        );
        let there = (
            r.demonstrations,
            r.collision_trajectories,
            r.discount,
            r.iterations,
        );
        if here != there {
            return Err(EvaluationError::References(format!(
                "(demonstrations, collision trajectories, γ, K) {there:?}, here {here:?}"
            )));
        }
    }
    let constant: ConstantReference = match shared {
        Some(r) => {
            let c = r.constant.cost as f32;
            let cells = plane;
            let nll =
                held_out.mean_nll(backend, |_, out| out.extend(std::iter::repeat_n(c, cells)))?;
            check_shared("best constant", r.constant.nll, nll)?;
            ConstantReference { nll, ..r.constant }
        }
        None => best_constant_cost(backend, &held_out, &options.search)?,
    };
    // Every path costs the same under a constant: each demonstration ties the cheapest
    // collision trajectory and is refused.
    let constant_trajectories = {
        let cost = vec![constant.cost as f32; plane];
        let mut tally = Tally::default();
        for map in &maps {
            tally.add(&cost, shape, map);
        }
        TrajectoryFigures::of(&tally.demonstrations, &tally.collisions)
    };
    let constant_mhd = if options.mhd_samples > 0 {
        let cost = vec![constant.cost as f32; options.chunk.max(1) * plane];
        let mut sum = 0.0;
        for chunk in &chunks {
            sum += nll_and_mhd(chunk, &cost[..chunk.len() * plane])?.1;
        }
        mhd_of(sum)
    } else {
        None
    };

    // The handcrafted map.
    let handcrafted = match (&options.handcrafted, &blocked) {
        (Some(rule), Some(blocked)) => {
            progress(Progress {
                stage: "handcrafted costs",
                done: 0,
                total: 1,
            });
            let fit = match shared {
                Some(r) => {
                    let Some(fit) = r.handcrafted.filter(|_| r.rule.as_ref() == Some(rule)) else {
                        return Err(EvaluationError::References(
                            "no handcrafted fit for this rule".into(),
                        ));
                    };
                    let (free, obstacle) = (fit.free_cost as f32, fit.obstacle_cost as f32);
                    let nll = held_out.mean_nll(backend, |i, out| {
                        out.extend(costs(&blocked[i], free, obstacle))
                    })?;
                    check_shared("handcrafted map", fit.nll, nll)?;
                    HandcraftedReference { nll, ..fit }
                }
                None => {
                    handcrafted_costs(backend, &held_out, blocked, constant.cost, &options.search)?
                }
            };
            let (free, obstacle) = (fit.free_cost as f32, fit.obstacle_cost as f32);
            let mut mhd = 0.0;
            let mut tally = Tally::default();
            for chunk in &chunks {
                let cost: Vec<f32> = chunk
                    .iter()
                    .flat_map(|&i| costs(&blocked[i], free, obstacle))
                    .collect();
                if options.mhd_samples > 0 {
                    mhd += nll_and_mhd(chunk, &cost)?.1;
                }
                for &i in chunk.iter() {
                    // At the rule's own costs: only which cells are blocked matters here.
                    let own = costs(&blocked[i], rule.free_cost, rule.obstacle_cost);
                    tally.add(&own, shape, &maps[i]);
                    if i < options.pictures {
                        // Drawn at the fitted costs its NLL and MHD are scored with.
                        pictures.push(Picture {
                            name: format!("handcrafted_{i:03}.png"),
                            sample: i,
                            map: PictureMap::Handcrafted {
                                free_cost: fit.free_cost,
                                obstacle_cost: fit.obstacle_cost,
                            },
                            cost: costs(&blocked[i], free, obstacle),
                            demonstration: drawn(i),
                        });
                    }
                }
            }
            Some(HandcraftedScores {
                free_cost: fit.free_cost,
                obstacle_cost: fit.obstacle_cost,
                search_evaluations: fit.evaluations,
                scores: tally.scores(fit.nll, mhd_of(mhd)),
                settings: rule.clone(),
            })
        }
        _ => None,
    };

    // The oracle, and the oracle at the obstacle price the demonstrations determine.
    let mut oracle_capped = None;
    let oracle_scores = if options.oracle && with_truth == maps.len() {
        progress(Progress {
            stage: "oracle",
            done: 0,
            total: 1,
        });
        let hidden: Vec<Vec<f32>> = maps
            .iter()
            .map(|m| {
                let t = m.truth.expect("every sample has ground truth");
                (0..plane)
                    .map(|i| {
                        if t.known(i) {
                            t.hidden_cost[i]
                        } else {
                            f32::NAN
                        }
                    })
                    .collect()
            })
            .collect();
        let fit = match shared {
            Some(r) => {
                let Some(fit) = r.oracle else {
                    return Err(EvaluationError::References("no oracle fit".into()));
                };
                let nll = held_out.mean_nll(backend, |i, out| {
                    // A sample with no finite cell costs NaN: a NaN NLL the check refuses.
                    let h = &hidden[i];
                    let relative = relative_hidden_cost(h).unwrap_or_else(|| h.clone());
                    out.extend(fit.cost(&relative))
                })?;
                check_shared("oracle", fit.nll, nll)?;
                OracleReference { nll, ..fit }
            }
            None => oracle(backend, &held_out, &hidden, constant.cost, &options.search)?,
        };
        let mut tally = Tally::default();
        // The fit above has checked that every sample has a finite cell.
        let relative: Vec<Vec<f32>> = hidden
            .iter()
            .map(|h| relative_hidden_cost(h).unwrap_or_else(|| h.clone()))
            .collect();
        for (r, map) in relative.iter().zip(&maps) {
            let cost: Vec<f32> = fit.cost(r).collect();
            tally.add(&cost, shape, map);
        }
        // The same cost with its obstacles capped at the price the demonstrations
        // determine.
        progress(Progress {
            stage: "oracle, obstacle price",
            done: 0,
            total: 1,
        });
        let obstacle = |i: usize, c: usize| {
            let t = maps[i].truth.expect("every sample has ground truth");
            t.known(c) && t.traversable[c] == 0
        };
        let demonstrations: Vec<&[Cell]> =
            maps.iter().map(|m| m.demonstration.as_slice()).collect();
        let collisions: Vec<Vec<Vec<Cell>>> = maps.iter().map(|m| m.collisions.clone()).collect();
        let ladder = obstacle_price(
            backend,
            &held_out,
            &hidden,
            &fit,
            obstacle,
            &demonstrations,
            &collisions,
        )?;
        oracle_capped = match ladder {
            Some(ladder) => {
                let price = ladder.determined_price;
                let mut capped = Tally::default();
                let costs: Vec<Vec<f32>> = relative
                    .iter()
                    .enumerate()
                    .map(|(i, r)| capped_cost(&fit, r, |c| obstacle(i, c), price))
                    .collect();
                for (cost, map) in costs.iter().zip(&maps) {
                    capped.add(cost, shape, map);
                }
                let nll = match price {
                    Some(p) => ladder
                        .caps
                        .iter()
                        .find(|c| c.price == p)
                        .map_or(fit.nll, |c| c.nll),
                    None => fit.nll,
                };
                Some(CappedOracleScores {
                    price,
                    scores: capped.scores(nll, None),
                    ladder,
                })
            }
            None => None,
        };
        Some(OracleScores {
            scores: tally.scores(fit.nll, None),
            a: fit.a,
            s: fit.s,
            evaluations: fit.evaluations,
            converged: fit.converged,
            // Demonstrations a constant explains exactly (NLL 0) leave no margin, where the
            // ratio would be 0 / 0.
            margin: if constant.nll > 0.0 {
                (constant.nll - fit.nll) / constant.nll
            } else {
                0.0
            },
        })
    } else {
        None
    };

    // Ground-truth figures.
    let ground_truth = (with_truth > 0).then(|| {
        let (mut in_world, mut seen, mut seen_blocked) = (0, 0, 0);
        let (mut traversable, mut traversable_seen, mut rough) = (0, 0, 0);
        let variance = data
            .channel_names
            .iter()
            .position(|c| c == "height_variance");
        let threshold = options
            .handcrafted
            .as_ref()
            .map(|h| h.variance_threshold_m2);
        for (i, m) in maps.iter().enumerate() {
            let Some(t) = &m.truth else { continue };
            for c in (0..plane).filter(|&c| t.known(c)) {
                in_world += 1;
                let drivable = t.traversable[c] == 1;
                traversable += usize::from(drivable);
                if m.seen[c] {
                    seen += 1;
                    seen_blocked += usize::from(!drivable);
                    if drivable {
                        traversable_seen += 1;
                        if let (Some(v), Some(th)) = (variance, threshold) {
                            rough += usize::from(feature(i, v)[c] > th);
                        }
                    }
                }
            }
        }
        let share = |part: usize, whole: usize| (whole > 0).then(|| part as f64 / whole as f64);
        GroundTruthFigures {
            in_world_cells: in_world,
            in_world_cells_seen: seen,
            not_traversable_share_seen: share(seen_blocked, seen),
            traversable_cells_seen: share(traversable_seen, traversable),
            seen_traversable_cells_rough: threshold.and_then(|_| share(rough, traversable_seen)),
        }
    });

    let info: BackendInfo = crate::backend::Backend::info(backend);
    let learned_nll = learned_scores.as_ref().map(|s| s.nll);
    let report = EvaluationReport {
        backend: info.backend,
        adapter: info.adapter,
        demonstrations: set.samples.len(),
        with_ground_truth: with_truth,
        discount: options.discount,
        iterations: options.iterations,
        mhd_samples: options.mhd_samples,
        collision_trajectories: maps.iter().map(|m| m.collisions.len()).sum(),
        learned_nll_minus_constant: learned_nll.map(|l| l - constant.nll),
        learned_share_of_oracle_margin: match (learned_nll, &oracle_scores) {
            (Some(l), Some(o)) if constant.nll > o.scores.nll => {
                Some((constant.nll - l) / (constant.nll - o.scores.nll))
            }
            _ => None,
        },
        learned: learned_scores,
        best_constant: ConstantScores {
            cost: constant.cost,
            nll: constant.nll,
            mhd_m: constant_mhd,
            trajectories: constant_trajectories,
            evaluations: constant.evaluations,
            at_bound: constant.at_bound,
        },
        handcrafted,
        oracle: oracle_scores,
        oracle_capped,
        ground_truth,
    };
    Ok(Evaluation { report, pictures })
}
