//! The cheapest 8-connected path on a cost map, with the MDP's accounting
//! (docs/mdp.md): the move `a` out of cell `s` costs `len(a) · cost(s)` (1 or √2 times the
//! cost of the cell being left), so a path pays for every cell but its goal. Dijkstra's
//! algorithm over the grid with a binary heap: exact, as every move costs at least 0.
//!
//! Cells of infinite or NaN cost are walls: a path may not leave them, so it never
//! passes through one (the goal, which is never left, must still be finite).

use crate::grid::{Cell, GridShape, Move, MOVE_COUNT, MOVE_DELTAS, MOVE_LENGTHS};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use thiserror::Error;

/// The optimal path and its cost.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedPath {
    /// From the start to the goal, consecutive cells 8-adjacent; `[start]` when they are one.
    pub cells: Vec<Cell>,
    /// `Σ len(a) · cost(s)` over the path's moves.
    pub cost: f64,
}

/// Why no path was planned.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    #[error("the cost map holds {values} values, a {height} × {width} grid needs {cells}", cells = height * width)]
    Size {
        values: usize,
        height: usize,
        width: usize,
    },
    #[error("{which} {cell} is outside the {height} × {width} grid")]
    OutsideGrid {
        which: &'static str,
        cell: Cell,
        height: usize,
        width: usize,
    },
    #[error(
        "{which} {cell} has cost {value}, not a finite number: no path can end or start there"
    )]
    Impassable {
        which: &'static str,
        cell: Cell,
        value: f64,
    },
    #[error("cell {cell} has cost {value}; costs must be ≥ 0 (or +inf/NaN for walls)")]
    NegativeCost { cell: Cell, value: f64 },
    #[error("no path of finite cost from {start} to {goal}: walls (infinite or NaN costs) separate them")]
    Unreachable { start: Cell, goal: Cell },
}

/// Checks the map and the ends; the costs as f64, walls as `+inf`.
fn checked_costs<T: Copy + Into<f64>>(
    shape: GridShape,
    cost: &[T],
    start: Cell,
    goal: Cell,
) -> Result<Vec<f64>, PlanError> {
    if cost.len() != shape.cells() {
        return Err(PlanError::Size {
            values: cost.len(),
            height: shape.height,
            width: shape.width,
        });
    }
    for (which, cell) in [("start", start), ("goal", goal)] {
        if !shape.contains(cell) {
            return Err(PlanError::OutsideGrid {
                which,
                cell,
                height: shape.height,
                width: shape.width,
            });
        }
        let value = cost[shape.state(cell)].into();
        if !value.is_finite() {
            return Err(PlanError::Impassable { which, cell, value });
        }
    }
    cost.iter()
        .enumerate()
        .map(|(s, &v)| {
            let v: f64 = v.into();
            if v < 0.0 {
                Err(PlanError::NegativeCost {
                    cell: shape.cell(s),
                    value: v,
                })
            } else if v.is_nan() {
                Ok(f64::INFINITY)
            } else {
                // −0 would order after every positive cost in the heap's bit order.
                Ok(v.abs())
            }
        })
        .collect()
}

/// The cheapest path from `start` to `goal` on `cost` (`[row][col]`, `shape.cells()`
/// values), moves costing `len(a) · cost(s)`. Of several optimal paths it returns one.
pub fn plan<T: Copy + Into<f64>>(
    shape: GridShape,
    cost: &[T],
    start: Cell,
    goal: Cell,
) -> Result<PlannedPath, PlanError> {
    let cost = checked_costs(shape, cost, start, goal)?;
    let (from, to) = (shape.state(start), shape.state(goal));
    let (height, width) = (shape.height as isize, shape.width as isize);
    let mut best = vec![f64::INFINITY; shape.cells()];
    let mut settled = vec![false; shape.cells()];
    // The state each one was reached from on its best path so far.
    let mut came_from = vec![usize::MAX; shape.cells()];
    // Costs are ≥ 0, where an f64's bits order as the number: the heap compares integers.
    let mut heap = BinaryHeap::with_capacity(4 * (shape.height + shape.width));
    best[from] = 0.0;
    heap.push(Reverse((0f64.to_bits(), from)));
    while let Some(Reverse((_, state))) = heap.pop() {
        // A stale entry: the state was settled through a cheaper one pushed later.
        if std::mem::replace(&mut settled[state], true) {
            continue;
        }
        if state == to {
            break;
        }
        let here = cost[state];
        if here.is_infinite() {
            continue;
        }
        let so_far = best[state];
        let (row, col) = (
            (state / shape.width) as isize,
            (state % shape.width) as isize,
        );
        for k in 0..MOVE_COUNT {
            let (r, c) = (row + MOVE_DELTAS[k].0, col + MOVE_DELTAS[k].1);
            if r < 0 || c < 0 || r >= height || c >= width {
                continue;
            }
            let next = (r * width + c) as usize;
            let through = so_far + MOVE_LENGTHS[k] * here;
            if through < best[next] {
                best[next] = through;
                came_from[next] = state;
                heap.push(Reverse((through.to_bits(), next)));
            }
        }
    }
    if best[to].is_infinite() {
        return Err(PlanError::Unreachable { start, goal });
    }
    let mut cells = vec![goal];
    let mut state = to;
    while state != from {
        state = came_from[state];
        cells.push(shape.cell(state));
    }
    cells.reverse();
    Ok(PlannedPath {
        cells,
        cost: best[to],
    })
}

/// The cost of walking `cells` on `cost` with the planner's accounting; `None` when two
/// consecutive cells are not 8-adjacent.
pub fn path_cost<T: Copy + Into<f64>>(shape: GridShape, cost: &[T], cells: &[Cell]) -> Option<f64> {
    cells.windows(2).try_fold(0.0, |sum, pair| {
        let mv = Move::between(pair[0], pair[1])?;
        Some(sum + mv.length() * cost[shape.state(pair[0])].into())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The cheapest cost over every simple path from `start` to `goal` (depth first).
    fn brute_force(shape: GridShape, cost: &[f64], start: Cell, goal: Cell) -> f64 {
        fn walk(
            shape: GridShape,
            cost: &[f64],
            at: Cell,
            goal: Cell,
            so_far: f64,
            visited: &mut [bool],
            best: &mut f64,
        ) {
            if at == goal {
                *best = best.min(so_far);
                return;
            }
            let here = cost[shape.state(at)];
            if !here.is_finite() || so_far >= *best {
                return;
            }
            for mv in Move::ALL {
                if let Some(next) = shape.step(at, mv) {
                    let s = shape.state(next);
                    if !visited[s] {
                        visited[s] = true;
                        let through = so_far + mv.length() * here;
                        walk(shape, cost, next, goal, through, visited, best);
                        visited[s] = false;
                    }
                }
            }
        }
        let mut visited = vec![false; shape.cells()];
        visited[shape.state(start)] = true;
        let mut best = f64::INFINITY;
        walk(shape, cost, start, goal, 0.0, &mut visited, &mut best);
        best
    }

    fn random_map(rng: &mut ChaCha8Rng, shape: GridShape, walls: f64) -> Vec<f64> {
        (0..shape.cells())
            .map(|_| {
                if rng.random_bool(walls) {
                    f64::INFINITY
                } else {
                    rng.random_range(0.0..5.0)
                }
            })
            .collect()
    }

    fn random_cell(rng: &mut ChaCha8Rng, shape: GridShape) -> Cell {
        Cell::new(
            rng.random_range(0..shape.height),
            rng.random_range(0..shape.width),
        )
    }

    #[test]
    fn optimal_against_brute_force_on_small_non_square_grids() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (h, w) in [(1, 5), (2, 3), (3, 2), (3, 4), (4, 3)] {
            let shape = GridShape::new(h, w);
            for _ in 0..25 {
                let cost = random_map(&mut rng, shape, 0.15);
                let (start, goal) = (random_cell(&mut rng, shape), random_cell(&mut rng, shape));
                let expected = brute_force(shape, &cost, start, goal);
                match plan(shape, &cost, start, goal) {
                    Ok(path) => {
                        // Both sum the same moves' f64 products, maybe in another order.
                        assert!(
                            (path.cost - expected).abs() <= 1e-12 * expected.max(1.0),
                            "{h}×{w} {start}→{goal}: {} vs brute force {expected}",
                            path.cost
                        );
                        assert_eq!(path.cells.first(), Some(&start));
                        assert_eq!(path.cells.last(), Some(&goal));
                        let walked = path_cost(shape, &cost, &path.cells).unwrap();
                        assert!((walked - path.cost).abs() <= 1e-12 * walked.max(1.0));
                    }
                    Err(PlanError::Impassable { .. }) => {
                        let ends = [cost[shape.state(start)], cost[shape.state(goal)]];
                        assert!(ends.iter().any(|c| c.is_infinite()));
                    }
                    Err(PlanError::Unreachable { .. }) => assert!(expected.is_infinite()),
                    Err(e) => panic!("{e}"),
                }
            }
        }
    }

    #[test]
    fn by_hand_the_start_pays_and_the_goal_does_not() {
        // 2 × 3: a wall in the middle of the top row forces the path down and up again.
        let shape = GridShape::new(2, 3);
        let cost = [1.0f32, f32::INFINITY, 4.0, 2.0, 3.0, 100.0];
        let path = plan(shape, &cost, Cell::new(0, 0), Cell::new(0, 2)).unwrap();
        // (0,0) →SE (1,1) →NE (0,2): √2·1 + √2·3.
        assert_eq!(
            path.cells,
            vec![Cell::new(0, 0), Cell::new(1, 1), Cell::new(0, 2)]
        );
        assert!((path.cost - 4.0 * std::f64::consts::SQRT_2).abs() < 1e-12);
        let same = plan(shape, &cost, Cell::new(1, 2), Cell::new(1, 2)).unwrap();
        assert_eq!((same.cells, same.cost), (vec![Cell::new(1, 2)], 0.0));
    }

    #[test]
    fn bad_ends_and_maps_are_named() {
        let shape = GridShape::new(2, 3);
        let cost = [1.0f64, f64::NAN, 1.0, f64::INFINITY, 1.0, 1.0];
        let outside = plan(shape, &cost, Cell::new(2, 0), Cell::new(0, 0)).unwrap_err();
        assert!(outside
            .to_string()
            .contains("start (2, 0) is outside the 2 × 3 grid"));
        let wall = plan(shape, &cost, Cell::new(0, 0), Cell::new(0, 1)).unwrap_err();
        assert!(
            wall.to_string().starts_with("goal (0, 1) has cost NaN"),
            "{wall}"
        );
        let wall = plan(shape, &cost, Cell::new(1, 0), Cell::new(0, 0)).unwrap_err();
        assert!(
            wall.to_string().starts_with("start (1, 0) has cost inf"),
            "{wall}"
        );
        let negative = [1.0, -0.5, 1.0, 1.0, 1.0, 1.0];
        let err = plan(shape, &negative, Cell::new(0, 0), Cell::new(1, 2)).unwrap_err();
        assert_eq!(
            err,
            PlanError::NegativeCost {
                cell: Cell::new(0, 1),
                value: -0.5
            }
        );
        assert!(matches!(
            plan(shape, &[1.0f32; 5], Cell::new(0, 0), Cell::new(0, 0)),
            Err(PlanError::Size { values: 5, .. })
        ));
        // A column of walls (NaN counts as one) cuts the grid in two.
        let cut = [1.0, f64::NAN, 1.0, 1.0, f64::INFINITY, 1.0];
        assert_eq!(
            plan(shape, &cut, Cell::new(0, 0), Cell::new(1, 2)),
            Err(PlanError::Unreachable {
                start: Cell::new(0, 0),
                goal: Cell::new(1, 2)
            })
        );
    }

    #[test]
    fn dijkstra_matches_bellman_ford_on_a_larger_non_square_grid() {
        // Relaxing every move until nothing changes is exact too, and shares no code.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let shape = GridShape::new(13, 21);
        let cost = random_map(&mut rng, shape, 0.2);
        let start = Cell::new(6, 10);
        let mut best = vec![f64::INFINITY; shape.cells()];
        best[shape.state(start)] = 0.0;
        let mut changed = true;
        while changed {
            changed = false;
            for s in 0..shape.cells() {
                if !best[s].is_finite() || !cost[s].is_finite() {
                    continue;
                }
                for mv in Move::ALL {
                    if let Some(next) = shape.step(shape.cell(s), mv) {
                        let through = best[s] + mv.length() * cost[s];
                        let n = shape.state(next);
                        if through < best[n] {
                            best[n] = through;
                            changed = true;
                        }
                    }
                }
            }
        }
        if !cost[shape.state(start)].is_finite() {
            return;
        }
        for goal in 0..shape.cells() {
            let goal_cell = shape.cell(goal);
            match plan(shape, &cost, start, goal_cell) {
                Ok(path) => assert!(
                    (path.cost - best[goal]).abs() <= 1e-12 * best[goal].max(1.0),
                    "{goal_cell}: {} vs {}",
                    path.cost,
                    best[goal]
                ),
                Err(PlanError::Impassable { .. }) => assert!(!cost[goal].is_finite()),
                Err(PlanError::Unreachable { .. }) => assert!(best[goal].is_infinite()),
                Err(e) => panic!("{e}"),
            }
        }
    }
}
