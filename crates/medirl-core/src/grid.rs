//! The grid the MDP lives on: cells, the eight canonical moves and their lengths.

use serde::{Deserialize, Serialize};

/// Height and width of every map in a batch, in cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct GridShape {
    pub height: usize,
    pub width: usize,
}

impl GridShape {
    pub fn new(height: usize, width: usize) -> Self {
        Self { height, width }
    }

    /// Number of cells (states) in one map.
    pub fn cells(&self) -> usize {
        self.height * self.width
    }

    pub fn contains(&self, cell: Cell) -> bool {
        cell.row < self.height && cell.col < self.width
    }

    /// Row-major state index `row·W + col` of a cell inside the grid.
    pub fn state(&self, cell: Cell) -> usize {
        debug_assert!(self.contains(cell));
        cell.row * self.width + cell.col
    }

    pub fn cell(&self, state: usize) -> Cell {
        Cell::new(state / self.width, state % self.width)
    }

    /// The cell reached by `mv` from `cell`, or `None` when the move leaves the grid
    /// (such a move does not exist at that state).
    pub fn step(&self, cell: Cell, mv: Move) -> Option<Cell> {
        let (dr, dc) = mv.delta();
        let row = cell.row as isize + dr;
        let col = cell.col as isize + dc;
        if row < 0 || col < 0 || row >= self.height as isize || col >= self.width as isize {
            None
        } else {
            Some(Cell::new(row as usize, col as usize))
        }
    }
}

/// A cell of the grid, by row and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Cell {
    pub row: usize,
    pub col: usize,
}

impl Cell {
    pub fn new(row: usize, col: usize) -> Self {
        Self { row, col }
    }

    /// The 8-connected straight line of cells from `self` to `to`, both included: one cell
    /// per step along the longer axis, the other coordinate rounded off the segment.
    pub fn line_to(self, to: Cell) -> Vec<Cell> {
        let dr = to.row as i64 - self.row as i64;
        let dc = to.col as i64 - self.col as i64;
        let steps = dr.abs().max(dc.abs());
        let mut cells = vec![self];
        for k in 1..=steps {
            let row = self.row as i64 + ((dr * k) as f64 / steps as f64).round() as i64;
            let col = self.col as i64 + ((dc * k) as f64 / steps as f64).round() as i64;
            cells.push(Cell::new(row as usize, col as usize));
        }
        cells
    }
}

/// An 8-connected chain of cells with the corner of every L-shaped step removed: where
/// `a → b → c` turns by a right angle and `a`, `c` are diagonal neighbours, the chain takes
/// the diagonal move `a → c`. A curve discretised cell by cell crosses a cell side at a
/// time (a 4-connected staircase); the MDP moves diagonally, at √2 of a cell's cost where
/// the staircase pays 2, so a demonstration keeps the diagonal. Other cells are kept.
pub fn thin_corners(cells: &[Cell]) -> Vec<Cell> {
    let mut out: Vec<Cell> = Vec::with_capacity(cells.len());
    for &c in cells {
        if let [.., a, b] = out[..] {
            let diagonal = a.row.abs_diff(c.row) == 1 && a.col.abs_diff(c.col) == 1;
            let corner = (b.row == a.row || b.col == a.col) && (b.row == c.row || b.col == c.col);
            if diagonal && corner {
                out.pop();
            }
        }
        out.push(c);
    }
    out
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.row, self.col)
    }
}

/// The eight moves in the canonical order of `MDP.md`; the discriminant is the move's index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Move {
    N = 0,
    NE = 1,
    E = 2,
    SE = 3,
    S = 4,
    SW = 5,
    W = 6,
    NW = 7,
}

/// Number of moves, the last axis of every policy array.
pub const MOVE_COUNT: usize = 8;

/// (Δrow, Δcol) of each move, indexed by move.
pub const MOVE_DELTAS: [(isize, isize); MOVE_COUNT] = [
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
];

/// Distance driven by each move, in cells: 1 for even moves, √2 for odd (diagonal) ones.
pub const MOVE_LENGTHS: [f64; MOVE_COUNT] = [
    1.0,
    std::f64::consts::SQRT_2,
    1.0,
    std::f64::consts::SQRT_2,
    1.0,
    std::f64::consts::SQRT_2,
    1.0,
    std::f64::consts::SQRT_2,
];

impl Move {
    pub const ALL: [Move; MOVE_COUNT] = [
        Move::N,
        Move::NE,
        Move::E,
        Move::SE,
        Move::S,
        Move::SW,
        Move::W,
        Move::NW,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(index: usize) -> Option<Move> {
        Move::ALL.get(index).copied()
    }

    pub fn delta(self) -> (isize, isize) {
        MOVE_DELTAS[self.index()]
    }

    pub fn length(self) -> f64 {
        MOVE_LENGTHS[self.index()]
    }

    /// The move that takes `from` to `to`, if the two cells are 8-adjacent and distinct.
    pub fn between(from: Cell, to: Cell) -> Option<Move> {
        let dr = to.row as isize - from.row as isize;
        let dc = to.col as isize - from.col as isize;
        Move::ALL.into_iter().find(|m| m.delta() == (dr, dc))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_staircase_becomes_a_diagonal_and_straight_runs_and_turns_stay() {
        let c = |r, col| Cell::new(r, col);
        // E, N, E, N: two diagonal moves.
        let stair = [c(5, 5), c(5, 6), c(4, 6), c(4, 7), c(3, 7)];
        assert_eq!(thin_corners(&stair), [c(5, 5), c(4, 6), c(3, 7)]);
        // A straight run, a diagonal run and a turn without an L step are unchanged.
        let kept = [
            c(5, 5),
            c(4, 5),
            c(3, 5),
            c(2, 6),
            c(1, 7),
            c(1, 8),
            c(1, 9),
        ];
        assert_eq!(thin_corners(&kept), kept);
        // A back-and-forth is not a corner.
        let back = [c(5, 5), c(5, 6), c(5, 5)];
        assert_eq!(thin_corners(&back), back);
        // Each result is 8-adjacent.
        for w in thin_corners(&stair).windows(2) {
            assert!(Move::between(w[0], w[1]).is_some());
        }
    }

    #[test]
    fn moves_follow_the_canonical_order() {
        let names: Vec<_> = Move::ALL.iter().map(|m| format!("{m:?}")).collect();
        assert_eq!(names, ["N", "NE", "E", "SE", "S", "SW", "W", "NW"]);
        for (i, m) in Move::ALL.iter().enumerate() {
            assert_eq!(m.index(), i);
            let (dr, dc) = m.delta();
            let diagonal = dr != 0 && dc != 0;
            assert_eq!(m.length() > 1.0, diagonal);
            assert_eq!(i % 2 == 1, diagonal);
        }
    }

    #[test]
    fn steps_off_the_grid_do_not_exist() {
        let shape = GridShape::new(3, 5);
        assert_eq!(shape.step(Cell::new(0, 0), Move::N), None);
        assert_eq!(shape.step(Cell::new(0, 4), Move::NE), None);
        assert_eq!(shape.step(Cell::new(2, 4), Move::SE), None);
        assert_eq!(shape.step(Cell::new(2, 0), Move::W), None);
        assert_eq!(shape.step(Cell::new(1, 1), Move::SE), Some(Cell::new(2, 2)));
        assert_eq!(shape.state(Cell::new(2, 3)), 13);
        assert_eq!(shape.cell(13), Cell::new(2, 3));
    }

    #[test]
    fn between_inverts_step() {
        let shape = GridShape::new(4, 4);
        let c = Cell::new(1, 2);
        for m in Move::ALL {
            let t = shape.step(c, m).unwrap();
            assert_eq!(Move::between(c, t), Some(m));
        }
        assert_eq!(Move::between(c, c), None);
        assert_eq!(Move::between(c, Cell::new(3, 2)), None);
    }
}
