//! The wasm-bindgen side of scoring on several workers: the coordinating worker's view of its helper
//! workers (www/pool.js), and the scorer a helper runs (www/helper.js).

use crate::solve::share::{HelperScorer, Helpers, Losses};
use crate::web::js_error;
use crate::Error;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;

#[wasm_bindgen]
extern "C" {
    /// The helper workers (www/pool.js): their count, and setups and shares sent to them.
    pub type Pool;
    #[wasm_bindgen(method, getter)]
    fn count(this: &Pool) -> u32;
    #[wasm_bindgen(method, catch)]
    fn open(this: &Pool, setup: &[u8]) -> Result<u32, JsValue>;
    /// Resolves to a Float32Array of the share's losses.
    #[wasm_bindgen(method)]
    fn score(this: &Pool, handle: u32, helper: u32, poses: &[f64]) -> js_sys::Promise;
    /// Resolves to a Float32Array: the semantic group's gradient, then its MS-SSIM.
    #[wasm_bindgen(method)]
    fn gradient(this: &Pool, handle: u32, helper: u32, pose: &[f64]) -> js_sys::Promise;
    #[wasm_bindgen(method)]
    fn close(this: &Pool, handle: u32);
}

/// What a rejected promise or a thrown error says.
fn message(v: JsValue) -> String {
    v.dyn_ref::<js_sys::Error>()
        .map(|e| String::from(e.message()))
        .or_else(|| v.as_string())
        .unwrap_or_else(|| format!("{v:?}"))
}

/// The numbers a helper's promise resolves to (a Float32Array).
fn numbers<'a>(reply: js_sys::Promise) -> Losses<'a> {
    let reply = JsFuture::from(reply);
    Box::pin(async move {
        let v = reply.await.map_err(|e| Error::Helper(message(e)))?;
        Ok(js_sys::Float32Array::from(v).to_vec())
    })
}

/// A pool as the search's helpers.
pub(crate) struct PoolHelpers(pub(crate) Pool);

impl std::fmt::Debug for PoolHelpers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} helper workers", self.0.count())
    }
}

impl Helpers for PoolHelpers {
    fn count(&self) -> usize {
        self.0.count() as usize
    }

    fn open(&self, setup: &[u8]) -> Result<u32, Error> {
        self.0.open(setup).map_err(|e| Error::Helper(message(e)))
    }

    fn score(&self, handle: u32, helper: usize, poses: Vec<f64>) -> Losses<'_> {
        numbers(self.0.score(handle, helper as u32, &poses))
    }

    fn semantic_gradient(&self, handle: u32, helper: usize, pose: Vec<f64>) -> Losses<'_> {
        numbers(self.0.gradient(handle, helper as u32, &pose))
    }

    fn close(&self, handle: u32) {
        self.0.close(handle);
    }
}

/// A helper worker's scorer of one setup (the bytes the coordinating worker's pool sent).
#[wasm_bindgen(js_name = HelperScorer)]
pub struct WebHelperScorer(HelperScorer);

#[wasm_bindgen(js_class = HelperScorer)]
impl WebHelperScorer {
    /// Rebuilds the setup and its target's statistics.
    #[wasm_bindgen(constructor)]
    pub fn new(setup: &[u8]) -> Result<WebHelperScorer, JsValue> {
        HelperScorer::new(setup).map(Self).map_err(js_error)
    }

    /// Losses of poses, 12 numbers each (the rotation's rows, then the translation).
    pub fn losses(&self, poses: &[f64]) -> Result<Vec<f32>, JsValue> {
        self.0.losses(poses).map_err(js_error)
    }

    /// At one pose (12 numbers): the semantic group's gradient, then its MS-SSIM.
    #[wasm_bindgen(js_name = semanticGradient)]
    pub fn semantic_gradient(&self, pose: &[f64]) -> Result<Vec<f32>, JsValue> {
        self.0.semantic_gradient(pose).map_err(js_error)
    }
}
