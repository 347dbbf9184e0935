//! CPU twin of the MS-SSIM kernels in `shaders/msssim_*.wgsl`: the same passes in the same order
//! (pool, blur, per-pixel cs/ssim, means, level combination; backward: per-pixel derivatives,
//! transposed blur, unpooling), loops by index and the same names, so a GPU result can be checked
//! line by line. It computes in f64: it is the oracle of the GPU tests, the fallback without a GPU,
//! and it precomputes the target's statistics (mu_y, sigma_yy per level) that the GPU kernels read.
//!
//! Definition (DESIGN.md §1 step 6): 11-tap Gaussian (sigma 1.5, normalised), valid separable
//! convolution, data range 1, C1 = 0.01², C2 = 0.03², 5 levels, 2x2 average pooling between levels
//! with padding (H%2, W%2) on both sides counted as zeros. Levels 0..3 contribute their mean cs,
//! level 4 its mean ssim, with the exponents of [`Variant::exponents`].
//!
//! Images are planar f32 `[channel][row][col]`, 3 channels, values in [0, 1]; `x` is the rendered
//! image (the one gradients are taken for), `y` the fixed target.

use std::fmt;
use std::str::FromStr;

use crate::cpu::widest::{widest, Wide};
use serde::{Deserialize, Serialize};
use thiserror::Error;

mod fast;
mod fir;

/// Number of scales.
pub const LEVELS: usize = 5;
/// Gaussian window size (taps).
pub const WIN: usize = 11;
/// Gaussian standard deviation in pixels.
pub const SIGMA: f64 = 1.5;
/// Channels per image.
pub const CHANNELS: usize = 3;
/// Luminance stabiliser (K1 * data range)².
pub const C1: f64 = 0.01 * 0.01;
/// Contrast stabiliser (K2 * data range)².
pub const C2: f64 = 0.03 * 0.03;
/// Per-level weights.
pub const WEIGHTS: [f64; LEVELS] = [0.0448, 0.2856, 0.3001, 0.2363, 0.1333];
/// Smallest image side: every one of the 5 levels (each the ceiling of half the previous one) must
/// hold the 11-tap window, so ceil(side / 16) >= 11.
pub const MIN_SIZE: usize = (WIN - 1) * (1 << (LEVELS - 1)) + 1;

/// Which MS-SSIM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// pytorch-msssim 1.0: per channel prod relu(cs_l)^w_l (l < 4) * relu(ssim_4)^w_4, then the
    /// mean over channels.
    #[default]
    Standard,
    /// The paper's loss: cs and ssim averaged over channels and pixels, mapped v -> (v + 1) / 2,
    /// combined as prod_{l<4} (cs_l^w_l * ssim_4^w_4), so the last ssim gets exponent 4 * w_4.
    Paper,
}

impl Variant {
    /// Both variants, for loops in tests and benchmarks.
    pub const ALL: [Variant; 2] = [Variant::Standard, Variant::Paper];

    /// The lowercase name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Standard => "standard",
            Variant::Paper => "paper",
        }
    }

    /// Exponent of each level's term: cs for levels 0..3, ssim for level 4.
    pub fn exponents(self) -> [f64; LEVELS] {
        let mut e = WEIGHTS;
        if self == Variant::Paper {
            e[LEVELS - 1] *= (LEVELS - 1) as f64;
        }
        e
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = MsSsimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Variant::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| MsSsimError::UnknownVariant(s.to_string()))
    }
}

/// Why an MS-SSIM could not be computed.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum MsSsimError {
    /// An image side is below [`MIN_SIZE`].
    #[error(
        "MS-SSIM with 5 levels and an 11-tap window needs images of at least {MIN_SIZE}x{MIN_SIZE} pixels \
         (each level, halved 4 times, must stay >= 11 px); got {height}x{width} (height x width)"
    )]
    TooSmall {
        /// Image height.
        height: usize,
        /// Image width.
        width: usize,
    },
    /// A buffer does not hold `[3][height][width]` values.
    #[error("expected {expected} values ([3][{height}][{width}] f32), got {got}")]
    Length {
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
        /// Image height.
        height: usize,
        /// Image width.
        width: usize,
    },
    /// A box of an image that does not lie within it or whose values do not fill it.
    #[error("a {rows}x{cols} box at row {r0}, column {c0} with {got} values does not fit a {height}x{width} image")]
    OutsideBox {
        /// First row.
        r0: usize,
        /// First column.
        c0: usize,
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// Values given.
        got: usize,
        /// Image height.
        height: usize,
        /// Image width.
        width: usize,
    },
    /// A variant name that is neither `standard` nor `paper`.
    #[error("unknown MS-SSIM variant '{0}': use 'standard' or 'paper'")]
    UnknownVariant(String),
}

/// Size of one level's image (`h` x `w`) and of its valid map (`hv` x `wv`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LevelDims {
    /// Image height at this level.
    pub h: usize,
    /// Image width at this level.
    pub w: usize,
}

impl LevelDims {
    /// Height of the valid convolution's output.
    pub fn hv(self) -> usize {
        self.h + 1 - WIN
    }

    /// Width of the valid convolution's output.
    pub fn wv(self) -> usize {
        self.w + 1 - WIN
    }

    /// Size after 2x2 pooling with padding (h%2, w%2) on both sides: floor((h + 2p - 2) / 2) + 1.
    pub fn pooled(self) -> Self {
        let side = |s: usize| (s + 2 * (s % 2) - 2) / 2 + 1;
        Self {
            h: side(self.h),
            w: side(self.w),
        }
    }
}

/// The sizes of the 5 levels of a `height` x `width` image.
pub fn pyramid(height: usize, width: usize) -> Result<[LevelDims; LEVELS], MsSsimError> {
    if height < MIN_SIZE || width < MIN_SIZE {
        return Err(MsSsimError::TooSmall { height, width });
    }
    let mut dims = [LevelDims {
        h: height,
        w: width,
    }; LEVELS];
    for l in 1..LEVELS {
        dims[l] = dims[l - 1].pooled();
    }
    Ok(dims)
}

/// The normalised Gaussian window.
pub fn gaussian() -> [f64; WIN] {
    let half = (WIN / 2) as f64;
    let mut g = [0.0; WIN];
    for (k, gk) in g.iter_mut().enumerate() {
        let t = k as f64 - half;
        *gk = (-t * t / (2.0 * SIGMA * SIGMA)).exp();
    }
    let sum: f64 = g.iter().sum();
    g.map(|v| v / sum)
}

/// Where each level's block starts in [`Target::packed`]: per level `y [3][h][w]`, then
/// `mu_y [3][hv][wv]`, then `sigma_yy [3][hv][wv]`. The GPU driver binds the packed buffer with these
/// offsets.
pub fn packed_offsets(dims: &[LevelDims; LEVELS]) -> ([usize; LEVELS], usize) {
    let mut offsets = [0; LEVELS];
    let mut len = 0;
    for (l, d) in dims.iter().enumerate() {
        offsets[l] = len;
        len += CHANNELS * (d.h * d.w + 2 * d.hv() * d.wv());
    }
    (offsets, len)
}

/// The target at every level with the statistics that do not depend on `x`.
struct TargetLevel {
    /// `[3][h][w]`: a box of the whole image.
    y: Boxed,
    /// Blur of y, `[3][hv][wv]`.
    mu_y: Vec<f64>,
    /// Blur of y² minus mu_y², `[3][hv][wv]`.
    sigma_yy: Vec<f64>,
    /// y, mu_y and sigma_yy in f32, for [`Target::ms_ssim_f32`]: y the whole image, `[3][h][w]`.
    y32: Vec<f32>,
    mu_y32: Vec<f32>,
    sigma_yy32: Vec<f32>,
    /// Per channel, the summed-area table of this level's term (cs, or ssim at the last level)
    /// against a blank x (all zeros): where no window pixel of x is lit, the term is this.
    blank: Vec<Vec<f64>>,
}

/// A fixed target image, ready to be compared with any number of rendered images.
///
/// [`Target::ms_ssim`] evaluates the maps only where the rendered image is lit: a valid-map pixel
/// whose window holds only zeros of x has the blank term, summed from a table. That is exact, and
/// makes the cost follow the rendered object's bounding box instead of the image.
pub struct Target {
    dims: [LevelDims; LEVELS],
    gauss: [f64; WIN],
    gauss32: [f32; WIN],
    levels: Vec<TargetLevel>,
}

/// The derivatives at one pixel of a level's maps that the gradient needs.
struct PixelTerms {
    /// d(cs)/d(mu_x, e_xx, e_xy).
    d_cs: [f64; 3],
    /// d(ssim)/d(mu_x, e_xx, e_xy).
    d_ssim: [f64; 3],
}

/// The contrast-structure and luminance ratios at one pixel, with their denominators.
struct Ratios {
    cs: f64,
    den_cs: f64,
    lum: f64,
    den_l: f64,
}

fn ratios(mu_x: f64, e_xx: f64, e_xy: f64, mu_y: f64, sigma_yy: f64) -> Ratios {
    let sigma_xx = e_xx - mu_x * mu_x;
    let sigma_xy = e_xy - mu_x * mu_y;
    let den_cs = sigma_xx + sigma_yy + C2;
    let den_l = mu_x * mu_x + mu_y * mu_y + C1;
    Ratios {
        cs: (2.0 * sigma_xy + C2) / den_cs,
        den_cs,
        lum: (2.0 * mu_x * mu_y + C1) / den_l,
        den_l,
    }
}

/// The term a valid-map pixel adds to its level's mean: cs, or ssim (= lum * cs) at the last level.
fn level_term(l: usize, mu_x: f64, e_xx: f64, e_xy: f64, mu_y: f64, sigma_yy: f64) -> f64 {
    let r = ratios(mu_x, e_xx, e_xy, mu_y, sigma_yy);
    if l == LEVELS - 1 {
        r.lum * r.cs
    } else {
        r.cs
    }
}

/// The derivatives of cs and ssim at one pixel from the blurred moments (e_xx = blur(x²),
/// e_xy = blur(xy)); with [`level_term`], the WGSL twin of `pixel_terms` in `msssim_level.wgsl`.
fn pixel_terms(mu_x: f64, e_xx: f64, e_xy: f64, mu_y: f64, sigma_yy: f64) -> PixelTerms {
    let Ratios {
        cs,
        den_cs,
        lum,
        den_l,
    } = ratios(mu_x, e_xx, e_xy, mu_y, sigma_yy);
    // sigma_xy = e_xy - mu_x mu_y and sigma_xx = e_xx - mu_x² carry the mu_x dependence.
    let d_cs = [
        (2.0 * mu_x * cs - 2.0 * mu_y) / den_cs,
        -cs / den_cs,
        2.0 / den_cs,
    ];
    let d_lum = 2.0 * (mu_y - mu_x * lum) / den_l;
    let d_ssim = [d_lum * cs + lum * d_cs[0], lum * d_cs[1], lum * d_cs[2]];
    PixelTerms { d_cs, d_ssim }
}

/// Rows `r0..r1` and columns `c0..c1` of a plane (half-open).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Window {
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
}

impl Window {
    /// The whole valid map of a level.
    fn valid(d: LevelDims) -> Self {
        Self::image(LevelDims {
            h: d.hv(),
            w: d.wv(),
        })
    }

    /// The whole image of a level.
    fn image(d: LevelDims) -> Self {
        Self {
            r0: 0,
            r1: d.h,
            c0: 0,
            c1: d.w,
        }
    }

    fn rows(self) -> usize {
        self.r1 - self.r0
    }

    fn cols(self) -> usize {
        self.c1 - self.c0
    }

    fn is_empty(self) -> bool {
        self.r0 >= self.r1 || self.c0 >= self.c1
    }

    /// The bounding box of the pixels of an image that are not zero in some channel (None when all are
    /// zero): only its box is read.
    fn support(img: &ImageBox<'_>) -> Option<Self> {
        if img.rows == 0 || img.cols == 0 {
            return None;
        }
        let mut b: Option<Self> = None;
        for plane in img.data.chunks_exact(img.rows * img.cols) {
            for (r, line) in plane.chunks_exact(img.cols).enumerate() {
                let Some(first) = line.iter().position(|&v| v != 0.0) else {
                    continue;
                };
                let last = line.iter().rposition(|&v| v != 0.0).unwrap_or(first);
                let (row, first, last) = (img.r0 + r, img.c0 + first, img.c0 + last);
                let w = b.get_or_insert(Self {
                    r0: row,
                    r1: row + 1,
                    c0: first,
                    c1: last + 1,
                });
                w.r0 = w.r0.min(row);
                w.r1 = w.r1.max(row + 1);
                w.c0 = w.c0.min(first);
                w.c1 = w.c1.max(last + 1);
            }
        }
        b
    }

    /// The cells of the next level that pixels of this window are pooled into ([`pool_parent`]).
    fn pooled(self, d: LevelDims) -> Self {
        let (ph, pw) = (d.h % 2, d.w % 2);
        Self {
            r0: (self.r0 + ph) / 2,
            r1: (self.r1 - 1 + ph) / 2 + 1,
            c0: (self.c0 + pw) / 2,
            c1: (self.c1 - 1 + pw) / 2 + 1,
        }
    }

    /// The valid-map pixels whose 11x11 window overlaps this window of the image.
    fn touching(self, d: LevelDims) -> Self {
        Self {
            r0: self.r0.saturating_sub(WIN - 1),
            r1: self.r1.min(d.hv()),
            c0: self.c0.saturating_sub(WIN - 1),
            c1: self.c1.min(d.wv()),
        }
    }

    /// The image pixels that the valid-map pixels of this window read: 10 more rows and columns.
    fn read(self) -> Self {
        Self {
            r1: self.r1 + WIN - 1,
            c1: self.c1 + WIN - 1,
            ..self
        }
    }

    /// This window's size as a level's.
    fn dims(self) -> LevelDims {
        LevelDims {
            h: self.rows(),
            w: self.cols(),
        }
    }
}

/// A summed-area table of a `[hv][wv]` map: `sat[(r * (wv + 1)) + c]` is the sum of rows `< r`,
/// columns `< c`.
fn summed_area(map: &[f64], d: LevelDims) -> Vec<f64> {
    let (hv, wv) = (d.hv(), d.wv());
    let mut sat = vec![0.0; (hv + 1) * (wv + 1)];
    for row in 0..hv {
        let mut line = 0.0;
        for col in 0..wv {
            line += map[row * wv + col];
            sat[(row + 1) * (wv + 1) + col + 1] = sat[row * (wv + 1) + col + 1] + line;
        }
    }
    sat
}

/// The sum of a map over a window from its summed-area table.
fn window_sum(sat: &[f64], d: LevelDims, win: Window) -> f64 {
    let at = |r: usize, c: usize| sat[r * (d.wv() + 1) + c];
    at(win.r1, win.c1) - at(win.r0, win.c1) - at(win.r1, win.c0) + at(win.r0, win.c0)
}

/// Valid separable blur of one `h` x `w` plane: horizontal into `[h][wv]`, then vertical into
/// `[hv][wv]` (`msssim_level.wgsl` does the same per column: row blurs into a private array,
/// then down the column).
fn blur_valid(src: &[f64], d: LevelDims, gauss: &[f64; WIN]) -> Vec<f64> {
    widest(BlurValid(src, d, gauss))
}

/// [`blur_valid`] at the widest vectors.
struct BlurValid<'a>(&'a [f64], LevelDims, &'a [f64; WIN]);

impl Wide for BlurValid<'_> {
    type Output = Vec<f64>;
    #[inline(always)]
    fn run(self) -> Vec<f64> {
        let BlurValid(src, d, gauss) = self;
        blur_valid_here(src, d, gauss)
    }
}

/// [`blur_valid`] at the vector width it is compiled for.
#[inline(always)]
fn blur_valid_here(src: &[f64], d: LevelDims, gauss: &[f64; WIN]) -> Vec<f64> {
    let (w, hv, wv) = (d.w, d.hv(), d.wv());
    let mut hb = vec![0.0; d.h * wv];
    for (row, out) in hb.chunks_exact_mut(wv).enumerate() {
        fir::blur_row(out, &src[row * w..(row + 1) * w], gauss);
    }
    let mut out = vec![0.0; hv * wv];
    for (row, o) in out.chunks_exact_mut(wv).enumerate() {
        fir::blur_down(o, &hb[row * wv..], wv, gauss);
    }
    out
}

/// The transpose of [`blur_valid`]: spreads a `[hv][wv]` map back onto the `[h][w]` plane,
/// out[p] = sum_k g[k] map[p - k] (kernel `msssim_grad.wgsl`). That is the valid blur of the map with
/// WIN - 1 zeros around it and the taps reversed, which are the same taps: the window is symmetric.
fn blur_transposed(map: &[f64], d: LevelDims, gauss: &[f64; WIN]) -> Vec<f64> {
    let (hv, wv, pad) = (d.hv(), d.wv(), WIN - 1);
    let padded_dims = LevelDims {
        h: d.h + pad,
        w: d.w + pad,
    };
    let mut padded = vec![0.0; padded_dims.h * padded_dims.w];
    for (row, line) in map.chunks_exact(wv).take(hv).enumerate() {
        let at = (row + pad) * padded_dims.w + pad;
        padded[at..at + wv].copy_from_slice(line);
    }
    blur_valid(&padded, padded_dims, gauss)
}

/// A `[3][h][w]` image that is zero outside a box: the box's pixels, planar `[3][rows][cols]`, from row
/// `r0` and column `c0` of the image. A render cut to its object's box is scored without the rest.
#[derive(Debug, Clone, Copy)]
pub struct ImageBox<'a> {
    /// First row of the box.
    pub r0: usize,
    /// First column.
    pub c0: usize,
    /// Rows of the box.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// `[3][rows][cols]` values.
    pub data: &'a [f32],
}

impl<'a> ImageBox<'a> {
    /// A whole `[3][height][width]` image.
    pub fn whole(data: &'a [f32], height: usize, width: usize) -> Self {
        Self {
            r0: 0,
            c0: 0,
            rows: height,
            cols: width,
            data,
        }
    }

    /// Fails unless the box lies within a `height` x `width` image and its values fill it.
    fn check(&self, height: usize, width: usize) -> Result<(), MsSsimError> {
        let fits = self.r0 + self.rows <= height
            && self.c0 + self.cols <= width
            && self.data.len() == CHANNELS * self.rows * self.cols;
        if fits {
            return Ok(());
        }
        if (self.r0, self.c0, self.rows, self.cols) == (0, 0, height, width) {
            check_len(self.data, height, width)?;
        }
        Err(MsSsimError::OutsideBox {
            r0: self.r0,
            c0: self.c0,
            rows: self.rows,
            cols: self.cols,
            got: self.data.len(),
            height,
            width,
        })
    }
}

/// One level of an image that is zero outside a window: the window's pixels, `[3][rows][cols]`.
/// A rendered object needs only its box at every level; the target is a box of the whole image.
struct Boxed {
    win: Window,
    data: Vec<f64>,
}

impl Boxed {
    /// The pixels of `win` (which lies within the image's box) of an image.
    fn of(img: &ImageBox<'_>, win: Window) -> Self {
        let plane = img.rows * img.cols;
        let mut data = Vec::with_capacity(CHANNELS * win.rows() * win.cols());
        for c in 0..CHANNELS {
            for row in win.r0..win.r1 {
                let start = c * plane + (row - img.r0) * img.cols;
                data.extend(
                    img.data[start + win.c0 - img.c0..start + win.c1 - img.c0]
                        .iter()
                        .map(|&v| f64::from(v)),
                );
            }
        }
        Self { win, data }
    }

    /// The valid-map pixels of the level whose windows overlap this box (None if there are none).
    fn touched(&self, d: LevelDims) -> Option<Window> {
        Some(self.win.touching(d)).filter(|v| !v.is_empty())
    }

    /// Channel `c` over the window `read` of the level, as a plane of its own (zero outside the box).
    fn crop(&self, c: usize, read: Window) -> Vec<f64> {
        self.crop_as(c, read, |v| v)
    }

    /// [`Boxed::crop`] with each value converted by `to`.
    fn crop_as<T: Copy + Default>(&self, c: usize, read: Window, to: impl Fn(f64) -> T) -> Vec<T> {
        let w = self.win;
        let mut out = vec![T::default(); read.rows() * read.cols()];
        let (c0, c1) = (read.c0.max(w.c0), read.c1.min(w.c1));
        if c0 < c1 {
            for row in read.r0.max(w.r0)..read.r1.min(w.r1) {
                let src = (c * w.rows() + row - w.r0) * w.cols();
                let dst = (row - read.r0) * read.cols();
                let from = &self.data[src + c0 - w.c0..src + c1 - w.c0];
                for (o, &v) in out[dst + c0 - read.c0..dst + c1 - read.c0]
                    .iter_mut()
                    .zip(from)
                {
                    *o = to(v);
                }
            }
        }
        out
    }

    /// 2x2 average pooling of all channels with padding (h%2, w%2) counted as zeros
    /// (`msssim_pool.wgsl`), into the cells of the next level that this box's pixels fall into (the
    /// others are zero).
    fn pooled(&self, d: LevelDims) -> Self {
        let (ph, pw) = (d.h % 2, d.w % 2);
        let (w, cells) = (self.win, self.win.pooled(d));
        let mut data = vec![0.0; CHANNELS * cells.rows() * cells.cols()];
        for c in 0..CHANNELS {
            for row in cells.r0..cells.r1 {
                for col in cells.c0..cells.c1 {
                    let mut sum = 0.0;
                    for a in 0..2 {
                        for b in 0..2 {
                            // Padded coordinates 2row+a, 2col+b; the image starts at (ph, pw).
                            let (r, q) = (2 * row + a, 2 * col + b);
                            if r >= ph + w.r0 && r - ph < w.r1 && q >= pw + w.c0 && q - pw < w.c1 {
                                sum += self.data
                                    [(c * w.rows() + r - ph - w.r0) * w.cols() + q - pw - w.c0];
                            }
                        }
                    }
                    data[(c * cells.rows() + row - cells.r0) * cells.cols() + col - cells.c0] =
                        0.25 * sum;
                }
            }
        }
        Self { win: cells, data }
    }
}

/// The pooled cell a pixel of a level falls into, as an index into the next level's plane
/// (the adjoint of [`Boxed::pooled`] gives every pixel a quarter of its cell's gradient).
fn pool_parent(row: usize, col: usize, d: LevelDims) -> usize {
    let n = d.pooled();
    ((row + d.h % 2) / 2) * n.w + (col + d.w % 2) / 2
}

/// The per-level means and the dV/dmean they give, for both variants (`msssim_combine.wgsl`).
/// `means[l][c]` is the mean cs (l < 4) or ssim (l = 4) of channel c. Returns the value and
/// `coef[l][c]` = d(value)/d(means[l][c]).
fn combine(
    variant: Variant,
    means: &[[f64; CHANNELS]; LEVELS],
) -> (f64, [[f64; CHANNELS]; LEVELS]) {
    let exponents = variant.exponents();
    let mut coef = [[0.0; CHANNELS]; LEVELS];
    match variant {
        Variant::Standard => {
            let mut value = 0.0;
            for c in 0..CHANNELS {
                let mut prod = 1.0;
                for l in 0..LEVELS {
                    prod *= relu_pow(means[l][c], exponents[l]);
                }
                for l in 0..LEVELS {
                    let v = means[l][c];
                    if v > 0.0 {
                        coef[l][c] = prod * exponents[l] / v / CHANNELS as f64;
                    }
                }
                value += prod / CHANNELS as f64;
            }
            (value, coef)
        }
        Variant::Paper => {
            let mut mapped = [0.0; LEVELS];
            let mut value = 1.0;
            for l in 0..LEVELS {
                let m = means[l].iter().sum::<f64>() / CHANNELS as f64;
                mapped[l] = 0.5 * (m + 1.0);
                value *= relu_pow(mapped[l], exponents[l]);
            }
            for l in 0..LEVELS {
                if mapped[l] > 0.0 {
                    coef[l] = [value * exponents[l] / mapped[l] * 0.5 / CHANNELS as f64; CHANNELS];
                }
            }
            (value, coef)
        }
    }
}

/// max(v, 0)^e with 0^e = 0 (e > 0).
fn relu_pow(v: f64, e: f64) -> f64 {
    if v > 0.0 {
        v.powf(e)
    } else {
        0.0
    }
}

/// Which valid-map pixels a forward pass evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Extent {
    /// Every one, as the WGSL kernels do (the gradient needs the whole pyramid).
    Whole,
    /// Those whose window overlaps the bounding box of the lit pixels of x.
    Lit,
}

/// What the lit windows' moments and terms are computed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Precision {
    /// f64: the oracle, and what gradients are taken in.
    F64,
    /// f32, vectorised (`fast.rs`).
    F32,
}

/// A rendered image's pyramid and per-level means.
struct Forward {
    /// Each level of x in the box that holds its lit pixels (the whole image for
    /// [`Extent::Whole`]); None when nothing is lit.
    xs: Vec<Option<Boxed>>,
    means: [[f64; CHANNELS]; LEVELS],
}

/// Blurred moments of one channel of x against the target at one level: (mu_x, e_xx, e_xy).
fn moments(x: &[f64], y: &[f64], d: LevelDims, gauss: &[f64; WIN]) -> [Vec<f64>; 3] {
    let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
    let xy: Vec<f64> = x.iter().zip(y).map(|(a, b)| a * b).collect();
    [
        blur_valid(x, d, gauss),
        blur_valid(&xx, d, gauss),
        blur_valid(&xy, d, gauss),
    ]
}

impl Target {
    /// Prepares a `[3][height][width]` target.
    pub fn new(y: &[f32], height: usize, width: usize) -> Result<Self, MsSsimError> {
        let dims = pyramid(height, width)?;
        let gauss = gaussian();
        check_len(y, height, width)?;
        let mut ys = vec![Boxed::of(
            &ImageBox::whole(y, height, width),
            Window::image(dims[0]),
        )];
        for l in 1..LEVELS {
            ys.push(ys[l - 1].pooled(dims[l - 1]));
        }
        let levels = ys
            .into_iter()
            .zip(dims)
            .enumerate()
            .map(|(l, (y, d))| {
                let plane = d.h * d.w;
                let mut mu_y = Vec::with_capacity(CHANNELS * d.hv() * d.wv());
                let mut sigma_yy = Vec::with_capacity(CHANNELS * d.hv() * d.wv());
                let mut blank = Vec::with_capacity(CHANNELS);
                for c in 0..CHANNELS {
                    let yc = &y.data[c * plane..(c + 1) * plane];
                    let yy: Vec<f64> = yc.iter().map(|v| v * v).collect();
                    let mu = blur_valid(yc, d, &gauss);
                    let e_yy = blur_valid(&yy, d, &gauss);
                    let sigma: Vec<f64> = mu.iter().zip(&e_yy).map(|(m, e)| e - m * m).collect();
                    let terms: Vec<f64> = mu
                        .iter()
                        .zip(&sigma)
                        .map(|(&m, &s)| level_term(l, 0.0, 0.0, 0.0, m, s))
                        .collect();
                    blank.push(summed_area(&terms, d));
                    sigma_yy.extend(sigma);
                    mu_y.extend(mu);
                }
                let f32s = |v: &[f64]| v.iter().map(|&v| v as f32).collect();
                TargetLevel {
                    y32: f32s(&y.data),
                    y,
                    mu_y32: f32s(&mu_y),
                    sigma_yy32: f32s(&sigma_yy),
                    mu_y,
                    sigma_yy,
                    blank,
                }
            })
            .collect();
        Ok(Self {
            dims,
            gauss,
            gauss32: gauss.map(|g| g as f32),
            levels,
        })
    }

    /// MS-SSIM of a `[3][h][w]` rendered image against this target.
    pub fn ms_ssim(&self, x: &[f32], variant: Variant) -> Result<f64, MsSsimError> {
        let (h, w) = (self.dims[0].h, self.dims[0].w);
        let fwd = self.forward(&ImageBox::whole(x, h, w), Extent::Lit, Precision::F64)?;
        Ok(combine(variant, &fwd.means).0)
    }

    /// [`Target::ms_ssim`] with the blurs and per-pixel terms in f32 (the search's scores; several
    /// times faster, within 1e-6 of the f64 value: tests/msssim.rs measured 2e-8 at most).
    pub fn ms_ssim_f32(&self, x: &[f32], variant: Variant) -> Result<f64, MsSsimError> {
        let (h, w) = (self.dims[0].h, self.dims[0].w);
        self.ms_ssim_f32_box(&ImageBox::whole(x, h, w), variant)
    }

    /// [`Target::ms_ssim_f32`] of an image given by its box: the same value, at a cost that follows the
    /// box.
    pub fn ms_ssim_f32_box(&self, x: &ImageBox<'_>, variant: Variant) -> Result<f64, MsSsimError> {
        let fwd = self.forward(x, Extent::Lit, Precision::F32)?;
        Ok(combine(variant, &fwd.means).0)
    }

    /// MS-SSIM and its gradient d(ms_ssim)/dx, `[3][h][w]`.
    pub fn ms_ssim_grad(
        &self,
        x: &[f32],
        variant: Variant,
    ) -> Result<(f64, Vec<f64>), MsSsimError> {
        self.gradient(x, variant, Extent::Whole)
    }

    /// MS-SSIM and its gradient on the bounding box of the lit pixels of x (zero outside it), at a
    /// cost that follows that box: what a pose gradient needs, as only lit (covered) pixels move
    /// with the pose. Inside the box it equals [`Target::ms_ssim_grad`].
    pub fn ms_ssim_grad_lit(
        &self,
        x: &[f32],
        variant: Variant,
    ) -> Result<(f64, Vec<f64>), MsSsimError> {
        self.gradient(x, variant, Extent::Lit)
    }

    /// Channel `c` of x against the target at the valid-map pixels `v` of level `l`: calls `pixel`
    /// with each pixel's index (row-major over `v`) and (mu_x, e_xx, e_xy, mu_y, sigma_yy), and
    /// returns the crops of x and y those pixels read.
    fn window_moments(
        &self,
        l: usize,
        c: usize,
        x: &Boxed,
        v: Window,
        mut pixel: impl FnMut(usize, [f64; 5]),
    ) -> [Vec<f64>; 2] {
        let (d, t) = (self.dims[l], &self.levels[l]);
        let read = v.read();
        let (x, y) = (x.crop(c, read), t.y.crop(c, read));
        let [mu_x, e_xx, e_xy] = moments(&x, &y, read.dims(), &self.gauss);
        for row in 0..v.rows() {
            for col in 0..v.cols() {
                let i = row * v.cols() + col;
                let at = (c * d.hv() + v.r0 + row) * d.wv() + v.c0 + col;
                pixel(i, [mu_x[i], e_xx[i], e_xy[i], t.mu_y[at], t.sigma_yy[at]]);
            }
        }
        [x, y]
    }

    fn gradient(
        &self,
        x: &[f32],
        variant: Variant,
        extent: Extent,
    ) -> Result<(f64, Vec<f64>), MsSsimError> {
        let (h, w) = (self.dims[0].h, self.dims[0].w);
        let fwd = self.forward(&ImageBox::whole(x, h, w), extent, Precision::F64)?;
        let (value, coef) = combine(variant, &fwd.means);
        // From the coarsest level down: each level adds its own term to the unpooled gradient of
        // the level below it (kernels `level_grad` then `grad`, level 4 first). Every window that
        // holds a lit pixel overlaps the lit box, so the windows of `touching` give the lit
        // pixels their whole gradient.
        let mut dx_coarse: Vec<f64> = Vec::new();
        for l in (0..LEVELS).rev() {
            let d = self.dims[l];
            let (plane, vplane) = (d.h * d.w, d.hv() * d.wv());
            let coarse_plane = d.pooled().h * d.pooled().w;
            let mut dx = vec![0.0; CHANNELS * plane];
            let Some((bx, v)) = fwd.xs[l].as_ref().and_then(|b| Some((b, b.touched(d)?))) else {
                dx_coarse = dx;
                continue;
            };
            let (lit, read) = (bx.win, v.read());
            for c in 0..CHANNELS {
                let scale = coef[l][c] / vplane as f64;
                let mut gmap = [0; 3].map(|_| vec![0.0; v.rows() * v.cols()]);
                let [x, y] =
                    self.window_moments(l, c, bx, v, |i, [mu_x, e_xx, e_xy, mu_y, sigma_yy]| {
                        let p = pixel_terms(mu_x, e_xx, e_xy, mu_y, sigma_yy);
                        let d_term = if l == LEVELS - 1 { p.d_ssim } else { p.d_cs };
                        for q in 0..3 {
                            gmap[q][i] = scale * d_term[q];
                        }
                    });
                let [g_mu, g_xx, g_xy] =
                    gmap.map(|m| blur_transposed(&m, read.dims(), &self.gauss));
                for row in lit.r0..lit.r1 {
                    for col in lit.c0..lit.c1 {
                        let i = (row - read.r0) * read.cols() + col - read.c0;
                        let mut g = g_mu[i] + 2.0 * x[i] * g_xx[i] + y[i] * g_xy[i];
                        if l + 1 < LEVELS {
                            g += 0.25 * dx_coarse[c * coarse_plane + pool_parent(row, col, d)];
                        }
                        dx[c * plane + row * d.w + col] = g;
                    }
                }
            }
            dx_coarse = dx;
        }
        Ok((value, dx_coarse))
    }

    /// The target's data for the GPU: per level `y`, `mu_y`, `sigma_yy` at [`packed_offsets`].
    pub fn packed(&self) -> Vec<f32> {
        let (_, len) = packed_offsets(&self.dims);
        let mut out = Vec::with_capacity(len);
        for t in &self.levels {
            for v in t.y.data.iter().chain(&t.mu_y).chain(&t.sigma_yy) {
                out.push(*v as f32);
            }
        }
        out
    }

    /// The pyramid and means of `x`; [`Extent::Whole`] takes a whole image's box.
    fn forward(
        &self,
        x: &ImageBox<'_>,
        extent: Extent,
        precision: Precision,
    ) -> Result<Forward, MsSsimError> {
        let d0 = self.dims[0];
        x.check(d0.h, d0.w)?;
        let lit = match extent {
            Extent::Whole => Some(Window::image(d0)),
            Extent::Lit => Window::support(x),
        };
        let mut xs = vec![lit.map(|w| Boxed::of(x, w))];
        let mut means = [[0.0; CHANNELS]; LEVELS];
        for (l, d) in self.dims.iter().copied().enumerate() {
            if l > 0 {
                let below = self.dims[l - 1];
                let next = xs[l - 1].as_ref().map(|b| b.pooled(below));
                xs.push(next);
            }
            let t = &self.levels[l];
            let vplane = d.hv() * d.wv();
            let touched = xs[l].as_ref().and_then(|b| Some((b, b.touched(d)?)));
            for (c, (blank, mean)) in t.blank.iter().zip(&mut means[l]).enumerate() {
                let mut sum = window_sum(blank, d, Window::valid(d));
                if let Some((bx, v)) = touched {
                    sum -= window_sum(blank, d, v);
                    match precision {
                        Precision::F64 => {
                            self.window_moments(
                                l,
                                c,
                                bx,
                                v,
                                |_, [mu_x, e_xx, e_xy, mu_y, s_yy]| {
                                    sum += level_term(l, mu_x, e_xx, e_xy, mu_y, s_yy);
                                },
                            );
                        }
                        Precision::F32 => {
                            sum += self.lit_sum_f32(l, c, bx, v);
                        }
                    }
                }
                *mean = sum / vplane as f64;
            }
        }
        Ok(Forward { xs, means })
    }
}

/// Checks the length of a `[3][height][width]` image.
fn check_len(img: &[f32], height: usize, width: usize) -> Result<(), MsSsimError> {
    let expected = CHANNELS * height * width;
    if img.len() != expected {
        return Err(MsSsimError::Length {
            expected,
            got: img.len(),
            height,
            width,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_sizes_follow_the_padded_pooling() {
        let dims = pyramid(161, 171).expect("large enough");
        let hw: Vec<(usize, usize)> = dims.iter().map(|d| (d.h, d.w)).collect();
        assert_eq!(hw, [(161, 171), (81, 86), (41, 43), (21, 22), (11, 11)]);
        assert_eq!(MIN_SIZE, 161);
        assert_eq!(
            pyramid(160, 400),
            Err(MsSsimError::TooSmall {
                height: 160,
                width: 400
            })
        );
    }

    #[test]
    fn gaussian_is_normalised_and_symmetric() {
        let g = gaussian();
        assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        for k in 0..WIN {
            assert_eq!(g[k], g[WIN - 1 - k]);
        }
    }

    #[test]
    fn variants_parse_and_print() {
        for v in Variant::ALL {
            assert_eq!(v.name().parse::<Variant>(), Ok(v));
        }
        assert!("ssim".parse::<Variant>().is_err());
    }
}
