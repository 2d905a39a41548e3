//! Static maps: returns in the ego-aligned map frame accumulated into an H×W ground grid
//! (default 100 × 100 at 0.25 m): mean height, height variance, visibility, point count,
//! and optionally mean intensity ([`MapConfig::intensity`]).
//!
//! Statistics are kept per voxel (cell × height slice) so that dynamic obstacles can be
//! removed afterwards: a voxel that a *later* scan's ray passed through, and that no scan
//! hit since, held something that moved; its returns are dropped from the map — except
//! within `ground_clearance_m` of the cell's lowest return, where grazing rays would
//! otherwise erase the ground.

use crate::map::scan::{EgoBox, Returns};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU32, Ordering};

/// Rays a parallel task traces: a scan of 10⁴–10⁵ returns becomes tens of tasks.
const RAYS_PER_TASK: usize = 1024;

/// The feature channels every static map has, in storage order.
pub const CHANNEL_NAMES: [&str; 4] = [
    "mean_height",
    "height_variance",
    "visibility",
    "point_count",
];

/// The optional fifth channel: the mean intensity of a cell's returns, in the clouds' own
/// units (0–255 for Velodyne and the simulator), 0 where no return carried an intensity.
pub const INTENSITY_CHANNEL: &str = "mean_intensity";

/// Geometry and statistics settings of a static map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapConfig {
    pub rows: usize,
    pub cols: usize,
    pub cell_size_m: f64,
    /// The row whose cell centre is the vehicle; it sits on the middle column (`cols / 2`),
    /// facing row 0 (north). The default 75 leaves 18.75 m ahead for a 15 m demonstration.
    pub ego_row: usize,
    /// A cell's mean height needs at least this many returns, its variance at least
    /// `max(2, min_points_for_stats)`; below that the statistic is 0. Visibility needs one.
    pub min_points_for_stats: u32,
    /// Returns of the vehicle itself, dropped before mapping; `None` keeps everything.
    pub ego_box: Option<EgoBox>,
    /// Remove returns of moving things by ray traversal (see the module docs).
    pub dynamic_removal: bool,
    /// Height range of the voxel grid used for ray traversal, in the map frame.
    pub z_min_m: f64,
    pub z_max_m: f64,
    pub voxel_height_m: f64,
    /// Voxels lying wholly within this height above the lowest return of their cell are
    /// never removed as dynamic: rays graze the ground, so passing over it says nothing, and a
    /// lidar's rings move with the vehicle, so later scans rarely hit the same ground.
    pub ground_clearance_m: f64,
    /// Add the [`INTENSITY_CHANNEL`] after the four geometric ones (off by default, as in
    /// the paper, whose maps hold geometry only).
    #[serde(default)]
    pub intensity: bool,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            rows: 100,
            cols: 100,
            cell_size_m: 0.25,
            ego_row: 75,
            min_points_for_stats: 1,
            ego_box: Some(EgoBox::CART),
            dynamic_removal: true,
            z_min_m: -4.0,
            z_max_m: 4.0,
            voxel_height_m: 0.25,
            ground_clearance_m: 0.3,
            intensity: false,
        }
    }
}

impl MapConfig {
    /// The channels this configuration's maps hold, in storage order.
    pub fn channel_names(&self) -> Vec<&'static str> {
        let mut names = CHANNEL_NAMES.to_vec();
        if self.intensity {
            names.push(INTENSITY_CHANNEL);
        }
        names
    }

    /// The cell `(row, col)` holding map-frame point `(x, y)` (x forward, y left), if any.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let row = (self.ego_row as f64 + 0.5 - x / self.cell_size_m).floor();
        let col = ((self.cols / 2) as f64 + 0.5 - y / self.cell_size_m).floor();
        if row >= 0.0 && col >= 0.0 && (row as usize) < self.rows && (col as usize) < self.cols {
            Some((row as usize, col as usize))
        } else {
            None
        }
    }

    fn slices(&self) -> usize {
        (((self.z_max_m - self.z_min_m) / self.voxel_height_m).ceil() as usize).max(1)
    }

    /// The reference for [`VoxelIndexer`], which inlines it.
    #[cfg(test)]
    fn slice_of(&self, z: f64) -> usize {
        let s = ((z - self.z_min_m) / self.voxel_height_m).floor();
        (s.max(0.0) as usize).min(self.slices() - 1)
    }
}

/// A finished static map: `channels` holds `[channel][rows][cols]` row-major, the channels
/// of [`MapConfig::channel_names`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaticMap {
    pub rows: usize,
    pub cols: usize,
    pub channels: Vec<f32>,
    /// Scans and returns that went into the map, and returns removed as dynamic.
    pub scans: u32,
    pub returns: u64,
    pub dynamic_removed: u64,
}

impl StaticMap {
    /// One channel, `rows × cols` row-major.
    pub fn channel(&self, index: usize) -> &[f32] {
        let n = self.rows * self.cols;
        &self.channels[index * n..(index + 1) * n]
    }
}

#[derive(Clone, Copy, Default)]
struct VoxelStats {
    count: u32,
    sum_z: f64,
    sum_z2: f64,
}

/// Intensity sums per voxel, kept apart so that maps without the channel do not carry them.
#[derive(Clone, Copy, Default)]
struct IntensityStats {
    count: u32,
    sum: f64,
}

/// The cell and slice arithmetic of [`MapConfig`] with its divisions done once, for the
/// per-point hot loop.
#[derive(Clone, Copy)]
struct VoxelIndexer {
    row0: f64,
    col0: f64,
    per_cell: f64,
    z_min: f64,
    per_slice: f64,
    rows: usize,
    cols: usize,
    slices: usize,
}

impl VoxelIndexer {
    fn new(c: &MapConfig) -> Self {
        Self {
            row0: c.ego_row as f64 + 0.5,
            col0: (c.cols / 2) as f64 + 0.5,
            per_cell: 1.0 / c.cell_size_m,
            z_min: c.z_min_m,
            per_slice: 1.0 / c.voxel_height_m,
            rows: c.rows,
            cols: c.cols,
            slices: c.slices(),
        }
    }

    /// Same cells as [`MapConfig::cell_of`], same slices as `MapConfig::slice_of`.
    #[inline]
    fn voxel(&self, x: f64, y: f64, z: f64) -> Option<usize> {
        let row = self.row0 - x * self.per_cell;
        let col = self.col0 - y * self.per_cell;
        // `floor(r)` lies in [0, n) exactly when `r` does, and on non-negative values the
        // truncating casts below are the floor: the same voxels as `floor`, without the
        // libm call baseline x86-64 makes for it (a fifth of `dataset build`'s time).
        if !(row >= 0.0 && col >= 0.0 && row < self.rows as f64 && col < self.cols as f64) {
            return None;
        }
        // Negative and NaN heights go to slice 0, as `floor().max(0.0)` sends them.
        let slice = ((z - self.z_min) * self.per_slice).max(0.0) as usize;
        let cell = row as usize * self.cols + col as usize;
        Some(cell * self.slices + slice.min(self.slices - 1))
    }
}

/// Accumulates scans into a static map.
pub struct StaticMapBuilder {
    config: MapConfig,
    indexer: VoxelIndexer,
    slices: usize,
    voxels: Vec<VoxelStats>,
    /// Per voxel when [`MapConfig::intensity`] is on, else empty.
    intensity: Vec<IntensityStats>,
    /// 1-based index of the last scan that hit / saw through each voxel (0 = never).
    last_hit: Vec<u32>,
    /// Atomic so that the rays of one scan are traced in parallel: every ray of a scan
    /// writes the same value, so the order of the writes does not matter.
    last_free: Vec<AtomicU32>,
    /// Lowest return per cell (the ground, where there is any).
    lowest_z: Vec<f32>,
    scans: u32,
    returns: u64,
}

impl StaticMapBuilder {
    pub fn new(config: MapConfig) -> Self {
        let slices = config.slices();
        let n = config.rows * config.cols * slices;
        let with_rays = if config.dynamic_removal { n } else { 0 };
        let with_intensity = if config.intensity { n } else { 0 };
        Self {
            indexer: VoxelIndexer::new(&config),
            config,
            slices,
            voxels: vec![VoxelStats::default(); n],
            intensity: vec![IntensityStats::default(); with_intensity],
            last_hit: vec![0; with_rays],
            last_free: (0..with_rays).map(|_| AtomicU32::new(0)).collect(),
            lowest_z: vec![f32::INFINITY; with_rays / slices],
            scans: 0,
            returns: 0,
        }
    }

    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// Scans added so far.
    pub fn scans(&self) -> u32 {
        self.scans
    }

    #[inline]
    fn voxel(&self, x: f64, y: f64, z: f64) -> Option<usize> {
        self.indexer.voxel(x, y, z)
    }

    /// Adds one scan: returns in the map frame and the sensor origin they were seen from.
    /// Scans must come in time order, since "later" decides what is dynamic.
    pub fn add_scan(&mut self, origin: [f64; 3], points: &[[f64; 3]]) {
        self.add_scan_with_intensity(origin, points, &[]);
    }

    /// [`StaticMapBuilder::add_scan`] for placed returns, with their intensities if any.
    pub fn add_returns(&mut self, origin: [f64; 3], returns: &Returns) {
        self.add_scan_with_intensity(origin, &returns.points, &returns.intensity);
    }

    /// [`StaticMapBuilder::add_scan`] with each return's intensity (`intensity` as long as
    /// `points`; empty when the scan has none, and then it adds nothing to the intensity
    /// channel).
    pub fn add_scan_with_intensity(
        &mut self,
        origin: [f64; 3],
        points: &[[f64; 3]],
        intensity: &[f32],
    ) {
        self.scans += 1;
        let scan = self.scans;
        let intensity =
            (self.config.intensity && intensity.len() == points.len()).then_some(intensity);
        if self.config.dynamic_removal {
            // Returns beyond the grid still see through it on their way out. The rays of
            // one scan mark voxels with the same scan number, so they are traced in
            // parallel; the hits below come from the same scan, so the order between the
            // two does not change the map either.
            let this = &*self;
            points
                .par_chunks(RAYS_PER_TASK)
                .for_each(|chunk| chunk.iter().for_each(|p| this.trace_free(origin, *p, scan)));
        }
        for (i, p) in points.iter().enumerate() {
            let voxel = self.voxel(p[0], p[1], p[2]);
            let Some(v) = voxel else {
                continue;
            };
            let stats = &mut self.voxels[v];
            stats.count += 1;
            stats.sum_z += p[2];
            stats.sum_z2 += p[2] * p[2];
            if let Some(intensity) = intensity {
                let slot = &mut self.intensity[v];
                slot.count += 1;
                slot.sum += f64::from(intensity[i]);
            }
            self.returns += 1;
            if self.config.dynamic_removal {
                self.last_hit[v] = scan;
                let lowest = &mut self.lowest_z[v / self.slices];
                *lowest = lowest.min(p[2] as f32);
            }
        }
    }

    /// Marks the voxels the ray from `origin` to `end` passes through as seen through,
    /// sampling every half voxel and stopping one cell short of the return itself. The
    /// ray is first clipped to the voxel grid's box, so only samples inside it are taken.
    fn trace_free(&self, origin: [f64; 3], end: [f64; 3], scan: u32) {
        let d = [end[0] - origin[0], end[1] - origin[1], end[2] - origin[2]];
        let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let free_length = length - self.config.cell_size_m;
        if free_length <= 0.0 || !free_length.is_finite() {
            return;
        }
        let ix = &self.indexer;
        let cs = self.config.cell_size_m;
        // The box the indexer maps into the grid: x in (x_lo, x_hi], y likewise, z in range.
        let bounds = [
            ((ix.row0 - ix.rows as f64) * cs, ix.row0 * cs),
            ((ix.col0 - ix.cols as f64) * cs, ix.col0 * cs),
            (self.config.z_min_m, self.config.z_max_m),
        ];
        let (mut t0, mut t1) = (0.0f64, free_length / length);
        for axis in 0..3 {
            let (lo, hi) = bounds[axis];
            if d[axis].abs() < 1e-12 {
                if origin[axis] < lo || origin[axis] > hi {
                    return;
                }
                continue;
            }
            let (ta, tb) = ((lo - origin[axis]) / d[axis], (hi - origin[axis]) / d[axis]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        if t0 >= t1 {
            return;
        }
        let step = 0.5 * cs.min(self.config.voxel_height_m) / length;
        let mut t = t0;
        while t < t1 {
            let z = origin[2] + t * d[2];
            // Clipping keeps z in range up to rounding; the indexer clamps slices at the edges.
            if z >= self.config.z_min_m && z < self.config.z_max_m {
                if let Some(v) = self.voxel(origin[0] + t * d[0], origin[1] + t * d[1], z) {
                    self.last_free[v].store(scan, Ordering::Relaxed);
                }
            }
            t += step;
        }
    }

    /// Computes the channels.
    pub fn finish(&self) -> StaticMap {
        let (rows, cols) = (self.config.rows, self.config.cols);
        let n = rows * cols;
        let mut channels = vec![0f32; self.config.channel_names().len() * n];
        let mut dynamic_removed = 0u64;
        let min_mean = self.config.min_points_for_stats.max(1);
        let min_variance = self.config.min_points_for_stats.max(2);
        let c = &self.config;
        for cell in 0..n {
            let mut total = VoxelStats::default();
            let mut total_intensity = IntensityStats::default();
            let protected_below = self
                .lowest_z
                .get(cell)
                .map(|&z| f64::from(z) + c.ground_clearance_m);
            for s in 0..self.slices {
                let v = cell * self.slices + s;
                let stats = self.voxels[v];
                let slice_top = c.z_min_m + (s + 1) as f64 * c.voxel_height_m;
                let above_ground = protected_below.is_some_and(|z| slice_top > z);
                // Without dynamic removal there are no ray records: `&&` never reads them.
                if c.dynamic_removal
                    && above_ground
                    && self.last_free[v].load(Ordering::Relaxed) > self.last_hit[v]
                {
                    dynamic_removed += u64::from(stats.count);
                    continue;
                }
                total.count += stats.count;
                total.sum_z += stats.sum_z;
                total.sum_z2 += stats.sum_z2;
                if let Some(i) = self.intensity.get(v) {
                    total_intensity.count += i.count;
                    total_intensity.sum += i.sum;
                }
            }
            let count = total.count;
            if count >= min_mean {
                let mean = total.sum_z / f64::from(count);
                channels[cell] = mean as f32;
                if count >= min_variance {
                    // Population variance; clamp the rounding error of E[z²] − E[z]².
                    let variance = (total.sum_z2 / f64::from(count) - mean * mean).max(0.0);
                    channels[n + cell] = variance as f32;
                }
            }
            channels[2 * n + cell] = if count >= 1 { 1.0 } else { 0.0 };
            channels[3 * n + cell] = count as f32;
            if c.intensity && total_intensity.count > 0 {
                channels[4 * n + cell] =
                    (total_intensity.sum / f64::from(total_intensity.count)) as f32;
            }
        }
        StaticMap {
            rows,
            cols,
            channels,
            scans: self.scans,
            returns: self.returns - dynamic_removed,
            dynamic_removed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(dynamic_removal: bool) -> MapConfig {
        MapConfig {
            rows: 4,
            cols: 4,
            cell_size_m: 1.0,
            ego_row: 2,
            ego_box: None,
            dynamic_removal,
            ground_clearance_m: 0.0,
            ..MapConfig::default()
        }
    }

    #[test]
    fn cells_are_ego_aligned_north_is_forward_east_is_right() {
        let c = config(false);
        // The vehicle is the centre of cell (2, 2): forward (+x) is up, left (+y) is west.
        assert_eq!(c.cell_of(0.2, 0.2), Some((2, 2)));
        assert_eq!(c.cell_of(1.2, -1.2), Some((1, 3)));
        assert_eq!(c.cell_of(-0.8, 0.8), Some((3, 1)));
        assert_eq!(c.cell_of(2.6, 0.0), None);
    }

    #[test]
    fn the_fast_indexer_agrees_with_the_config() {
        let c = MapConfig::default();
        let fast = VoxelIndexer::new(&c);
        for i in 0..2000 {
            let (x, y, z) = (
                (i as f64 * 0.0137) % 30.0 - 10.0,
                (i as f64 * 0.0291) % 30.0 - 15.0,
                (i as f64 * 0.0071) % 10.0 - 5.0,
            );
            let slow = c
                .cell_of(x, y)
                .map(|(r, col)| (r * c.cols + col) * c.slices() + c.slice_of(z));
            assert_eq!(fast.voxel(x, y, z), slow, "({x}, {y}, {z})");
        }
        // Either side of the grid's edges and of the height range (within a cell, where a
        // truncation and a floor part), and NaN heights.
        let (cs, e) = (c.cell_size_m, 1e-9);
        let x_edges = [fast.row0 * cs, (fast.row0 - c.rows as f64) * cs];
        let y_edges = [fast.col0 * cs, (fast.col0 - c.cols as f64) * cs];
        for (x, y) in x_edges
            .iter()
            .flat_map(|&x| y_edges.iter().map(move |&y| (x, y)))
        {
            for (dx, dy) in [(-e, -e), (e, e), (-e, e), (e, -e), (0.1, 0.0), (0.0, -0.1)] {
                for z in [
                    c.z_min_m - 0.05,
                    c.z_min_m,
                    c.z_max_m,
                    c.z_max_m + 1.0,
                    f64::NAN,
                ] {
                    let (x, y) = (x + dx, y + dy);
                    let slow = c
                        .cell_of(x, y)
                        .map(|(r, col)| (r * c.cols + col) * c.slices() + c.slice_of(z));
                    assert_eq!(fast.voxel(x, y, z), slow, "({x}, {y}, {z})");
                }
            }
        }
    }

    #[test]
    fn known_points_give_exact_statistics() {
        let mut b = StaticMapBuilder::new(config(false));
        b.add_scan(
            [0.0; 3],
            &[[0.2, 0.2, 1.0], [0.2, 0.2, 3.0], [1.2, -1.2, -2.0]],
        );
        let m = b.finish();
        let at = |ch: usize, row: usize, col: usize| m.channel(ch)[row * 4 + col];
        assert_eq!(at(0, 2, 2), 2.0);
        assert_eq!(at(1, 2, 2), 1.0);
        assert_eq!(at(2, 2, 2), 1.0);
        assert_eq!(at(3, 2, 2), 2.0);
        // One return: a mean, visibility, no variance.
        assert_eq!((at(0, 1, 3), at(1, 1, 3), at(2, 1, 3)), (-2.0, 0.0, 1.0));
        assert_eq!(at(2, 3, 0), 0.0);
    }

    #[test]
    fn min_points_hides_thin_cells_but_not_visibility() {
        let mut c = config(false);
        c.min_points_for_stats = 3;
        let mut b = StaticMapBuilder::new(c);
        b.add_scan([0.0; 3], &[[0.2, 0.2, 1.0], [0.2, 0.2, 3.0]]);
        let m = b.finish();
        assert_eq!(m.channel(0)[10], 0.0);
        assert_eq!(m.channel(2)[10], 1.0);
    }

    #[test]
    fn a_return_seen_through_later_is_removed_and_a_static_one_kept() {
        let mut b = StaticMapBuilder::new(config(true));
        // Scan 1: something at (0.2, 0.2, 0.1) and a wall at x = -1.2.
        b.add_scan([0.0, 0.0, 0.1], &[[0.2, 0.2, 0.1], [-1.2, 0.2, 0.1]]);
        // Scan 2 from further back sees past where the obstacle was, to x = 1.9.
        b.add_scan([-1.0, 0.2, 0.1], &[[1.9, 0.2, 0.1], [-1.2, 0.2, 0.1]]);
        let m = b.finish();
        assert_eq!(m.dynamic_removed, 1);
        let count = m.channel(3);
        // The wall cell (3, 2) kept both returns; the obstacle's cell (2, 2) is empty.
        assert_eq!(count[3 * 4 + 2], 2.0);
        assert_eq!(count[2 * 4 + 2], 0.0);
    }

    #[test]
    fn the_intensity_channel_is_the_mean_over_returns_that_carry_one() {
        let mut c = config(false);
        c.intensity = true;
        assert_eq!(c.channel_names().last(), Some(&INTENSITY_CHANNEL));
        let mut b = StaticMapBuilder::new(c);
        b.add_scan_with_intensity(
            [0.0; 3],
            &[[0.2, 0.2, 1.0], [0.2, 0.2, 3.0], [1.2, -1.2, -2.0]],
            &[10.0, 30.0, 5.0],
        );
        // A scan without intensities adds geometry only.
        b.add_scan([0.0; 3], &[[0.2, 0.2, 2.0], [-0.8, 0.8, 0.0]]);
        let m = b.finish();
        assert_eq!(m.channels.len(), 5 * 16);
        let at = |ch: usize, row: usize, col: usize| m.channel(ch)[row * 4 + col];
        assert_eq!((at(4, 2, 2), at(3, 2, 2)), (20.0, 3.0));
        assert_eq!(at(4, 1, 3), 5.0);
        // Seen, but by a scan without intensity: 0, as for unseen cells.
        assert_eq!((at(2, 3, 1), at(4, 3, 1)), (1.0, 0.0));
        assert_eq!(at(4, 0, 0), 0.0);
        // The geometric channels do not change when the intensity channel is added.
        let mut plain = StaticMapBuilder::new(config(false));
        plain.add_scan(
            [0.0; 3],
            &[[0.2, 0.2, 1.0], [0.2, 0.2, 3.0], [1.2, -1.2, -2.0]],
        );
        plain.add_scan([0.0; 3], &[[0.2, 0.2, 2.0], [-0.8, 0.8, 0.0]]);
        assert_eq!(plain.finish().channels[..], m.channels[..4 * 16]);
    }

    #[test]
    fn returns_removed_as_dynamic_take_their_intensity_with_them() {
        let mut c = config(true);
        c.intensity = true;
        let mut b = StaticMapBuilder::new(c);
        b.add_scan_with_intensity(
            [0.0, 0.0, 0.1],
            &[[0.2, 0.2, 0.1], [-1.2, 0.2, 0.1]],
            &[200.0, 40.0],
        );
        b.add_scan_with_intensity(
            [-1.0, 0.2, 0.1],
            &[[1.9, 0.2, 0.1], [-1.2, 0.2, 0.1]],
            &[90.0, 60.0],
        );
        let m = b.finish();
        assert_eq!(m.dynamic_removed, 1);
        let intensity = m.channel(4);
        assert_eq!((intensity[3 * 4 + 2], intensity[2 * 4 + 2]), (50.0, 0.0));
    }
}
