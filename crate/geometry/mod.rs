//! Cameras, image-plane affines, rotations and poses.

pub mod camera;
pub mod rotation;
pub mod sampler;

pub use camera::{Affine2, Intrinsics};
pub use rotation::{geodesic_deg, Pose};
