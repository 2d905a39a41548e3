//! Pictures of maps: a perceptually ordered colour map over a scalar field, paths drawn
//! on top, images tiled into a grid, and PNG files written atomically.
//!
//! Every figure medirl produces (cost maps, feature channels, demonstrations) goes
//! through here, so they all share one colour scale convention: the finite values are
//! stretched over the full colour map, non-finite values (unseen cells, unreachable
//! states) are drawn in grey.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// The colour non-finite values are drawn in.
pub const MISSING: [u8; 3] = [96, 96, 96];

/// The viridis colour of `t` in [0, 1] (clamped; NaN is 0): matplotlib's default colour
/// map, its 256-entry table linearly interpolated (the `colorous` crate).
pub fn viridis(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    colorous::VIRIDIS.eval_continuous(f64::from(t)).into_array()
}

/// An RGB image, row-major, 3 bytes a pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
}

impl Image {
    /// A `width × height` image filled with one colour.
    pub fn filled(width: usize, height: usize, colour: [u8; 3]) -> Self {
        let pixels = colour
            .iter()
            .copied()
            .cycle()
            .take(width * height * 3)
            .collect();
        Image {
            width,
            height,
            pixels,
        }
    }

    /// A scalar field (row-major `height × width`) through the viridis colour map, the
    /// finite values stretched to [min, max]; non-finite values are [`MISSING`].
    pub fn from_field(values: &[f32], height: usize, width: usize) -> Self {
        assert_eq!(values.len(), height * width, "field is not height × width");
        let (lo, hi) = finite_range(values);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let mut pixels = Vec::with_capacity(values.len() * 3);
        for &v in values {
            let colour = if v.is_finite() {
                viridis((v - lo) / span)
            } else {
                MISSING
            };
            pixels.extend_from_slice(&colour);
        }
        Image {
            width,
            height,
            pixels,
        }
    }

    /// The colour at (`row`, `col`).
    pub fn get(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * self.width + col) * 3;
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    /// Sets (`row`, `col`) to `colour`; pixels outside the image are ignored.
    pub fn set(&mut self, row: usize, col: usize, colour: [u8; 3]) {
        if row < self.height && col < self.width {
            let i = (row * self.width + col) * 3;
            self.pixels[i..i + 3].copy_from_slice(&colour);
        }
    }

    /// Paints the given (row, col) cells, e.g. a demonstration, in `colour`.
    pub fn draw_cells(&mut self, cells: impl IntoIterator<Item = (usize, usize)>, colour: [u8; 3]) {
        for (row, col) in cells {
            self.set(row, col, colour);
        }
    }

    /// A demonstration as every picture of the project draws it: its cells white, its
    /// start cyan, its goal red.
    pub fn draw_demonstration(&mut self, cells: &[(usize, usize)]) {
        self.draw_cells(cells.iter().copied(), [255, 255, 255]);
        if let (Some(&(r0, c0)), Some(&(r1, c1))) = (cells.first(), cells.last()) {
            self.set(r0, c0, [0, 200, 255]);
            self.set(r1, c1, [255, 40, 40]);
        }
    }

    /// Each pixel repeated `factor × factor` times (nearest neighbour), for small grids.
    pub fn upscale(&self, factor: usize) -> Self {
        let factor = factor.max(1);
        let mut out = Image::filled(self.width * factor, self.height * factor, [0; 3]);
        for row in 0..out.height {
            for col in 0..out.width {
                out.set(row, col, self.get(row / factor, col / factor));
            }
        }
        out
    }

    /// Images laid out left to right, `columns` to a row, separated by `gap` pixels of
    /// `background`. Cells are as large as the largest image.
    pub fn tile(images: &[Image], columns: usize, gap: usize, background: [u8; 3]) -> Self {
        let columns = columns.max(1).min(images.len().max(1));
        let rows = images.len().div_ceil(columns).max(1);
        let cell_w = images.iter().map(|i| i.width).max().unwrap_or(0);
        let cell_h = images.iter().map(|i| i.height).max().unwrap_or(0);
        let width = columns * cell_w + (columns + 1) * gap;
        let height = rows * cell_h + (rows + 1) * gap;
        let mut out = Image::filled(width, height, background);
        for (k, image) in images.iter().enumerate() {
            let top = gap + (k / columns) * (cell_h + gap);
            let left = gap + (k % columns) * (cell_w + gap);
            for row in 0..image.height {
                for col in 0..image.width {
                    out.set(top + row, left + col, image.get(row, col));
                }
            }
        }
        out
    }

    /// Writes the image as an 8-bit RGB PNG. The file appears whole or not at all: it is
    /// written beside `path` under a temporary name, then renamed.
    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        let name = path
            .file_name()
            .ok_or_else(|| std::io::Error::other(format!("{}: not a file path", path.display())))?;
        let partial = path.with_file_name(format!(
            ".{}.partial-{}",
            name.to_string_lossy(),
            std::process::id()
        ));
        let result = (|| {
            let file = BufWriter::new(File::create(&partial)?);
            let mut encoder = png::Encoder::new(file, self.width as u32, self.height as u32);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
            writer
                .write_image_data(&self.pixels)
                .map_err(std::io::Error::other)?;
            writer.finish().map_err(std::io::Error::other)?;
            std::fs::rename(&partial, path)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&partial);
        }
        result
    }
}

/// The smallest and largest finite value, or (0, 0) when there is none.
pub fn finite_range(values: &[f32]) -> (f32, f32) {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for &v in values.iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        (0.0, 0.0)
    } else {
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_ends_and_missing() {
        let image = Image::from_field(&[0.0, 1.0, f32::NAN, f32::NEG_INFINITY, 0.5, 2.0], 2, 3);
        assert_eq!(image.get(0, 0), viridis(0.0));
        assert_eq!(image.get(1, 2), viridis(1.0));
        assert_eq!(image.get(0, 2), MISSING);
        assert_eq!(image.get(1, 0), MISSING);
        assert_eq!(image.get(1, 1), viridis(0.25));
        assert_ne!(viridis(0.0), viridis(1.0));
    }

    /// The 9-anchor table `viridis` interpolated before it used `colorous`, kept as the
    /// reference. Its anchors are viridis at 0, 0.1, ..., 0.7 and 1 (0.8 and 0.9 were
    /// missing), although it spread them evenly over [0, 1].
    const OLD_ANCHORS: [[f32; 3]; 9] = [
        [0.267, 0.005, 0.329],
        [0.283, 0.141, 0.458],
        [0.254, 0.265, 0.530],
        [0.207, 0.372, 0.553],
        [0.164, 0.471, 0.558],
        [0.128, 0.567, 0.551],
        [0.135, 0.659, 0.518],
        [0.267, 0.749, 0.441],
        [0.993, 0.906, 0.144],
    ];

    #[test]
    fn viridis_agrees_with_the_old_anchor_table() {
        // The ends are viridis's own end colours, #440154 and #fde725.
        assert_eq!(viridis(0.0), [0x44, 0x01, 0x54]);
        assert_eq!(viridis(1.0), [0xfd, 0xe7, 0x25]);
        assert_eq!(viridis(f32::NAN), viridis(0.0));
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(7.0), viridis(1.0));
        let positions = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0];
        let mut worst = 0.0f32;
        for (anchor, t) in OLD_ANCHORS.iter().zip(positions) {
            let new = viridis(t);
            for k in 0..3 {
                worst = worst.max((f32::from(new[k]) - anchor[k] * 255.0).abs());
            }
        }
        // Measured: at most 2.08 of 255 (red at 0.7; the anchors had 3 decimals, colorous
        // interpolates its 256-entry table and rounds to bytes).
        assert!(worst <= 2.5, "{worst} of 255");
    }

    #[test]
    fn constant_field_does_not_divide_by_zero() {
        let image = Image::from_field(&[3.0; 4], 2, 2);
        assert!(image.pixels.chunks(3).all(|p| p == viridis(0.0)));
    }

    #[test]
    fn tile_places_images_and_png_round_trips() {
        let a = Image::filled(2, 3, [255, 0, 0]);
        let b = Image::filled(3, 1, [0, 255, 0]);
        let tiled = Image::tile(&[a, b], 2, 1, [0, 0, 0]);
        assert_eq!((tiled.width, tiled.height), (1 + 3 + 1 + 3 + 1, 1 + 3 + 1));
        assert_eq!(tiled.get(1, 1), [255, 0, 0]);
        assert_eq!(tiled.get(1, 5), [0, 255, 0]);
        assert_eq!(tiled.get(2, 5), [0, 0, 0]);

        let dir = std::env::temp_dir().join(format!("medirl-picture-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.png");
        tiled.upscale(2).write_png(&path).unwrap();
        let decoder = png::Decoder::new(std::io::BufReader::new(File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (18, 10));
        assert_eq!(&buf[..3], &[0, 0, 0]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
