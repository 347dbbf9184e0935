//! Pinhole intrinsics in the convention of the data: integer pixel coordinates are pixel centres.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics of an image of `width` x `height` pixels; (u, v) = (fx X/Z + cx, fy Y/Z + cy)
/// with integer (u, v) at pixel centres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width the intrinsics belong to.
    pub width: u32,
    /// Image height the intrinsics belong to.
    pub height: u32,
}

impl Intrinsics {
    /// Projects a camera-frame point to pixel coordinates.
    pub fn project(&self, p: DVec3) -> DVec2 {
        DVec2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// Back-projects pixel (u, v) at depth z.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> DVec3 {
        DVec3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// The intrinsics of the same view resampled to `factor` times the size (pixel centres stay centres;
    /// a partial trailing pixel is dropped, as 2x2 pooling does).
    pub fn scaled(&self, factor: f64) -> Self {
        let a = Affine2 {
            scale: DVec2::splat(factor),
            offset: DVec2::splat(0.5 * factor - 0.5),
        };
        let size = |n: u32| (n as f64 * factor + 1e-9).floor() as u32;
        self.warped(&a, size(self.width), size(self.height))
    }

    /// The intrinsics of the image warped by `a` into a `width` x `height` image: K' = A K.
    pub fn warped(&self, a: &Affine2, width: u32, height: u32) -> Self {
        Self {
            fx: a.scale.x * self.fx,
            fy: a.scale.y * self.fy,
            cx: a.scale.x * self.cx + a.offset.x,
            cy: a.scale.y * self.cy + a.offset.y,
            width,
            height,
        }
    }
}

/// An axis-aligned image-plane affine p' = scale * p + offset (pixel-centre convention on both sides).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Affine2 {
    /// Per-axis scale.
    pub scale: DVec2,
    /// Translation after scaling.
    pub offset: DVec2,
}

impl Affine2 {
    /// The similarity with uniform `scale` that maps `src_centre` onto `dst_centre`.
    pub fn centre_to_centre(src_centre: DVec2, dst_centre: DVec2, scale: f64) -> Self {
        Self {
            scale: DVec2::splat(scale),
            offset: dst_centre - scale * src_centre,
        }
    }

    /// Maps a source point to the destination.
    pub fn apply(&self, p: DVec2) -> DVec2 {
        self.scale * p + self.offset
    }

    /// Maps a destination point back to the source.
    pub fn invert(&self, q: DVec2) -> DVec2 {
        (q - self.offset) / self.scale
    }

    /// `self` after `first`: p -> self(first(p)).
    pub fn after(&self, first: &Affine2) -> Self {
        Self {
            scale: self.scale * first.scale,
            offset: self.scale * first.offset + self.offset,
        }
    }
}
