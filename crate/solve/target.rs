//! What renders are compared with: the query's loss-size images, planar `[3][h][w]` in [0, 1].

use crate::crop::Rgb;
use crate::protocol::Pair;

/// The query at the loss resolution: RGB and, when semantic maps are on, the semantic map.
#[derive(Debug, Clone, PartialEq)]
pub struct LossTarget {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Planar RGB.
    pub rgb: Vec<f32>,
    /// Planar semantic map.
    pub sem: Option<Vec<f32>>,
}

/// The first 3 channels of interleaved pixels as planar `[3][h][w]`.
pub fn planar<const N: usize>(pixels: &[[f32; N]]) -> Vec<f32> {
    let n = pixels.len();
    let mut out = vec![0.0; 3 * n];
    for (i, p) in pixels.iter().enumerate() {
        for c in 0..3 {
            out[c * n + i] = p[c];
        }
    }
    out
}

/// 2x2 box downsampling of a planar image (odd trailing rows/columns dropped); matches
/// `Intrinsics::scaled(0.5)` (new pixel i is centred between old pixels 2i and 2i + 1).
fn half(src: &[f32], width: u32, height: u32) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    let (hw, hh) = (w / 2, h / 2);
    let mut out = vec![0.0; 3 * hw * hh];
    for c in 0..3 {
        for y in 0..hh {
            for x in 0..hw {
                let at = |yy: usize, xx: usize| src[c * w * h + yy * w + xx];
                out[c * hw * hh + y * hw + x] = 0.25
                    * (at(2 * y, 2 * x)
                        + at(2 * y, 2 * x + 1)
                        + at(2 * y + 1, 2 * x)
                        + at(2 * y + 1, 2 * x + 1));
            }
        }
    }
    out
}

impl LossTarget {
    /// The target of a query crop (and its semantic map, same size).
    pub fn new(rgb: &Rgb, sem: Option<&Rgb>) -> Self {
        Self {
            width: rgb.width,
            height: rgb.height,
            rgb: planar(&rgb.data),
            sem: sem.map(|s| planar(&s.data)),
        }
    }

    /// A pair's target: the query's crop 2 and, when the pair has semantic maps, the query's map.
    pub fn of_pair(pair: &Pair) -> Self {
        Self::new(
            &pair.query.crop2.rgb,
            pair.semantic.as_ref().map(|m| &m.query),
        )
    }

    /// The target halved `n` times, for a coarse stage rendered with `Intrinsics::scaled(0.5^n)`.
    pub fn halved(&self, n: u32) -> Self {
        (0..n).fold(self.clone(), |t, _| t.half())
    }

    fn half(&self) -> Self {
        Self {
            width: self.width / 2,
            height: self.height / 2,
            rgb: half(&self.rgb, self.width, self.height),
            sem: self.sem.as_ref().map(|s| half(s, self.width, self.height)),
        }
    }
}
