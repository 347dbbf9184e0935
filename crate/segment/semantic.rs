//! A foreground prior for the query's box segmentation from semantic features: what the object looks
//! like to the feature extractor is learnt from the reference (RGB-D, so its mask from depth is reliable),
//! what the background looks like from the reference's surroundings and from the query outside its box,
//! and each feature cell of the query's box gets the probability that it is object.
//!
//! Both images are cut the same way: a square around the box (the reference's: its mask's tight box)
//! with [`PriorOptions::margin`] of the box's longer side on each side, unmasked, brought to the
//! extractor's working size (area-averaged where that shrinks it). A cell is a foreground prototype where
//! the reference's mask covers at least [`PriorOptions::fg_cover`] of it, a background one where neither
//! the reference's mask nor the query's box touches it (cells mostly outside the image are dropped: they
//! are black padding). A query cell scores the mean cosine similarity of its `k` nearest foreground
//! prototypes minus that of its `k` nearest background ones; the score over a temperature is a logit.
//! A round of self-training follows: the box's most object-like cells join the foreground prototypes (the
//! query's own view of the object) and the box is scored again; without it the prior is worse than none
//! (BENCHMARKS.md, "A semantic prior for the query's mask").
//! The cells' probabilities are bilinearly interpolated to the query's pixels, as [`super::Hints::prior`]
//! takes them.

use super::{BoxPx, SegmentError};
use crate::capture::{Mask, Plane};
use crate::crop::Rgb;
use crate::features::{FeatureExtractor, FeatureGrid, FeaturesError};
use serde::{Deserialize, Serialize};

/// How the prior is made (printed with a result, so it can be reproduced).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PriorOptions {
    /// Margin around the box on each side of the square crop, as a fraction of the box's longer side.
    pub margin: f64,
    /// Nearest prototypes averaged on each side.
    pub k: usize,
    /// Temperature: the score (a difference of cosine similarities) is divided by it to give a logit.
    pub temperature: f64,
    /// Probabilities are kept inside [floor, 1 - floor].
    pub floor: f64,
    /// A reference cell is a foreground prototype when the mask covers at least this fraction of it.
    pub fg_cover: f64,
    /// Take background prototypes from the reference's surroundings.
    pub reference_background: bool,
    /// Take background prototypes from the query outside its box.
    pub query_background: bool,
    /// Cells within this many cells of the reference's mask or of the query's box are no background
    /// prototypes (a cell's features see its neighbours: next to the object it looks partly like it).
    pub gap: usize,
    /// Added to every logit (positive: more foreground).
    pub bias: f64,
    /// Rounds of self-training: the box's best and worst cells join the prototypes and the box is
    /// scored again (0: the reference's prototypes alone).
    pub rounds: usize,
    /// Fraction of the box's cells taken as foreground prototypes in a round.
    pub take_fg: f64,
    /// Fraction of the box's cells taken as background prototypes in a round.
    pub take_bg: f64,
    /// Keep each round's prototypes for the next (else every round starts from the reference's).
    pub replace: bool,
}

impl Default for PriorOptions {
    fn default() -> Self {
        Self {
            margin: 0.25,
            k: 5,
            temperature: 0.05,
            floor: 0.05,
            fg_cover: 0.5,
            reference_background: true,
            query_background: true,
            gap: 1,
            bias: 0.0,
            rounds: 1,
            take_fg: 0.3,
            take_bg: 0.0,
            replace: false,
        }
    }
}

impl PriorOptions {
    /// Refuses settings that cannot make a prior.
    pub fn check(&self) -> Result<(), SegmentError> {
        let ok = self.margin.is_finite()
            && (0.0..=4.0).contains(&self.margin)
            && self.k >= 1
            && self.temperature.is_finite()
            && self.temperature > 0.0
            && self.bias.is_finite()
            && self.gap <= 8
            && self.rounds <= 8
            && (0.0..=1.0).contains(&self.take_fg)
            && (0.0..=1.0).contains(&self.take_bg)
            && self.take_fg + self.take_bg <= 1.0
            && (0.0..0.5).contains(&self.floor)
            && (0.0..=1.0).contains(&self.fg_cover)
            && (self.reference_background || self.query_background);
        if ok {
            Ok(())
        } else {
            Err(SegmentError::BadHints(
                "the semantic prior's settings are out of range: margin 0-4, k >= 1, temperature \
                 > 0, finite bias, gap 0-8, rounds 0-8, take_fg + take_bg <= 1, floor in [0, 0.5), \
                 fg_cover in [0, 1], and at least one source of background"
                    .into(),
            ))
        }
    }
}

/// A square crop of an image around a box, in full-image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Square {
    /// Left edge (may be negative: the crop can pass the image's edge).
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Side.
    pub side: f64,
}

impl Square {
    /// The square centred on `b` with `margin` times its longer side on each side.
    pub fn around(b: &BoxPx, margin: f64) -> Self {
        let side = f64::from(b.w.max(b.h)) * (1.0 + 2.0 * margin);
        let (cx, cy) = (
            f64::from(b.x) + f64::from(b.w) / 2.0,
            f64::from(b.y) + f64::from(b.h) / 2.0,
        );
        Self {
            x0: cx - side / 2.0,
            y0: cy - side / 2.0,
            side,
        }
    }

    /// The crop at `n` x `n` pixels: each output pixel the mean of `m` x `m` samples over its
    /// footprint (m = 1 when the crop is enlarged, so bilinear; up to 8 when it is shrunk), black outside
    /// the image.
    pub fn sample(&self, img: &image::RgbImage, n: u32) -> Rgb {
        let (w, h) = img.dimensions();
        let step = self.side / f64::from(n);
        let m = step.ceil().clamp(1.0, 8.0) as u32;
        let bilinear = |x: f64, y: f64| -> [f32; 3] {
            let (fx, fy) = (x.floor(), y.floor());
            let (ax, ay) = ((x - fx) as f32, (y - fy) as f32);
            let mut acc = [0.0f32; 3];
            for (dx, dy, wgt) in [
                (0, 0, (1.0 - ax) * (1.0 - ay)),
                (1, 0, ax * (1.0 - ay)),
                (0, 1, (1.0 - ax) * ay),
                (1, 1, ax * ay),
            ] {
                let (sx, sy) = (fx as i64 + dx, fy as i64 + dy);
                if wgt > 0.0 && sx >= 0 && sy >= 0 && sx < i64::from(w) && sy < i64::from(h) {
                    let p = img.get_pixel(sx as u32, sy as u32).0;
                    for c in 0..3 {
                        acc[c] += wgt * f32::from(p[c]) / 255.0;
                    }
                }
            }
            acc
        };
        let mut out = Rgb::new(n, n);
        let inv = 1.0 / (m * m) as f32;
        for j in 0..n {
            for i in 0..n {
                let mut acc = [0.0f32; 3];
                for sj in 0..m {
                    for si in 0..m {
                        // Sub-sample centres over the output pixel's footprint; pixel centres at integers.
                        let x =
                            self.x0 + (f64::from(i) + (f64::from(si) + 0.5) / f64::from(m)) * step;
                        let y =
                            self.y0 + (f64::from(j) + (f64::from(sj) + 0.5) / f64::from(m)) * step;
                        let p = bilinear(x - 0.5, y - 0.5);
                        for c in 0..3 {
                            acc[c] += p[c];
                        }
                    }
                }
                out.set(i, j, acc.map(|v| v * inv));
            }
        }
        out
    }

    /// For each of the `g` x `g` cells, the fraction of it for which `inside(x, y)` holds, estimated on
    /// 4 x 4 points per cell (full-image pixel coordinates).
    pub fn cover(&self, g: usize, inside: impl Fn(f64, f64) -> bool) -> Vec<f64> {
        let cell = self.side / g as f64;
        let mut out = vec![0.0; g * g];
        for (idx, o) in out.iter_mut().enumerate() {
            let (cx, cy) = ((idx % g) as f64, (idx / g) as f64);
            let mut hit = 0u32;
            for s in 0..16 {
                let x = self.x0 + (cx + (f64::from(s % 4) + 0.5) / 4.0) * cell;
                let y = self.y0 + (cy + (f64::from(s / 4) + 0.5) / 4.0) * cell;
                hit += u32::from(inside(x, y));
            }
            *o = f64::from(hit) / 16.0;
        }
        out
    }
}

/// The features of one square crop: unit-length cells and where the crop lies.
#[derive(Debug, Clone)]
pub struct SquareFeatures {
    /// The crop in the image.
    pub square: Square,
    /// The cells, each of unit length.
    pub grid: FeatureGrid,
    /// Per cell, the fraction of it inside the image.
    pub in_image: Vec<f64>,
    /// The image's size.
    pub size: (u32, u32),
}

impl SquareFeatures {
    /// Runs the extractor on the square crop of `img` around `b` (see the module's description).
    pub fn extract(
        extractor: &FeatureExtractor,
        img: &image::RgbImage,
        b: &BoxPx,
        margin: f64,
    ) -> Result<Self, FeaturesError> {
        let square = Square::around(b, margin);
        let rgb = square.sample(img, extractor.input_size());
        let mut grid = extractor.extract(&rgb)?;
        if grid.h != grid.w || grid.h == 0 {
            return Err(FeaturesError::OutputShape(format!(
                "a square crop gave a {}x{} feature grid",
                grid.w, grid.h
            )));
        }
        grid.l2_normalise_cells();
        let (w, h) = img.dimensions();
        let in_image = square.cover(grid.w, |x, y| {
            x >= 0.0 && y >= 0.0 && x < f64::from(w) && y < f64::from(h)
        });
        Ok(Self {
            square,
            grid,
            in_image,
            size: (w, h),
        })
    }

    /// Per cell, the fraction of it that `mask` covers.
    fn mask_cover(&self, mask: &Mask) -> Vec<f64> {
        let (w, h) = (mask.width as f64, mask.height as f64);
        self.square.cover(self.grid.w, |x, y| {
            x >= 0.0 && y >= 0.0 && x < w && y < h && mask.get(x as u32, y as u32)
        })
    }

    /// Per cell, the fraction of it inside box `b`.
    fn box_cover(&self, b: &BoxPx) -> Vec<f64> {
        self.square.cover(self.grid.w, |x, y| {
            x >= f64::from(b.x)
                && y >= f64::from(b.y)
                && x < f64::from(b.x1())
                && y < f64::from(b.y1())
        })
    }

    fn cells(&self, keep: impl Fn(usize) -> bool) -> Vec<f32> {
        (0..self.grid.w * self.grid.h)
            .filter(|&i| keep(i))
            .flat_map(|i| self.grid.cell(i).iter().copied())
            .collect()
    }
}

/// Cells at most `gap` cells (chessboard distance) from a cell with `cover > 0`, on a `g` x `g` grid.
fn near(cover: &[f64], g: usize, gap: usize) -> Vec<bool> {
    let mut out = vec![false; g * g];
    for (i, _) in cover.iter().enumerate().filter(|(_, &c)| c > 0.0) {
        let (x, y) = (i % g, i / g);
        for ny in y.saturating_sub(gap)..=(y + gap).min(g - 1) {
            for nx in x.saturating_sub(gap)..=(x + gap).min(g - 1) {
                out[ny * g + nx] = true;
            }
        }
    }
    out
}

/// Fewest foreground prototypes a reference must give.
pub const MIN_PROTOTYPES: usize = 4;

/// The reference's foreground and background prototypes (unit-length cells, `c` values each).
#[derive(Debug, Clone)]
pub struct Prototypes {
    /// Values per cell.
    pub c: usize,
    /// Foreground cells, concatenated.
    pub fg: Vec<f32>,
    /// Background cells, concatenated.
    pub bg: Vec<f32>,
}

impl Prototypes {
    /// The prototypes of a reference crop and its mask.
    pub fn of_reference(
        crop: &SquareFeatures,
        mask: &Mask,
        o: &PriorOptions,
    ) -> Result<Self, SegmentError> {
        let cover = crop.mask_cover(mask);
        let fg = crop.cells(|i| cover[i] >= o.fg_cover.max(1e-6) && crop.in_image[i] >= 0.75);
        let bg = if o.reference_background {
            let near = near(&cover, crop.grid.w, o.gap);
            crop.cells(|i| !near[i] && crop.in_image[i] >= 0.75)
        } else {
            Vec::new()
        };
        let c = crop.grid.c;
        if fg.len() / c < MIN_PROTOTYPES {
            return Err(SegmentError::Empty(format!(
                "the reference's mask covers {} feature cell(s), fewer than {MIN_PROTOTYPES}: its object is \
                 too small to learn what it looks like from",
                fg.len() / c
            )));
        }
        Ok(Self { c, fg, bg })
    }
}

/// Mean of the `k` largest dot products of `q` with the rows of `set` (`c` values each); `None` for an
/// empty set.
fn top_k_similarity(q: &[f32], set: &[f32], c: usize, k: usize) -> Option<f64> {
    if set.is_empty() {
        return None;
    }
    let mut best: Vec<f32> = Vec::with_capacity(k + 1);
    for row in set.chunks_exact(c) {
        let s: f32 = q.iter().zip(row).map(|(a, b)| a * b).sum();
        if best.len() < k || s > best[best.len() - 1] {
            let at = best.partition_point(|&b| b >= s);
            best.insert(at, s);
            best.truncate(k);
        }
    }
    Some(best.iter().map(|&v| f64::from(v)).sum::<f64>() / best.len() as f64)
}

/// The query's foreground probability per cell of its crop (row-major, `g` x `g`), from the reference's
/// prototypes and the query's cells outside its box `b`.
pub fn cell_prior(
    reference: &Prototypes,
    query: &SquareFeatures,
    b: &BoxPx,
    o: &PriorOptions,
) -> Vec<f64> {
    let c = query.grid.c;
    let n = query.grid.w * query.grid.h;
    let in_box = query.box_cover(b);
    let mut bg = reference.bg.clone();
    if o.query_background {
        let near = near(&in_box, query.grid.w, o.gap);
        bg.extend(query.cells(|i| !near[i] && query.in_image[i] >= 0.75));
    }
    let mut fg = reference.fg.clone();
    // Outside the box is background to the cut whatever the prior says: only the box's cells are scored.
    let scored: Vec<usize> = (0..n).filter(|&i| in_box[i] > 0.0).collect();
    let score = |fg: &[f32], bg: &[f32]| -> Vec<f64> {
        scored
            .iter()
            .map(|&i| {
                let q = query.grid.cell(i);
                let f = top_k_similarity(q, fg, c, o.k).unwrap_or(0.0);
                top_k_similarity(q, bg, c, o.k).map_or(0.0, |s| f - s)
            })
            .collect()
    };
    let mut s = score(&fg, &bg);
    // Self-training: the box's most and least object-like cells join the prototypes (the query's own
    // view of the object and of what hides it), and the box is scored again.
    let inner: Vec<usize> = (0..scored.len())
        .filter(|&j| in_box[scored[j]] >= 0.5)
        .collect();
    for _ in 0..o.rounds {
        let mut order = inner.clone();
        order.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
        let take = |f: f64| ((f * order.len() as f64).round() as usize).min(order.len());
        let (nf, nb) = (take(o.take_fg), take(o.take_bg));
        let mut fg2 = fg.clone();
        let mut bg2 = bg.clone();
        for &j in &order[..nf] {
            fg2.extend_from_slice(query.grid.cell(scored[j]));
        }
        for &j in &order[order.len() - nb..] {
            bg2.extend_from_slice(query.grid.cell(scored[j]));
        }
        s = score(&fg2, &bg2);
        if o.replace {
            fg = fg2;
            bg = bg2;
        }
    }
    let mut out = vec![o.floor; n];
    for (&i, &v) in scored.iter().zip(&s) {
        let logit = v / o.temperature + o.bias;
        out[i] = (1.0 / (1.0 + (-logit).exp())).clamp(o.floor, 1.0 - o.floor);
    }
    out
}

/// Cell probabilities at the image's pixels: bilinear between cell centres inside the crop, edges
/// clamped; 0.5 (no opinion) outside the crop.
pub fn to_pixels(query: &SquareFeatures, cells: &[f64]) -> Plane<f32> {
    let (w, h) = query.size;
    let g = query.grid.w;
    let mut out = Plane::<f32>::new(w, h);
    out.data.fill(0.5);
    let sq = query.square;
    let cell = sq.side / g as f64;
    let clamp = |v: f64, hi: u32| v.clamp(0.0, f64::from(hi)) as u32;
    let (x0, y0) = (clamp(sq.x0.floor(), w), clamp(sq.y0.floor(), h));
    let (x1, y1) = (
        clamp((sq.x0 + sq.side).ceil(), w),
        clamp((sq.y0 + sq.side).ceil(), h),
    );
    let at = |i: i64, j: i64| {
        cells[j.clamp(0, g as i64 - 1) as usize * g + i.clamp(0, g as i64 - 1) as usize]
    };
    for y in y0..y1 {
        // Pixel centre (y + 0.5) in cell units, cell centres at k + 0.5.
        let v = (f64::from(y) + 0.5 - sq.y0) / cell - 0.5;
        let (j, fy) = (v.floor() as i64, v - v.floor());
        for x in x0..x1 {
            let u = (f64::from(x) + 0.5 - sq.x0) / cell - 0.5;
            let (i, fx) = (u.floor() as i64, u - u.floor());
            let p = (1.0 - fy) * ((1.0 - fx) * at(i, j) + fx * at(i + 1, j))
                + fy * ((1.0 - fx) * at(i, j + 1) + fx * at(i + 1, j + 1));
            out.set(x, y, p.clamp(0.0, 1.0) as f32);
        }
    }
    out
}

/// The semantic prior ready to use: an extractor and the settings.
#[derive(Debug, Clone, Copy)]
pub struct SemanticPrior<'a> {
    /// The feature extractor (the one the semantic maps use).
    pub extractor: &'a FeatureExtractor,
    /// How the prior is made.
    pub options: PriorOptions,
}

impl SemanticPrior<'_> {
    /// The query's foreground prior inside box `b` of `query`, for [`super::Hints::prior`], learnt from
    /// the reference's picture and mask; `None` where the reference's object covers too few feature cells
    /// to learn from (the query is then segmented on colour alone).
    pub fn for_query(
        &self,
        reference: &image::RgbImage,
        reference_mask: &Mask,
        query: &image::RgbImage,
        b: &BoxPx,
    ) -> Result<Option<Plane<f32>>, crate::Error> {
        match self.prototypes(reference, reference_mask)? {
            Some(p) => Ok(Some(self.query(&p, query, b)?)),
            None => Ok(None),
        }
    }

    /// The reference's prototypes from its picture and its mask; `None` where its object covers too
    /// few feature cells to learn from.
    fn prototypes(
        &self,
        img: &image::RgbImage,
        mask: &Mask,
    ) -> Result<Option<Prototypes>, crate::Error> {
        self.options.check()?;
        let Some(b) = BoxPx::of_mask(mask) else {
            return Ok(None);
        };
        let crop = SquareFeatures::extract(self.extractor, img, &b, self.options.margin)?;
        // The only refusal: too few foreground cells.
        Ok(Prototypes::of_reference(&crop, mask, &self.options).ok())
    }

    /// The query's prior inside box `b`: the crop around it through the extractor, scored against the
    /// reference's prototypes.
    fn query(
        &self,
        reference: &Prototypes,
        img: &image::RgbImage,
        b: &BoxPx,
    ) -> Result<Plane<f32>, crate::Error> {
        let (w, h) = img.dimensions();
        let b = b.checked(w, h)?;
        let crop = SquareFeatures::extract(self.extractor, img, &b, self.options.margin)?;
        if crop.grid.c != reference.c {
            return Err(FeaturesError::OutputShape(format!(
                "the query's cells have {} values but the reference's {}: use one extractor for both",
                crop.grid.c, reference.c
            ))
            .into());
        }
        Ok(to_pixels(
            &crop,
            &cell_prior(reference, &crop, &b, &self.options),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_of(g: usize, c: usize, f: impl Fn(usize) -> Vec<f32>) -> FeatureGrid {
        FeatureGrid {
            h: g,
            w: g,
            c,
            data: (0..g * g).flat_map(f).collect(),
        }
    }

    #[test]
    fn cells_like_the_references_object_get_a_high_prior_and_the_rest_a_low_one() {
        // An 8 x 8 grid over a 16 x 16 image, the box the middle 8 x 8 pixels. Object cells point along
        // x, background cells along y; the query's box holds object cells on its left half only.
        let b = BoxPx {
            x: 4,
            y: 4,
            w: 8,
            h: 8,
        };
        let square = Square::around(&b, 0.5);
        assert_eq!((square.x0, square.y0, square.side), (0.0, 0.0, 16.0));
        let mut mask = Mask::new(16, 16);
        for y in 4..12 {
            for x in 4..12 {
                mask.set(x, y, true);
            }
        }
        let object = |i: usize| (2..6).contains(&(i % 8)) && (2..6).contains(&(i / 8));
        let unit = |along_x: bool| {
            if along_x {
                vec![1.0, 0.0]
            } else {
                vec![0.0, 1.0]
            }
        };
        let reference = SquareFeatures {
            square,
            grid: grid_of(8, 2, |i| unit(object(i))),
            in_image: vec![1.0; 64],
            size: (16, 16),
        };
        let o = PriorOptions {
            margin: 0.5,
            rounds: 0,
            ..PriorOptions::default()
        };
        let p = Prototypes::of_reference(&reference, &mask, &o).expect("16 object cells");
        assert_eq!((p.fg.len() / 2, p.bg.len() / 2), (16, 28));
        let left = |i: usize| object(i) && i % 8 < 4;
        let query = SquareFeatures {
            grid: grid_of(8, 2, |i| unit(left(i))),
            ..reference.clone()
        };
        let cells = cell_prior(&p, &query, &b, &o);
        for (i, &v) in cells.iter().enumerate() {
            let want = if left(i) { 1.0 - o.floor } else { o.floor };
            assert!((v - want).abs() < 1e-9, "cell {i}: {v}");
        }
        let px = to_pixels(&query, &cells);
        assert!(px.get(5, 7) > 0.9 && px.get(10, 7) < 0.1);
        // Too small a reference object is refused.
        let mut dot = Mask::new(16, 16);
        dot.set(7, 7, true);
        assert!(Prototypes::of_reference(&reference, &dot, &o).is_err());
    }

    #[test]
    fn the_crop_is_area_averaged_when_shrunk() {
        let mut img = image::RgbImage::new(64, 64);
        for (x, _, p) in img.enumerate_pixels_mut() {
            p.0 = if x % 2 == 0 { [255; 3] } else { [0; 3] };
        }
        let sq = Square {
            x0: 0.0,
            y0: 0.0,
            side: 64.0,
        };
        let small = sq.sample(&img, 16);
        assert!(
            small.data.iter().all(|p| (p[0] - 0.5).abs() < 1e-3),
            "{:?}",
            small.data[0]
        );
        // Outside the image is black.
        let off = Square {
            x0: -64.0,
            y0: 0.0,
            side: 64.0,
        };
        assert!(off.sample(&img, 8).data.iter().all(|p| p[0] == 0.0));
    }
}
