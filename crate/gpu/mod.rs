//! GPU side of the pipeline (wgpu: Vulkan natively, WebGPU in the browser).

pub mod atlas;
pub mod context;
mod layout;
pub mod msssim;
pub mod readback;

pub use atlas::AtlasLayout;
pub use context::{GpuContext, GpuError};
pub mod raster;
pub mod raster_backward;
