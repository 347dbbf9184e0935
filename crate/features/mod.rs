//! Semantic maps (DESIGN.md §1 step 3): a dense feature extractor on each masked crop 1, PCA to 3 channels
//! fitted on the reference's foreground cells, each image min-max normalised over its own foreground (or,
//! with [`MapRange::Reference`], both over the reference's),
//! bilinearly upsampled to its crop and masked.
//!
//! The reference's map is at its crop-1 resolution, for [`crate::mesh::Mesh::set_semantic`]. The query's is
//! wanted at the loss resolution (crop 2, 480 x 360). It is computed on the query's crop 1, exactly as the
//! reference's (same working size for the same object scale, same grid, same upsampling), and then warped
//! to crop 2 by the crop-2 affine and masked with the crop-2 mask, as crop 2's RGB is made from crop 1's.
//! Running the extractor on crop 2 instead would feed the model another framing than the reference got
//! (crop 2 is 480 x 360 and the model input square), so the two maps would no longer be made the same way.

mod extractor;
mod grid;
mod pca;
mod statistics;

pub use extractor::{
    Background, ExtractorOptions, FeatureExtractor, Layers, MapRange, ModelKind, Normalization,
    RawOutput, DEFAULT_INPUT_SIZE,
};
pub use grid::{FeatureGrid, Foreground, MIN_FOREGROUND_CELLS};
pub use pca::{Pca, Ranges, COMPONENTS, DEFAULT_FIRST_COMPONENT, LAST_FIRST_COMPONENT};

use crate::capture::Mask;
use crate::crop::{warp_rgb, Crop, Crops, Rgb};
use thiserror::Error;

/// Why no semantic map could be made.
#[derive(Debug, Error)]
pub enum FeaturesError {
    /// The model file could not be read.
    #[error("cannot read the feature model {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bytes are not an ONNX model tract can load.
    #[error(
        "the feature model is not a readable ONNX model ({0}); check that the file is a complete .onnx \
         (not truncated, not a Git LFS pointer)"
    )]
    Unreadable(String),
    /// The model's input, or the working size, does not fit.
    #[error("feature model input: {0}")]
    Input(String),
    /// The outputs are neither a CNN's nor a ViT's and no kind was given.
    #[error(
        "cannot tell the feature model's kind from its outputs ({found}): a CNN has strided maps named \
         by their stride (f8 [1, C, H/8, W/8], f16 [1, C, H/16, W/16], f32 [1, C, H/32, W/32]), a ViT \
         one output of tokens [1, 1 + N, C]; re-export the model with those outputs"
    )]
    UnknownKind {
        /// The outputs, with their shapes.
        found: String,
    },
    /// The chosen kind's outputs are missing.
    #[error(
        "the feature model's outputs ({found}) lack what a {kind} model needs (cnn: the chosen maps among \
         f8, f16 and f32; vit: one output of tokens [1, 1 + N, C]); choose other layers or the other \
         kind, or re-export the model"
    )]
    UnsupportedOutputs {
        /// The kind in use.
        kind: ModelKind,
        /// The outputs, with their shapes.
        found: String,
    },
    /// An output has the wrong shape or type.
    #[error("feature model output: {0}")]
    OutputShape(String),
    /// tract failed while preparing or running the model.
    #[error("running the feature model failed: {0}")]
    Inference(String),
    /// The maps' first principal component is out of range.
    #[error(
        "the semantic maps' first principal component must be 1 to {last} (1: the largest; the default \
         {default}), not {0}",
        last = pca::LAST_FIRST_COMPONENT, default = pca::DEFAULT_FIRST_COMPONENT
    )]
    FirstComponent(u32),
    /// The crop cannot be used.
    #[error("cannot compute features of this crop: {0}")]
    BadCrop(String),
    /// The crop has fewer pixels than the feature grid has cells.
    #[error(
        "the {what} crop is {}x{} pixels, fewer than the {grid}x{grid} cells of the feature grid: the object \
         is too small in the image (for the paper's crop 1 a mask box {} pixels across is enough); use a \
         closer or higher-resolution image, or a smaller working size",
        crop.0, crop.1, grid / 2 + 1
    )]
    CropTooSmall {
        /// Which image.
        what: String,
        /// Crop width and height.
        crop: (u32, u32),
        /// Grid cells per side.
        grid: usize,
    },
    /// Too few foreground cells on the feature grid.
    #[error(
        "the {what} mask covers {cells} cell(s) of the {}x{} feature grid but at least {} are needed; a \
         cell is {cell_pixels:.1} crop pixels wide, so the object must cover at least 2 x 2 cells (about \
         {:.0} x {:.0} crop pixels): give a mask of the whole object, or a larger working size",
        grid.0, grid.1, MIN_FOREGROUND_CELLS, 2.0 * cell_pixels, 2.0 * cell_pixels
    )]
    TooFewCells {
        /// Which image.
        what: String,
        /// Foreground cells found.
        cells: usize,
        /// Grid width and height.
        grid: (usize, usize),
        /// Crop pixels per cell side.
        cell_pixels: f64,
    },
}

/// One crop's features and which of its cells are foreground.
#[derive(Debug, Clone)]
pub struct CropFeatures {
    /// The feature grid over the whole crop.
    pub grid: FeatureGrid,
    /// Cells the crop's mask covers.
    pub foreground: Foreground,
}

fn masked(mut rgb: Rgb, mask: &Mask) -> Rgb {
    for (p, &m) in rgb.data.iter_mut().zip(&mask.data) {
        if !m {
            *p = [0.0; 3];
        }
    }
    rgb
}

impl CropFeatures {
    /// Runs the extractor on a masked crop; `what` names the image in errors.
    pub fn extract(
        extractor: &FeatureExtractor,
        crop: &Crop,
        what: &str,
    ) -> Result<Self, FeaturesError> {
        if (crop.rgb.width, crop.rgb.height) != (crop.mask.width, crop.mask.height) {
            return Err(FeaturesError::BadCrop(format!(
                "the {what} crop is {}x{} but its mask {}x{}",
                crop.rgb.width, crop.rgb.height, crop.mask.width, crop.mask.height
            )));
        }
        let grid = extractor.grid_side();
        if (crop.rgb.width.min(crop.rgb.height) as usize) < grid {
            return Err(FeaturesError::CropTooSmall {
                what: what.to_string(),
                crop: (crop.rgb.width, crop.rgb.height),
                grid,
            });
        }
        let grid = extractor.extract(match extractor.background() {
            Background::Black => &crop.rgb,
            Background::Kept => &crop.context,
        })?;
        let foreground = grid.foreground(&crop.mask, what)?;
        Ok(Self { grid, foreground })
    }

    /// The semantic map of this crop under `pca`: cells projected and min-max normalised over this crop's
    /// foreground, bilinearly upsampled to the crop, masked with the crop's mask.
    pub fn semantic_map(&self, pca: &Pca, crop: &Crop) -> Rgb {
        Self::upsampled(pca.map_cells(&self.grid, &self.foreground), crop)
    }

    /// [`Self::semantic_map`] normalised over another image's `ranges`.
    pub fn semantic_map_over(&self, pca: &Pca, ranges: &Ranges, crop: &Crop) -> Rgb {
        Self::upsampled(
            pca.map_cells_over(&self.grid, &self.foreground, ranges),
            crop,
        )
    }

    fn upsampled(cells: FeatureGrid, crop: &Crop) -> Rgb {
        let up = cells.resized(crop.mask.height as usize, crop.mask.width as usize);
        masked(up.to_rgb(), &crop.mask)
    }
}

/// The reference's and the query's semantic maps.
#[derive(Debug, Clone)]
pub struct SemanticMaps {
    /// At the reference crop 1's resolution (for the mesh).
    pub reference: Rgb,
    /// At the query crop 2's resolution (for the loss).
    pub query: Rgb,
    /// The PCA fitted on the reference.
    pub pca: Pca,
    /// How the extractor that made them was loaded.
    pub extractor: ExtractorOptions,
}

impl SemanticMaps {
    /// The maps of a reference crop 1 and a query's paper crops, PCA fitted on the reference.
    pub fn compute(
        extractor: &FeatureExtractor,
        reference: &Crop,
        query: &Crops,
    ) -> Result<Self, FeaturesError> {
        let r = CropFeatures::extract(extractor, reference, "reference")?;
        let q = CropFeatures::extract(extractor, &query.crop1, "query")?;
        let pca = Pca::fit(&r.grid, &r.foreground, extractor.first_component());
        let query1 = match extractor.map_range() {
            MapRange::Own => q.semantic_map(&pca, &query.crop1),
            MapRange::Reference => {
                q.semantic_map_over(&pca, &pca.ranges(&r.grid, &r.foreground), &query.crop1)
            }
        };
        let crop2 = &query.crop2;
        let warped = warp_rgb(
            &query1,
            &query.crop1_to_crop2(),
            crop2.mask.width,
            crop2.mask.height,
        );
        Ok(Self {
            reference: r.semantic_map(&pca, reference),
            query: masked(warped, &crop2.mask),
            pca,
            extractor: extractor.options(),
        })
    }
}

/// The semantic map of one crop with the PCA fitted on itself (for looking at a single image).
pub fn self_map(extractor: &FeatureExtractor, crop: &Crop) -> Result<Rgb, FeaturesError> {
    let f = CropFeatures::extract(extractor, crop, "image")?;
    Ok(f.semantic_map(
        &Pca::fit(&f.grid, &f.foreground, extractor.first_component()),
        crop,
    ))
}
