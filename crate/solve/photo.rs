//! A check of a hypothesis that needs no query mask: its render against the query's loss crop as
//! photographed (unmasked), over the render's own pixels. The loss compares renders with the masked
//! query, so a cut that misses a part or holds a neighbour asks every render to reproduce that error;
//! here the reference's mesh, whose mask came from depth, decides which pixels count, and a flip shows
//! its parts over the photo's other parts. Where the render covers background (a wrong silhouette) it
//! is compared with that background and pays for it too.
//!
//! The agreement is the normalised cross-correlation of the render's colours with the photo's, averaged
//! over the three channels: insensitive to a change of exposure or white balance between the two photos.

use crate::cpu::raster::BoxRender;
use crate::crop::{warp_rgb, Rgb};
use crate::protocol::Pair;

/// The query's loss crop as photographed.
#[derive(Debug, Clone)]
pub struct Photo(Rgb);

/// Sums over the covered pixels of one channel: render x, photo y.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    x: f64,
    y: f64,
    xx: f64,
    yy: f64,
    xy: f64,
}

impl Sums {
    fn add(&mut self, x: f64, y: f64) {
        self.x += x;
        self.y += y;
        self.xx += x * x;
        self.yy += y * y;
        self.xy += x * y;
    }

    /// The correlation of `n` samples; 0 where either side is flat.
    fn correlation(&self, n: f64) -> f64 {
        let (mx, my) = (self.x / n, self.y / n);
        let (vx, vy) = (self.xx / n - mx * mx, self.yy / n - my * my);
        if vx <= 1e-12 || vy <= 1e-12 {
            return 0.0;
        }
        (self.xy / n - mx * my) / (vx * vy).sqrt()
    }
}

impl Photo {
    /// The pair's query crop 2 as photographed: crop 1's unmasked pixels brought to crop 2 by the affine
    /// that made crop 2 (crop 2 itself is cut from the masked crop 1).
    pub fn of_pair(pair: &Pair) -> Self {
        let q = &pair.query;
        Self(warp_rgb(
            &q.crop1.context,
            &q.crop1_to_crop2(),
            q.crop2.mask.width,
            q.crop2.mask.height,
        ))
    }

    /// The render's agreement with the photo in [-1, 1] (1: its colours are the photo's up to gain and
    /// offset); 0 where the render covers nothing or is flat. The render is at the loss crop's size; its
    /// pixels that are exactly black count as uncovered (a box render's background is, and so are only
    /// the few covered pixels at black vertices on the mask's edge).
    pub fn agreement(&self, render: &BoxRender) -> f32 {
        let mut sums = [Sums::default(); 3];
        let mut n = 0.0;
        let plane = render.rows * render.cols;
        let width = self.0.width as usize;
        for i in 0..plane {
            let r = [0, 1, 2].map(|c| render.rgb[c * plane + i]);
            if r == [0.0; 3] {
                continue;
            }
            let p =
                self.0.data[(render.y0 + i / render.cols) * width + render.x0 + i % render.cols];
            n += 1.0;
            for (c, s) in sums.iter_mut().enumerate() {
                s.add(f64::from(r[c]), f64::from(p[c]));
            }
        }
        if n < 2.0 {
            return 0.0;
        }
        (sums.iter().map(|s| s.correlation(n)).sum::<f64>() / 3.0) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box render of the whole `w` x `h` image.
    fn rendered(w: u32, h: u32, px: impl Fn(u32, u32) -> Option<[f32; 3]>) -> BoxRender {
        let (cols, rows) = (w as usize, h as usize);
        let mut rgb = vec![0.0; 3 * rows * cols];
        for y in 0..h {
            for x in 0..w {
                if let Some(v) = px(x, y) {
                    for (c, v) in v.into_iter().enumerate() {
                        rgb[c * rows * cols + (y * w + x) as usize] = v;
                    }
                }
            }
        }
        BoxRender {
            y0: 0,
            x0: 0,
            rows,
            cols,
            sem: vec![0.0; rgb.len()],
            rgb,
        }
    }

    #[test]
    fn a_render_agrees_with_the_photo_it_shows_up_to_exposure_and_not_with_its_mirror() {
        let (w, h) = (24u32, 16u32);
        let colour = |x: u32, y: u32| {
            let (u, v) = (x as f32 / w as f32, y as f32 / h as f32);
            [u, v, 0.5 * (u + v * v)]
        };
        let mut photo = Rgb::new(w, h);
        for y in 0..h {
            for x in 0..w {
                photo.data[(y * w + x) as usize] = colour(x, y);
            }
        }
        let photo = Photo(photo);
        let inside = |x: u32, y: u32| (4..20).contains(&x) && (3..13).contains(&y);
        let same = rendered(w, h, |x, y| {
            inside(x, y).then(|| colour(x, y).map(|c| 0.6 * c + 0.1))
        });
        let mirrored = rendered(w, h, |x, y| inside(x, y).then(|| colour(w - 1 - x, y)));
        let (a, m) = (photo.agreement(&same), photo.agreement(&mirrored));
        assert!(
            (a - 1.0).abs() < 1e-5,
            "same colours under another exposure: {a}"
        );
        assert!(m < 0.5, "mirrored: {m}");
        assert_eq!(photo.agreement(&rendered(w, h, |_, _| None)), 0.0);
    }
}
