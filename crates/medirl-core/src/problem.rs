//! What one MDP call is asked to solve: a batch of maps, each with its own start, goal,
//! discount and (optionally) demonstration, checked once before any backend sees it.

use crate::grid::{Cell, GridShape, Move};
use serde::{Deserialize, Serialize};

/// Largest reward magnitude accepted. Values live in f32 on the GPU with −1e30 standing for
/// "unreachable", so `K·√2·|r|` must stay far below that for every K we accept.
pub const MAX_ABS_REWARD: f64 = 1e15;
/// Largest iteration count accepted (keeps `K·√2·MAX_ABS_REWARD` ≪ 1e30).
pub const MAX_ITERATIONS: usize = 1_000_000;

/// Why a problem or a reward map was rejected. Every variant names the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    #[error("grid is {height}×{width}: both sides must be at least 1")]
    EmptyGrid { height: usize, width: usize },
    #[error("grid of {cells} cells is too large (at most {max})")]
    GridTooLarge { cells: usize, max: usize },
    #[error("batch has no maps")]
    EmptyBatch,
    #[error("iterations = {0}: must be between 1 and {MAX_ITERATIONS}")]
    Iterations(usize),
    #[error("map {map}: {which} {cell} is off the {height}×{width} grid")]
    OffGrid {
        map: usize,
        which: &'static str,
        cell: Cell,
        height: usize,
        width: usize,
    },
    #[error("map {map}: start and goal are the same cell {cell}")]
    StartIsGoal { map: usize, cell: Cell },
    #[error("map {map}: discount {discount} must be in (0, 1]")]
    Discount { map: usize, discount: f64 },
    #[error("map {map}: {0}", .source)]
    Demonstration {
        map: usize,
        #[source]
        source: DemonstrationError,
    },
    #[error("reward has {got} values, expected {expected} ({maps} maps of {height}×{width})")]
    RewardLength {
        got: usize,
        expected: usize,
        maps: usize,
        height: usize,
        width: usize,
    },
    #[error("reward at map {map}, cell {cell} is {value}: rewards must be finite")]
    NonFiniteReward { map: usize, cell: Cell, value: f64 },
    #[error("reward at map {map}, cell {cell} is {value}: magnitude above {MAX_ABS_REWARD:e}")]
    RewardTooLarge { map: usize, cell: Cell, value: f64 },
}

/// Why a list of cells is not a demonstration of a given task.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemonstrationError {
    #[error("demonstration has {0} cells; it needs at least 2 (start and goal)")]
    TooShort(usize),
    #[error("demonstration cell {index} {cell} is off the {height}×{width} grid")]
    OffGrid {
        index: usize,
        cell: Cell,
        height: usize,
        width: usize,
    },
    #[error("demonstration cells {index} {from} and {next} {to} are not 8-adjacent", next = .index + 1)]
    NotAdjacent { index: usize, from: Cell, to: Cell },
    #[error("demonstration starts at {got}, but the start is {expected}")]
    WrongStart { got: Cell, expected: Cell },
    #[error("demonstration ends at {got}, but the goal is {expected}")]
    WrongEnd { got: Cell, expected: Cell },
    #[error(
        "demonstration reaches the goal at cell {index} before its end (the goal is absorbing)"
    )]
    GoalBeforeEnd { index: usize },
    #[error("demonstration has {moves} moves but only {iterations} iterations: the goal would be unreachable along it")]
    LongerThanHorizon { moves: usize, iterations: usize },
}

/// A demonstration as the canonical state-action sequence `(s_i, a_i)`, built from cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    cells: Vec<Cell>,
    moves: Vec<Move>,
}

impl Demonstration {
    /// Builds a demonstration from consecutive 8-adjacent cells inside `shape`.
    pub fn from_cells(shape: GridShape, cells: Vec<Cell>) -> Result<Self, DemonstrationError> {
        if cells.len() < 2 {
            return Err(DemonstrationError::TooShort(cells.len()));
        }
        for (index, &cell) in cells.iter().enumerate() {
            if !shape.contains(cell) {
                return Err(DemonstrationError::OffGrid {
                    index,
                    cell,
                    height: shape.height,
                    width: shape.width,
                });
            }
        }
        let moves = cells
            .windows(2)
            .enumerate()
            .map(|(index, pair)| {
                Move::between(pair[0], pair[1]).ok_or(DemonstrationError::NotAdjacent {
                    index,
                    from: pair[0],
                    to: pair[1],
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { cells, moves })
    }

    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// The moves `a_i`; move `i` is taken in `cells()[i]`.
    pub fn moves(&self) -> &[Move] {
        &self.moves
    }

    pub fn start(&self) -> Cell {
        self.cells[0]
    }

    pub fn end(&self) -> Cell {
        self.cells[self.cells.len() - 1]
    }
}

/// One map's task: where the agent starts, the absorbing goal, the discount γ.
#[derive(Clone, Debug, PartialEq)]
pub struct MapTask {
    pub start: Cell,
    pub goal: Cell,
    pub discount: f64,
    pub demonstration: Option<Demonstration>,
}

impl MapTask {
    pub fn new(start: Cell, goal: Cell, discount: f64) -> Self {
        Self {
            start,
            goal,
            discount,
            demonstration: None,
        }
    }

    /// A task whose start and goal are the demonstration's first and last cells.
    pub fn from_demonstration(demonstration: Demonstration, discount: f64) -> Self {
        Self {
            start: demonstration.start(),
            goal: demonstration.end(),
            discount,
            demonstration: Some(demonstration),
        }
    }
}

/// A validated batch of tasks over maps of one shape, solved with `iterations` sweeps.
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemSpec {
    shape: GridShape,
    tasks: Vec<MapTask>,
    iterations: usize,
}

/// Largest map accepted, so that every state index and buffer offset fits a u32 on the GPU.
pub const MAX_CELLS: usize = 1 << 26;

impl ProblemSpec {
    pub fn new(
        shape: GridShape,
        tasks: Vec<MapTask>,
        iterations: usize,
    ) -> Result<Self, ProblemError> {
        if shape.height == 0 || shape.width == 0 {
            return Err(ProblemError::EmptyGrid {
                height: shape.height,
                width: shape.width,
            });
        }
        if shape.cells() > MAX_CELLS {
            return Err(ProblemError::GridTooLarge {
                cells: shape.cells(),
                max: MAX_CELLS,
            });
        }
        if tasks.is_empty() {
            return Err(ProblemError::EmptyBatch);
        }
        if iterations == 0 || iterations > MAX_ITERATIONS {
            return Err(ProblemError::Iterations(iterations));
        }
        for (map, task) in tasks.iter().enumerate() {
            for (which, cell) in [("start", task.start), ("goal", task.goal)] {
                if !shape.contains(cell) {
                    return Err(ProblemError::OffGrid {
                        map,
                        which,
                        cell,
                        height: shape.height,
                        width: shape.width,
                    });
                }
            }
            if task.start == task.goal {
                return Err(ProblemError::StartIsGoal {
                    map,
                    cell: task.start,
                });
            }
            // Written as a negated range check so that NaN is rejected too.
            if !(task.discount > 0.0 && task.discount <= 1.0) {
                return Err(ProblemError::Discount {
                    map,
                    discount: task.discount,
                });
            }
            if let Some(demo) = &task.demonstration {
                check_demonstration(shape, task, demo, iterations)
                    .map_err(|source| ProblemError::Demonstration { map, source })?;
            }
        }
        Ok(Self {
            shape,
            tasks,
            iterations,
        })
    }

    pub fn shape(&self) -> GridShape {
        self.shape
    }

    pub fn tasks(&self) -> &[MapTask] {
        &self.tasks
    }

    pub fn iterations(&self) -> usize {
        self.iterations
    }

    pub fn maps(&self) -> usize {
        self.tasks.len()
    }

    /// Number of values in one `[map][row][col]` array over the whole batch.
    pub fn grid_len(&self) -> usize {
        self.maps() * self.shape.cells()
    }

    /// Whether every task carries a demonstration (needed for the loss and gradient).
    pub fn has_demonstrations(&self) -> bool {
        self.tasks.iter().all(|t| t.demonstration.is_some())
    }

    /// Checks a `[map][row][col]` reward array for this batch: length, finiteness, range.
    pub fn check_reward<T: Into<f64> + Copy>(&self, reward: &[T]) -> Result<(), ProblemError> {
        if reward.len() != self.grid_len() {
            return Err(ProblemError::RewardLength {
                got: reward.len(),
                expected: self.grid_len(),
                maps: self.maps(),
                height: self.shape.height,
                width: self.shape.width,
            });
        }
        let cells = self.shape.cells();
        for (i, &r) in reward.iter().enumerate() {
            let value: f64 = r.into();
            let locate = || (i / cells, self.shape.cell(i % cells));
            if !value.is_finite() {
                let (map, cell) = locate();
                return Err(ProblemError::NonFiniteReward { map, cell, value });
            }
            if value.abs() > MAX_ABS_REWARD {
                let (map, cell) = locate();
                return Err(ProblemError::RewardTooLarge { map, cell, value });
            }
        }
        Ok(())
    }
}

fn check_demonstration(
    shape: GridShape,
    task: &MapTask,
    demo: &Demonstration,
    iterations: usize,
) -> Result<(), DemonstrationError> {
    if let Some(index) = demo.cells().iter().position(|c| !shape.contains(*c)) {
        return Err(DemonstrationError::OffGrid {
            index,
            cell: demo.cells()[index],
            height: shape.height,
            width: shape.width,
        });
    }
    if demo.start() != task.start {
        return Err(DemonstrationError::WrongStart {
            got: demo.start(),
            expected: task.start,
        });
    }
    if demo.end() != task.goal {
        return Err(DemonstrationError::WrongEnd {
            got: demo.end(),
            expected: task.goal,
        });
    }
    let last = demo.cells().len() - 1;
    if let Some(index) = demo.cells()[..last].iter().position(|&c| c == task.goal) {
        return Err(DemonstrationError::GoalBeforeEnd { index });
    }
    if demo.moves().len() > iterations {
        return Err(DemonstrationError::LongerThanHorizon {
            moves: demo.moves().len(),
            iterations,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> GridShape {
        GridShape::new(3, 4)
    }

    #[test]
    fn demonstration_must_be_adjacent() {
        let err =
            Demonstration::from_cells(shape(), vec![Cell::new(0, 0), Cell::new(0, 2)]).unwrap_err();
        assert!(matches!(
            err,
            DemonstrationError::NotAdjacent { index: 0, .. }
        ));
        let err =
            Demonstration::from_cells(shape(), vec![Cell::new(0, 0), Cell::new(0, 0)]).unwrap_err();
        assert!(matches!(err, DemonstrationError::NotAdjacent { .. }));
        let err =
            Demonstration::from_cells(shape(), vec![Cell::new(0, 3), Cell::new(0, 4)]).unwrap_err();
        assert!(matches!(err, DemonstrationError::OffGrid { index: 1, .. }));
    }

    #[test]
    fn spec_rejects_bad_tasks() {
        let t = |s: (usize, usize), g: (usize, usize), d: f64| {
            MapTask::new(Cell::new(s.0, s.1), Cell::new(g.0, g.1), d)
        };
        let new = |task| ProblemSpec::new(shape(), vec![task], 10);
        assert!(matches!(
            new(t((0, 0), (3, 0), 0.9)),
            Err(ProblemError::OffGrid { which: "goal", .. })
        ));
        assert!(matches!(
            new(t((1, 1), (1, 1), 0.9)),
            Err(ProblemError::StartIsGoal { .. })
        ));
        assert!(matches!(
            new(t((0, 0), (1, 1), 0.0)),
            Err(ProblemError::Discount { .. })
        ));
        assert!(matches!(
            new(t((0, 0), (1, 1), f64::NAN)),
            Err(ProblemError::Discount { .. })
        ));
        assert!(new(t((0, 0), (1, 1), 1.0)).is_ok());
        assert!(matches!(
            ProblemSpec::new(shape(), vec![t((0, 0), (1, 1), 1.0)], 0),
            Err(ProblemError::Iterations(0))
        ));
    }

    #[test]
    fn spec_checks_demonstration_against_task() {
        let cells = vec![Cell::new(0, 0), Cell::new(1, 1), Cell::new(1, 2)];
        let demo = Demonstration::from_cells(shape(), cells).unwrap();
        let mut task = MapTask::from_demonstration(demo.clone(), 0.9);
        assert!(ProblemSpec::new(shape(), vec![task.clone()], 2).is_ok());
        assert!(matches!(
            ProblemSpec::new(shape(), vec![task.clone()], 1),
            Err(ProblemError::Demonstration {
                source: DemonstrationError::LongerThanHorizon { .. },
                ..
            })
        ));
        task.goal = Cell::new(2, 2);
        assert!(matches!(
            ProblemSpec::new(shape(), vec![task], 5),
            Err(ProblemError::Demonstration {
                source: DemonstrationError::WrongEnd { .. },
                ..
            })
        ));
        let looped = vec![
            Cell::new(0, 0),
            Cell::new(0, 1),
            Cell::new(0, 2),
            Cell::new(0, 1),
        ];
        let demo = Demonstration::from_cells(shape(), looped).unwrap();
        let task = MapTask::from_demonstration(demo, 0.9);
        assert!(matches!(
            ProblemSpec::new(shape(), vec![task], 5),
            Err(ProblemError::Demonstration {
                source: DemonstrationError::GoalBeforeEnd { index: 1 },
                ..
            })
        ));
    }

    #[test]
    fn reward_check_names_the_cell() {
        let spec = ProblemSpec::new(
            shape(),
            vec![MapTask::new(Cell::new(0, 0), Cell::new(2, 3), 1.0)],
            4,
        )
        .unwrap();
        let mut r = vec![0.0f32; 12];
        assert!(spec.check_reward(&r).is_ok());
        r[7] = f32::NAN;
        assert!(matches!(
            spec.check_reward(&r),
            Err(ProblemError::NonFiniteReward {
                map: 0,
                cell: Cell { row: 1, col: 3 },
                ..
            })
        ));
        r[7] = f32::NEG_INFINITY;
        assert!(spec.check_reward(&r).is_err());
        assert!(matches!(
            spec.check_reward(&r[..5]),
            Err(ProblemError::RewardLength { got: 5, .. })
        ));
    }
}
