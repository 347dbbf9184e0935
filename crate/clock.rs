//! Seconds for stage timings that work natively and on wasm32 (where `std::time::Instant` panics).

/// Seconds since an arbitrary fixed origin.
#[cfg(not(target_arch = "wasm32"))]
pub fn now_s() -> f64 {
    use std::sync::OnceLock;
    use std::time::Instant;
    static ORIGIN: OnceLock<Instant> = OnceLock::new();
    ORIGIN.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// Seconds since the page's or the worker's time origin (`performance.now()`); 0 where the global has no
/// `performance`. Read through the global object, which is a `Window` on a page and not in a worker.
#[cfg(target_arch = "wasm32")]
pub fn now_s() -> f64 {
    use wasm_bindgen::JsCast;
    js_sys::Reflect::get(&js_sys::global(), &"performance".into())
        .ok()
        .filter(|p| !p.is_undefined())
        .map(|p| p.unchecked_into::<web_sys::Performance>().now() / 1000.0)
        .unwrap_or(0.0)
}
