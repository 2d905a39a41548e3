//! Demonstrations: the vehicle's path over the next ~15 m, mapped into the sample's map
//! frame, discretised to cells, repeats removed, gaps filled to 8-adjacency, the corner of
//! every staircase step dropped (the diagonal move, [`thin_corners`]) and turned into
//! canonical moves. A path that leaves the grid is **cut** at its last in-grid cell; it is
//! dropped only when what is left is shorter than `min_length_m`. A path on which the
//! vehicle backs up (a three-point turn, a manoeuvre out of a tight spot) ends where the
//! backing up starts: the MDP has no reverse move, and a manoeuvre says nothing of the
//! route the driver chose; it is dropped when what is left is shorter than `min_length_m`.

use crate::map::static_map::MapConfig;
use crate::pose::{Trajectory, Transform};
use medirl_core::grid::thin_corners;
use medirl_core::{Cell, Demonstration, GridShape, Move};
use serde::{Deserialize, Serialize};

/// How long demonstrations are and when a cut one is still kept.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoConfig {
    pub length_m: f64,
    pub min_length_m: f64,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            length_m: 15.0,
            min_length_m: 5.0,
        }
    }
}

/// Why no demonstration came out of a start time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum DemoSkip {
    /// The trajectory ends (or has no pose) before `length_m` was driven.
    TrajectoryEnds,
    /// Cut at the grid's edge, less than `min_length_m` was left.
    LeavesGrid,
    /// Ended at the first visit of its last cell (see [`cut_at_first_goal_visit`]), less
    /// than `min_length_m` was left.
    LoopsToGoal,
    /// Ended where the vehicle started backing up, less than `min_length_m` was left.
    Reverses,
}

/// Backing up over this distance (m, along the vehicle's heading, without forward motion
/// between) ends a demonstration: more than odometry's jitter at a standstill.
pub const REVERSING_M: f64 = 0.2;

/// A demonstration and whether it was cut at the grid's edge.
#[derive(Clone, Debug, PartialEq)]
pub struct BuiltDemonstration {
    pub demonstration: Demonstration,
    pub cut: bool,
}

/// Builds the demonstration starting at `start_ns` in the map frame `map_from_world`.
pub fn demonstration_at(
    trajectory: &Trajectory,
    start_ns: i64,
    map_from_world: &Transform,
    map: &MapConfig,
    config: &DemoConfig,
) -> Result<BuiltDemonstration, DemoSkip> {
    let start = trajectory.at(start_ns).ok_or(DemoSkip::TrajectoryEnds)?;
    let mut path = vec![start.translation];
    let mut driven = 0.0;
    // Backing up so far (m) and the path and length where it began.
    let mut backing = 0.0;
    let mut forward_end = (1, 0.0);
    let mut reversed = false;
    for (stamp, pose) in trajectory.iter() {
        if stamp <= start_ns {
            continue;
        }
        let last = path[path.len() - 1];
        let p = pose.translation;
        let (dx, dy) = (p[0] - last[0], p[1] - last[1]);
        let (sin, cos) = pose.yaw().sin_cos();
        let along = dx * cos + dy * sin;
        if along < 0.0 {
            if backing == 0.0 {
                forward_end = (path.len(), driven);
            }
            backing -= along;
            if backing > REVERSING_M {
                reversed = true;
                break;
            }
        } else {
            backing = 0.0;
        }
        driven += dx.hypot(dy);
        path.push(p);
        if driven >= config.length_m {
            break;
        }
    }
    let min_length_m = config.min_length_m.min(config.length_m);
    if reversed {
        path.truncate(forward_end.0);
        if forward_end.1 < min_length_m {
            return Err(DemoSkip::Reverses);
        }
    } else if driven < config.length_m {
        return Err(DemoSkip::TrajectoryEnds);
    }
    let in_map: Vec<[f64; 2]> = path
        .iter()
        .map(|&p| {
            let q = map_from_world.apply(p);
            [q[0], q[1]]
        })
        .collect();
    let (cells, kept_length_m, cut) = cells_along(&in_map, map);
    let mut cells = thin_corners(&cells);
    if kept_length_m < min_length_m || cells.len() < 2 {
        return Err(DemoSkip::LeavesGrid);
    }
    let left_m = cut_at_first_goal_visit(&mut cells, map.cell_size_m);
    if left_m < min_length_m || cells.len() < 2 {
        return Err(DemoSkip::LoopsToGoal);
    }
    let shape = GridShape::new(map.rows, map.cols);
    // Cells come from the grid and are 8-adjacent by construction; a failure is a bug.
    let demonstration =
        Demonstration::from_cells(shape, cells).map_err(|_| DemoSkip::LeavesGrid)?;
    Ok(BuiltDemonstration { demonstration, cut })
}

/// Discretises a map-frame polyline: cells of its vertices, consecutive repeats removed,
/// gaps filled so consecutive cells are 8-adjacent. Stops at the first vertex off the grid.
/// Returns the cells, the length of the part kept, and whether it was cut.
pub fn cells_along(path: &[[f64; 2]], map: &MapConfig) -> (Vec<Cell>, f64, bool) {
    let mut cells: Vec<Cell> = Vec::new();
    let mut kept_length_m = 0.0;
    for (i, p) in path.iter().enumerate() {
        let Some((row, col)) = map.cell_of(p[0], p[1]) else {
            return (cells, kept_length_m, true);
        };
        if i > 0 {
            let q = path[i - 1];
            kept_length_m += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
        }
        let cell = Cell::new(row, col);
        match cells.last() {
            Some(&last) if last == cell => {}
            Some(&last) => fill_gap(&mut cells, last, cell),
            None => cells.push(cell),
        }
    }
    (cells, kept_length_m, false)
}

/// The MDP's goal is absorbing, so a path that passes through its last cell before it ends
/// (a loop, a manoeuvre back and forth) ends at the first visit: cuts `cells` there.
/// Returns the length of what is left, counting √2 cells for a diagonal step, in metres
/// for cells of `cell_m` (infinite when nothing was cut).
pub fn cut_at_first_goal_visit(cells: &mut Vec<Cell>, cell_m: f64) -> f64 {
    let Some(&goal) = cells.last() else {
        return f64::INFINITY;
    };
    let first = cells.iter().position(|&c| c == goal).unwrap_or(0);
    if first + 1 == cells.len() {
        return f64::INFINITY;
    }
    cells.truncate(first + 1);
    cells
        .windows(2)
        .map(|w| Move::between(w[0], w[1]).map_or(0.0, Move::length))
        .sum::<f64>()
        * cell_m
}

/// Appends the cells of a straight 8-connected line from `from` (already in `cells`) to `to`.
fn fill_gap(cells: &mut Vec<Cell>, from: Cell, to: Cell) {
    cells.extend(from.line_to(to).into_iter().skip(1));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> MapConfig {
        MapConfig::default()
    }

    /// The demonstration from `start_ns` in the world frame on the default map.
    fn built_from(
        traj: &Trajectory,
        start_ns: i64,
        config: &DemoConfig,
    ) -> Result<BuiltDemonstration, DemoSkip> {
        demonstration_at(traj, start_ns, &Transform::IDENTITY, &map(), config)
    }

    #[test]
    fn straight_ahead_path_gives_the_middle_column() {
        let mut traj = Trajectory::default();
        for i in 0..=20 {
            traj.push(
                i * 100_000_000,
                Transform::from_xyz_rpy([i as f64, 0.0, 0.0], 0.0, 0.0, 0.0),
            );
        }
        let built = built_from(&traj, 0, &DemoConfig::default()).unwrap();
        let cells = built.demonstration.cells();
        // The vehicle is the centre of cell (75, 50).
        assert_eq!(cells[0], Cell::new(75, 50));
        // 15 m ahead: x = 15 → row 75 − 60 = 15.
        assert_eq!(*cells.last().unwrap(), Cell::new(15, 50));
        assert_eq!(cells.len(), 61);
        assert!(!built.cut);
    }

    #[test]
    fn gaps_are_filled_diagonally_and_repeats_removed() {
        let m = map();
        let path = [[0.1, -0.1], [0.1, -0.1], [1.1, -1.1]];
        let (cells, _, cut) = cells_along(&path, &m);
        assert!(!cut);
        let expected: Vec<Cell> = (0..=4).map(|k| Cell::new(75 - k, 50 + k)).collect();
        assert_eq!(cells, expected);
    }

    #[test]
    fn a_path_through_its_goal_before_its_end_ends_at_the_first_visit() {
        let c = |r, c| Cell::new(r, c);
        let mut cells = vec![c(5, 5), c(4, 5), c(3, 6), c(3, 7), c(4, 6), c(3, 6)];
        let left = cut_at_first_goal_visit(&mut cells, 0.25);
        assert_eq!(cells, [c(5, 5), c(4, 5), c(3, 6)]);
        assert!((left - 0.25 * (1.0 + std::f64::consts::SQRT_2)).abs() < 1e-12);
        let mut straight = vec![c(0, 0), c(0, 1)];
        assert_eq!(cut_at_first_goal_visit(&mut straight, 0.25), f64::INFINITY);
        assert_eq!(straight.len(), 2);
    }

    #[test]
    fn leaving_the_grid_cuts_or_drops() {
        let mut traj = Trajectory::default();
        // Drives towards the map's rear edge (facing it): off the grid after 6.25 m.
        for i in 0..=20 {
            traj.push(
                i * 100_000_000,
                Transform::from_xyz_rpy([-(i as f64), 0.0, 0.0], 0.0, 0.0, std::f64::consts::PI),
            );
        }
        // 6 m stay on the grid (x = −6 is row 99): kept with the default 5 m minimum ...
        let config = DemoConfig::default();
        let cut = built_from(&traj, 0, &config).unwrap();
        assert!(cut.cut);
        assert_eq!(
            *cut.demonstration.cells().last().unwrap(),
            Cell::new(99, 50)
        );
        // ... and dropped when 8 m are required.
        let strict = DemoConfig {
            min_length_m: 8.0,
            ..config
        };
        let dropped = built_from(&traj, 0, &strict);
        assert_eq!(dropped, Err(DemoSkip::LeavesGrid));
    }

    /// 8 m forward along +x at 0.1 m a pose, then backing up along −x facing +x.
    fn forward_then_back(back_m: f64) -> Trajectory {
        let mut traj = Trajectory::default();
        let mut x = 0.0;
        let mut t = 0;
        let mut push = |x: f64| {
            traj.push(t, Transform::from_xyz_rpy([x, 0.0, 0.0], 0.0, 0.0, 0.0));
            t += 100_000_000;
        };
        for _ in 0..=80 {
            push(x);
            x += 0.1;
        }
        x -= 0.1;
        for _ in 0..(back_m / 0.1).round() as usize {
            x -= 0.1;
            push(x);
        }
        traj
    }

    #[test]
    fn backing_up_ends_a_demonstration_where_it_starts() {
        // Backing up 10 m after 8 m forward: the demonstration is the 8 m forward (rows
        // 75 → 43), kept with the default 5 m minimum, dropped with a 9 m one.
        let traj = forward_then_back(10.0);
        let config = DemoConfig::default();
        let built = built_from(&traj, 0, &config).unwrap();
        let cells = built.demonstration.cells();
        assert_eq!(cells[0], Cell::new(75, 50));
        assert_eq!(*cells.last().unwrap(), Cell::new(43, 50));
        assert!(cells.windows(2).all(|w| w[1].row + 1 == w[0].row));
        let strict = DemoConfig {
            min_length_m: 9.0,
            ..config
        };
        let dropped = built_from(&traj, 0, &strict);
        assert_eq!(dropped, Err(DemoSkip::Reverses));
    }

    #[test]
    fn a_start_while_backing_up_gives_no_demonstration() {
        let traj = forward_then_back(10.0);
        let start_ns = 85 * 100_000_000;
        let got = built_from(&traj, start_ns, &DemoConfig::default());
        assert_eq!(got, Err(DemoSkip::Reverses));
    }

    #[test]
    fn jitter_backwards_below_the_threshold_does_not_end_a_demonstration() {
        // Odometry jitter at a standstill: 5 cm back, then on forward for 15 m.
        let mut traj = Trajectory::default();
        let xs = (0..=30)
            .map(|i| i as f64 * 0.1)
            .chain([2.95])
            .chain((31..=200).map(|i| i as f64 * 0.1));
        for (k, x) in xs.enumerate() {
            traj.push(
                k as i64 * 100_000_000,
                Transform::from_xyz_rpy([x, 0.0, 0.0], 0.0, 0.0, 0.0),
            );
        }
        let built = built_from(&traj, 0, &DemoConfig::default()).unwrap();
        assert!(built.demonstration.cells().len() > 55);
    }
}
