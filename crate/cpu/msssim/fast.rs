//! The search's MS-SSIM in f32, the precision of the WGSL kernels: the lit windows' moments and
//! per-pixel terms of [`Target::ms_ssim`] computed with the three blurs of a channel fused into one pass
//! over its rows, then one down its columns, in loops compiled for the CPU's widest vectors (AVX-512,
//! AVX2 or SSE2, chosen at run time by `cpu::widest`; SIMD128 in the browser build). Every sum keeps
//! the order of the f64 twin and no multiply-add is fused, so the value does not depend on the vector
//! width. The f64 path stays the oracle
//! (tests/msssim.rs bounds the difference) and gives the refinement's gradients.

use super::fir::{blur_down, blur_row};
use super::{Boxed, Target, Window, C1, C2, LEVELS, WIN};
use crate::cpu::widest::{widest, Wide};

/// One channel at one level: x's crop, and views of the target's planes where the valid pixels are.
struct Lit<'a> {
    /// x over the window the valid pixels read, `[rows + WIN - 1][cols + WIN - 1]`.
    x: &'a [f32],
    /// y from the read window's first pixel, rows `y_stride` apart.
    y: &'a [f32],
    y_stride: usize,
    /// The valid pixels' rows and columns.
    rows: usize,
    cols: usize,
    /// mu_y and sigma_yy from the first valid pixel, rows `stats_stride` apart.
    mu_y: &'a [f32],
    sigma_yy: &'a [f32],
    stats_stride: usize,
    /// Whether this is the last level, whose term is ssim (cs elsewhere).
    last: bool,
}

impl Target {
    /// The sum of level `l`'s term (cs, or ssim at the last level) of channel `c` over the valid pixels
    /// `v`, whose windows read x's box `bx`: the f32 twin of the f64 sum in `forward`.
    pub(super) fn lit_sum_f32(&self, l: usize, c: usize, bx: &Boxed, v: Window) -> f64 {
        let (d, t) = (self.dims[l], &self.levels[l]);
        let read = v.read();
        let x = bx.crop_as(c, read, |v| v as f32);
        let stats = (c * d.hv() + v.r0) * d.wv() + v.c0;
        let lit = Lit {
            x: &x,
            y: &t.y32[(c * d.h + read.r0) * d.w + read.c0..],
            y_stride: d.w,
            rows: v.rows(),
            cols: v.cols(),
            mu_y: &t.mu_y32[stats..],
            sigma_yy: &t.sigma_yy32[stats..],
            stats_stride: d.wv(),
            last: l == LEVELS - 1,
        };
        widest(TermSum(&lit, &self.gauss32))
    }
}

/// [`term_sum`] of a level's channel, at the widest vectors.
struct TermSum<'a>(&'a Lit<'a>, &'a [f32; WIN]);

impl Wide for TermSum<'_> {
    type Output = f64;
    #[inline(always)]
    fn run(self) -> f64 {
        term_sum(self.0, self.1)
    }
}

/// The blurred moments of x at the valid pixels and the sum of their terms. Horizontal pass: each row
/// of the read window gives its three moments (x, x², xy) at the valid columns; vertical pass: each
/// valid row sums 11 of those rows, then its terms are summed (in f64, left to right).
#[inline(always)]
fn term_sum(lit: &Lit<'_>, gauss: &[f32; WIN]) -> f64 {
    let (rows, cols) = (lit.rows, lit.cols);
    let (read_rows, read_cols) = (rows + WIN - 1, cols + WIN - 1);
    let plane = read_rows * cols;
    // [mu_x | e_xx | e_xy] of each read row, blurred along the row.
    let mut h = vec![0.0f32; 3 * plane];
    let (mut xx, mut xy) = (vec![0.0f32; read_cols], vec![0.0f32; read_cols]);
    for r in 0..read_rows {
        let xr = &lit.x[r * read_cols..(r + 1) * read_cols];
        let yr = &lit.y[r * lit.y_stride..][..read_cols];
        for ((a, b), (&p, &q)) in xx.iter_mut().zip(xy.iter_mut()).zip(xr.iter().zip(yr)) {
            *a = p * p;
            *b = p * q;
        }
        let span = r * cols..(r + 1) * cols;
        blur_row(&mut h[span.clone()], xr, gauss);
        blur_row(&mut h[plane..][span.clone()], &xx, gauss);
        blur_row(&mut h[2 * plane..][span], &xy, gauss);
    }
    let (hx, rest) = h.split_at(plane);
    let (hxx, hxy) = rest.split_at(plane);
    let [mut mu_x, mut e_xx, mut e_xy, mut term] = [0; 4].map(|_| vec![0.0f32; cols]);
    let mut total = 0.0f64;
    for r in 0..rows {
        blur_down(&mut mu_x, &hx[r * cols..], cols, gauss);
        blur_down(&mut e_xx, &hxx[r * cols..], cols, gauss);
        blur_down(&mut e_xy, &hxy[r * cols..], cols, gauss);
        let mu_y = &lit.mu_y[r * lit.stats_stride..][..cols];
        let sigma_yy = &lit.sigma_yy[r * lit.stats_stride..][..cols];
        let (c1, c2, last) = (C1 as f32, C2 as f32, lit.last);
        let moments = mu_x.iter().zip(&e_xx).zip(&e_xy);
        for (t, (((&mx, &exx), &exy), (&my, &syy))) in
            term.iter_mut().zip(moments.zip(mu_y.iter().zip(sigma_yy)))
        {
            let sigma_xx = exx - mx * mx;
            let sigma_xy = exy - mx * my;
            let cs = (2.0 * sigma_xy + c2) / (sigma_xx + syy + c2);
            *t = if last {
                cs * (2.0 * mx * my + c1) / (mx * mx + my * my + c1)
            } else {
                cs
            };
        }
        total += term.iter().map(|&t| f64::from(t)).sum::<f64>();
    }
    total
}
