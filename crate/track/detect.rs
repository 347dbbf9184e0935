//! Finding a lost object again: its appearance in the last frame that tracked it, matched over a new
//! frame by normalised cross-correlation at a few scales. The render-and-compare loss is sharp (a
//! fifth of the object off and it no longer tells the object from the things around it), so a lost
//! track first asks where the object's colours are, and only then scores poses there. A template holds
//! one view of the object; where the object has turned, its colours against the scene's
//! ([`Colours`]) still say where it is, for a full estimate to search there.

use crate::crop::Rgb;
use crate::geometry::Affine2;
use glam::DVec2;

/// The template's longer side, in its own pixels.
const TEMPLATE_SIDE: u32 = 24;

/// A small RGB template of the object, zero-mean, with the frame pixels per template pixel.
#[derive(Debug, Clone)]
pub struct Appearance {
    width: u32,
    height: u32,
    pixels: Vec<[f32; 3]>,
    norm: f32,
    factor: u32,
}

/// Where a template matches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// The matched window's centre in frame pixels.
    pub centre: DVec2,
    /// How much larger the object looks than in the template's frame.
    pub scale: f64,
    /// Normalised cross-correlation, -1 to 1.
    pub score: f32,
}

/// `rgb` box-filtered by `factor` (each output pixel the mean of factor x factor inputs).
fn shrink(rgb: &Rgb, factor: u32) -> Rgb {
    let (w, h) = (rgb.width / factor, rgb.height / factor);
    let mut out = Rgb::new(w.max(1), h.max(1));
    let n = (factor * factor) as f32;
    for y in 0..h {
        for x in 0..w {
            let mut s = [0.0f32; 3];
            for dy in 0..factor {
                for dx in 0..factor {
                    let p = rgb.get(x * factor + dx, y * factor + dy);
                    for c in 0..3 {
                        s[c] += p[c];
                    }
                }
            }
            out.set(x, y, s.map(|v| v / n));
        }
    }
    out
}

impl Appearance {
    /// The template of the box (x, y, w, h in frame pixels) of `rgb`; None for a box under two
    /// template pixels a side or a flat one.
    pub fn of(rgb: &Rgb, (x, y, w, h): (u32, u32, u32, u32)) -> Option<Self> {
        let factor = w.max(h).div_ceil(TEMPLATE_SIDE).max(1);
        let small = shrink(rgb, factor);
        let (x0, y0) = (x / factor, y / factor);
        let (tw, th) = (w / factor, h / factor);
        if tw < 2 || th < 2 || x0 + tw > small.width || y0 + th > small.height {
            return None;
        }
        let mut pixels = Vec::with_capacity((tw * th) as usize);
        for j in 0..th {
            for i in 0..tw {
                pixels.push(small.get(x0 + i, y0 + j));
            }
        }
        let n = pixels.len() as f32;
        let mean = [0, 1, 2].map(|c| pixels.iter().map(|p| p[c]).sum::<f32>() / n);
        for p in &mut pixels {
            for c in 0..3 {
                p[c] -= mean[c];
            }
        }
        let norm = pixels.iter().flatten().map(|v| v * v).sum::<f32>().sqrt();
        (norm > 1e-3).then_some(Self {
            width: tw,
            height: th,
            pixels,
            norm,
            factor,
        })
    }

    /// The best `top` matches in `rgb` over `scales`, each at least half a template apart from the
    /// better ones, best first.
    pub fn find(&self, rgb: &Rgb, scales: &[f64], top: usize) -> Vec<Match> {
        let base = shrink(rgb, self.factor);
        let mut found: Vec<Match> = Vec::new();
        for &scale in scales {
            // The frame shrunk by 1 / scale more, so an object `scale` times larger fits the template.
            let a = Affine2 {
                scale: DVec2::splat(1.0 / scale),
                offset: DVec2::splat(0.5 / scale - 0.5),
            };
            let (w, h) = (
                (base.width as f64 / scale) as u32,
                (base.height as f64 / scale) as u32,
            );
            if w < self.width || h < self.height {
                continue;
            }
            let img = crate::crop::warp_rgb(&base, &a, w, h);
            for m in self.correlate(&img) {
                let centre_small = DVec2::new(
                    m.0 as f64 + self.width as f64 / 2.0,
                    m.1 as f64 + self.height as f64 / 2.0,
                );
                found.push(Match {
                    centre: centre_small * scale * self.factor as f64,
                    scale,
                    score: m.2,
                });
            }
        }
        found.sort_by(|a, b| b.score.total_cmp(&a.score));
        let apart = 0.5 * (self.width.max(self.height) * self.factor) as f64;
        let mut kept: Vec<Match> = Vec::new();
        for m in found {
            if kept.len() == top {
                break;
            }
            if kept.iter().all(|k| k.centre.distance(m.centre) >= apart) {
                kept.push(m);
            }
        }
        kept
    }

    /// The normalised cross-correlation of the template at every position of `img`: the local maxima
    /// (x, y, score) over 3 x 3 neighbourhoods.
    fn correlate(&self, img: &Rgb) -> Vec<(u32, u32, f32)> {
        let (nx, ny) = (img.width - self.width + 1, img.height - self.height + 1);
        let n = f64::from(self.width * self.height);
        let sums = WindowSums::of(img);
        let mut scores = vec![f32::NEG_INFINITY; (nx * ny) as usize];
        for y in 0..ny {
            for x in 0..nx {
                let mut dot = 0.0f32;
                for j in 0..self.height {
                    let row = ((y + j) * img.width + x) as usize;
                    let t_row = (j * self.width) as usize;
                    for i in 0..self.width as usize {
                        let (p, t) = (img.data[row + i], self.pixels[t_row + i]);
                        dot += p[0] * t[0] + p[1] * t[1] + p[2] * t[2];
                    }
                }
                // The template is zero-mean, so the window's mean drops out of the dot product.
                let (sum, sq) = sums.window(x, y, self.width, self.height);
                let var = sq - sum.iter().map(|s| s * s).sum::<f64>() / n;
                if var > 1e-6 {
                    scores[(y * nx + x) as usize] = dot / (self.norm * var.sqrt() as f32);
                }
            }
        }
        let mut peaks = Vec::new();
        for y in 0..ny {
            for x in 0..nx {
                let s = scores[(y * nx + x) as usize];
                if !s.is_finite() {
                    continue;
                }
                let peak = (y.saturating_sub(1)..(y + 2).min(ny)).all(|yy| {
                    (x.saturating_sub(1)..(x + 2).min(nx))
                        .all(|xx| scores[(yy * nx + xx) as usize] <= s)
                });
                if peak {
                    peaks.push((x, y, s));
                }
            }
        }
        peaks
    }
}

/// Summed-area tables of a picture's channels and of its squared values: any window's sums in four
/// lookups (in f64, where f32 would lose the small differences of large sums).
struct WindowSums {
    stride: usize,
    sum: Vec<[f64; 3]>,
    sq: Vec<f64>,
}

impl WindowSums {
    fn of(img: &Rgb) -> Self {
        let stride = img.width as usize + 1;
        let mut sum = vec![[0.0f64; 3]; stride * (img.height as usize + 1)];
        let mut sq = vec![0.0f64; sum.len()];
        for y in 0..img.height as usize {
            let (mut row_sum, mut row_sq) = ([0.0f64; 3], 0.0f64);
            for x in 0..img.width as usize {
                let p = img.data[y * img.width as usize + x].map(f64::from);
                for c in 0..3 {
                    row_sum[c] += p[c];
                }
                row_sq += p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
                let (at, above) = ((y + 1) * stride + x + 1, y * stride + x + 1);
                sum[at] = [0, 1, 2].map(|c| sum[above][c] + row_sum[c]);
                sq[at] = sq[above] + row_sq;
            }
        }
        Self { stride, sum, sq }
    }

    /// The channel sums and the sum of squares of the w x h window at (x, y).
    fn window(&self, x: u32, y: u32, w: u32, h: u32) -> ([f64; 3], f64) {
        let (x0, y0, x1, y1) = (x as usize, y as usize, (x + w) as usize, (y + h) as usize);
        let [a, b, c, d] = [
            y0 * self.stride + x0,
            y0 * self.stride + x1,
            y1 * self.stride + x0,
            y1 * self.stride + x1,
        ];
        let sum =
            [0, 1, 2].map(|k| self.sum[d][k] - self.sum[b][k] - self.sum[c][k] + self.sum[a][k]);
        (sum, self.sq[d] - self.sq[b] - self.sq[c] + self.sq[a])
    }
}

/// Bins per channel of a colour histogram.
const BINS: usize = 8;

/// Frame pixels per cell of the grid a window slides on.
const CELL: u32 = 4;

/// The histogram bin of a colour.
fn bin(p: [f32; 3]) -> usize {
    let b = |v: f32| ((v.clamp(0.0, 1.0) * BINS as f32) as usize).min(BINS - 1);
    (b(p[0]) * BINS + b(p[1])) * BINS + b(p[2])
}

/// How much likelier each colour is on the object than in the rest of the scene: the log ratio of the
/// object's colour histogram to the background's.
#[derive(Debug, Clone)]
pub struct Colours {
    log_ratio: Vec<f32>,
}

impl Colours {
    /// From the object's pixels (`object`: frame pixel positions, repeats allowed) and the background's
    /// (every pixel of `rgb` outside the box `around`, x0, y0, x1, y1); None without pixels of either.
    pub fn of(rgb: &Rgb, object: &[(u32, u32)], around: (u32, u32, u32, u32)) -> Option<Self> {
        let mut fg = vec![0f32; BINS * BINS * BINS];
        let mut bg = fg.clone();
        for &(x, y) in object {
            if x < rgb.width && y < rgb.height {
                fg[bin(rgb.get(x, y))] += 1.0;
            }
        }
        let (x0, y0, x1, y1) = around;
        for y in 0..rgb.height {
            for x in 0..rgb.width {
                if !(x0..x1).contains(&x) || !(y0..y1).contains(&y) {
                    bg[bin(rgb.get(x, y))] += 1.0;
                }
            }
        }
        let (nf, nb) = (fg.iter().sum::<f32>(), bg.iter().sum::<f32>());
        if nf == 0.0 || nb == 0.0 {
            return None;
        }
        // One count of prior in every bin, so an unseen colour is neither proof nor disproof.
        let bins = fg.len() as f32;
        let log_ratio = fg
            .iter()
            .zip(&bg)
            .map(|(f, b)| {
                (((f + 1.0) / (nf + bins)) / ((b + 1.0) / (nb + bins)))
                    .ln()
                    .clamp(-3.0, 3.0)
            })
            .collect();
        Some(Self { log_ratio })
    }

    /// The mean log ratio of the colours of `rgb` at `points` (frame pixel positions; those outside it
    /// left out): above 0 where the object's colours are more than the scene's; None with no point in.
    pub fn mean_at(&self, rgb: &Rgb, points: impl Iterator<Item = (u32, u32)>) -> Option<f32> {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (x, y) in points.filter(|&(x, y)| x < rgb.width && y < rgb.height) {
            sum += f64::from(self.log_ratio[bin(rgb.get(x, y))]);
            n += 1;
        }
        (n > 0).then(|| (sum / n as f64) as f32)
    }

    /// The square window of `rgb` (side `side` frame pixels times each of `scales`) whose colours are
    /// the object's most: the highest sum of the log ratios; x, y, w, h in frame pixels.
    pub fn find(&self, rgb: &Rgb, side: f64, scales: &[f64]) -> Option<(u32, u32, u32, u32)> {
        let (gw, gh) = (rgb.width / CELL, rgb.height / CELL);
        if gw == 0 || gh == 0 {
            return None;
        }
        // Summed-area table of the cells' mean log ratio, one row and column of zeros in front.
        let stride = gw as usize + 1;
        let mut sat = vec![0f64; stride * (gh as usize + 1)];
        for cy in 0..gh as usize {
            for cx in 0..gw as usize {
                let mut cell = 0f64;
                for y in 0..CELL {
                    for x in 0..CELL {
                        let p = rgb.get(cx as u32 * CELL + x, cy as u32 * CELL + y);
                        cell += f64::from(self.log_ratio[bin(p)]);
                    }
                }
                sat[(cy + 1) * stride + cx + 1] =
                    cell + sat[cy * stride + cx + 1] + sat[(cy + 1) * stride + cx]
                        - sat[cy * stride + cx];
            }
        }
        let mut best: Option<(f64, (u32, u32, u32, u32))> = None;
        for &scale in scales {
            let n = ((side * scale / CELL as f64).round() as u32).clamp(1, gw.min(gh));
            for cy in 0..=(gh - n) as usize {
                for cx in 0..=(gw - n) as usize {
                    let (x1, y1) = (cx + n as usize, cy + n as usize);
                    let sum = sat[y1 * stride + x1] - sat[cy * stride + x1] - sat[y1 * stride + cx]
                        + sat[cy * stride + cx];
                    if best.is_none_or(|(b, _)| sum > b) {
                        let c = |v: usize| v as u32 * CELL;
                        best = Some((sum, (c(cx), c(cy), n * CELL, n * CELL)));
                    }
                }
            }
        }
        best.map(|(_, b)| b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured square on a grey field, at a position and size.
    fn scene(w: u32, h: u32, at: (u32, u32), side: u32) -> Rgb {
        let mut img = Rgb::new(w, h);
        for y in 0..h {
            for x in 0..w {
                img.set(x, y, [0.5, 0.5, 0.5]);
            }
        }
        for j in 0..side {
            for i in 0..side {
                let u = i as f32 / side as f32;
                let v = j as f32 / side as f32;
                img.set(
                    at.0 + i,
                    at.1 + j,
                    [u, v, if u + v > 1.0 { 0.9 } else { 0.1 }],
                );
            }
        }
        img
    }

    #[test]
    fn the_object_is_found_where_it_moved_and_at_its_new_size() {
        let before = scene(320, 240, (40, 50), 60);
        let t = Appearance::of(&before, (40, 50, 60, 60)).expect("template");
        let moved = scene(320, 240, (200, 120), 60);
        let m = t.find(&moved, &[1.0], 1)[0];
        assert!(m.centre.distance(DVec2::new(230.0, 150.0)) < 4.0, "{m:?}");
        assert!(m.score > 0.9, "{m:?}");
        let larger = scene(320, 240, (150, 100), 72);
        let m = t.find(&larger, &[0.85, 1.0, 1.2], 1)[0];
        assert_eq!(m.scale, 1.2, "{m:?}");
        assert!(m.centre.distance(DVec2::new(186.0, 136.0)) < 6.0, "{m:?}");
    }

    /// The 60-pixel textured square at (40, 50) in a 320 x 240 scene, its pixels and its colours
    /// against the scene's.
    fn square_and_its_colours() -> (Rgb, Vec<(u32, u32)>, Colours) {
        let img = scene(320, 240, (40, 50), 60);
        let object: Vec<(u32, u32)> = (50..110)
            .flat_map(|y| (40..100).map(move |x| (x, y)))
            .collect();
        let colours = Colours::of(&img, &object, (40, 50, 100, 110)).expect("colours");
        (img, object, colours)
    }

    #[test]
    fn the_object_turned_is_found_by_its_colours() {
        let (before, _, colours) = square_and_its_colours();
        // The square turned upside down (its colours where they were not) and moved.
        let mut turned = scene(320, 240, (0, 0), 1);
        for j in 0..60 {
            for i in 0..60 {
                turned.set(200 + i, 120 + j, before.get(40 + 59 - i, 50 + 59 - j));
            }
        }
        let (x, y, w, h) = colours.find(&turned, 60.0, &[0.85, 1.0]).expect("a window");
        let centre = DVec2::new(x as f64 + w as f64 / 2.0, y as f64 + h as f64 / 2.0);
        assert!(
            centre.distance(DVec2::new(230.0, 150.0)) < 6.0,
            "{x} {y} {w} {h}"
        );
        assert_eq!((w, h), (60, 60));
    }

    #[test]
    fn the_summed_areas_give_each_windows_sums_as_adding_its_pixels_does() {
        let img = scene(41, 33, (7, 5), 19);
        let sums = WindowSums::of(&img);
        for (x, y, w, h) in [
            (0, 0, 41, 33),
            (3, 4, 10, 7),
            (30, 20, 11, 13),
            (7, 5, 1, 1),
        ] {
            let (mut sum, mut sq) = ([0.0f64; 3], 0.0f64);
            for j in y..y + h {
                for i in x..x + w {
                    let p = img.get(i, j).map(f64::from);
                    for c in 0..3 {
                        sum[c] += p[c];
                        sq += p[c] * p[c];
                    }
                }
            }
            let (s, q) = sums.window(x, y, w, h);
            for c in 0..3 {
                assert!(
                    (s[c] - sum[c]).abs() < 1e-9,
                    "{x} {y} {w} {h}: {s:?} {sum:?}"
                );
            }
            assert!((q - sq).abs() < 1e-9, "{x} {y} {w} {h}: {q} {sq}");
        }
    }

    #[test]
    fn the_objects_colours_score_above_zero_on_it_and_below_on_the_scene() {
        let (img, object, colours) = square_and_its_colours();
        let on = colours
            .mean_at(&img, object.iter().copied())
            .expect("points");
        let off = colours
            .mean_at(&img, object.iter().map(|&(x, y)| (x + 150, y + 100)))
            .expect("points");
        assert!(
            on > 1.0 && off < -1.0,
            "on the object {on}, on the scene {off}"
        );
        // Points outside the picture are left out; none inside is None.
        assert_eq!(
            colours.mean_at(&img, [(400, 10), (10, 300)].into_iter()),
            None
        );
    }
}
