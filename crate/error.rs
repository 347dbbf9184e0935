//! The library's error: one variant per layer, each carrying that layer's message.

use thiserror::Error;

/// Any failure of the pipeline.
#[derive(Debug, Error)]
pub enum Error {
    /// Reading or validating inputs.
    #[error(transparent)]
    Capture(#[from] crate::capture::CaptureError),
    /// Cropping.
    #[error(transparent)]
    Crop(#[from] crate::crop::CropError),
    /// Building the mesh.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// The loss.
    #[error(transparent)]
    MsSsim(#[from] crate::cpu::msssim::MsSsimError),
    /// A configuration that cannot run.
    #[error("{0}")]
    Config(String),
    /// Semantic maps.
    #[error(transparent)]
    Features(#[from] crate::features::FeaturesError),
    /// GPU work.
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    /// A helper worker that scores shares of the search (the tab's workers).
    #[error("a helper worker: {0}")]
    Helper(String),
}
