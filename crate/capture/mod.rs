//! Inputs: decoded frames in one internal type (RGB8 upright, depth in metres, K, mask, provenance).

pub mod bop;
pub mod decode;
pub mod depth;
pub mod exif;
pub mod files;
pub mod phone;
pub mod ply;
mod record3d;
mod stray;
pub mod upload;
pub mod y4m;

use crate::geometry::Intrinsics;
use thiserror::Error;

/// A single-channel image stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane<T> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major values, `width * height` of them.
    pub data: Vec<T>,
}

impl<T: Copy + Default> Plane<T> {
    /// A plane filled with `T::default()`.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![T::default(); width as usize * height as usize],
        }
    }

    /// The value at (x, y); the caller keeps (x, y) inside the plane.
    pub fn get(&self, x: u32, y: u32) -> T {
        self.data[(y * self.width + x) as usize]
    }

    /// Sets the value at (x, y).
    pub fn set(&mut self, x: u32, y: u32, v: T) {
        self.data[(y * self.width + x) as usize] = v;
    }
}

/// Depth in metres, 0 where invalid.
pub type DepthMap = Plane<f32>;
/// Object mask.
pub type Mask = Plane<bool>;

impl Mask {
    /// The tight bounding box (x0, y0, w, h) of the set pixels, or `None` for an empty mask.
    pub fn bbox(&self) -> Option<(u32, u32, u32, u32)> {
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for y in 0..self.height {
            for x in 0..self.width {
                if self.get(x, y) {
                    x0 = x0.min(x);
                    y0 = y0.min(y);
                    x1 = x1.max(x);
                    y1 = y1.max(y);
                }
            }
        }
        (x0 != u32::MAX).then(|| (x0, y0, x1 - x0 + 1, y1 - y0 + 1))
    }

    /// Number of set pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&m| m).count()
    }

    /// Mean pixel coordinates (pixel centres) of the set pixels, or `None` for an empty mask.
    pub fn centroid(&self) -> Option<glam::DVec2> {
        let (w, mut sum, mut n) = (self.width as usize, glam::DVec2::ZERO, 0usize);
        for (i, _) in self.data.iter().enumerate().filter(|(_, &m)| m) {
            sum += glam::DVec2::new((i % w) as f64, (i / w) as f64);
            n += 1;
        }
        (n > 0).then(|| sum / n as f64)
    }
}

/// One image of an object: the reference (with depth) or the query (without).
#[derive(Debug, Clone)]
pub struct Frame {
    /// RGB8, upright.
    pub rgb: image::RgbImage,
    /// Depth in metres at the RGB resolution (None for a query).
    pub depth: Option<DepthMap>,
    /// Intrinsics for the RGB resolution.
    pub k: Intrinsics,
    /// Object mask at the RGB resolution.
    pub mask: Mask,
    /// Where the frame came from, for reports and errors.
    pub provenance: String,
}

/// What is wrong with an input, named so that a user can fix it.
#[derive(Debug, Error)]
pub enum CaptureError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file is not a valid image or is truncated.
    #[error("{path} is not a readable image: {reason}")]
    Image {
        /// The file.
        path: String,
        /// Decoder message.
        reason: String,
    },
    /// A JSON file or one of its fields is missing or malformed.
    #[error("{path}: {what}")]
    Json {
        /// The file.
        path: String,
        /// Which field and what is wrong with it.
        what: String,
    },
    /// Inputs that do not fit together or values out of range.
    #[error("{0}")]
    Invalid(String),
}

impl Mask {
    /// Intersection over union with another mask of the same size (0 if both are empty).
    pub fn iou(&self, other: &Mask) -> f64 {
        let (mut inter, mut union) = (0usize, 0usize);
        for (&a, &b) in self.data.iter().zip(&other.data) {
            inter += usize::from(a && b);
            union += usize::from(a || b);
        }
        if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        }
    }
}
