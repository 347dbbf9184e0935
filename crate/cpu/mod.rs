//! CPU twins of the shaders, written to read like the WGSL (loops by index, the same names): the oracle
//! for GPU tests and the fallback where there is no GPU.

pub mod msssim;
pub mod raster;
pub mod raster_backward;
pub(crate) mod widest;
