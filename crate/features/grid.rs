//! The feature grid: cells in row-major order with `c` values each, its bilinear resampling, and which cells
//! an object mask covers.

use super::FeaturesError;
use crate::capture::Mask;
use crate::crop::Rgb;

/// Fewest foreground cells an image may have: 3 principal components need 4 samples (the centred
/// samples span at most n - 1 dimensions).
pub const MIN_FOREGROUND_CELLS: usize = 4;

/// Features on a regular grid of cells over an image (row-major cells, `c` floats each).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureGrid {
    /// Rows of cells.
    pub h: usize,
    /// Cells per row.
    pub w: usize,
    /// Values per cell.
    pub c: usize,
    /// `h * w * c` values: cell (x, y) holds `data[(y * w + x) * c..][..c]`.
    pub data: Vec<f32>,
}

/// Source indices and weight of the upper one along one axis: half-pixel centres, positions outside the
/// source clamped to its edge (as torch's `interpolate(mode="bilinear", align_corners=False)`).
fn axis_taps(n_in: usize, n_out: usize) -> Vec<(usize, usize, f32)> {
    (0..n_out)
        .map(|o| {
            let s =
                ((o as f64 + 0.5) * n_in as f64 / n_out as f64 - 0.5).clamp(0.0, (n_in - 1) as f64);
            let lo = s.floor() as usize;
            (lo, (lo + 1).min(n_in - 1), (s - lo as f64) as f32)
        })
        .collect()
}

impl FeatureGrid {
    /// The values of cell `i` (= y * w + x).
    pub fn cell(&self, i: usize) -> &[f32] {
        &self.data[i * self.c..(i + 1) * self.c]
    }

    /// An RGB image as a grid of pixels with 3 values each.
    pub fn from_rgb(rgb: &Rgb) -> Self {
        Self {
            h: rgb.height as usize,
            w: rgb.width as usize,
            c: 3,
            data: rgb.data.as_flattened().to_vec(),
        }
    }

    /// The grid as an RGB image; the caller keeps `c == 3`.
    pub(crate) fn to_rgb(&self) -> Rgb {
        Rgb {
            width: self.w as u32,
            height: self.h as u32,
            data: self
                .data
                .chunks_exact(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect(),
        }
    }

    /// Bilinear resampling to `h` x `w` cells (half-pixel centres, edges clamped); an empty grid gives
    /// zeros.
    pub fn resized(&self, h: usize, w: usize) -> Self {
        let c = self.c;
        let mut data = vec![0.0; h * w * c];
        if self.h == 0 || self.w == 0 {
            return Self { h, w, c, data };
        }
        let (ys, xs) = (axis_taps(self.h, h), axis_taps(self.w, w));
        for (y, &(y0, y1, fy)) in ys.iter().enumerate() {
            for (x, &(x0, x1, fx)) in xs.iter().enumerate() {
                let out = &mut data[(y * w + x) * c..][..c];
                for (src, wgt) in [
                    ((y0, x0), (1.0 - fy) * (1.0 - fx)),
                    ((y0, x1), (1.0 - fy) * fx),
                    ((y1, x0), fy * (1.0 - fx)),
                    ((y1, x1), fy * fx),
                ] {
                    if wgt == 0.0 {
                        continue;
                    }
                    let cell = self.cell(src.0 * self.w + src.1);
                    for (o, v) in out.iter_mut().zip(cell) {
                        *o += wgt * v;
                    }
                }
            }
        }
        Self { h, w, c, data }
    }

    /// Scales every cell to unit Euclidean length (a zero cell stays zero).
    pub(crate) fn l2_normalise_cells(&mut self) {
        for cell in self.data.chunks_exact_mut(self.c) {
            let norm = cell.iter().map(|v| v * v).sum::<f32>().sqrt();
            if norm > 0.0 {
                cell.iter_mut().for_each(|v| *v /= norm);
            }
        }
    }

    /// Cells side by side: the channels of `self` then those of `other` (same `h` and `w`).
    pub(crate) fn concat_channels(&self, other: &Self) -> Self {
        let c = self.c + other.c;
        let mut data = Vec::with_capacity(self.h * self.w * c);
        for i in 0..self.h * self.w {
            data.extend_from_slice(self.cell(i));
            data.extend_from_slice(other.cell(i));
        }
        Self {
            h: self.h,
            w: self.w,
            c,
            data,
        }
    }

    /// Which cells the mask covers, when the grid spans the mask's image (area downsampling): a cell is
    /// foreground if the mask's area inside it is not 0. `what` names the image in the error when fewer
    /// than [`MIN_FOREGROUND_CELLS`] cells are foreground.
    pub fn foreground(&self, mask: &Mask, what: &str) -> Result<Foreground, FeaturesError> {
        // Pixel x spans [x, x + 1) of the mask, cell j spans [j, j + 1) * mask_w / w: pixel x overlaps
        // cells x * w / mask_w ..= ((x + 1) * w - 1) / mask_w.
        let span = |p: usize, cells: usize, pixels: usize| {
            (p * cells / pixels)..=(((p + 1) * cells - 1) / pixels).min(cells - 1)
        };
        let mut cells = vec![false; self.h * self.w];
        let (mw, mh) = (mask.width as usize, mask.height as usize);
        let rows = if cells.is_empty() { 0 } else { mh };
        for y in 0..rows {
            for x in (0..mw).filter(|&x| mask.data[y * mw + x]) {
                for cy in span(y, self.h, mh) {
                    for cx in span(x, self.w, mw) {
                        cells[cy * self.w + cx] = true;
                    }
                }
            }
        }
        let count = cells.iter().filter(|&&f| f).count();
        if count < MIN_FOREGROUND_CELLS {
            return Err(FeaturesError::TooFewCells {
                what: what.to_string(),
                cells: count,
                grid: (self.w, self.h),
                cell_pixels: mw as f64 / self.w as f64,
            });
        }
        Ok(Foreground { cells })
    }
}

/// The foreground cells of a grid: at least [`MIN_FOREGROUND_CELLS`] of them.
#[derive(Debug, Clone, PartialEq)]
pub struct Foreground {
    cells: Vec<bool>,
}

impl Foreground {
    /// One flag per cell, row-major.
    pub fn cells(&self) -> &[bool] {
        &self.cells
    }

    /// Indices of the foreground cells, in order.
    pub fn indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.cells
            .iter()
            .enumerate()
            .filter(|(_, &f)| f)
            .map(|(i, _)| i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_matches_half_pixel_bilinear() {
        // 1 x 2 -> 1 x 4: samples at source x = -0.25, 0.25, 0.75, 1.25, clamped to [0, 1].
        let g = FeatureGrid {
            h: 1,
            w: 2,
            c: 1,
            data: vec![0.0, 4.0],
        };
        assert_eq!(g.resized(1, 4).data, vec![0.0, 1.0, 3.0, 4.0]);
        assert_eq!(g.resized(1, 2), g);
    }

    #[test]
    fn foreground_marks_cells_under_set_pixels() {
        let g = FeatureGrid {
            h: 2,
            w: 2,
            c: 1,
            data: vec![0.0; 4],
        };
        let mut mask = Mask::new(3, 4);
        // Column 1 of 3 straddles both cell columns; row 3 is in the lower cell row.
        mask.set(1, 3, true);
        assert!(matches!(
            g.foreground(&mask, "t"),
            Err(FeaturesError::TooFewCells { cells: 2, .. })
        ));
        mask.set(0, 0, true);
        mask.set(2, 0, true);
        let f = g.foreground(&mask, "t").expect("4 cells");
        assert_eq!(f.cells(), &[true, true, true, true][..]);
        mask.data.fill(false);
        mask.set(2, 0, true);
        mask.set(1, 1, true);
        // Pixel (1, 1) covers cells x 0..=1, row 0 only (rows [1, 2) of 4 fall in cell row 0).
        assert!(matches!(
            g.foreground(&mask, "t"),
            Err(FeaturesError::TooFewCells { cells: 2, .. })
        ));
    }
}
