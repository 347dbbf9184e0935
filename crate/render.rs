//! What a render is, independent of who draws it (GPU pipeline or CPU twin): the camera, the poses, the
//! culling rule and the output images.

use crate::geometry::{Intrinsics, Pose};
use serde::{Deserialize, Serialize};

/// Near and far planes (metres): objects are 0.3-2 m away.
pub const NEAR: f32 = 0.01;
/// Far plane (metres).
pub const FAR: f32 = 100.0;

/// How back-facing triangles are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Culling {
    /// Depth test over all triangles; where the nearest one is back-facing, background. What the paper's
    /// culling actually did.
    #[default]
    Paper,
    /// Back faces are removed before the depth test.
    True,
    /// Back faces are drawn like front faces.
    None,
}

impl std::str::FromStr for Culling {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "true" => Ok(Self::True),
            "none" => Ok(Self::None),
            _ => Err(format!("unknown culling {s:?}: use paper, true or none")),
        }
    }
}

/// Camera uniform of `shaders/raster.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CameraUniform {
    /// Focal length x.
    pub fx: f32,
    /// Focal length y.
    pub fy: f32,
    /// Principal point x.
    pub cx: f32,
    /// Principal point y.
    pub cy: f32,
    /// Output width.
    pub width: f32,
    /// Output height.
    pub height: f32,
    /// Near plane.
    pub near: f32,
    /// Far plane.
    pub far: f32,
    /// 1 to shade back faces (Culling::None).
    pub shade_back: u32,
    /// Padding to 16 bytes.
    pub pad: [u32; 3],
}

impl CameraUniform {
    /// The uniform for rendering with `k` at its own size under `culling`.
    pub fn new(k: &Intrinsics, culling: Culling) -> Self {
        Self {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            width: k.width as f32,
            height: k.height as f32,
            near: NEAR,
            far: FAR,
            shade_back: u32::from(culling == Culling::None),
            pad: [0; 3],
        }
    }
}

/// Pose uniform: rows of R, then t.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PoseUniform {
    /// Rows of R in .xyz.
    pub rows: [[f32; 4]; 3],
    /// Translation in .xyz.
    pub t: [f32; 4],
}

impl PoseUniform {
    /// R p + t, as the shaders compute it (`dot(pose.r0.xyz, p)`, ... `+ pose.t.xyz`).
    pub fn apply(&self, p: glam::Vec3) -> glam::Vec3 {
        let v = |r: [f32; 4]| glam::Vec3::new(r[0], r[1], r[2]);
        glam::Vec3::new(
            v(self.rows[0]).dot(p),
            v(self.rows[1]).dot(p),
            v(self.rows[2]).dot(p),
        ) + v(self.t)
    }
}

impl From<&Pose> for PoseUniform {
    fn from(p: &Pose) -> Self {
        let row = |i: usize| {
            let r = p.r.row(i).as_vec3();
            [r.x, r.y, r.z, 0.0]
        };
        let t = p.t.as_vec3();
        Self {
            rows: [row(0), row(1), row(2)],
            t: [t.x, t.y, t.z, 0.0],
        }
    }
}

/// One rendered image: RGBA where A = 1 on drawn object pixels, and the semantic channels likewise.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Row-major RGB + coverage.
    pub rgb: Vec<[f32; 4]>,
    /// Row-major semantic + coverage.
    pub sem: Vec<[f32; 4]>,
}

impl Rendered {
    /// A `width` x `height` image of background (all zeros).
    pub fn blank(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self {
            width,
            height,
            rgb: vec![[0.0; 4]; n],
            sem: vec![[0.0; 4]; n],
        }
    }

    /// The RGB channels as an 8-bit image (for PNG output).
    pub fn rgb_image(&self) -> image::RgbImage {
        image::RgbImage::from_fn(self.width, self.height, |x, y| {
            let p = self.rgb[(y * self.width + x) as usize];
            image::Rgb([p[0], p[1], p[2]].map(crate::picture::byte))
        })
    }
}

impl Rendered {
    /// Pixels where the object was drawn (front-facing, or any face with `Culling::None`).
    pub fn coverage(&self) -> crate::capture::Mask {
        crate::capture::Mask {
            width: self.width,
            height: self.height,
            data: self.rgb.iter().map(|p| p[3] > 0.5).collect(),
        }
    }
}
