//! Maps that are not learned at all, the floor a learned extractor must beat (issue "Semantic maps that
//! earn their keep"): on the working image, each cell of 8 x 8 pixels holds its mean colour (opponent
//! axes) and a histogram of gradient orientations weighted by gradient magnitude (8 unsigned bins,
//! each gradient split linearly between its two nearest bins), at three scales: the cell, and the 2 x 2
//! and 4 x 4 blocks of cells around it (pooled, then bilinearly upsampled to the cell grid). Every scale's
//! colour and orientation parts are L2-normalised per cell on their own, as a CNN's layers are.

use super::grid::FeatureGrid;
use crate::crop::Rgb;

/// Pixels per cell side (the finest scale).
pub(super) const CELL: usize = 8;
/// Orientation bins over [0, pi).
const BINS: usize = 8;
/// Block sides, in cells, of the coarser scales.
const SCALES: [usize; 3] = [1, 2, 4];

/// Per-pixel colour on opponent axes: red-green, yellow-blue, intensity.
fn opponent(p: &[f32]) -> [f32; 3] {
    let (r, g, b) = (p[0], p[1], p[2]);
    [
        (r - g) * std::f32::consts::FRAC_1_SQRT_2,
        (r + g - 2.0 * b) / 6f32.sqrt(),
        (r + g + b) / 3f32.sqrt(),
    ]
}

/// Cell sums of colour and orientation over the `s` x `s` image in `px` (3 values per pixel).
fn cell_sums(px: &FeatureGrid) -> FeatureGrid {
    let (s, n) = (px.w, px.w / CELL);
    let c = 3 + BINS;
    let mut cells = FeatureGrid {
        h: n,
        w: n,
        c,
        data: vec![0.0; n * n * c],
    };
    let intensity = |x: usize, y: usize| opponent(px.cell(y * s + x))[2];
    for y in 0..n * CELL {
        for x in 0..n * CELL {
            let cell = &mut cells.data[((y / CELL) * n + x / CELL) * c..][..c];
            for (sum, v) in cell.iter_mut().zip(opponent(px.cell(y * s + x))) {
                *sum += v;
            }
            let gx = intensity((x + 1).min(s - 1), y) - intensity(x.saturating_sub(1), y);
            let gy = intensity(x, (y + 1).min(s - 1)) - intensity(x, y.saturating_sub(1));
            let magnitude = (gx * gx + gy * gy).sqrt();
            if magnitude == 0.0 {
                continue;
            }
            let angle = gy.atan2(gx).rem_euclid(std::f32::consts::PI);
            let at = angle / std::f32::consts::PI * BINS as f32 - 0.5;
            let lo = at.floor();
            let frac = at - lo;
            let bin = |b: f32| 3 + (b as i64).rem_euclid(BINS as i64) as usize;
            cell[bin(lo)] += magnitude * (1.0 - frac);
            cell[bin(lo + 1.0)] += magnitude * frac;
        }
    }
    cells
}

/// Sums over `block` x `block` cells (the last block takes what is left), upsampled back to the grid.
fn pooled(cells: &FeatureGrid, block: usize) -> FeatureGrid {
    let (n, c) = (cells.w, cells.c);
    let m = n.div_ceil(block);
    let mut out = FeatureGrid {
        h: m,
        w: m,
        c,
        data: vec![0.0; m * m * c],
    };
    for y in 0..n {
        for x in 0..n {
            let dst = &mut out.data[((y / block) * m + x / block) * c..][..c];
            for (d, v) in dst.iter_mut().zip(cells.cell(y * n + x)) {
                *d += v;
            }
        }
    }
    out.resized(n, n)
}

/// The channels `range` of every cell, L2-normalised per cell.
fn normalised_part(grid: &FeatureGrid, range: std::ops::Range<usize>) -> FeatureGrid {
    let c = range.len();
    let mut part = FeatureGrid {
        h: grid.h,
        w: grid.w,
        c,
        data: (0..grid.h * grid.w)
            .flat_map(|i| grid.cell(i)[range.clone()].to_vec())
            .collect(),
    };
    part.l2_normalise_cells();
    part
}

/// The statistics grid of `rgb` at working side `side` (a multiple of [`CELL`]): `side / CELL` cells a
/// side, 3 scales x (3 colour + 8 orientation) channels.
#[cfg_attr(target_arch = "wasm32", allow(dead_code))] // native only (see `statistics_of`)
pub(super) fn statistics_grid(rgb: &Rgb, side: usize) -> FeatureGrid {
    let cells = cell_sums(&FeatureGrid::from_rgb(rgb).resized(side, side));
    SCALES
        .iter()
        .map(|&block| {
            let scale = if block == 1 {
                cells.clone()
            } else {
                pooled(&cells, block)
            };
            normalised_part(&scale, 0..3).concat_channels(&normalised_part(&scale, 3..3 + BINS))
        })
        .reduce(|a, b| a.concat_channels(&b))
        .expect("three scales")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(side: u32, f: impl Fn(u32, u32) -> [f32; 3]) -> Rgb {
        Rgb {
            width: side,
            height: side,
            data: (0..side * side).map(|i| f(i % side, i / side)).collect(),
        }
    }

    #[test]
    fn vertical_stripes_put_their_gradient_in_the_horizontal_bin() {
        let stripes = image(64, |x, _| [((x / 4) % 2) as f32; 3]);
        let grid = statistics_grid(&stripes, 64);
        assert_eq!((grid.h, grid.w, grid.c), (8, 8, 3 * (3 + BINS)));
        // Gradients along x have angle 0 (or pi): split between the first and last bins.
        let cell = grid.cell(3 * 8 + 3);
        let orientation = &cell[3..3 + BINS];
        let edge = orientation[0] + orientation[BINS - 1];
        let rest: f32 = orientation[1..BINS - 1].iter().sum();
        assert!(edge > 0.99 && rest < 1e-3, "{orientation:?}");
    }

    #[test]
    fn a_flat_image_has_colour_only_and_every_part_is_unit_length() {
        let flat = image(32, |_, _| [0.8, 0.2, 0.1]);
        let grid = statistics_grid(&flat, 32);
        for i in 0..grid.h * grid.w {
            let cell = grid.cell(i);
            for part in cell.chunks(3 + BINS) {
                let colour: f32 = part[..3].iter().map(|v| v * v).sum();
                assert!((colour - 1.0).abs() < 1e-5);
                assert!(part[3..].iter().all(|&v| v == 0.0));
            }
        }
    }
}
