//! The wasm-bindgen API the web app calls. It grows with the pipeline: so far it opens the WebGPU
//! context, decodes pictures and runs the feature extractor, so that a page (or Node, for the
//! extractor's timing) can drive the browser build end to end.

use crate::capture::decode;
use crate::crop::{rgb_of, Rgb};
use crate::features::{ExtractorOptions, FeatureExtractor};
use crate::gpu::GpuContext;
use wasm_bindgen::prelude::*;

fn js_error(e: impl std::fmt::Display) -> JsValue {
    JsValue::from_str(&e.to_string())
}

/// Opens a WebGPU device with default limits and describes the adapter; rejects with an actionable message
/// when the browser has no WebGPU.
#[wasm_bindgen(js_name = gpuInfo)]
pub async fn gpu_info() -> Result<String, JsValue> {
    let ctx = GpuContext::new().await.map_err(js_error)?;
    Ok(ctx.describe())
}

/// A decoded RGB picture in wasm memory.
#[wasm_bindgen]
pub struct Picture(Rgb);

#[wasm_bindgen]
impl Picture {
    /// Decodes PNG or JPEG bytes, with the size limits of the native loader (a corrupt, truncated or
    /// huge file is an error, not a crash).
    #[wasm_bindgen(constructor)]
    pub fn new(bytes: &[u8]) -> Result<Picture, JsValue> {
        let img = decode::rgb(bytes, "the picture").map_err(js_error)?;
        Ok(Picture(rgb_of(&img)))
    }

    /// Width in pixels.
    #[wasm_bindgen(getter)]
    pub fn width(&self) -> u32 {
        self.0.width
    }

    /// Height in pixels.
    #[wasm_bindgen(getter)]
    pub fn height(&self) -> u32 {
        self.0.height
    }
}

/// The feature extractor (tract, on the CPU of the tab).
#[wasm_bindgen]
pub struct Extractor(FeatureExtractor);

#[wasm_bindgen]
impl Extractor {
    /// Loads an ONNX model (the kind is detected from its outputs) for a square working size;
    /// 0 takes the model's own size, else the default.
    #[wasm_bindgen(constructor)]
    pub fn new(model: &[u8], size: u32) -> Result<Extractor, JsValue> {
        let opts = ExtractorOptions {
            input_size: (size > 0).then_some(size),
            ..ExtractorOptions::default()
        };
        Ok(Extractor(
            FeatureExtractor::from_bytes(model, &opts).map_err(js_error)?,
        ))
    }

    /// The working size in pixels.
    #[wasm_bindgen(getter, js_name = inputSize)]
    pub fn input_size(&self) -> u32 {
        self.0.input_size()
    }

    /// Runs the model on the picture resized to the working size and returns the feature grid's
    /// shape, "HxWxC".
    pub fn extract(&self, picture: &Picture) -> Result<String, JsValue> {
        let grid = self.0.extract(&picture.0).map_err(js_error)?;
        Ok(format!("{}x{}x{}", grid.h, grid.w, grid.c))
    }
}
