//! The reproduction of the paper's Tables I–IV (`medirl reproduce`): `medirl evaluate`'s
//! reports of the three architectures on the calibrated and on the miscalibrated test
//! split, the data's learnability and how the run was made, rendered as the paper's tables
//! with its figures beside this run's ([`Reproduction::markdown`]) and as one small JSON
//! object ([`Reproduction::summary`]).

mod markdown;
#[cfg(test)]
mod tests;

pub use markdown::duration;

use super::obstacle_price::ObstaclePrice;
use super::reference::{ConstantReference, OracleReference};
use super::report::{CostMapScores, EvaluationReport, HandcraftedScores};
use serde::{Deserialize, Serialize};

/// The paper's three architectures, in its order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaperArchitecture {
    Standard,
    Pooling,
    MultiScale,
}

impl PaperArchitecture {
    pub const ALL: [Self; 3] = [Self::Standard, Self::Pooling, Self::MultiScale];

    /// The network preset that builds it (`network.preset` of `medirl train`'s config).
    pub fn preset(self) -> &'static str {
        match self {
            Self::Standard => "fcn",
            Self::Pooling => "pool-fcn",
            Self::MultiScale => "ms-fcn",
        }
    }

    /// Its name in the paper's tables.
    pub fn paper_name(self) -> &'static str {
        match self {
            Self::Standard => "Standard FCN",
            Self::Pooling => "Pooling FCN",
            Self::MultiScale => "MS FCN",
        }
    }

    /// Its figures in the paper's Tables I and II (calibrated data); the FNR is the share of
    /// demonstrations refused at FPR 0.
    pub fn paper(self) -> PaperFigures {
        match self {
            Self::Standard => PaperFigures::new(69.35, 0.221, 0.471),
            Self::Pooling => PaperFigures::new(69.73, 0.230, 1.000),
            Self::MultiScale => PaperFigures::new(65.39, 0.200, 0.206),
        }
    }
}

/// One cost map's figures in the paper: NLL and MHD (its Table I, or IV on miscalibrated
/// data), FNR at FPR 0 (Table II, or III). The paper does not state the MHD's unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperFigures {
    pub nll: f64,
    pub mhd: f64,
    pub fnr: f64,
}

impl PaperFigures {
    const fn new(nll: f64, mhd: f64, fnr: f64) -> Self {
        Self { nll, mhd, fnr }
    }
}

/// The handcrafted map ("Manual CF") in Tables I and II.
pub const PAPER_HANDCRAFTED: PaperFigures = PaperFigures::new(78.13, 0.284, 0.441);
/// Tables III and IV, one lidar's pitch 1° off: the paper reports only MS FCN ...
pub const PAPER_MISCALIBRATED_MS_FCN: PaperFigures = PaperFigures::new(69.35, 0.267, 0.525);
/// ... and the handcrafted map there.
pub const PAPER_MISCALIBRATED_HANDCRAFTED: PaperFigures = PaperFigures::new(89.40, 0.432, 0.971);

/// Why the reports do not make a reproduction.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReproductionError {
    #[error("the {0} evaluation holds no learned cost map")]
    NoLearned(&'static str),
    #[error("the evaluation of variant {0} holds no learned cost map")]
    NoLearnedVariant(String),
}

/// A model beyond the paper's three (`[train.variants.<name>]` of the reproduction file):
/// one of its architectures trained with other `[training]` keys, evaluated beside them.
#[derive(Clone, Debug, PartialEq)]
pub struct VariantReport {
    pub name: String,
    pub architecture: PaperArchitecture,
    /// Its `[training]` keys in words (`key = value, …`).
    pub overrides: String,
    pub report: EvaluationReport,
}

impl VariantReport {
    pub fn learned(&self) -> &CostMapScores {
        self.report
            .learned
            .as_ref()
            .expect("SplitEvaluations::with_variants checked every variant scores a network")
    }
}

/// `medirl evaluate`'s report of each architecture on one test split. The references in
/// them (best constant, handcrafted map, oracle) do not depend on the network, so the
/// three carry the same ones; the tables take the Standard FCN's.
#[derive(Clone, Debug, PartialEq)]
pub struct SplitEvaluations {
    fcn: EvaluationReport,
    pool_fcn: EvaluationReport,
    ms_fcn: EvaluationReport,
    variants: Vec<VariantReport>,
}

impl SplitEvaluations {
    /// The three reports, in [`PaperArchitecture::ALL`] order; each must score a network.
    pub fn new(reports: [EvaluationReport; 3]) -> Result<Self, ReproductionError> {
        for (report, a) in reports.iter().zip(PaperArchitecture::ALL) {
            if report.learned.is_none() {
                return Err(ReproductionError::NoLearned(a.preset()));
            }
        }
        let [fcn, pool_fcn, ms_fcn] = reports;
        Ok(Self {
            fcn,
            pool_fcn,
            ms_fcn,
            variants: Vec::new(),
        })
    }

    /// With the variants' reports of the same split beside the architectures'; each must
    /// score a network.
    pub fn with_variants(
        mut self,
        variants: Vec<VariantReport>,
    ) -> Result<Self, ReproductionError> {
        if let Some(v) = variants.iter().find(|v| v.report.learned.is_none()) {
            return Err(ReproductionError::NoLearnedVariant(v.name.clone()));
        }
        self.variants = variants;
        Ok(self)
    }

    pub fn variants(&self) -> &[VariantReport] {
        &self.variants
    }

    pub fn report(&self, a: PaperArchitecture) -> &EvaluationReport {
        match a {
            PaperArchitecture::Standard => &self.fcn,
            PaperArchitecture::Pooling => &self.pool_fcn,
            PaperArchitecture::MultiScale => &self.ms_fcn,
        }
    }

    pub fn learned(&self, a: PaperArchitecture) -> &CostMapScores {
        self.report(a)
            .learned
            .as_ref()
            .expect("SplitEvaluations::new checked every report scores a network")
    }

    /// The best constant, handcrafted map, oracle and the split's counts.
    pub fn references(&self) -> &EvaluationReport {
        &self.fcn
    }

    pub fn handcrafted(&self) -> Option<&HandcraftedScores> {
        self.fcn.handcrafted.as_ref()
    }

    /// Whether the three evaluations found the same references (they should: the same
    /// shard, MDP and searches).
    pub fn references_agree(&self) -> bool {
        let key = |r: &EvaluationReport| {
            (
                r.best_constant.clone(),
                r.handcrafted.clone(),
                r.oracle.clone(),
                r.oracle_capped.clone(),
                r.collision_trajectories,
            )
        };
        key(&self.pool_fcn) == key(&self.fcn)
            && key(&self.ms_fcn) == key(&self.fcn)
            && self
                .variants
                .iter()
                .all(|v| key(&v.report) == key(&self.fcn))
    }
}

/// The test split's learnability as `medirl dataset inspect --json` prints it under
/// `learnability` (medirl-data's `Learnability`): the figures the report shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DataFigures {
    pub samples: usize,
    pub discount: f64,
    pub iterations: usize,
    pub best_constant: ConstantReference,
    pub oracle: Option<OracleReference>,
    pub oracle_margin: Option<f64>,
    pub demo_cells_seen: Option<f64>,
    pub not_traversable_share_seen: Option<f64>,
    pub seen_in_world_cells: usize,
    pub channel_auc: Vec<ChannelFigure>,
    pub collision_trajectories: Option<usize>,
    /// How dear the demonstrations say an obstacle is (absent from older inspections).
    #[serde(default)]
    pub obstacle_price: Option<ObstaclePrice>,
}

/// One input channel's AUC for non-traversable against traversable seen cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChannelFigure {
    pub channel: String,
    pub auc: Option<f64>,
}

/// Where the run was made.
#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    /// The processor's model name (`/proc/cpuinfo`).
    pub cpu: String,
    pub threads: usize,
}

/// One trained network, as `medirl train`'s summary says.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingRun {
    pub preset: String,
    pub epochs: usize,
    pub steps: u64,
    pub train_demonstrations: usize,
    pub backend: String,
    pub adapter: String,
}

/// One stage of the run: its command and how long it took.
#[derive(Clone, Debug, PartialEq)]
pub struct StageRecord {
    pub name: String,
    pub command: String,
    pub wall_s: f64,
}

/// A row of pictures: a caption and `(label, path relative to the report)` pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct PictureRow {
    pub caption: String,
    pub pictures: Vec<(String, String)>,
}

/// Everything the report shows.
#[derive(Clone, Debug, PartialEq)]
pub struct Reproduction {
    /// The command that made it.
    pub command: String,
    /// What differs in the miscalibrated world, in words.
    pub miscalibration: String,
    pub machine: Machine,
    pub calibrated: SplitEvaluations,
    pub miscalibrated: SplitEvaluations,
    /// In [`PaperArchitecture::ALL`] order.
    pub training: Vec<TrainingRun>,
    /// Of the calibrated test split.
    pub learnability: Option<DataFigures>,
    pub stages: Vec<StageRecord>,
    /// The sample grid of `medirl dataset inspect`, relative to the report.
    pub inspect_picture: Option<String>,
    pub pictures: Vec<PictureRow>,
}

/// `summary.json`: per split and map the paper's figures and the ground-truth ones.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub calibrated: SplitSummary,
    pub miscalibrated: SplitSummary,
    /// Of the calibrated Standard FCN's evaluation.
    pub backend: String,
    pub adapter: String,
    /// Every stage's wall time, summed.
    pub wall_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SplitSummary {
    pub fcn: MapSummary,
    #[serde(rename = "pool-fcn")]
    pub pool_fcn: MapSummary,
    #[serde(rename = "ms-fcn")]
    pub ms_fcn: MapSummary,
    pub handcrafted: Option<MapSummary>,
    pub best_constant: ConstantSummary,
    /// The hidden cost at its best affine fit (no MHD); absent without ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<MapSummary>,
    /// The same with its obstacles capped at the price the demonstrations determine
    /// (`obstacle_price`); absent without ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_capped: Option<MapSummary>,
    /// The variants beyond the paper's architectures, each under its name.
    #[serde(flatten)]
    pub variants: std::collections::BTreeMap<String, MapSummary>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConstantSummary {
    pub cost: f64,
    pub nll: f64,
    /// Every path scores alike: 1.0 and 0.5 wherever there are collision trajectories.
    pub fnr: Option<f64>,
    pub trajectory_auc: Option<f64>,
}

/// One cost map's figures; null where the data cannot give them (no ground truth, no
/// collision trajectories).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapSummary {
    pub nll: f64,
    pub mhd_m: Option<f64>,
    /// The share of demonstrations refused at the threshold no collision trajectory
    /// passes (FPR 0, the paper's operating point; ties refused).
    pub fnr: Option<f64>,
    /// The same with up to 5 % of the collision trajectories passing.
    pub fnr_at_fpr5: Option<f64>,
    /// ROC AUC of collision against demonstration scores.
    pub trajectory_auc: Option<f64>,
    /// Share of the collision trajectories at or below the dearest demonstration (the
    /// classification read with the collisions as positives; not the paper's FNR).
    pub collision_miss_rate: Option<f64>,
    pub collision_trajectories: usize,
    /// The oracle capped at the determined price: that price.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle_price: Option<f64>,
    pub auc_not_traversable: Option<f64>,
    pub rank_correlation: Option<f64>,
    /// Learned maps: NLL minus the best constant's, and the share of the oracle's margin.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nll_minus_constant: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub share_of_oracle_margin: Option<f64>,
    /// The handcrafted map: its two costs as fitted to the demonstrations.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub free_cost: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle_cost: Option<f64>,
}

impl MapSummary {
    fn of(scores: &CostMapScores, collision_trajectories: usize) -> Self {
        Self {
            nll: scores.nll,
            mhd_m: scores.mhd_m,
            fnr: scores.trajectories.fnr,
            fnr_at_fpr5: scores.trajectories.fnr_at_fpr5,
            trajectory_auc: scores.trajectories.trajectory_auc,
            collision_miss_rate: scores.trajectories.collision_miss_rate,
            collision_trajectories,
            obstacle_price: None,
            auc_not_traversable: scores.auc_not_traversable,
            rank_correlation: scores.rank_correlation,
            nll_minus_constant: None,
            share_of_oracle_margin: None,
            free_cost: None,
            obstacle_cost: None,
        }
    }

    fn learned(report: &EvaluationReport, scores: &CostMapScores) -> Self {
        Self {
            nll_minus_constant: report.learned_nll_minus_constant,
            share_of_oracle_margin: report.learned_share_of_oracle_margin,
            ..Self::of(scores, report.collision_trajectories)
        }
    }
}

impl SplitSummary {
    fn of(split: &SplitEvaluations) -> Self {
        let learned = |a: PaperArchitecture| MapSummary::learned(split.report(a), split.learned(a));
        let references = split.references();
        Self {
            fcn: learned(PaperArchitecture::Standard),
            pool_fcn: learned(PaperArchitecture::Pooling),
            ms_fcn: learned(PaperArchitecture::MultiScale),
            handcrafted: split.handcrafted().map(|h| MapSummary {
                free_cost: Some(h.free_cost),
                obstacle_cost: Some(h.obstacle_cost),
                ..MapSummary::of(&h.scores, references.collision_trajectories)
            }),
            best_constant: ConstantSummary {
                cost: references.best_constant.cost,
                nll: references.best_constant.nll,
                fnr: references.best_constant.trajectories.fnr,
                trajectory_auc: references.best_constant.trajectories.trajectory_auc,
            },
            oracle: references.oracle.as_ref().map(|o| MapSummary {
                nll_minus_constant: Some(o.scores.nll - references.best_constant.nll),
                share_of_oracle_margin: Some(1.0),
                ..MapSummary::of(&o.scores, references.collision_trajectories)
            }),
            variants: split
                .variants()
                .iter()
                .map(|v| (v.name.clone(), MapSummary::learned(&v.report, v.learned())))
                .collect(),
            oracle_capped: references.oracle_capped.as_ref().map(|o| MapSummary {
                nll_minus_constant: Some(o.scores.nll - references.best_constant.nll),
                obstacle_price: o.price,
                ..MapSummary::of(&o.scores, references.collision_trajectories)
            }),
        }
    }
}

impl Reproduction {
    /// Every stage's wall time, summed (seconds).
    pub fn wall_s(&self) -> f64 {
        self.stages.iter().map(|s| s.wall_s).sum()
    }

    pub fn summary(&self) -> Summary {
        let first = self.calibrated.references();
        Summary {
            calibrated: SplitSummary::of(&self.calibrated),
            miscalibrated: SplitSummary::of(&self.miscalibrated),
            backend: first.backend.clone(),
            adapter: first.adapter.clone(),
            wall_s: self.wall_s(),
        }
    }

    /// `report.md`: the paper's tables with its figures beside this run's.
    pub fn markdown(&self) -> String {
        markdown::render(self)
    }
}
