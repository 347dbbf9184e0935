//! The wasm-bindgen API the web app calls. It grows with the pipeline; for now it opens the WebGPU context
//! and renders the bundled sample's mesh at a pose, so the page can check the browser end to end.

use crate::gpu::GpuContext;
use wasm_bindgen::prelude::*;

/// Opens a WebGPU device with default limits and describes the adapter; rejects with an actionable message
/// when the browser has no WebGPU.
#[wasm_bindgen(js_name = gpuInfo)]
pub async fn gpu_info() -> Result<String, JsValue> {
    let ctx = GpuContext::new()
        .await
        .map_err(|e| JsValue::from_str(&e.to_string()))?;
    Ok(ctx.describe())
}
