//! Figures people read: a cost map with its title, a colour bar giving the unit and the
//! range, a metre scale and the demonstration's start and goal marked; a grid of images
//! with labelled columns; a line plot (training curves). Text is drawn in the 8 × 8
//! bitmap font of `font8x8` (ASCII), doubled for titles.

use crate::picture::{viridis, Image, MISSING};

const WHITE: [u8; 3] = [255, 255, 255];
const BLACK: [u8; 3] = [0, 0, 0];
const INK: [u8; 3] = [30, 30, 30];
/// The start of a demonstration (cyan) and its goal (red), as every picture marks them.
pub const START: [u8; 3] = [0, 200, 255];
pub const GOAL: [u8; 3] = [255, 40, 40];
/// A planned path (orange), drawn beside or instead of a demonstration.
pub const PLANNED: [u8; 3] = [255, 150, 0];

/// Pixels a character takes across at text scale 1 (8 wide, no gap: the glyphs have one).
const GLYPH: usize = 8;

/// The width in pixels of `text` drawn at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * GLYPH * scale.max(1)
}

/// Draws `text` with its top-left corner at (`top`, `left`), each font pixel a
/// `scale × scale` block; characters the font lacks are drawn as `?`, pixels outside the
/// image are skipped.
pub fn draw_text(
    image: &mut Image,
    top: usize,
    left: usize,
    text: &str,
    colour: [u8; 3],
    scale: usize,
) {
    use font8x8::UnicodeFonts;
    let scale = scale.max(1);
    for (k, ch) in text.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS
            .get(ch)
            .or_else(|| font8x8::BASIC_FONTS.get('?'))
            .unwrap_or([0; 8]);
        let x0 = left + k * GLYPH * scale;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..GLYPH {
                if bits >> col & 1 == 1 {
                    fill_rect(
                        image,
                        top + row * scale,
                        x0 + col * scale,
                        scale,
                        scale,
                        colour,
                    );
                }
            }
        }
    }
}

/// Fills the `height × width` rectangle at (`top`, `left`), clipped to the image.
pub fn fill_rect(
    image: &mut Image,
    top: usize,
    left: usize,
    height: usize,
    width: usize,
    colour: [u8; 3],
) {
    for r in top..(top + height).min(image.height) {
        for c in left..(left + width).min(image.width) {
            image.set(r, c, colour);
        }
    }
}

/// Copies `source` into `target` with its top-left corner at (`top`, `left`).
pub fn paste(target: &mut Image, source: &Image, top: usize, left: usize) {
    for r in 0..source.height {
        for c in 0..source.width {
            target.set(top + r, left + c, source.get(r, c));
        }
    }
}

/// A ring of `radius` pixels (and `thickness`) centred on (`row`, `col`), clipped.
fn ring(image: &mut Image, row: f64, col: f64, radius: f64, thickness: f64, colour: [u8; 3]) {
    let reach = (radius + thickness).ceil() as i64;
    let (r0, c0) = (row.round() as i64, col.round() as i64);
    for dr in -reach..=reach {
        for dc in -reach..=reach {
            let (r, c) = (r0 + dr, c0 + dc);
            let d = ((r as f64 + 0.5 - row).powi(2) + (c as f64 + 0.5 - col).powi(2)).sqrt();
            if r >= 0 && c >= 0 && (d - radius).abs() <= thickness / 2.0 {
                image.set(r as usize, c as usize, colour);
            }
        }
    }
}

/// A line from (`r0`, `c0`) to (`r1`, `c1`) `width` pixels wide, clipped.
fn line(image: &mut Image, from: (f64, f64), to: (f64, f64), width: usize, colour: [u8; 3]) {
    let steps = ((to.0 - from.0).abs().max((to.1 - from.1).abs()).ceil() as usize).max(1);
    let half = (width.max(1) - 1) / 2;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        let r = from.0 + t * (to.0 - from.0);
        let c = from.1 + t * (to.1 - from.1);
        if r >= 0.0 && c >= 0.0 {
            let (r, c) = (r.round() as usize, c.round() as usize);
            fill_rect(
                image,
                r.saturating_sub(half),
                c.saturating_sub(half),
                width,
                width,
                colour,
            );
        }
    }
}

/// The range a colour map spans: `lo` is drawn darkest, `hi` brightest, values beyond
/// either end in its end colour, non-finite ones grey.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColourScale {
    pub lo: f32,
    pub hi: f32,
}

impl ColourScale {
    /// The range of the finite values of every field (0 to 1 when there is none), so that
    /// the maps it draws can be compared colour for colour.
    pub fn spanning<'a>(fields: impl IntoIterator<Item = &'a [f32]>) -> Self {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for v in fields.into_iter().flatten().filter(|v| v.is_finite()) {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        if lo > hi {
            return Self { lo: 0.0, hi: 1.0 };
        }
        Self { lo, hi }
    }

    fn fraction(&self, v: f32) -> f32 {
        let span = self.hi - self.lo;
        if span > 0.0 {
            (v - self.lo) / span
        } else {
            0.5
        }
    }

    /// The colour of `v`.
    pub fn colour(&self, v: f32) -> [u8; 3] {
        if v.is_finite() {
            viridis(self.fraction(v))
        } else {
            MISSING
        }
    }

    /// A `rows × cols` field through the scale, one pixel a cell.
    pub fn image(&self, values: &[f32], rows: usize, cols: usize) -> Image {
        let mut image = Image::filled(cols, rows, MISSING);
        for (i, &v) in values.iter().take(rows * cols).enumerate() {
            image.set(i / cols, i % cols, self.colour(v));
        }
        image
    }
}

/// A number as a tick label: whole numbers without decimals, else about three significant
/// digits; an exponent for magnitudes below 10⁻³ or from 10⁶.
pub fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{v:.2e}")
    } else if v.fract() == 0.0 || a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 || a == 0.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// The longest of 1, 2, 5 × 10ⁿ metres that fits in `at_most_m`.
fn scale_bar_length(at_most_m: f64) -> f64 {
    if !(at_most_m > 0.0 && at_most_m.is_finite()) {
        return 0.0;
    }
    let mut best = 0.0;
    let mut decade = 10f64.powf(at_most_m.log10().floor() - 1.0);
    for _ in 0..3 {
        for m in [1.0, 2.0, 5.0] {
            let length = m * decade;
            if length <= at_most_m {
                best = length;
            }
        }
        decade *= 10.0;
    }
    best
}

/// A map figure: title above, the map (`pixels_per_cell` pixels a cell), the colour bar
/// with `unit` to its right, a metre scale and the legend below.
pub struct MapFigure<'a> {
    pub title: String,
    pub values: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    /// Metres a cell; the scale bar is left out when unknown.
    pub cell_size_m: Option<f64>,
    pub scale: ColourScale,
    /// What the colours measure, e.g. `cost (nats a cell length)`.
    pub unit: &'a str,
    /// Demonstration cells, first the start, last the goal.
    pub demonstration: Option<&'a [(usize, usize)]>,
    /// A planned path drawn over the map (its start and goal marked like a demonstration's).
    pub planned: Option<&'a [(usize, usize)]>,
    pub pixels_per_cell: usize,
}

impl<'a> MapFigure<'a> {
    /// A `rows × cols` map of `values` on `scale`, with no metre scale, demonstration or
    /// planned path (set those fields as needed) at [`MapFigure::pixels_per_cell_for`].
    pub fn new(
        title: String,
        values: &'a [f32],
        (rows, cols): (usize, usize),
        scale: ColourScale,
        unit: &'a str,
    ) -> Self {
        Self {
            title,
            values,
            rows,
            cols,
            cell_size_m: None,
            scale,
            unit,
            demonstration: None,
            planned: None,
            pixels_per_cell: Self::pixels_per_cell_for(rows, cols),
        }
    }

    /// The line under the map that says what the colours measure.
    /// Grey is named only when some cell has no value (drawn grey): a channel that is
    /// defined everywhere, or a cost map, has none.
    fn unit_line(&self) -> String {
        if self.values.iter().any(|v| !v.is_finite()) {
            format!(
                "colour: {}; grey: no value (unseen or unreachable)",
                self.unit
            )
        } else {
            format!("colour: {}", self.unit)
        }
    }

    /// At least 4 pixels a cell (a 100 × 100 map is 400 px across), up to 8 for small maps;
    /// grids over 1024 cells across get fewer, down to 1, so a picture stays within about
    /// 4096 px (50 MB of pixels).
    pub fn pixels_per_cell_for(rows: usize, cols: usize) -> usize {
        let across = rows.max(cols).max(1);
        if across > 1024 {
            (4096 / across).max(1)
        } else {
            (400 / across).clamp(4, 8)
        }
    }

    pub fn render(&self) -> Image {
        const MARGIN: usize = 8;
        const BAR_W: usize = 16;
        let f = self.pixels_per_cell.max(1);
        let (map_h, map_w) = (self.rows * f, self.cols * f);
        let mid = 0.5 * (self.scale.lo + self.scale.hi);
        let tick_w = [self.scale.lo, mid, self.scale.hi]
            .map(|v| text_width(&tick_label(f64::from(v)), 1))
            .into_iter()
            .max()
            .unwrap_or(0);
        let title_h = 2 * GLYPH + 2 * MARGIN;
        let legend_h = 3 * (GLYPH + 6) + MARGIN;
        let width = (MARGIN + map_w + MARGIN + BAR_W + 4 + tick_w + MARGIN)
            .max(text_width(&self.title, 2) + 2 * MARGIN)
            .max(text_width(&self.unit_line(), 1) + 2 * MARGIN);
        let height = title_h + map_h + MARGIN + legend_h;
        let mut image = Image::filled(width, height, WHITE);
        draw_text(&mut image, MARGIN, MARGIN, &self.title, INK, 2);

        // The map, the demonstration and the planned path.
        let mut map = self
            .scale
            .image(self.values, self.rows, self.cols)
            .upscale(f);
        let centre =
            |(r, c): (usize, usize)| ((r as f64 + 0.5) * f as f64, (c as f64 + 0.5) * f as f64);
        let mark = |map: &mut Image, cells: &[(usize, usize)], colour: [u8; 3]| {
            for pair in cells.windows(2) {
                line(
                    map,
                    centre(pair[0]),
                    centre(pair[1]),
                    (f / 2).max(1),
                    colour,
                );
            }
            if let [only] = cells {
                let (r, c) = centre(*only);
                ring(map, r, c, f as f64 * 0.5, 2.0, colour);
            }
        };
        if let Some(cells) = self.demonstration {
            mark(&mut map, cells, WHITE);
        }
        if let Some(cells) = self.planned {
            mark(&mut map, cells, PLANNED);
        }
        for cells in [self.demonstration, self.planned].into_iter().flatten() {
            if let (Some(&s), Some(&g)) = (cells.first(), cells.last()) {
                let radius = (2.0 * f as f64).max(6.0);
                for (cell, colour) in [(s, START), (g, GOAL)] {
                    let (r, c) = centre(cell);
                    ring(&mut map, r, c, radius, 4.0, BLACK);
                    ring(&mut map, r, c, radius, 2.0, colour);
                }
            }
        }
        let top = title_h;
        paste(&mut image, &map, top, MARGIN);

        // The colour bar: high at the top, with the range's ends and middle labelled.
        let bar_left = MARGIN + map_w + MARGIN;
        for r in 0..map_h {
            let t = 1.0 - r as f32 / (map_h.max(2) - 1) as f32;
            let v = self.scale.lo + t * (self.scale.hi - self.scale.lo);
            fill_rect(
                &mut image,
                top + r,
                bar_left,
                1,
                BAR_W,
                self.scale.colour(v),
            );
        }
        let label_left = bar_left + BAR_W + 4;
        // As many labels as fit without overprinting: the top, then the bottom, the middle.
        let mut labels = vec![(self.scale.hi, top)];
        if map_h >= 2 * GLYPH + 2 {
            labels.push((self.scale.lo, top + map_h - GLYPH));
        }
        if map_h >= 3 * GLYPH + 4 {
            labels.push((mid, top + map_h / 2 - GLYPH / 2));
        }
        for (v, r) in labels {
            draw_text(&mut image, r, label_left, &tick_label(f64::from(v)), INK, 1);
        }

        // Below: metre scale, the unit, the legend.
        let mut y = top + map_h + MARGIN;
        if let Some(cell) = self.cell_size_m.filter(|c| *c > 0.0 && c.is_finite()) {
            let metres = scale_bar_length(0.3 * self.cols as f64 * cell);
            let px = (metres / cell * f as f64).round() as usize;
            if px > 0 {
                fill_rect(&mut image, y + 2, MARGIN, 4, px, INK);
                let label = format!("{} m", tick_label(metres));
                draw_text(&mut image, y, MARGIN + px + 6, &label, INK, 1);
            }
        }
        y += GLYPH + 6;
        draw_text(&mut image, y, MARGIN, &self.unit_line(), INK, 1);
        y += GLYPH + 6;
        let mut left = MARGIN;
        let mut legend = |image: &mut Image, colour: [u8; 3], text: &str| {
            fill_rect(image, y, left, GLYPH, GLYPH, BLACK);
            fill_rect(image, y + 1, left + 1, GLYPH - 2, GLYPH - 2, colour);
            draw_text(image, y, left + GLYPH + 4, text, INK, 1);
            left += GLYPH + 4 + text_width(text, 1) + 12;
        };
        if self.demonstration.is_some() {
            legend(&mut image, WHITE, "demonstration");
        }
        if self.planned.is_some() {
            legend(&mut image, PLANNED, "planned path");
        }
        if self.demonstration.is_some() || self.planned.is_some() {
            legend(&mut image, START, "start");
            legend(&mut image, GOAL, "goal");
        }
        image
    }
}

/// Images in a grid under a header row of column labels; every cell as large as the
/// largest image.
pub fn labelled_grid(images: &[Image], labels: &[String], gap: usize) -> Image {
    let columns = labels.len().max(1);
    let header = GLYPH + 2 * gap;
    let grid = Image::tile(images, columns, gap, WHITE);
    let cell_w = images.iter().map(|i| i.width).max().unwrap_or(0);
    let mut out = Image::filled(grid.width, grid.height + header, WHITE);
    paste(&mut out, &grid, header, 0);
    for (k, label) in labels.iter().enumerate() {
        // Labels longer than the column are cut to fit.
        let fits = (cell_w / GLYPH).max(1);
        let shown: String = label.chars().take(fits).collect();
        let left = gap + k * (cell_w + gap);
        draw_text(&mut out, gap, left, &shown, INK, 1);
    }
    out
}

/// One line of a [`LinePlot`].
pub struct Series {
    pub name: String,
    pub colour: [u8; 3],
    /// (x, y) in data units; non-finite points break the line.
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// A line plot with axes, ticks and a legend.
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// About `count` round tick values covering [lo, hi].
fn ticks(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return vec![lo];
    }
    let raw = (hi - lo) / count.max(1) as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * magnitude);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

impl LinePlot {
    pub fn render(&self, width: usize, height: usize) -> Image {
        const MARGIN: usize = 10;
        let mut image = Image::filled(width, height, WHITE);
        draw_text(&mut image, MARGIN, MARGIN, &self.title, INK, 2);
        let points = || {
            self.series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
        };
        let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in points() {
            x_lo = x_lo.min(x);
            x_hi = x_hi.max(x);
            y_lo = y_lo.min(y);
            y_hi = y_hi.max(y);
        }
        if x_lo > x_hi {
            (x_lo, x_hi, y_lo, y_hi) = (0.0, 1.0, 0.0, 1.0);
        }
        if x_hi <= x_lo {
            x_hi = x_lo + 1.0;
        }
        let pad = ((y_hi - y_lo) * 0.05).max(1e-6 * y_hi.abs().max(1.0));
        let (y_lo, y_hi) = (y_lo - pad, y_hi + pad);
        let legend_h = self.series.len() * (GLYPH + 4);
        let top = 2 * GLYPH + 2 * MARGIN + legend_h;
        let left = text_width("000.00", 1) + 2 * MARGIN + GLYPH;
        let bottom = height.saturating_sub(2 * GLYPH + 3 * MARGIN);
        let right = width.saturating_sub(MARGIN * 2);
        if bottom <= top + 10 || right <= left + 10 {
            return image;
        }
        let px = |x: f64| left as f64 + (x - x_lo) / (x_hi - x_lo) * (right - left) as f64;
        let py = |y: f64| bottom as f64 - (y - y_lo) / (y_hi - y_lo) * (bottom - top) as f64;
        // Axes, ticks and their labels.
        fill_rect(&mut image, top, left, bottom - top + 1, 1, INK);
        fill_rect(&mut image, bottom, left, 1, right - left + 1, INK);
        for y in ticks(y_lo, y_hi, 5) {
            let r = py(y).round() as usize;
            fill_rect(&mut image, r, left.saturating_sub(4), 1, 4, INK);
            fill_rect(&mut image, r, left + 1, 1, right - left, [225, 225, 225]);
            let label = tick_label(y);
            let lx = left.saturating_sub(6 + text_width(&label, 1));
            draw_text(&mut image, r.saturating_sub(GLYPH / 2), lx, &label, INK, 1);
        }
        for x in ticks(x_lo, x_hi, 8) {
            let c = px(x).round() as usize;
            fill_rect(&mut image, bottom + 1, c, 4, 1, INK);
            let label = tick_label(x);
            let lx = c.saturating_sub(text_width(&label, 1) / 2);
            draw_text(&mut image, bottom + 8, lx, &label, INK, 1);
        }
        let x_label_left =
            (left + right) / 2 - text_width(&self.x_label, 1).min((left + right) / 2) / 2;
        draw_text(
            &mut image,
            bottom + 8 + GLYPH + MARGIN,
            x_label_left,
            &self.x_label,
            INK,
            1,
        );
        draw_text(
            &mut image,
            top.saturating_sub(GLYPH + 4),
            MARGIN,
            &self.y_label,
            INK,
            1,
        );
        // The lines, then the legend above the plot.
        for s in &self.series {
            let mut previous: Option<(f64, f64)> = None;
            for (k, &(x, y)) in s.points.iter().enumerate() {
                if !(x.is_finite() && y.is_finite()) {
                    previous = None;
                    continue;
                }
                let here = (py(y), px(x));
                if let Some(p) = previous {
                    if s.dashed {
                        dashed_line(&mut image, p, here, s.colour);
                    } else {
                        line(&mut image, p, here, 2, s.colour);
                    }
                }
                if !s.dashed || s.points.len() == 1 || k == 0 {
                    fill_rect(
                        &mut image,
                        (here.0 as usize).saturating_sub(2),
                        (here.1 as usize).saturating_sub(2),
                        5,
                        5,
                        s.colour,
                    );
                }
                previous = Some(here);
            }
        }
        for (k, s) in self.series.iter().enumerate() {
            let y = 2 * GLYPH + 2 * MARGIN + k * (GLYPH + 4) - GLYPH;
            if s.dashed {
                fill_rect(&mut image, y + 3, left, 2, 9, s.colour);
                fill_rect(&mut image, y + 3, left + 15, 2, 9, s.colour);
            } else {
                fill_rect(&mut image, y + 3, left, 2, 24, s.colour);
            }
            draw_text(&mut image, y, left + 30, &s.name, INK, 1);
        }
        image
    }
}

fn dashed_line(image: &mut Image, from: (f64, f64), to: (f64, f64), colour: [u8; 3]) {
    let length = ((to.0 - from.0).powi(2) + (to.1 - from.1).powi(2)).sqrt();
    let dashes = (length / 8.0).ceil().max(1.0) as usize;
    for i in (0..dashes).step_by(2) {
        let (a, b) = (
            i as f64 / dashes as f64,
            ((i + 1) as f64 / dashes as f64).min(1.0),
        );
        let at = |t: f64| (from.0 + t * (to.0 - from.0), from.1 + t * (to.1 - from.1));
        line(image, at(a), at(b), 2, colour);
    }
}

/// What the colours of every cost picture measure: the MDP charges a move `len(a)·cost(s)`
/// nats of log-likelihood, `len` in cells (docs/mdp.md).
pub const COST_UNIT: &str = "cost, nats per cell length";

/// A cost map's figure: `cost` (`rows × cols`) on `scale`, its colour bar in [`COST_UNIT`],
/// metre scale at `cell_size_m`; set `demonstration` or `planned` on it to draw a path.
pub fn cost_figure<'a>(
    title: String,
    cost: &'a [f32],
    shape: (usize, usize),
    cell_size_m: f64,
    scale: ColourScale,
) -> MapFigure<'a> {
    MapFigure {
        cell_size_m: Some(cell_size_m),
        ..MapFigure::new(title, cost, shape, scale, COST_UNIT)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(image: &Image, colour: [u8; 3]) -> usize {
        image.pixels.chunks(3).filter(|p| *p == colour).count()
    }

    #[test]
    fn text_draws_the_glyphs_ink_and_nothing_outside_its_box() {
        let mut image = Image::filled(40, 20, WHITE);
        draw_text(&mut image, 2, 3, "Hi", BLACK, 1);
        let inked: Vec<(usize, usize)> = (0..20)
            .flat_map(|r| (0..40).map(move |c| (r, c)))
            .filter(|&(r, c)| image.get(r, c) == BLACK)
            .collect();
        assert!(inked.len() > 10, "{}", inked.len());
        assert!(inked
            .iter()
            .all(|&(r, c)| (2..10).contains(&r) && (3..19).contains(&c)));
        // Doubled, four times the ink; text past the edge is clipped, not a panic.
        let mut big = Image::filled(40, 20, WHITE);
        draw_text(&mut big, 2, 3, "Hi", BLACK, 2);
        assert_eq!(count(&big, BLACK), 4 * inked.len());
        draw_text(&mut big, 15, 35, "clipped ±", BLACK, 3);
        assert_eq!(text_width("abc", 2), 48);
    }

    #[test]
    fn a_shared_scale_gives_equal_costs_equal_colours_across_maps() {
        let a = [1.0f32, 2.0, 3.0, f32::NAN];
        let b = [2.0f32, 5.0, 2.0, 2.0];
        let scale = ColourScale::spanning([&a[..], &b[..]]);
        assert_eq!((scale.lo, scale.hi), (1.0, 5.0));
        let (ia, ib) = (scale.image(&a, 2, 2), scale.image(&b, 2, 2));
        assert_eq!(ia.get(0, 1), ib.get(0, 0), "cost 2 in both");
        assert_eq!(ia.get(1, 1), MISSING);
        assert_eq!(ib.get(0, 1), viridis(1.0));
        // Beyond the range: the end colours.
        let narrow = ColourScale { lo: 2.0, hi: 3.0 };
        assert_eq!(narrow.colour(10.0), viridis(1.0));
        assert_eq!(narrow.colour(-10.0), viridis(0.0));
        assert_eq!(
            ColourScale::spanning([&[f32::NAN][..]]),
            ColourScale { lo: 0.0, hi: 1.0 }
        );
    }

    #[test]
    fn scale_bars_are_round_lengths_that_fit() {
        assert_eq!(scale_bar_length(7.5), 5.0);
        assert_eq!(scale_bar_length(2.5), 2.0);
        assert_eq!(scale_bar_length(10.0), 10.0);
        assert_eq!(scale_bar_length(0.3), 0.2);
        assert_eq!(scale_bar_length(0.0), 0.0);
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(tick_label(6.1234), "6.12");
        assert_eq!(tick_label(36.82), "36.8");
        assert_eq!(tick_label(20.0), "20");
        assert_eq!(tick_label(0.0004), "4.00e-4");
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(MapFigure::pixels_per_cell_for(4096, 10), 1);
        assert_eq!(MapFigure::pixels_per_cell_for(1000, 10), 4);
    }

    #[test]
    fn a_map_figure_holds_the_map_its_bar_and_the_marked_start_and_goal() {
        let (rows, cols) = (30, 40);
        let values: Vec<f32> = (0..rows * cols).map(|i| (i % cols) as f32).collect();
        let demo: Vec<(usize, usize)> = (5..25).map(|r| (r, 20)).collect();
        let figure = MapFigure {
            cell_size_m: Some(0.25),
            demonstration: Some(&demo),
            ..MapFigure::new(
                "sample 0 - fcn".into(),
                &values,
                (rows, cols),
                ColourScale::spanning([&values[..]]),
                "cost",
            )
        };
        assert_eq!(figure.pixels_per_cell, 8);
        let image = figure.render();
        assert!(image.width >= cols * 8 && image.height >= rows * 8);
        assert!(count(&image, START) > 20, "the start ring");
        assert!(count(&image, GOAL) > 20, "the goal ring");
        // The bar runs the whole scale: its end colours are on the picture.
        assert!(count(&image, viridis(1.0)) > 0 && count(&image, viridis(0.0)) > 0);
    }

    #[test]
    fn the_caption_names_grey_only_when_a_cell_is_drawn_grey() {
        let scale = ColourScale { lo: 0.0, hi: 1.0 };
        let full = [0.5f32; 6];
        let figure = MapFigure::new("t".into(), &full, (2, 3), scale, "cost");
        assert_eq!(figure.unit_line(), "colour: cost");
        let holed = [0.5, f32::NAN, 0.5, 0.5, 0.5, 0.5];
        let figure = MapFigure::new("t".into(), &holed, (2, 3), scale, "cost");
        assert!(
            figure.unit_line().contains("grey"),
            "{}",
            figure.unit_line()
        );
    }

    #[test]
    fn a_line_plot_draws_each_series_in_its_colour() {
        let plot = LinePlot {
            title: "training".into(),
            x_label: "epoch".into(),
            y_label: "NLL".into(),
            series: vec![
                Series {
                    name: "train".into(),
                    colour: [200, 0, 0],
                    points: vec![(1.0, 40.0), (2.0, 38.0), (3.0, f64::NAN), (4.0, 36.0)],
                    dashed: false,
                },
                Series {
                    name: "constant".into(),
                    colour: [0, 0, 200],
                    points: vec![(1.0, 41.0), (4.0, 41.0)],
                    dashed: true,
                },
            ],
        };
        let image = plot.render(480, 320);
        assert!(count(&image, [200, 0, 0]) > 100);
        assert!(count(&image, [0, 0, 200]) > 50);
        // A plot without points is an empty frame, not a panic.
        let empty = LinePlot {
            series: Vec::new(),
            ..plot
        };
        empty.render(100, 60);
        empty.render(20, 10);
    }

    #[test]
    fn grid_labels_sit_above_their_columns() {
        let images = vec![Image::filled(50, 30, [0, 0, 255]); 4];
        let labels: Vec<String> = ["mean_height", "visibility"].map(String::from).to_vec();
        let grid = labelled_grid(&images, &labels, 4);
        assert_eq!(grid.width, 2 * 50 + 3 * 4);
        assert_eq!(grid.height, 2 * 30 + 3 * 4 + 8 + 8);
        let header_ink = (0..16)
            .flat_map(|r| (0..grid.width).map(move |c| (r, c)))
            .filter(|&(r, c)| grid.get(r, c) == INK)
            .count();
        assert!(header_ink > 20);
    }
}
