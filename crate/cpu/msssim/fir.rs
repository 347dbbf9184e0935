//! The 11-tap valid blur of the MS-SSIM, in f32 (the search) or f64 (the oracle and the gradients): each
//! output the sum of its taps in order from the first (the order of the WGSL kernels' loops), computed a
//! chunk of outputs at a time so that the accumulators stay in vector registers and the loops vectorise.

use super::WIN;
use std::ops::{Add, Mul};

/// f32 or f64. Each blurs a chunk of outputs at a time; in the browser build the blurs are not inlined:
/// one copy of the unrolled taps serves every caller, which keeps the wasm small.
pub(super) trait Sample: Copy + Default + Add<Output = Self> + Mul<Output = Self> {
    /// [`blur_row`] of this type.
    fn row(out: &mut [Self], src: &[Self], g: &[Self; WIN]);
    /// [`blur_down`] of this type.
    fn down(out: &mut [Self], rows: &[Self], stride: usize, g: &[Self; WIN]);
}

/// Outputs blurred at a time: a 512-bit register natively, where the blurs are inlined into loops
/// compiled for the CPU's widest vectors (`cpu::widest`); two 128-bit ones in the browser.
#[cfg(not(target_arch = "wasm32"))]
const F32_CHUNK: usize = 16;
#[cfg(target_arch = "wasm32")]
const F32_CHUNK: usize = 8;
#[cfg(not(target_arch = "wasm32"))]
const F64_CHUNK: usize = 8;
#[cfg(target_arch = "wasm32")]
const F64_CHUNK: usize = 4;

impl Sample for f32 {
    #[cfg_attr(not(target_arch = "wasm32"), inline(always))]
    #[cfg_attr(target_arch = "wasm32", inline(never))]
    fn row(out: &mut [f32], src: &[f32], g: &[f32; WIN]) {
        blur_taps::<_, F32_CHUNK>(out, |k| &src[k..], g);
    }
    #[cfg_attr(not(target_arch = "wasm32"), inline(always))]
    #[cfg_attr(target_arch = "wasm32", inline(never))]
    fn down(out: &mut [f32], rows: &[f32], stride: usize, g: &[f32; WIN]) {
        blur_taps::<_, F32_CHUNK>(out, |k| &rows[k * stride..], g);
    }
}

impl Sample for f64 {
    #[cfg_attr(not(target_arch = "wasm32"), inline(always))]
    #[cfg_attr(target_arch = "wasm32", inline(never))]
    fn row(out: &mut [f64], src: &[f64], g: &[f64; WIN]) {
        blur_taps::<_, F64_CHUNK>(out, |k| &src[k..], g);
    }
    #[cfg_attr(not(target_arch = "wasm32"), inline(always))]
    #[cfg_attr(target_arch = "wasm32", inline(never))]
    fn down(out: &mut [f64], rows: &[f64], stride: usize, g: &[f64; WIN]) {
        blur_taps::<_, F64_CHUNK>(out, |k| &rows[k * stride..], g);
    }
}

/// `out[i] = sum_k g[k] src[i + k]`, k = 0..WIN in order: the valid blur along a row.
#[inline(always)]
pub(super) fn blur_row<T: Sample>(out: &mut [T], src: &[T], g: &[T; WIN]) {
    T::row(out, src, g);
}

/// `out[i] = sum_k g[k] rows[k * stride + i]`, k = 0..WIN in order: the valid blur down columns.
#[inline(always)]
pub(super) fn blur_down<T: Sample>(out: &mut [T], rows: &[T], stride: usize, g: &[T; WIN]) {
    T::down(out, rows, stride, g);
}

/// `out[i] = sum_k g[k] tap(k)[i]`, k = 0..WIN in order, `N` outputs at a time.
#[inline(always)]
fn blur_taps<'a, T: Sample + 'a, const N: usize>(
    out: &mut [T],
    tap: impl Fn(usize) -> &'a [T],
    g: &[T; WIN],
) {
    let n = out.len();
    let whole = n - n % N;
    for (i, chunk) in out[..whole].chunks_exact_mut(N).enumerate() {
        let mut acc = [T::default(); N];
        for (k, &gk) in g.iter().enumerate() {
            let s: &[T; N] = tap(k)[i * N..(i + 1) * N].try_into().expect("N values");
            for (a, v) in acc.iter_mut().zip(s) {
                *a = *a + gk * *v;
            }
        }
        chunk.copy_from_slice(&acc);
    }
    for (i, o) in out.iter_mut().enumerate().skip(whole) {
        let mut acc = T::default();
        for (k, &gk) in g.iter().enumerate() {
            acc = acc + gk * tap(k)[i];
        }
        *o = acc;
    }
}
