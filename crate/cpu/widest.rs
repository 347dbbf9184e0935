//! Runs a loop compiled for the widest vector instructions the CPU has, chosen at run time (natively
//! SSE2, AVX2 or AVX-512 on x86_64; the browser build has SIMD128 at compile time). Its results do not
//! depend on the width: Rust neither reorders float sums nor fuses a multiply and an add.

/// A loop to run at the widest vectors. [`Wide::run`] and every function it calls must be
/// `#[inline(always)]`: only code inlined into the dispatched function is compiled for the wider
/// instructions.
pub(crate) trait Wide {
    /// What the loop gives.
    type Output;
    /// The loop.
    fn run(self) -> Self::Output;
}

/// `w.run()`, compiled for this CPU's widest vectors.
#[cfg(not(target_arch = "wasm32"))]
pub(crate) fn widest<W: Wide>(w: W) -> W::Output {
    struct Dispatched<W>(W);
    impl<W: Wide> pulp::WithSimd for Dispatched<W> {
        type Output = W::Output;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) -> W::Output {
            self.0.run()
        }
    }
    pulp::Arch::new().dispatch(Dispatched(w))
}

/// `w.run()`: the browser build's width is fixed when it is compiled.
#[cfg(target_arch = "wasm32")]
pub(crate) fn widest<W: Wide>(w: W) -> W::Output {
    w.run()
}
