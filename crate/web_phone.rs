//! The wasm-bindgen API of phone RGB-D captures (a Record3D `.r3d`, a zipped Stray Scanner export): the
//! capture is opened once from its bytes (only its tables are read), and any frame of it becomes a
//! [`Reference`] or a [`Query`] with an empty mask, which `segment` (a box) or `setMask` (a file) then
//! fills. The phone's own tracking gives the rotation a static object should be estimated at. Also the
//! approximate K of a plain photo from its EXIF.

use crate::capture::{decode, exif, phone};
use crate::web::{js_error, Query, Reference};
use wasm_bindgen::prelude::*;

/// A phone capture held in wasm memory.
#[wasm_bindgen]
pub struct PhoneCapture(phone::PhoneCapture);

#[wasm_bindgen]
impl PhoneCapture {
    /// Opens the capture's bytes (called `name` in messages). The bytes are moved into wasm memory once
    /// and kept there; frames are decoded only when asked for. A truncated archive, a file that is no
    /// capture or a zip bomb is an error with the library's message.
    #[wasm_bindgen(constructor)]
    pub fn new(bytes: Vec<u8>, name: &str) -> Result<PhoneCapture, JsValue> {
        phone::PhoneCapture::open_zip(bytes, name)
            .map(PhoneCapture)
            .map_err(js_error)
    }

    /// What the capture holds, as JSON: `app`, `frames` (the frame numbers with depth), `rgb_size`,
    /// `depth_size`, `k` (fx, fy, cx, cy), `poses` (how many frames have one) and `rgb_in_capture`
    /// (false for a Stray export whose colour is only in its video).
    pub fn info(&self) -> Result<String, JsValue> {
        serde_json::to_string(self.0.info()).map_err(js_error)
    }

    /// The encoded picture of frame `n` as the capture stores it (a JPEG or PNG), or undefined where the
    /// colour is only in the capture's video.
    #[wasm_bindgen(js_name = rgbFile)]
    pub fn rgb_file(&mut self, n: u32) -> Result<Option<Vec<u8>>, JsValue> {
        self.0.rgb_file(n).map_err(js_error)
    }

    /// Frame `n` as a reference: its RGB (the capture's, or `rgb`, an encoded picture of that frame such
    /// as one taken from the video), its depth brought to the RGB size, K; the mask is empty.
    pub fn reference(&mut self, n: u32, rgb: Option<Vec<u8>>) -> Result<Reference, JsValue> {
        self.0
            .reference(n, rgb.as_deref())
            .map(Reference::from_frame)
            .map_err(js_error)
    }

    /// Frame `n` as a query (RGB and K, as [`PhoneCapture::reference`] without depth); the mask is empty.
    pub fn query(&mut self, n: u32, rgb: Option<Vec<u8>>) -> Result<Query, JsValue> {
        self.0
            .query(n, rgb.as_deref())
            .map(Query::from_frame)
            .map_err(js_error)
    }

    /// The rotation from the camera of frame `reference` to the camera of frame `query` that the phone's
    /// tracking measured, 9 numbers row-major (the answer for a static object), or undefined where a
    /// frame has no pose.
    #[wasm_bindgen(js_name = relativeRotation)]
    pub fn relative_rotation(&self, reference: u32, query: u32) -> Option<Vec<f64>> {
        let r = self.0.relative_rotation(reference, query)?;
        Some(r.transpose().to_cols_array().to_vec())
    }

    /// Depth pixels whose confidence (0 low, 1 medium, 2 high) is below `c` are dropped from the frames
    /// made after this call (2 by default).
    #[wasm_bindgen(js_name = setMinConfidence)]
    pub fn set_min_confidence(&mut self, c: u8) {
        self.0.depth_options.min_confidence = c;
    }
}

/// An approximate K for a photo without calibration, from its EXIF focal length, as JSON `{k: [fx, fy,
/// cx, cy], how}` (`how` says what it came from, for the result's label), or undefined when the photo
/// has no usable focal length (then the user gives K).
#[wasm_bindgen(js_name = approximateK)]
pub fn approximate_k(bytes: &[u8]) -> Option<String> {
    let (w, h) = decode::upright_size(bytes, "the photo").ok()?;
    serde_json::to_string(&exif::approximate_k(bytes, w, h)?).ok()
}
