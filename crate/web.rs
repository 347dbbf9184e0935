//! The wasm-bindgen API the web app calls (from a worker, so the page stays responsive): the WebGPU
//! context, picture decoding, the feature extractor, captures with an uploaded mask or a mask found from
//! a box (and strokes), and a product-mode session that prepares a pair, estimates its rotation on WebGPU
//! (or the CPU twins) and draws its crops and renders.

use crate::bundle::RecordedResult;
use crate::capture::{decode, upload, Frame, Mask, Plane};
use crate::clock::now_s;
use crate::crop::{rgb_of, Rgb};
use crate::features::{ExtractorOptions, FeatureExtractor};
use crate::geometry::{Intrinsics, Pose};
use crate::gpu::GpuContext;
use crate::mesh::MeshOptions;
use crate::picture::byte;
use crate::protocol::{Pair, Placement};
use crate::segment::semantic::SemanticPrior;
use crate::segment::{segment_frame, BoxPx, Hints, PriorOptions, SegmentOptions};
use crate::solve::estimate::{estimate_reporting, Backend};
use crate::solve::progress::Progress;
use crate::solve::share::Helpers;
use crate::solve::summary::Summary;
use crate::solve::{QueryMask, SearchConfig};
use crate::web_pool::{Pool, PoolHelpers};
use crate::web_result::{axes, rgba_render};
use glam::{DMat3, DVec3};
use std::cell::RefCell;
use std::rc::Rc;
use wasm_bindgen::prelude::*;

/// An error as JavaScript sees it: its message.
pub(crate) fn js_error(e: impl std::fmt::Display) -> JsValue {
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

/// `[fx, fy, cx, cy]` from JavaScript.
fn k4(k: &[f64]) -> Result<[f64; 4], JsValue> {
    k.try_into().map_err(|_| {
        js_error(format!(
            "K must be 4 numbers [fx, fy, cx, cy], got {}",
            k.len()
        ))
    })
}

/// A capture's frame and where its mask came from, shared by [`Reference`] and [`Query`].
struct Capture {
    frame: Frame,
    /// The box the segmentation worked in (the user's box grown to hold the include strokes); `None`
    /// for an uploaded mask.
    segmented: Option<BoxPx>,
}

impl Capture {
    /// A frame with its mask as it came (uploaded, or empty until [`Capture::segment`] or
    /// [`Capture::set_mask`] fills it).
    fn uploaded(frame: Frame) -> Self {
        Self {
            frame,
            segmented: None,
        }
    }

    /// A frame without its mask, given the mask found inside `bbox`.
    fn from_box(
        frame: Frame,
        bbox: &str,
        include: Option<Vec<u8>>,
        exclude: Option<Vec<u8>>,
    ) -> Result<Self, JsValue> {
        let mut c = Self::uploaded(frame);
        c.segment(bbox, include, exclude, None)?;
        Ok(c)
    }

    /// Finds the mask inside `bbox` ("x,y,w,h") with the strokes: from depth refined on colour where the
    /// frame has depth (a reference), by colour otherwise, helped by the foreground `prior` where given.
    /// On an error the frame is unchanged.
    fn segment(
        &mut self,
        bbox: &str,
        include: Option<Vec<u8>>,
        exclude: Option<Vec<u8>>,
        prior: Option<Plane<f32>>,
    ) -> Result<(), JsValue> {
        let bbox: BoxPx = bbox.parse().map_err(js_error)?;
        let (w, h) = self.frame.rgb.dimensions();
        let hints = Hints {
            include: strokes(include, w, h, "include")?,
            exclude: strokes(exclude, w, h, "exclude")?,
            prior,
        };
        let o = SegmentOptions::default();
        let seg = segment_frame(&self.frame, bbox, &hints, &o).map_err(js_error)?;
        self.frame.mask = seg.mask;
        self.segmented = Some(seg.bbox);
        Ok(())
    }

    /// Gives the frame an uploaded mask (a PNG, white = object) in place of the one it has; on an error
    /// the frame is unchanged.
    fn set_mask(&mut self, png: &[u8], name: &str) -> Result<(), JsValue> {
        upload::set_mask(&mut self.frame, png, name).map_err(js_error)?;
        self.segmented = None;
        Ok(())
    }

    fn mask(&self) -> Vec<u8> {
        let m = &self.frame.mask;
        m.data.iter().map(|&v| 255 * u8::from(v)).collect()
    }

    fn segmented_box(&self) -> Option<String> {
        self.segmented.map(|b| b.to_string())
    }
}

/// Include or exclude strokes from JavaScript: one byte per pixel of the `width` x `height` image,
/// row-major, nonzero = marked. `None` or an array with nothing marked is no strokes.
fn strokes(
    bytes: Option<Vec<u8>>,
    width: u32,
    height: u32,
    what: &str,
) -> Result<Option<Mask>, JsValue> {
    let Some(bytes) = bytes.filter(|b| b.iter().any(|&v| v != 0)) else {
        return Ok(None);
    };
    let n = width as usize * height as usize;
    if bytes.len() != n {
        return Err(js_error(format!(
            "the {what} strokes hold {} pixels but the image is {width}x{height} ({n} pixels): draw them on \
             the image itself",
            bytes.len()
        )));
    }
    Ok(Some(Mask {
        width,
        height,
        data: bytes.iter().map(|&v| v != 0).collect(),
    }))
}

/// The reference capture: RGB, depth, mask (uploaded or found from a box) and K, decoded and checked.
#[wasm_bindgen]
pub struct Reference(Capture);

#[wasm_bindgen]
impl Reference {
    /// `depth` is a 16-bit PNG whose raw values times `unit_m` are metres; `k` is [fx, fy, cx, cy] in
    /// pixels of the RGB image.
    #[wasm_bindgen(constructor)]
    pub fn new(
        rgb: &[u8],
        depth: &[u8],
        unit_m: f64,
        mask: &[u8],
        k: &[f64],
    ) -> Result<Reference, JsValue> {
        Ok(Reference(Capture::uploaded(
            upload::reference(rgb, depth, unit_m, mask, k4(k)?).map_err(js_error)?,
        )))
    }

    /// The same capture without a mask: the object is segmented inside `bbox` ("x,y,w,h" in pixels of
    /// the RGB image) from depth (the supporting plane removed), refined on colour. `include` and
    /// `exclude` are optional strokes, one byte per RGB pixel (nonzero = marked).
    #[wasm_bindgen(js_name = withBox)]
    pub fn with_box(
        rgb: &[u8],
        depth: &[u8],
        unit_m: f64,
        bbox: &str,
        k: &[f64],
        include: Option<Vec<u8>>,
        exclude: Option<Vec<u8>>,
    ) -> Result<Reference, JsValue> {
        let frame = upload::reference_image(rgb, depth, unit_m, k4(k)?).map_err(js_error)?;
        Ok(Reference(Capture::from_box(frame, bbox, include, exclude)?))
    }
}

/// The query capture: RGB, mask (uploaded or found from a box) and K.
#[wasm_bindgen]
pub struct Query(Capture);

#[wasm_bindgen]
impl Query {
    /// `k` is [fx, fy, cx, cy] in pixels of the RGB image.
    #[wasm_bindgen(constructor)]
    pub fn new(rgb: &[u8], mask: &[u8], k: &[f64]) -> Result<Query, JsValue> {
        Ok(Query(Capture::uploaded(
            upload::query(rgb, mask, k4(k)?, "query").map_err(js_error)?,
        )))
    }

    /// The same capture without a mask: the object is segmented inside `bbox` ("x,y,w,h") by a
    /// box-initialised GrabCut on colour, with optional `include` / `exclude` strokes as in
    /// [`Reference::with_box`].
    #[wasm_bindgen(js_name = withBox)]
    pub fn with_box(
        rgb: &[u8],
        bbox: &str,
        k: &[f64],
        include: Option<Vec<u8>>,
        exclude: Option<Vec<u8>>,
    ) -> Result<Query, JsValue> {
        let frame = upload::query_image(rgb, k4(k)?, "query").map_err(js_error)?;
        Ok(Query(Capture::from_box(frame, bbox, include, exclude)?))
    }

    /// Finds the mask again inside `bbox` with the strokes (as `segment`), helped by a foreground prior
    /// learnt from the semantic features of `reference`'s mask (its object and its surroundings; two
    /// runs of the extractor). Returns false, the capture unchanged, where the reference's object covers
    /// too few feature cells to learn from. On an error the capture is unchanged.
    #[wasm_bindgen(js_name = segmentWithPrior)]
    pub fn segment_with_prior(
        &mut self,
        bbox: &str,
        include: Option<Vec<u8>>,
        exclude: Option<Vec<u8>>,
        extractor: &Extractor,
        reference: &Reference,
    ) -> Result<bool, JsValue> {
        let r = &reference.0.frame;
        let sp = SemanticPrior {
            extractor: &extractor.0,
            options: PriorOptions::default(),
        };
        let b: BoxPx = bbox.parse().map_err(js_error)?;
        let prior = sp.for_query(&r.rgb, &r.mask, &self.0.frame.rgb, &b);
        let Some(prior) = prior.map_err(js_error)? else {
            return Ok(false);
        };
        self.0.segment(bbox, include, exclude, Some(prior))?;
        Ok(true)
    }
}

/// What a reference and a query share once decoded: finding the mask again or taking an uploaded one,
/// and showing it; `$name` names the capture in messages.
macro_rules! capture_methods {
    ($capture:ident, $name:literal) => {
        impl $capture {
            /// A frame decoded elsewhere (a phone capture's), its mask empty until `segment` or `setMask`
            /// fills it.
            pub(crate) fn from_frame(frame: Frame) -> Self {
                Self(Capture::uploaded(frame))
            }
        }

        #[wasm_bindgen]
        impl $capture {
            /// Finds the mask again from another box or other strokes (as `withBox`), without decoding
            /// the files again. On an error the capture is unchanged.
            pub fn segment(
                &mut self,
                bbox: &str,
                include: Option<Vec<u8>>,
                exclude: Option<Vec<u8>>,
            ) -> Result<(), JsValue> {
                self.0.segment(bbox, include, exclude, None)
            }

            /// Takes an uploaded mask (a PNG aligned with the RGB image, white = object) in place of the
            /// one the capture has. On an error the capture is unchanged.
            #[wasm_bindgen(js_name = setMask)]
            pub fn set_mask(&mut self, png: &[u8]) -> Result<(), JsValue> {
                self.0.set_mask(png, $name)
            }

            /// The mask, one byte per RGB pixel (255 = object), row-major.
            pub fn mask(&self) -> Vec<u8> {
                self.0.mask()
            }

            /// Width of the RGB image (and the mask).
            #[wasm_bindgen(getter)]
            pub fn width(&self) -> u32 {
                self.0.frame.k.width
            }

            /// Height of the RGB image (and the mask).
            #[wasm_bindgen(getter)]
            pub fn height(&self) -> u32 {
                self.0.frame.k.height
            }

            /// The box the segmentation worked in, "x,y,w,h" (the user's, grown to hold the include
            /// strokes), or undefined for an uploaded mask.
            #[wasm_bindgen(getter, js_name = segmentedBox)]
            pub fn segmented_box(&self) -> Option<String> {
                self.0.segmented_box()
            }
        }
    };
}

capture_methods!(Reference, "reference");
capture_methods!(Query, "query");

/// Row-major RGBA bytes of an RGB image (alpha opaque).
fn rgba_of(img: &Rgb) -> Vec<u8> {
    img.data
        .iter()
        .flat_map(|p| {
            let [r, g, b] = p.map(byte);
            [r, g, b, 255]
        })
        .collect()
}

/// One pair under the product protocol, from preparation to the estimate's pictures.
#[wasm_bindgen]
pub struct Session {
    pub(crate) pair: Rc<Pair>,
    /// How the mesh was built and placed.
    pub(crate) mesh: MeshOptions,
    pub(crate) placement: Placement,
    /// The reference as the pair was prepared from it (for a reproduction bundle).
    pub(crate) reference: Frame,
    /// The query as given (its whole picture): a tracker's first frame.
    pub(crate) query: Frame,
    /// Whether the query's mask was uploaded or found from a box (how the hypotheses are picked).
    pub(crate) query_mask: QueryMask,
    /// The last estimate's configuration, backend and result.
    pub(crate) last: Rc<RefCell<Option<Run>>>,
}

/// What an estimate ran with and gave.
pub(crate) struct Run {
    pub(crate) config: SearchConfig,
    /// The solver's name for it.
    pub(crate) backend: String,
    pub(crate) result: RecordedResult,
}

impl Session {
    /// A session of `pair`, prepared from these frames with this mesh and placement.
    pub(crate) fn of(
        pair: Pair,
        (mesh, placement): (MeshOptions, Placement),
        reference: &Frame,
        (query, query_mask): (&Frame, QueryMask),
    ) -> Self {
        Session {
            pair: Rc::new(pair),
            mesh,
            placement,
            reference: reference.clone(),
            query: query.clone(),
            query_mask,
            last: Rc::default(),
        }
    }
}

#[wasm_bindgen]
impl Session {
    /// Crops both captures, builds the reference's 2.5D mesh and places it from the masks.
    #[wasm_bindgen(constructor)]
    pub fn new(reference: &Reference, query: &Query) -> Result<Session, JsValue> {
        let (r, q) = (&reference.0.frame, &query.0.frame);
        let mesh = MeshOptions::default();
        let pair = Pair::prepare(r, q, &mesh, Placement::Product).map_err(js_error)?;
        let query_mask = match query.0.segmented {
            Some(_) => QueryMask::Segmented,
            None => QueryMask::Given,
        };
        Ok(Session::of(
            pair,
            (mesh, Placement::Product),
            r,
            (q, query_mask),
        ))
    }

    /// Vertices and triangles of the mesh, "V vertices, T triangles".
    #[wasm_bindgen(js_name = meshSize)]
    pub fn mesh_size(&self) -> String {
        let m = &self.pair.mesh;
        format!(
            "{} vertices, {} triangles",
            m.positions.len(),
            m.triangles.len()
        )
    }

    /// Computes the semantic maps of both crops (PCA fitted on the reference) and adds the semantic term.
    #[wasm_bindgen(js_name = addSemantic)]
    pub fn add_semantic(&mut self, extractor: &Extractor) -> Result<(), JsValue> {
        let pair = (*self.pair).clone().with_semantic(&extractor.0);
        self.pair = Rc::new(pair.map_err(js_error)?);
        Ok(())
    }

    /// Searches and refines with a named configuration (fast or paper) or a configuration's JSON, on
    /// `device`: "gpu" (the WebGPU kernels), "cpu" (the CPU twins) or "auto" (WebGPU on a hardware adapter,
    /// the CPU twins on a software one such as SwiftShader, where they are much faster, or without
    /// WebGPU), or "gpu-lost" (as "gpu", the device destroyed first: the fault a test injects; the CPU
    /// twins carry on), or "gpu-oom" (as "gpu" on a device that holds 8 MiB of render targets: batches
    /// shrink until they fit). Resolves to the JSON of a [`Summary`], whose note says when the device differs
    /// from the one asked for. `progress` is called with the JSON of each [`Progress`] report (candidates of a
    /// stage scored, refinement evaluations); what it throws is ignored. With a `pool` of helper workers
    /// the CPU twins share every search stage with them (the same result as alone).
    pub fn estimate(
        &self,
        config: String,
        device: String,
        progress: js_sys::Function,
        pool: Option<Pool>,
    ) -> js_sys::Promise {
        let pair = Rc::clone(&self.pair);
        let last = Rc::clone(&self.last);
        let helpers = pool.map(PoolHelpers).filter(|h| h.count() > 0);
        let query_mask = self.query_mask;
        wasm_bindgen_futures::future_to_promise(async move {
            let cfg = SearchConfig::from_name_or_json(&config)
                .map_err(js_error)?
                .for_inputs(pair.protocol, query_mask);
            // "gpu-lost" is "gpu" with the device destroyed before the run, "gpu-oom" with a device
            // that holds 8 MiB of render targets: the faults a test injects.
            enum Fault {
                Lost,
                OutOfMemory,
            }
            let fault = match device.as_str() {
                "gpu-lost" => Some(Fault::Lost),
                "gpu-oom" => Some(Fault::OutOfMemory),
                _ => None,
            };
            let device = if fault.is_some() {
                "gpu".to_string()
            } else {
                device
            };
            let (ctx, mut note) = match device.as_str() {
                "cpu" => (None, None),
                "gpu" | "auto" => match GpuContext::new().await {
                    Ok(c) if matches!(fault, Some(Fault::OutOfMemory)) => {
                        (Some(c.limit_memory(8 << 20)), None)
                    }
                    Ok(c) => (Some(c), None),
                    Err(e) => (None, Some(format!("{e}; the CPU twins ran instead"))),
                },
                _ => {
                    return Err(js_error(format!(
                        "unknown device {device:?}: use auto, gpu or cpu"
                    )))
                }
            };
            let backend = match (device.as_str(), &ctx, &helpers) {
                ("gpu", Some(c), _) => Backend::Gpu(c),
                (_, ctx, helpers) => match (Backend::auto(ctx.as_ref()), helpers) {
                    (Backend::Cpu, Some(h)) => Backend::CpuShared(h),
                    (b, _) => b,
                },
            };
            if let (Some(Fault::Lost), Some(c)) = (&fault, &ctx) {
                c.device.destroy();
            }
            if let (Backend::Cpu | Backend::CpuShared(_), Some(c)) = (backend, &ctx) {
                note = Some(format!(
                    "the WebGPU adapter is a software one ({}): the CPU twins are faster there",
                    c.describe()
                ));
            }
            let mut report = |p: Progress| {
                if let Ok(json) = serde_json::to_string(&p) {
                    let _ = progress.call1(&JsValue::NULL, &JsValue::from_str(&json));
                }
            };
            let est = estimate_reporting(backend, &pair, &cfg, &mut report)
                .await
                .map_err(js_error)?;
            let device = est.device(backend);
            let note = est.device_note().or(note);
            let summary =
                Summary::new(&pair, &est, &cfg, device.clone(), note).map_err(js_error)?;
            *last.borrow_mut() = Some(Run {
                config: cfg,
                backend: device,
                result: RecordedResult::of(&pair, &est),
            });
            serde_json::to_string(&summary)
                .map(|s| JsValue::from_str(&s))
                .map_err(js_error)
        })
    }

    /// Side lengths of the loss image (query crop 2): [width, height].
    #[wasm_bindgen(js_name = lossSize)]
    pub fn loss_size(&self) -> Vec<u32> {
        let k = self.pair.loss_k();
        vec![k.width, k.height]
    }

    /// Side lengths of the reference crop 1: [width, height].
    #[wasm_bindgen(js_name = referenceSize)]
    pub fn reference_size(&self) -> Vec<u32> {
        let c = &self.pair.reference.crop1;
        vec![c.rgb.width, c.rgb.height]
    }

    /// RGBA of a picture of the pair: "reference" (crop 1), "query" (crop 2), "reference-semantic",
    /// "query-semantic".
    pub fn picture(&self, which: &str) -> Result<Vec<u8>, JsValue> {
        let sem = || {
            self.pair
                .semantic
                .as_ref()
                .ok_or_else(|| js_error("no semantic maps: call addSemantic first"))
        };
        Ok(match which {
            "reference" => rgba_of(&self.pair.reference.crop1.rgb),
            "query" => rgba_of(&self.pair.query.crop2.rgb),
            "reference-semantic" => rgba_of(&sem()?.reference),
            "query-semantic" => rgba_of(&sem()?.query),
            _ => return Err(js_error(format!("unknown picture {which:?}"))),
        })
    }

    /// RGBA (alpha = coverage) of the mesh rendered at a mesh pose (`rotation`: 9 numbers, row-major;
    /// `translation`: 3, metres), at the loss size, by the CPU rasterizer.
    pub fn render(&self, rotation: &[f64], translation: &[f64]) -> Result<Vec<u8>, JsValue> {
        let pose = pose_of(rotation, translation)?;
        let culling = crate::render::Culling::Paper;
        Ok(rgba_render(
            &self.pair.mesh,
            &self.pair.loss_k(),
            &pose,
            culling,
        ))
    }
}

/// A mesh pose from the page: 9 rotation numbers (row-major) and 3 translation numbers (metres).
pub(crate) fn pose_of(rotation: &[f64], translation: &[f64]) -> Result<Pose, JsValue> {
    let (Ok(r), Ok(t)) = (
        <[f64; 9]>::try_from(rotation),
        <[f64; 3]>::try_from(translation),
    ) else {
        return Err(js_error(
            "a pose is 9 rotation numbers (row-major) and 3 translation numbers",
        ));
    };
    Ok(Pose {
        r: DMat3::from_cols_array(&r).transpose(),
        t: DVec3::from(t),
    })
}

/// Runs a future that never waits (the CPU twins' scoring) to its end.
fn finished<T>(f: impl std::future::Future<Output = T>) -> Result<T, JsValue> {
    let mut f = std::pin::pin!(f);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    match f.as_mut().poll(&mut cx) {
        std::task::Poll::Ready(v) => Ok(v),
        std::task::Poll::Pending => Err(js_error(
            "the tracker's CPU scoring waited on something: please report this",
        )),
    }
}

/// A video frame as the page grabs it (RGBA rows) with its K.
fn video_frame(
    rgba: &[u8],
    width: u32,
    height: u32,
    k: &[f64],
) -> Result<(image::RgbImage, Intrinsics), JsValue> {
    if width == 0 || height == 0 || rgba.len() != 4 * width as usize * height as usize {
        return Err(js_error(format!(
            "a {width}x{height} frame needs {} RGBA bytes, not {}",
            4 * width as usize * height as usize,
            rgba.len()
        )));
    }
    let k = crate::capture::upload::intrinsics(k4(k)?, width, height).map_err(js_error)?;
    let rgb = image::RgbImage::from_fn(width, height, |x, y| {
        let i = 4 * (y * width + x) as usize;
        image::Rgb([rgba[i], rgba[i + 1], rgba[i + 2]])
    });
    Ok((rgb, k))
}

/// Follows the object of a session from frame to frame after an estimate (live AR), on the CPU twins.
#[wasm_bindgen]
pub struct Tracker(crate::track::Tracker);

#[wasm_bindgen]
impl Session {
    /// A tracker starting at a mesh pose (`rotation`: 9 numbers, row-major; `translation`: 3, metres; an
    /// estimate's `mesh_pose`), scoring with a named configuration's or a configuration JSON's loss; the
    /// session's query is its first frame.
    pub fn tracker(
        &self,
        config: String,
        rotation: &[f64],
        translation: &[f64],
    ) -> Result<Tracker, JsValue> {
        let cfg = SearchConfig::from_name_or_json(&config)
            .map_err(js_error)?
            .for_inputs(self.pair.protocol, self.query_mask);
        let start = pose_of(rotation, translation)?;
        let mut t = crate::track::Tracker::new(&self.pair, &cfg, start, Default::default())
            .map_err(js_error)?;
        // The estimated frame is tracked first: it sets the loss level a good pose scores at and the
        // object's appearance, whatever the camera shows by the time tracking starts.
        let q = &self.query;
        finished(t.step(Backend::Cpu, q.rgb.clone(), &q.k, now_s()))?.map_err(js_error)?;
        Ok(Tracker(t))
    }
}

#[wasm_bindgen]
impl Tracker {
    /// Tracks one frame (RGBA, `width` x `height`; `k`: fx, fy, cx, cy). Returns the JSON of the step:
    /// state and why lost, loss, inside, seconds, the relative rotation (rows), the mesh translation,
    /// the object's axes projected into the frame (origin, x, y, z ends, pixels), and `full_search`, the
    /// box (x, y, w, h) to estimate a frame in when the track has been lost for long (else null).
    pub fn step(
        &mut self,
        rgba: &[u8],
        width: u32,
        height: u32,
        k: &[f64],
    ) -> Result<String, JsValue> {
        let (rgb, k) = video_frame(rgba, width, height, k)?;
        let step = finished(self.0.step(Backend::Cpu, rgb, &k, now_s()))?.map_err(js_error)?;
        Ok(self.step_json(&step, &k))
    }

    /// A lost track taken up again from a full estimate of `session` (a frame frozen where the track
    /// asked for one): its query searched from the estimate's mesh pose (`rotation`: 9 numbers,
    /// row-major; `translation`: 3), found only if it scores like a tracked frame. The step's JSON, as
    /// [`Tracker::step`]'s.
    pub fn restart(
        &mut self,
        session: &Session,
        rotation: &[f64],
        translation: &[f64],
    ) -> Result<String, JsValue> {
        let pose = pose_of(rotation, translation)?;
        let q = &session.query;
        let step = finished(
            self.0
                .restart(Backend::Cpu, q.rgb.clone(), &q.k, pose, now_s()),
        )?
        .map_err(js_error)?;
        Ok(self.step_json(&step, &q.k))
    }

    /// RGBA (alpha = coverage) of the mesh at the current pose in a `width` x `height` picture with K
    /// `k` (fx, fy, cx, cy), by the CPU rasterizer.
    pub fn overlay(&self, width: u32, height: u32, k: &[f64]) -> Result<Vec<u8>, JsValue> {
        let k = crate::capture::upload::intrinsics(k4(k)?, width, height).map_err(js_error)?;
        let culling = crate::render::Culling::Paper;
        Ok(rgba_render(self.0.mesh(), &k, &self.0.pose(), culling))
    }
}

/// A tracked step as the page reads it (a struct, not a JSON value built field by field: less wasm).
#[derive(serde::Serialize)]
struct StepView {
    state: crate::track::TrackState,
    loss: Option<f32>,
    reference_loss: Option<f32>,
    inside: f64,
    seconds: f64,
    evaluations: usize,
    relative_rotation: [[f64; 3]; 3],
    translation: [f64; 3],
    axes: Vec<[f64; 2]>,
    full_search: Option<[u32; 4]>,
    full_search_in_s: Option<f64>,
}

impl Tracker {
    fn step_json(&self, step: &crate::track::TrackStep, k: &Intrinsics) -> String {
        let pose = self.0.pose();
        let view = StepView {
            state: step.state,
            loss: step.loss,
            reference_loss: step.reference_loss,
            inside: step.inside,
            seconds: step.seconds,
            evaluations: step.evaluations,
            relative_rotation: crate::geometry::rotation::rows(&self.0.relative_rotation()),
            translation: pose.t.to_array(),
            axes: axes(k, &pose, self.0.radius()),
            full_search: step.full_search,
            full_search_in_s: step.full_search_in_s,
        };
        serde_json::to_string(&view).unwrap_or_default()
    }
}
