//! The 11-tap valid blur of the MS-SSIM, in f32 (the search) or f64 (the oracle and the gradients): each
//! output the sum of its taps in order from the first (the order of the WGSL kernels' loops), computed
//! CHUNK outputs at a time so that the accumulators stay in vector registers and the loops vectorise.

use super::WIN;
use std::ops::{Add, Mul};

/// f32 or f64.
pub(super) trait Sample: Copy + Default + Add<Output = Self> + Mul<Output = Self> {}
impl Sample for f32 {}
impl Sample for f64 {}

/// Columns blurred at once: the accumulators stay in vector registers through the 11 taps.
const CHUNK: usize = 8;

/// `out[i] = sum_k g[k] src[i + k]`, k = 0..WIN in order: the valid blur along a row.
pub(super) fn blur_row<T: Sample>(out: &mut [T], src: &[T], g: &[T; WIN]) {
    blur_taps(out, |k| &src[k..], g);
}

/// `out[i] = sum_k g[k] rows[k * stride + i]`, k = 0..WIN in order: the valid blur down columns.
pub(super) fn blur_down<T: Sample>(out: &mut [T], rows: &[T], stride: usize, g: &[T; WIN]) {
    blur_taps(out, |k| &rows[k * stride..], g);
}

/// `out[i] = sum_k g[k] tap(k)[i]`, k = 0..WIN in order, CHUNK outputs at a time.
#[inline(always)]
fn blur_taps<'a, T: Sample + 'a>(out: &mut [T], tap: impl Fn(usize) -> &'a [T], g: &[T; WIN]) {
    let n = out.len();
    let whole = n - n % CHUNK;
    for (i, chunk) in out[..whole].chunks_exact_mut(CHUNK).enumerate() {
        let mut acc = [T::default(); CHUNK];
        for (k, &gk) in g.iter().enumerate() {
            let s: &[T; CHUNK] = tap(k)[i * CHUNK..(i + 1) * CHUNK]
                .try_into()
                .expect("CHUNK values");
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
