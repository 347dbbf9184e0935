//! Search and refinement of the rotation.

pub mod agreement;
pub mod align;
pub mod config;
pub mod estimate;
#[cfg(not(target_arch = "wasm32"))]
pub mod hybrid;
pub mod photo;
pub mod progress;
pub mod refine;
pub mod score;
pub mod search;
pub mod share;
pub mod summary;
pub mod target;

pub use config::{QueryMask, SearchConfig};
pub use search::{search, Hypothesis, Scorer, SearchResult};
