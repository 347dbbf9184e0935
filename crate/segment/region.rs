//! The working grid: the box plus a margin, scaled down so its longer side is at most a few hundred
//! pixels, so that a segmentation costs the same whatever the photo's resolution. Images are brought to
//! the grid by area averaging (colours, priors), by "any" (strokes) or by the nearest sample (depth, never
//! averaged across depth edges); masks go back to full resolution by bilinear interpolation.

use super::bbox::BoxPx;
use super::gmm::Colour;
use crate::capture::{DepthMap, Mask, Plane};

/// A rectangle of the full image and the grid it is sampled on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// Left column of the rectangle in the full image.
    pub x0: u32,
    /// Top row of the rectangle in the full image.
    pub y0: u32,
    /// Rectangle width, full-resolution pixels.
    pub w: u32,
    /// Rectangle height, full-resolution pixels.
    pub h: u32,
    /// Grid pixels per full-resolution pixel (at most 1).
    pub scale: f64,
    /// Grid width.
    pub gw: u32,
    /// Grid height.
    pub gh: u32,
}

impl Region {
    /// The box grown by `margin` times its longer side on each side (at least 4 pixels), clipped to the
    /// `width` x `height` image, on a grid whose longer side is at most `max_side`.
    pub fn around(b: &BoxPx, width: u32, height: u32, margin: f64, max_side: u32) -> Self {
        let m = ((margin * b.w.max(b.h) as f64).ceil() as u32).max(4);
        let (x0, y0) = (b.x.saturating_sub(m), b.y.saturating_sub(m));
        let (x1, y1) = (
            b.x1().saturating_add(m).min(width),
            b.y1().saturating_add(m).min(height),
        );
        let (w, h) = (x1 - x0, y1 - y0);
        let scale = (max_side.max(16) as f64 / w.max(h) as f64).min(1.0);
        let side = |n: u32| ((n as f64 * scale).round() as u32).clamp(1, n);
        Self {
            x0,
            y0,
            w,
            h,
            scale,
            gw: side(w),
            gh: side(h),
        }
    }

    /// Number of grid pixels.
    pub fn len(&self) -> usize {
        self.gw as usize * self.gh as usize
    }

    /// Whether the grid has no pixels (never, for a region from [`Region::around`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn sx(&self) -> f64 {
        self.gw as f64 / self.w as f64
    }

    fn sy(&self) -> f64 {
        self.gh as f64 / self.h as f64
    }

    /// Full-image coordinates of grid pixel (i, j)'s centre (pixel centres at integers on both).
    pub fn full_of(&self, i: u32, j: u32) -> (f64, f64) {
        (
            self.x0 as f64 + (i as f64 + 0.5) / self.sx() - 0.5,
            self.y0 as f64 + (j as f64 + 0.5) / self.sy() - 0.5,
        )
    }

    /// The grid pixel that holds full-image pixel (x, y), or `None` outside the rectangle.
    pub fn grid_of(&self, x: u32, y: u32) -> Option<usize> {
        if x < self.x0 || y < self.y0 || x >= self.x0 + self.w || y >= self.y0 + self.h {
            return None;
        }
        let i = (((x - self.x0) as f64 * self.sx()) as u32).min(self.gw - 1);
        let j = (((y - self.y0) as f64 * self.sy()) as u32).min(self.gh - 1);
        Some((j * self.gw + i) as usize)
    }

    /// Grid pixels whose centres fall inside box `b`.
    pub fn inside(&self, b: &BoxPx) -> Vec<bool> {
        let mut out = vec![false; self.len()];
        for j in 0..self.gh {
            for i in 0..self.gw {
                let (x, y) = self.full_of(i, j);
                out[(j * self.gw + i) as usize] = x >= b.x as f64 - 0.5
                    && x < b.x1() as f64 - 0.5
                    && y >= b.y as f64 - 0.5
                    && y < b.y1() as f64 - 0.5;
            }
        }
        out
    }

    /// The image's colours averaged over each grid pixel's full-resolution pixels.
    pub fn colours(&self, img: &image::RgbImage) -> Vec<Colour> {
        let mut sum = vec![[0.0f32; 3]; self.len()];
        let mut n = vec![0u32; self.len()];
        for y in self.y0..self.y0 + self.h {
            for x in self.x0..self.x0 + self.w {
                if let Some(g) = self.grid_of(x, y) {
                    let p = img.get_pixel(x, y).0;
                    for c in 0..3 {
                        sum[g][c] += p[c] as f32;
                    }
                    n[g] += 1;
                }
            }
        }
        sum.iter()
            .zip(&n)
            .map(|(s, &k)| s.map(|v| v / k.max(1) as f32))
            .collect()
    }

    /// A map's values averaged over each grid pixel.
    pub fn averaged(&self, map: &Plane<f32>) -> Vec<f32> {
        let mut sum = vec![0.0f32; self.len()];
        let mut n = vec![0u32; self.len()];
        for y in self.y0..self.y0 + self.h {
            for x in self.x0..self.x0 + self.w {
                if let Some(g) = self.grid_of(x, y) {
                    sum[g] += map.get(x, y);
                    n[g] += 1;
                }
            }
        }
        sum.iter()
            .zip(&n)
            .map(|(s, &k)| s / k.max(1) as f32)
            .collect()
    }

    /// Grid pixels holding at least one set pixel of `mask`.
    pub fn any(&self, mask: &Mask) -> Vec<bool> {
        let mut out = vec![false; self.len()];
        for y in self.y0..self.y0 + self.h {
            for x in self.x0..self.x0 + self.w {
                if mask.get(x, y) {
                    if let Some(g) = self.grid_of(x, y) {
                        out[g] = true;
                    }
                }
            }
        }
        out
    }

    /// Depth at the full-resolution pixel nearest each grid pixel's centre (0 where invalid).
    pub fn nearest(&self, depth: &DepthMap) -> Vec<f32> {
        let mut out = vec![0.0f32; self.len()];
        for j in 0..self.gh {
            for i in 0..self.gw {
                let (x, y) = self.full_of(i, j);
                let x = (x.round().max(0.0) as u32).min(depth.width - 1);
                let y = (y.round().max(0.0) as u32).min(depth.height - 1);
                out[(j * self.gw + i) as usize] = depth.get(x, y);
            }
        }
        out
    }

    /// A grid mask at full resolution (`width` x `height`): bilinear interpolation of 0/1 thresholded at
    /// one half, inside `limit` only.
    pub fn to_full(&self, grid: &[bool], limit: &BoxPx, width: u32, height: u32) -> Mask {
        let mut out = Mask::new(width, height);
        let at = |i: i64, j: i64| -> f64 {
            let i = i.clamp(0, self.gw as i64 - 1) as usize;
            let j = j.clamp(0, self.gh as i64 - 1) as usize;
            f64::from(u8::from(grid[j * self.gw as usize + i]))
        };
        let x1 = limit.x1().min(self.x0 + self.w).min(width);
        let y1 = limit.y1().min(self.y0 + self.h).min(height);
        for y in limit.y.max(self.y0)..y1 {
            let v = ((y - self.y0) as f64 + 0.5) * self.sy() - 0.5;
            let (j, fy) = (v.floor() as i64, v - v.floor());
            for x in limit.x.max(self.x0)..x1 {
                let u = ((x - self.x0) as f64 + 0.5) * self.sx() - 0.5;
                let (i, fx) = (u.floor() as i64, u - u.floor());
                let value = (1.0 - fy) * ((1.0 - fx) * at(i, j) + fx * at(i + 1, j))
                    + fy * ((1.0 - fx) * at(i, j + 1) + fx * at(i + 1, j + 1));
                out.set(x, y, value >= 0.5);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_box_is_worked_on_at_full_resolution_and_a_large_one_scaled_down() {
        let b = BoxPx {
            x: 20,
            y: 30,
            w: 40,
            h: 20,
        };
        let r = Region::around(&b, 200, 100, 0.5, 200);
        assert_eq!((r.x0, r.y0, r.w, r.h, r.gw, r.gh), (0, 10, 80, 60, 80, 60));
        assert_eq!(r.full_of(3, 4), (3.0, 14.0));
        let inside = r.inside(&b);
        assert_eq!(inside.iter().filter(|&&v| v).count(), 40 * 20);
        let big = BoxPx {
            x: 1000,
            y: 500,
            w: 1600,
            h: 1200,
        };
        let r = Region::around(&big, 4000, 3000, 0.25, 200);
        assert_eq!((r.w, r.h), (2400, 2000));
        assert_eq!((r.gw, r.gh), (200, 167));
        // A grid mask comes back as the box it stands for.
        let grid = r.inside(&big);
        let full = r.to_full(&grid, &big, 4000, 3000);
        let back = BoxPx::of_mask(&full).expect("not empty");
        assert!(
            back.x.abs_diff(big.x) <= 12 && back.w.abs_diff(big.w) <= 24,
            "{back}"
        );
    }
}
