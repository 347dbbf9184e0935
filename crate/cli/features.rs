//! `refpose features`: the semantic map of one image, PCA fitted on itself.
//!
//! The image is cut to the paper's crop 1 around its mask (the crop the pipeline computes features on), so
//! the picture is what the mesh and the query get; the map is written at the crop's resolution.

use super::CliResult;
use clap::Args;
use refpose::capture::{decode, Frame};
use refpose::crop::paper_crops;
use refpose::features::{
    self_map, Background, ExtractorOptions, FeatureExtractor, Layers, MapRange, ModelKind,
    DEFAULT_FIRST_COMPONENT,
};
use refpose::geometry::Intrinsics;
use refpose::picture;
use std::path::PathBuf;
use std::time::Instant;

/// Model flags shared by `features`, `bench features`, `estimate` and `eval`.
#[derive(Args, Debug, Clone)]
pub(crate) struct ModelArgs {
    /// ONNX feature extractor (a CNN with strided maps f8/f16/f32, or a ViT with tokens [1, 1+N, C]).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/www/models/efficientnet-lite0-dense.onnx"))]
    pub(crate) model: PathBuf,
    /// Model kind: cnn or vit (detected from the outputs by default), or statistics (no model: colour and
    /// gradient statistics, --model unused).
    #[arg(long)]
    pub(crate) kind: Option<ModelKind>,
    /// A CNN's maps to use, e.g. f8,f16,f32 (default: f16 where the model has it, else all).
    #[arg(long)]
    pub(crate) layers: Option<Layers>,
    /// ViT patch side in pixels.
    #[arg(long, default_value_t = 14)]
    pub(crate) patch: u32,
    /// Working size of the extractor where a command does not set its own (default: the model's own,
    /// else 448).
    #[arg(long)]
    pub(crate) feature_size: Option<u32>,
    /// What the extractor sees around the object: black (the masked crop) or kept (the crop as
    /// photographed; only the mask's cells are used).
    #[arg(long, default_value = "black")]
    pub(crate) feature_background: Background,
    /// Append the model-free colour and gradient statistics to the model's features.
    #[arg(long)]
    pub(crate) with_statistics: bool,
    /// Whose foreground the semantic maps' channels are min-max normalised over: own (each image's) or
    /// reference (both over the reference's, so that a part has one colour in both maps).
    #[arg(long, default_value = "own")]
    pub(crate) map_range: MapRange,
    /// The first of the 3 principal components the semantic maps' channels are: 1 (the largest, the
    /// paper's) to 8.
    #[arg(long, default_value_t = DEFAULT_FIRST_COMPONENT)]
    pub(crate) first_component: u32,
}

impl ModelArgs {
    /// Loads the model for working size `size` (None: --feature-size, else the model's own or the
    /// default).
    pub(crate) fn load(&self, size: Option<u32>) -> Result<FeatureExtractor, refpose::Error> {
        let opts = ExtractorOptions {
            kind: self.kind,
            layers: self.layers,
            background: self.feature_background,
            map_range: self.map_range,
            first_component: self.first_component,
            with_statistics: self.with_statistics,
            input_size: size.or(self.feature_size),
            patch: self.patch,
            ..ExtractorOptions::default()
        };
        Ok(FeatureExtractor::from_file(&self.model, &opts)?)
    }
}

#[derive(Args, Debug)]
pub(crate) struct FeaturesArgs {
    /// RGB image (PNG or JPEG).
    image: PathBuf,
    /// Object mask aligned with the image (a pixel is set where > 0).
    #[arg(long)]
    mask: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Working size (side of the square model input); default: the model's own, else 448.
    #[arg(long)]
    size: Option<u32>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run(a: FeaturesArgs) -> CliResult {
    let name = |p: &PathBuf| p.display().to_string();
    let rgb = decode::rgb(&decode::read_file(&a.image)?, &name(&a.image))?;
    let mask = decode::mask(&decode::read_file(&a.mask)?, &name(&a.mask))?;
    // The map does not depend on the intrinsics; the crop needs some.
    let (w, h) = rgb.dimensions();
    let k = Intrinsics {
        fx: w.max(h) as f64,
        fy: w.max(h) as f64,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        width: w,
        height: h,
    };
    let frame = Frame {
        rgb,
        depth: None,
        k,
        mask,
        provenance: name(&a.image),
    };
    let crop = paper_crops(&frame)?.crop1;
    let extractor = a.model.load(a.size)?;
    let start = Instant::now();
    let map = self_map(&extractor, &crop)?;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    picture::save(&picture::to_image(&map), &a.out)?;
    println!(
        "{{\"out\": {:?}, \"crop\": [{}, {}], \"kind\": \"{}\", \"input_size\": {}, \"ms\": {ms:.1}}}",
        name(&a.out),
        crop.rgb.width,
        crop.rgb.height,
        extractor.kind(),
        extractor.input_size()
    );
    Ok(())
}
