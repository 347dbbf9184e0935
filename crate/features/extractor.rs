//! The dense feature extractor: an ONNX model, run by tract, on the masked crop resized to a fixed working
//! size. One interface, two kinds of model:
//!
//! - *CNN* (the default `www/models/efficientnet-lite0-dense.onnx`): strided feature maps named by their
//!   stride, `f8` [1, C8, H/8, W/8], `f16` [1, C16, H/16, W/16], `f32` [1, C32, H/32, W/32], any of them.
//!   The chosen [`Layers`] (by default `f16` and `f32` where the model has both, else every stride it has)
//!   are bilinearly upsampled to the finest one's grid, each is L2-normalised per cell, and they are
//!   concatenated (112 + 320 = 432 channels for the default model's `f16` and `f32`).
//! - *ViT* (e.g. a DINOv2 ViT-S/14 or ViT-L/14 export): one output of tokens [1, T, C], leading tokens (CLS,
//!   and registers if any) first, then the (H/14)·(W/14) patch tokens in row-major order; the leading
//!   tokens are dropped and the patch tokens used as they are (the paper's choice).

use super::grid::FeatureGrid;
use super::pca::{DEFAULT_FIRST_COMPONENT, LAST_FIRST_COMPONENT};
use super::statistics::CELL;
use super::{FeaturesError, COMPONENTS};
use crate::crop::Rgb;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;
use tract_onnx::tract_hir::internal::DimLike;

/// The working side when the model does not fix one: a multiple of both 32 (CNN) and 14 (ViT patches).
/// For the default CNN it gives a 28 x 28 grid (crop 1's object then spans about 14 x 14 cells); see
/// BENCHMARKS.md "Feature extractor" for the cost of 224 and 448.
pub const DEFAULT_INPUT_SIZE: u32 = 448;
/// The stride of a CNN's coarsest output: its input side must be a multiple of it.
const CNN_STRIDE: usize = 32;
/// The strides a CNN's outputs may have, each named `f{stride}`.
const STRIDES: [usize; 3] = [8, 16, 32];

/// Which of a CNN's strided outputs make the features (a set of `f8`, `f16`, `f32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layers {
    /// Bit i set: stride `STRIDES[i]` is used.
    bits: u8,
}

impl Layers {
    /// The default model's recipe: `f16` alone, which places the colours' search nearer the pose than
    /// `f16` with `f32` under the product protocol, with boxes and on sensor depth (BENCHMARKS.md,
    /// "Semantic maps from Lite0's f16 alone").
    pub const DEFAULT: Self = Self { bits: 0b010 };

    fn has(self, i: usize) -> bool {
        self.bits & (1 << i) != 0
    }

    fn contains(self, other: Self) -> bool {
        self.bits & other.bits == other.bits
    }

    /// The strides in the set, finest first.
    pub fn strides(self) -> impl Iterator<Item = usize> {
        (0..STRIDES.len())
            .filter(move |&i| self.has(i))
            .map(|i| STRIDES[i])
    }

    fn of(strides: impl IntoIterator<Item = usize>) -> Self {
        let bits = strides
            .into_iter()
            .filter_map(|s| STRIDES.iter().position(|&t| t == s))
            .fold(0, |b, i| b | 1 << i);
        Self { bits }
    }
}

impl std::fmt::Display for Layers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<String> = self.strides().map(|s| format!("f{s}")).collect();
        f.write_str(&names.join(","))
    }
}

impl std::str::FromStr for Layers {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let strides = s
            .split(',')
            .map(|name| {
                name.trim()
                    .strip_prefix('f')
                    .and_then(|n| n.parse::<usize>().ok())
                    .filter(|n| STRIDES.contains(n))
                    .ok_or_else(|| {
                        format!("unknown layer {name:?}: use f8, f16 and f32, comma-separated")
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::of(strides))
    }
}

/// Which kind of model the extractor runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// Convolutional feature maps `f8`, `f16`, `f32` (the default model has all three).
    Cnn,
    /// Transformer tokens [1, T, C] with the CLS token first (a DINOv2 export).
    Vit,
    /// No model: colour and gradient-orientation statistics at three scales ([`super::statistics`]).
    Statistics,
}

impl std::fmt::Display for ModelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Cnn => "cnn",
            Self::Vit => "vit",
            Self::Statistics => "statistics",
        })
    }
}

impl std::str::FromStr for ModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cnn" => Ok(Self::Cnn),
            "vit" => Ok(Self::Vit),
            "statistics" => Ok(Self::Statistics),
            _ => Err(format!(
                "unknown model kind {s:?}: use cnn, vit or statistics (no model)"
            )),
        }
    }
}

/// Per-channel input normalisation applied before the model: (x - mean) / std, x in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Mean per RGB channel.
    pub mean: [f32; 3],
    /// Standard deviation per RGB channel.
    pub std: [f32; 3],
}

impl Normalization {
    /// None: for models that normalise inside the graph (the default CNN).
    pub const NONE: Self = Self {
        mean: [0.0; 3],
        std: [1.0; 3],
    };
    /// The paper's for DINOv2: mean 0.5, std 0.2.
    pub const PAPER: Self = Self {
        mean: [0.5; 3],
        std: [0.2; 3],
    };
}

/// What the extractor sees around the object in a crop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    /// Black outside the mask: the masked crop (the paper's and DESIGN.md's input).
    #[default]
    Black,
    /// The crop as photographed, the object among its surroundings; only the mask's cells are used.
    Kept,
}

impl std::str::FromStr for Background {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "black" => Ok(Self::Black),
            "kept" => Ok(Self::Kept),
            _ => Err(format!(
                "unknown feature background {s:?}: use black or kept"
            )),
        }
    }
}

/// Which foreground's ranges each channel of a semantic map is min-max normalised over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapRange {
    /// Each image over its own foreground (DESIGN.md): a query that shows other parts than the
    /// reference gets its colours stretched to them.
    #[default]
    Own,
    /// Both images over the reference's foreground, the query's values clamped to [0, 1]: a part has
    /// the same colour in both maps.
    Reference,
}

impl std::str::FromStr for MapRange {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "own" => Ok(Self::Own),
            "reference" => Ok(Self::Reference),
            _ => Err(format!("unknown map range {s:?}: use own or reference")),
        }
    }
}

/// How to load a model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExtractorOptions {
    /// The model kind; `None` detects it from the outputs (`f8`, `f16` or `f32` -> CNN, tokens [1, T, C]
    /// -> ViT).
    pub kind: Option<ModelKind>,
    /// A CNN's outputs to use; `None`: [`Layers::DEFAULT`] where the model has it, else all it has.
    pub layers: Option<Layers>,
    /// Side of the square working image; `None`: the model's own if its input is fixed, else
    /// [`DEFAULT_INPUT_SIZE`]. A multiple of 32 for a CNN and of `patch` for a ViT.
    pub input_size: Option<u32>,
    /// Input normalisation; `None`: [`Normalization::NONE`] for a CNN, [`Normalization::PAPER`] for a ViT.
    pub normalization: Option<Normalization>,
    /// A ViT's patch side in pixels (14 for DINOv2).
    pub patch: u32,
    /// What the model sees around the object.
    pub background: Background,
    /// Whose foreground the maps' channels are normalised over.
    #[serde(default)]
    pub map_range: MapRange,
    /// Append the model-free statistics ([`super::statistics`]) on the model's grid to its features,
    /// each part scaled to unit length per cell so that neither outweighs the other in the PCA.
    pub with_statistics: bool,
    /// The first of the 3 principal components the maps' channels are (1: the largest); 1 in records
    /// made before the choice existed, whose maps are the 3 largest.
    #[serde(default = "largest_components")]
    pub first_component: u32,
}

fn largest_components() -> u32 {
    1
}

impl ExtractorOptions {
    /// These options with the working size a load resolved them to.
    fn at_size(&self, side: u32) -> Self {
        Self {
            input_size: Some(side),
            ..*self
        }
    }
}

impl Default for ExtractorOptions {
    fn default() -> Self {
        Self {
            kind: None,
            layers: None,
            input_size: None,
            normalization: None,
            patch: 14,
            background: Background::Black,
            map_range: MapRange::Own,
            with_statistics: false,
            first_component: DEFAULT_FIRST_COMPONENT,
        }
    }
}

/// One output tensor of the model as it came out (float32, row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct RawOutput {
    /// The ONNX output name.
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values.
    pub data: Vec<f32>,
}

/// Where the features are among the (selected) outputs.
#[derive(Debug, Clone, Copy)]
enum Head {
    /// The selected outputs are the strided maps, finest (of stride `finest`) first.
    Cnn { finest: usize },
    /// Output 0 holds `skip` leading tokens then `side` x `side` patch tokens.
    Vit { skip: usize, side: usize },
}

/// An output as tract declares it after typing: name and concrete shape (None if not concrete).
struct OutputInfo {
    name: String,
    shape: Option<Vec<usize>>,
}

fn describe(outputs: &[OutputInfo]) -> String {
    outputs
        .iter()
        .map(|o| match &o.shape {
            Some(s) => format!("{} {s:?}", o.name),
            None => format!("{} [unknown shape]", o.name),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// What turns the working image into features.
enum Engine {
    /// An ONNX model: its plan, where the features are in its selected outputs, and their names.
    Onnx {
        plan: Arc<TypedRunnableModel>,
        head: Head,
        output_names: Vec<String>,
    },
    /// [`super::statistics`], computed here.
    Statistics,
}

/// A loaded, optimised model (or the model-free statistics) ready to turn crops into feature grids.
pub struct FeatureExtractor {
    engine: Engine,
    kind: ModelKind,
    side: u32,
    normalization: Normalization,
    with_statistics: bool,
    /// The options it was loaded with, its working size resolved: what loads it again the same way
    /// (and what the model sees around the object, whose foreground the maps are normalised over).
    options: ExtractorOptions,
}

impl std::fmt::Debug for FeatureExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureExtractor")
            .field("kind", &self.kind)
            .field("input_size", &self.side)
            .field("normalization", &self.normalization)
            .field("outputs", &self.output_names())
            .finish()
    }
}

fn tract_message(e: &TractError) -> String {
    format!("{e:#}")
}

/// The input's fixed (height, width) if the model declares them, after checking what it does declare.
fn declared_input(model: &InferenceModel) -> Result<Option<(u32, u32)>, FeaturesError> {
    let inputs = model.input_outlets().map_err(|e| tract_message(&e));
    let count = inputs.map_err(FeaturesError::Input)?.len();
    if count != 1 {
        return Err(FeaturesError::Input(format!(
            "the model has {count} inputs; a feature extractor takes one image [1, 3, H, W]"
        )));
    }
    let fact = model
        .input_fact(0)
        .map_err(|e| FeaturesError::Input(tract_message(&e)))?;
    let dim = |i: usize| {
        fact.shape
            .dim(i)
            .and_then(|d| d.concretize())
            .and_then(|d| d.to_usize().ok())
    };
    let rank = fact.shape.rank().concretize();
    if rank.is_some_and(|r| r != 4) || dim(1).is_some_and(|c| c != 3) {
        return Err(FeaturesError::Input(format!(
            "the model's input is {}; a feature extractor takes one RGB image [1, 3, H, W]",
            fact.format_dt_shape()
        )));
    }
    Ok(match (dim(2), dim(3)) {
        (Some(h), Some(w)) => Some((h as u32, w as u32)),
        _ => None,
    })
}

fn working_side(
    requested: Option<u32>,
    declared: Option<(u32, u32)>,
) -> Result<u32, FeaturesError> {
    match (requested, declared) {
        (_, Some((h, w))) if h != w => Err(FeaturesError::Input(format!(
            "the model's input is fixed at {h}x{w}; the extractor needs a square input (export the model \
             with a square or dynamic input)"
        ))),
        (Some(s), Some((h, _))) if s != h => Err(FeaturesError::Input(format!(
            "the model's input is fixed at {h}x{h} but the working size is {s}: use {h}, or export the \
             model with dynamic height and width"
        ))),
        (Some(0), _) => Err(FeaturesError::Input(
            "the working size must be positive".into(),
        )),
        (Some(s), _) => Ok(s),
        (None, Some((h, _))) => Ok(h),
        (None, None) => Ok(DEFAULT_INPUT_SIZE),
    }
}

/// The strides of the outputs named `f8`, `f16`, `f32`.
fn strided(outputs: &[OutputInfo]) -> Layers {
    Layers::of(
        STRIDES
            .into_iter()
            .filter(|s| outputs.iter().any(|o| o.name == format!("f{s}"))),
    )
}

/// The kind the outputs suggest: a strided map -> CNN, else one rank-3 output -> ViT.
fn detect_kind(outputs: &[OutputInfo]) -> Option<ModelKind> {
    if strided(outputs).bits != 0 {
        Some(ModelKind::Cnn)
    } else if outputs
        .iter()
        .any(|o| o.shape.as_ref().is_some_and(|s| s.len() == 3))
    {
        Some(ModelKind::Vit)
    } else {
        None
    }
}

/// Picks the outputs a kind needs (their indices) and checks their shapes at working side `side`.
fn head_for(
    kind: ModelKind,
    outputs: &[OutputInfo],
    opts: &ExtractorOptions,
    side: usize,
) -> Result<(Head, Vec<usize>), FeaturesError> {
    let patch = opts.patch as usize;
    let unsupported = || FeaturesError::UnsupportedOutputs {
        kind,
        found: describe(outputs),
    };
    match kind {
        ModelKind::Cnn => {
            let has = strided(outputs);
            let fallback = if has.contains(Layers::DEFAULT) {
                Layers::DEFAULT
            } else {
                has
            };
            let layers = opts.layers.unwrap_or(fallback);
            if layers.bits == 0 || !has.contains(layers) {
                return Err(FeaturesError::UnsupportedOutputs {
                    kind,
                    found: format!("{}; the layers asked for are {layers}", describe(outputs)),
                });
            }
            if !side.is_multiple_of(CNN_STRIDE) {
                return Err(FeaturesError::Input(format!(
                    "a CNN's working size must be a multiple of {CNN_STRIDE}, not {side} (e.g. 224 or 448)"
                )));
            }
            let check = |stride: usize| -> Result<usize, FeaturesError> {
                let name = format!("f{stride}");
                let i = outputs
                    .iter()
                    .position(|o| o.name == name)
                    .ok_or_else(unsupported)?;
                match &outputs[i].shape {
                    Some(s) if s.len() == 4 && s[0] == 1 && s[2..] == [side / stride; 2] => Ok(i),
                    _ => Err(FeaturesError::OutputShape(format!(
                        "output {name} is {} but a stride-{stride} map at input {side} is [1, C, {n}, {n}]",
                        describe(&outputs[i..=i]),
                        n = side / stride
                    ))),
                }
            };
            let used = layers.strides().map(check).collect::<Result<Vec<_>, _>>()?;
            let finest = layers.strides().next().unwrap_or(CNN_STRIDE);
            Ok((Head::Cnn { finest }, used))
        }
        ModelKind::Vit => {
            if patch == 0 || !side.is_multiple_of(patch) {
                return Err(FeaturesError::Input(format!(
                    "a ViT's working size must be a multiple of its patch {patch}, not {side} (e.g. 224, \
                     448 or 518 for patch 14)"
                )));
            }
            let i = outputs
                .iter()
                .position(|o| o.shape.as_ref().is_some_and(|s| s.len() == 3))
                .ok_or_else(unsupported)?;
            let grid = side / patch;
            match outputs[i].shape.as_deref() {
                Some(&[1, t, c]) if t >= grid * grid && c >= COMPONENTS => Ok((
                    Head::Vit {
                        skip: t - grid * grid,
                        side: grid,
                    },
                    vec![i],
                )),
                _ => Err(FeaturesError::OutputShape(format!(
                    "output {} does not fit: at input {side} with patch {patch} a ViT gives [1, T, C] \
                     with T = 1 + {grid}x{grid} (CLS, then the patch tokens) and C >= {COMPONENTS}; check \
                     the patch size",
                    describe(&outputs[i..=i]),
                ))),
            }
        }
        ModelKind::Statistics => Err(unsupported()),
    }
}

/// The statistics grid of `rgb` at working side `side`. The browser build leaves the statistics out: no
/// page can choose them, and the wasm has no room to spare.
fn statistics_of(rgb: &Rgb, side: usize) -> Result<FeatureGrid, FeaturesError> {
    #[cfg(not(target_arch = "wasm32"))]
    return Ok(super::statistics::statistics_grid(rgb, side));
    #[cfg(target_arch = "wasm32")]
    Err(FeaturesError::Input(format!(
        "the statistics maps ({}x{} image at {side}) are not in the browser build: use a model",
        rgb.width, rgb.height
    )))
}

fn check_not_empty(rgb: &Rgb) -> Result<(), FeaturesError> {
    if rgb.width == 0 || rgb.height == 0 {
        return Err(FeaturesError::BadCrop(
            "the image is empty (0 pixels)".into(),
        ));
    }
    Ok(())
}

/// An NCHW tensor [1, C, H, W] as a grid of H x W cells with C values each.
fn grid_from_nchw(out: &RawOutput) -> FeatureGrid {
    let (c, h, w) = (out.shape[1], out.shape[2], out.shape[3]);
    let mut data = vec![0.0; c * h * w];
    for (ch, plane) in out.data.chunks_exact(h * w).enumerate() {
        for (i, &v) in plane.iter().enumerate() {
            data[i * c + ch] = v;
        }
    }
    FeatureGrid { h, w, c, data }
}

/// Refuses a first component the PCA does not fit.
fn check_first_component(opts: &ExtractorOptions) -> Result<(), FeaturesError> {
    if (1..=LAST_FIRST_COMPONENT).contains(&opts.first_component) {
        return Ok(());
    }
    Err(FeaturesError::FirstComponent(opts.first_component))
}

impl FeatureExtractor {
    /// Loads an ONNX model from its bytes (a file natively, a fetched buffer on the web) and optimises it
    /// for the working size.
    pub fn from_bytes(bytes: &[u8], opts: &ExtractorOptions) -> Result<Self, FeaturesError> {
        if opts.kind == Some(ModelKind::Statistics) {
            return Self::statistics(opts);
        }
        check_first_component(opts)?;
        let model = tract_onnx::onnx()
            .model_for_read(&mut &*bytes)
            .map_err(|e| FeaturesError::Unreadable(tract_message(&e)))?;
        let side = working_side(opts.input_size, declared_input(&model)?)?;
        let s = side as usize;
        let mut typed = model
            .with_input_fact(0, f32::fact([1, 3, s, s]).into())
            .and_then(|m| m.into_typed())
            .map_err(|e| {
                FeaturesError::Input(format!(
                    "the model does not accept a float32 [1, 3, {side}, {side}] image: {}",
                    tract_message(&e)
                ))
            })?;
        let outlets = typed
            .output_outlets()
            .map_err(|e| FeaturesError::Inference(tract_message(&e)))?
            .to_vec();
        let outputs: Vec<OutputInfo> = outlets
            .iter()
            .map(|&o| OutputInfo {
                name: typed
                    .outlet_label(o)
                    .unwrap_or(typed.node(o.node).name.as_str())
                    .to_string(),
                shape: typed
                    .outlet_fact(o)
                    .ok()
                    .and_then(|f| f.shape.as_concrete().map(<[usize]>::to_vec)),
            })
            .collect();
        let kind = match opts.kind {
            Some(k) => k,
            None => detect_kind(&outputs).ok_or_else(|| FeaturesError::UnknownKind {
                found: describe(&outputs),
            })?,
        };
        let (head, used) = head_for(kind, &outputs, opts, s)?;
        let selected: Vec<OutletId> = used.iter().map(|&i| outlets[i]).collect();
        let plan = typed
            .select_output_outlets(&selected)
            .and_then(|()| typed.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| FeaturesError::Inference(tract_message(&e)))?;
        Ok(Self {
            engine: Engine::Onnx {
                plan,
                head,
                output_names: used.iter().map(|&i| outputs[i].name.clone()).collect(),
            },
            kind,
            side,
            normalization: opts.normalization.unwrap_or(match kind {
                ModelKind::Vit => Normalization::PAPER,
                ModelKind::Cnn | ModelKind::Statistics => Normalization::NONE,
            }),
            with_statistics: opts.with_statistics,
            options: opts.at_size(side),
        })
    }

    /// The model-free statistics maps at the working size of `opts` (a multiple of 32, as a CNN's).
    pub fn statistics(opts: &ExtractorOptions) -> Result<Self, FeaturesError> {
        check_first_component(opts)?;
        let side = working_side(opts.input_size, None)?;
        if !(side as usize).is_multiple_of(CNN_STRIDE) {
            return Err(FeaturesError::Input(format!(
                "the statistics maps' working size must be a multiple of {CNN_STRIDE}, not {side}"
            )));
        }
        Ok(Self {
            engine: Engine::Statistics,
            kind: ModelKind::Statistics,
            side,
            normalization: Normalization::NONE,
            with_statistics: false,
            options: opts.at_size(side),
        })
    }

    /// Reads and loads an ONNX file (native code; the web passes fetched bytes to [`Self::from_bytes`]);
    /// the statistics read no file.
    pub fn from_file(
        path: &std::path::Path,
        opts: &ExtractorOptions,
    ) -> Result<Self, FeaturesError> {
        if opts.kind == Some(ModelKind::Statistics) {
            return Self::statistics(opts);
        }
        let bytes = std::fs::read(path).map_err(|source| FeaturesError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes, opts)
    }

    /// The model kind in use.
    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// Side of the square working image.
    pub fn input_size(&self) -> u32 {
        self.side
    }

    /// Cells per side of the feature grid (the working size over the finest layer's stride for a CNN,
    /// over the patch for a ViT).
    pub fn grid_side(&self) -> usize {
        match &self.engine {
            Engine::Onnx { head, .. } => match *head {
                Head::Cnn { finest } => self.side as usize / finest,
                Head::Vit { side, .. } => side,
            },
            Engine::Statistics => self.side as usize / CELL,
        }
    }

    /// The model outputs the features are made of (none for the statistics).
    pub fn output_names(&self) -> &[String] {
        match &self.engine {
            Engine::Onnx { output_names, .. } => output_names,
            Engine::Statistics => &[],
        }
    }

    /// The options that load this extractor again from the same model (its working size resolved).
    pub fn options(&self) -> ExtractorOptions {
        self.options
    }

    /// What the model sees around the object in a crop.
    pub fn background(&self) -> Background {
        self.options.background
    }

    /// Whose foreground the maps' channels are normalised over.
    pub fn map_range(&self) -> MapRange {
        self.options.map_range
    }

    /// The first of the principal components the maps' channels are (1: the largest).
    pub fn first_component(&self) -> u32 {
        self.options.first_component
    }

    /// The input normalisation in use.
    pub fn normalization(&self) -> Normalization {
        self.normalization
    }

    /// The model's outputs, as they come out, for `rgb` resized to the working size (none for the
    /// statistics, which have no model).
    pub fn raw_outputs(&self, rgb: &Rgb) -> Result<Vec<RawOutput>, FeaturesError> {
        check_not_empty(rgb)?;
        let Engine::Onnx {
            plan, output_names, ..
        } = &self.engine
        else {
            return Ok(Vec::new());
        };
        let s = self.side as usize;
        let resized = FeatureGrid::from_rgb(rgb).resized(s, s);
        let Normalization { mean, std } = self.normalization;
        let mut chw = vec![0.0f32; 3 * s * s];
        for (i, px) in resized.data.chunks_exact(3).enumerate() {
            for c in 0..3 {
                chw[c * s * s + i] = (px[c] - mean[c]) / std[c];
            }
        }
        let input = Tensor::from_shape(&[1, 3, s, s], &chw)
            .map_err(|e| FeaturesError::Inference(tract_message(&e)))?;
        let outputs = plan
            .run(tvec!(input.into()))
            .map_err(|e| FeaturesError::Inference(tract_message(&e)))?;
        outputs
            .iter()
            .zip(output_names)
            .map(|(t, name)| {
                let view = t.to_plain_array_view::<f32>().map_err(|e| {
                    FeaturesError::OutputShape(format!(
                        "output {name} is not float32: {}",
                        tract_message(&e)
                    ))
                })?;
                Ok(RawOutput {
                    name: name.clone(),
                    shape: view.shape().to_vec(),
                    data: view.iter().copied().collect(),
                })
            })
            .collect()
    }

    /// The feature grid of `rgb` (the masked crop), which the extractor resizes to its working size.
    pub fn extract(&self, rgb: &Rgb) -> Result<FeatureGrid, FeaturesError> {
        let head = match &self.engine {
            Engine::Onnx { head, .. } => *head,
            Engine::Statistics => {
                check_not_empty(rgb)?;
                return statistics_of(rgb, self.side as usize);
            }
        };
        let raw = self.raw_outputs(rgb)?;
        let grid = match head {
            Head::Cnn { .. } => {
                let mut finest = grid_from_nchw(&raw[0]);
                finest.l2_normalise_cells();
                raw[1..].iter().fold(finest, |grid, out| {
                    let mut coarser = grid_from_nchw(out).resized(grid.h, grid.w);
                    coarser.l2_normalise_cells();
                    grid.concat_channels(&coarser)
                })
            }
            Head::Vit { skip, side } => {
                let c = raw[0].shape[2];
                FeatureGrid {
                    h: side,
                    w: side,
                    c,
                    data: raw[0].data[skip * c..].to_vec(),
                }
            }
        };
        Ok(if self.with_statistics {
            let mut model = grid;
            model.l2_normalise_cells();
            // The working image is square: the statistics at the grid's side times a cell are on its grid.
            let mut statistics = statistics_of(rgb, model.w * CELL)?;
            statistics.l2_normalise_cells();
            model.concat_channels(&statistics)
        } else {
            grid
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_the_extractor_sees_and_its_map_range_parse_and_refuse_by_name() {
        assert_eq!("kept".parse(), Ok(Background::Kept));
        assert_eq!("reference".parse(), Ok(MapRange::Reference));
        assert_eq!(
            "theirs".parse::<MapRange>(),
            Err("unknown map range \"theirs\": use own or reference".to_string())
        );
        assert_eq!(
            "grey".parse::<Background>(),
            Err("unknown feature background \"grey\": use black or kept".to_string())
        );
    }
}
