//! refpose: relative 3D rotation of an unseen object between one RGB-D reference and one RGB query,
//! by render-and-compare (semantic maps + a 2.5D mesh of the reference + a differentiable renderer).
//!
//! The modules follow the data: capture -> crops/features/mesh -> render -> loss -> search/refine -> report.

pub mod bundle;
pub mod capture;
pub mod clock;
pub mod cpu;
pub mod crop;
mod error;
pub mod eval;
pub mod features;
pub mod geometry;
pub mod gpu;
pub mod link;
pub mod mesh;
pub mod pack;
mod parallel;
pub mod picture;
pub mod protocol;
pub mod render;
pub mod segment;
pub mod solve;
pub mod surface_filter;
pub mod track;
pub mod translation;

pub use error::Error;

#[cfg(target_arch = "wasm32")]
pub mod web;
#[cfg(target_arch = "wasm32")]
pub mod web_phone;
#[cfg(target_arch = "wasm32")]
pub mod web_pool;
#[cfg(target_arch = "wasm32")]
pub mod web_repro;
#[cfg(target_arch = "wasm32")]
pub mod web_result;
