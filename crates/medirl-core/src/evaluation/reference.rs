//! Reference cost maps a learned cost must beat, each fitted to the held-out
//! demonstrations by a proper search of their mean NLL:
//!
//! - [`best_constant_cost`]: one cost for every cell, what a planner that sees nothing
//!   but distance achieves. A 1-D search over `ln c`.
//! - [`oracle`]: the ground truth's hidden cost `H` at its best affine fit
//!   `c = a + s·(H − min H)`, `min H` the sample's lowest hidden cost, so that `a` is the
//!   cost of the cheapest cell and `s` the drivers' scale (their Boltzmann temperature,
//!   which the data do not carry). A 2-D search over `(ln a, ln s)`; `s → 0` is the
//!   constant cost `a`.
//! - [`handcrafted_costs`]: the handcrafted map's two costs, `free` off and `obstacle` on
//!   its blocked cells. A 2-D search over `(ln free, ln obstacle)`, unconstrained, so a
//!   map whose "obstacles" the drivers cross shows up as `obstacle < free`.
//!
//! Costs are searched on a log scale because the NLL's sensitivity scales with the cost
//! (a step's log-probability is a difference of soft values in units of cost). The NLL is
//! the undiscounted `−Σ log π(a_i|s_i)` of the canonical MDP (`MDP.md`), averaged over the
//! demonstrations. Every function here is generic over [`Backend`].

use super::search::{minimise_1d, minimise_2d};
use crate::backend::{score_demonstrations, Backend, BackendError};
use crate::grid::GridShape;
use crate::problem::{Demonstration, MapTask, ProblemError, ProblemSpec};
use serde::{Deserialize, Serialize};

/// Why a reference could not be fitted.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error(transparent)]
    Problem(#[from] ProblemError),
    #[error("no held-out demonstrations to fit a reference to")]
    Empty,
    #[error("{what} has {got} maps for {expected} demonstrations")]
    Count {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("{what} of demonstration {index} has {got} cells, expected {expected}")]
    Length {
        what: &'static str,
        index: usize,
        got: usize,
        expected: usize,
    },
    #[error("hidden cost of demonstration {0} has no finite cell")]
    NoHiddenCost(usize),
}

/// Held-out demonstrations, batched into MDP problems of at most `chunk` maps so that
/// memory does not grow with the split.
#[derive(Clone, Debug)]
pub struct HeldOut {
    shape: GridShape,
    chunks: Vec<ProblemSpec>,
    demonstrations: usize,
}

impl HeldOut {
    /// Each demonstration as its own map's task (start and goal its ends) under `discount`
    /// and `iterations` sweeps.
    pub fn new(
        shape: GridShape,
        demonstrations: Vec<Demonstration>,
        discount: f64,
        iterations: usize,
        chunk: usize,
    ) -> Result<Self, ReferenceError> {
        if demonstrations.is_empty() {
            return Err(ReferenceError::Empty);
        }
        let count = demonstrations.len();
        let tasks: Vec<MapTask> = demonstrations
            .into_iter()
            .map(|d| MapTask::from_demonstration(d, discount))
            .collect();
        let chunks = tasks
            .chunks(chunk.max(1))
            .map(|t| ProblemSpec::new(shape, t.to_vec(), iterations))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            shape,
            chunks,
            demonstrations: count,
        })
    }

    pub fn shape(&self) -> GridShape {
        self.shape
    }

    pub fn demonstrations(&self) -> usize {
        self.demonstrations
    }

    /// Mean NLL of the demonstrations when demonstration `i` is scored under the cost map
    /// `cost_of(i)` (`[row][col]`, reward = −cost).
    pub fn mean_nll<B: Backend>(
        &self,
        backend: &B,
        mut cost_of: impl FnMut(usize, &mut Vec<f32>),
    ) -> Result<f64, ReferenceError> {
        let mut total = 0.0;
        let mut index = 0;
        let mut reward = Vec::new();
        for spec in &self.chunks {
            reward.clear();
            for _ in 0..spec.maps() {
                let before = reward.len();
                cost_of(index, &mut reward);
                if reward.len() - before != self.shape.cells() {
                    return Err(ReferenceError::Length {
                        what: "cost map",
                        index,
                        got: reward.len() - before,
                        expected: self.shape.cells(),
                    });
                }
                index += 1;
            }
            for r in &mut reward {
                *r = -*r;
            }
            total += score_demonstrations(backend, spec, &reward)?
                .iter()
                .map(|s| s.nll)
                .sum::<f64>();
        }
        Ok(total / self.demonstrations as f64)
    }
}

/// How far and how finely the references are searched.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SearchOptions {
    /// The constant cost's bracket; also bounds `a`, `s`, `free` and `obstacle`.
    pub lowest_cost: f64,
    pub highest_cost: f64,
    /// Log-spaced evaluations of the constant cost before Brent's refinement.
    pub scan_points: usize,
    /// The minimiser is known to within this in `ln cost` (1e-3: 0.1 % of the cost; at a
    /// minimum the NLL changes only to second order in it).
    pub log_tolerance: f64,
    /// The 2-D searches stop when the simplex's vertices lie within this of the best in
    /// each log-cost (1e-2: 1 % of each cost) and their values agree to within
    /// `relative_nll_tolerance` of the best NLL.
    pub log_tolerance_2d: f64,
    pub relative_nll_tolerance: f64,
    /// Evaluation budget of each 2-D search.
    pub max_evaluations_2d: usize,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            lowest_cost: 1e-2,
            highest_cost: 1e2,
            scan_points: 7,
            log_tolerance: 1e-3,
            log_tolerance_2d: 1e-2,
            relative_nll_tolerance: 1e-5,
            max_evaluations_2d: 120,
        }
    }
}

/// The best constant cost and its NLL.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstantReference {
    pub cost: f64,
    /// Mean held-out NLL (nats).
    pub nll: f64,
    /// NLL evaluations (one soft value iteration over the split each).
    pub evaluations: usize,
    /// The best cost lies at an end of the bracket: widen it.
    pub at_bound: bool,
}

/// The ground truth at its best affine fit `a + s·(H − min H)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleReference {
    pub nll: f64,
    /// The cost of each sample's cheapest cell.
    pub a: f64,
    /// Cost per unit of hidden cost above the cheapest.
    pub s: f64,
    pub evaluations: usize,
    pub converged: bool,
}

impl OracleReference {
    /// The fitted cost `a + s·v` of each cell of `relative` (a sample's `H − min H`,
    /// [`relative_hidden_cost`]).
    pub fn cost<'a>(&self, relative: &'a [f32]) -> impl Iterator<Item = f32> + 'a {
        let (a, s) = (self.a as f32, self.s as f32);
        relative.iter().map(move |&v| a + s * v)
    }
}

/// The handcrafted map at its best two costs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HandcraftedReference {
    pub nll: f64,
    pub free_cost: f64,
    pub obstacle_cost: f64,
    pub evaluations: usize,
    pub converged: bool,
}

/// The constant cost with the lowest mean NLL in `[lowest_cost, highest_cost]`.
pub fn best_constant_cost<B: Backend>(
    backend: &B,
    held_out: &HeldOut,
    options: &SearchOptions,
) -> Result<ConstantReference, ReferenceError> {
    let cells = held_out.shape.cells();
    let m = minimise_1d(
        |log_c| {
            let c = log_c.exp() as f32;
            held_out.mean_nll(backend, |_, out| out.extend(std::iter::repeat_n(c, cells)))
        },
        options.lowest_cost.ln(),
        options.highest_cost.ln(),
        options.scan_points.max(3),
        options.log_tolerance,
    )?;
    Ok(ConstantReference {
        cost: m.x.exp(),
        nll: m.value,
        evaluations: m.evaluations,
        at_bound: m.at_bound,
    })
}

/// [`best_constant_cost`] of a split's demonstrations (a validation split, say) under
/// `discount` and `iterations`, scored in chunks of 16 maps.
pub fn best_constant_of_split<B: Backend>(
    backend: &B,
    split: &crate::train::Dataset,
    discount: f64,
    iterations: usize,
    options: &SearchOptions,
) -> Result<ConstantReference, ReferenceError> {
    let demonstrations = split
        .samples
        .iter()
        .map(|s| s.demonstration.clone())
        .collect();
    let held_out = HeldOut::new(split.shape, demonstrations, discount, iterations, 16)?;
    best_constant_cost(backend, &held_out, options)
}

/// `H − min H` over a sample's finite cells, cells outside the world (non-finite) taking
/// the highest: what [`oracle`] scales. None when no cell is finite.
pub fn relative_hidden_cost(hidden: &[f32]) -> Option<Vec<f32>> {
    let finite = hidden.iter().copied().filter(|c| c.is_finite());
    let low = finite.clone().fold(f32::INFINITY, f32::min);
    let high = finite.fold(f32::NEG_INFINITY, f32::max);
    low.is_finite().then(|| {
        hidden
            .iter()
            .map(|&c| if c.is_finite() { c - low } else { high - low })
            .collect()
    })
}

/// `relative` (a sample's `H − min H`, as [`oracle`] scales it) with every cell where
/// `obstacle` holds re-priced at the median over the cells where `free` holds: the oracle
/// with obstacles priced like a typical traversable cell. Unchanged when no cell is free.
pub fn obstacles_at_median(
    relative: &[f32],
    obstacle: impl Fn(usize) -> bool,
    free: impl Fn(usize) -> bool,
) -> Vec<f32> {
    let mut out = relative.to_vec();
    let mut values: Vec<f32> = (0..relative.len())
        .filter(|&i| free(i))
        .map(|i| relative[i])
        .collect();
    if values.is_empty() {
        return out;
    }
    let mid = values.len() / 2;
    let median = *values.select_nth_unstable_by(mid, f32::total_cmp).1;
    for (i, v) in out.iter_mut().enumerate() {
        if obstacle(i) {
            *v = median;
        }
    }
    out
}

/// Mean NLL of the oracle at its own fit (`fit.a + fit.s·(H − min H)`) with each sample's
/// obstacles priced like its typical traversable cell ([`obstacles_at_median`]):
/// `obstacle(i, c)` and `free(i, c)` say which cells of sample `i` are which. Its excess
/// over `fit.nll` is what the demonstrations say about obstacles beyond "not on the path"
/// (`dataset inspect`'s `obstacle_ablation`, `sim check-drivers`' obstacle margin).
pub fn obstacle_ablated_nll<B: Backend>(
    backend: &B,
    held_out: &HeldOut,
    hidden: &[Vec<f32>],
    fit: &OracleReference,
    obstacle: impl Fn(usize, usize) -> bool,
    free: impl Fn(usize, usize) -> bool,
) -> Result<f64, ReferenceError> {
    held_out.mean_nll(backend, |i, out| {
        let h = &hidden[i];
        // `oracle` has already checked that every sample has a finite cell.
        let relative = relative_hidden_cost(h).unwrap_or_else(|| h.clone());
        let ablated = obstacles_at_median(&relative, |c| obstacle(i, c), |c| free(i, c));
        out.extend(fit.cost(&ablated));
    })
}

/// Clamps a log-cost into the searched bracket; the distance outside is returned so the
/// objective can push the simplex back.
fn clamp_log(x: f64, options: &SearchOptions) -> (f64, f64) {
    let (lo, hi) = (options.lowest_cost.ln(), options.highest_cost.ln());
    let c = x.clamp(lo, hi);
    (c, (x - c).abs())
}

/// A 2-D search over `(ln p, ln q)` from `start` with the objective `nll(p, q)`, kept
/// inside the bracket by clamping (plus a penalty growing with the distance outside, so
/// the simplex walks back). Returns the best clamped point, its NLL, the evaluations and
/// whether the simplex converged.
fn search_pair<E>(
    mut nll: impl FnMut(f64, f64) -> Result<f64, E>,
    start: [f64; 2],
    options: &SearchOptions,
) -> Result<([f64; 2], f64, usize, bool), E> {
    let mut seen: Vec<([f64; 2], f64)> = Vec::new();
    let m = minimise_2d(
        |p| {
            let ((u, du), (v, dv)) = (clamp_log(p[0], options), clamp_log(p[1], options));
            let value = nll(u.exp(), v.exp())?;
            seen.push(([u, v], value));
            Ok(value + (1.0 + value.abs()) * (du + dv))
        },
        [
            clamp_log(start[0].ln(), options).0,
            clamp_log(start[1].ln(), options).0,
        ],
        // Steps of a factor of 4 in each cost.
        4f64.ln(),
        options.log_tolerance_2d,
        options.relative_nll_tolerance,
        options.max_evaluations_2d,
    )?;
    let clamped = [clamp_log(m.x[0], options).0, clamp_log(m.x[1], options).0];
    let value = seen
        .iter()
        .find(|(p, _)| *p == clamped)
        .map_or(m.value, |(_, v)| *v);
    Ok((
        [clamped[0].exp(), clamped[1].exp()],
        value,
        m.evaluations,
        m.converged,
    ))
}

/// The hidden cost's best affine fit; `hidden[i]` is demonstration `i`'s hidden cost
/// (`[row][col]`, non-finite outside the world). The search starts at `a = start_cost`
/// (the best constant's, so the fit starts near the constant) and `s = start_cost / 4`.
pub fn oracle<B: Backend>(
    backend: &B,
    held_out: &HeldOut,
    hidden: &[Vec<f32>],
    start_cost: f64,
    options: &SearchOptions,
) -> Result<OracleReference, ReferenceError> {
    if hidden.len() != held_out.demonstrations {
        return Err(ReferenceError::Count {
            what: "hidden cost",
            got: hidden.len(),
            expected: held_out.demonstrations,
        });
    }
    let relative = hidden
        .iter()
        .enumerate()
        .map(|(i, h)| {
            if h.len() != held_out.shape.cells() {
                return Err(ReferenceError::Length {
                    what: "hidden cost",
                    index: i,
                    got: h.len(),
                    expected: held_out.shape.cells(),
                });
            }
            relative_hidden_cost(h).ok_or(ReferenceError::NoHiddenCost(i))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let nll_at = |a: f64, s: f64| {
        let (a, s) = (a as f32, s as f32);
        held_out.mean_nll(backend, |i, out| {
            out.extend(relative[i].iter().map(|&h| a + s * h))
        })
    };
    let (x, nll, evaluations, converged) =
        search_pair(nll_at, [start_cost, start_cost / 4.0], options)?;
    // The search runs in ln s, so it never reaches s = 0, the constant cost the family
    // holds: a hidden cost that explains nothing beyond distance gets s = 0, not a fit
    // worse than the constant.
    let at_constant = nll_at(start_cost, 0.0)?;
    let (nll, a, s) = if at_constant < nll {
        (at_constant, start_cost, 0.0)
    } else {
        (nll, x[0], x[1])
    };
    Ok(OracleReference {
        nll,
        a,
        s,
        evaluations: evaluations + 1,
        converged,
    })
}

/// The handcrafted map's best `free` and `obstacle` costs; `blocked[i]` is demonstration
/// `i`'s blocked-cell mask (`[row][col]`). The search starts at `free = start_cost` and
/// `obstacle = 4·start_cost`.
pub fn handcrafted_costs<B: Backend>(
    backend: &B,
    held_out: &HeldOut,
    blocked: &[Vec<bool>],
    start_cost: f64,
    options: &SearchOptions,
) -> Result<HandcraftedReference, ReferenceError> {
    if blocked.len() != held_out.demonstrations {
        return Err(ReferenceError::Count {
            what: "blocked mask",
            got: blocked.len(),
            expected: held_out.demonstrations,
        });
    }
    if let Some((i, b)) = blocked
        .iter()
        .enumerate()
        .find(|(_, b)| b.len() != held_out.shape.cells())
    {
        return Err(ReferenceError::Length {
            what: "blocked mask",
            index: i,
            got: b.len(),
            expected: held_out.shape.cells(),
        });
    }
    let score = |free: f32, obstacle: f32| {
        held_out.mean_nll(backend, |i, out| {
            out.extend(blocked[i].iter().map(|&b| if b { obstacle } else { free }))
        })
    };
    let (x, nll, evaluations, converged) = search_pair(
        |free, obstacle| score(free as f32, obstacle as f32),
        [start_cost, 4.0 * start_cost],
        options,
    )?;
    Ok(HandcraftedReference {
        nll,
        free_cost: x[0],
        obstacle_cost: x[1],
        evaluations,
        converged,
    })
}
