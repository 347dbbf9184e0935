//! The reference's textured 2.5D mesh (DESIGN.md §1 step 4): one vertex per masked pixel with valid depth,
//! Delaunay triangles on the pixel grid, long depth-jump edges dropped.

use crate::crop::{Crop, Rgb};
use crate::geometry::Pose;
use crate::surface_filter::SurfaceFilter;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};
use thiserror::Error;

/// Attribute channels per vertex: RGB, then the 3 semantic channels.
pub const ATTRIBUTES: usize = 6;

/// How to build the mesh.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeshOptions {
    /// Use every `stride`-th pixel in x and y (1 = every pixel).
    pub stride: u32,
    /// Drop a triangle when an edge's |dz| >= ratio * (75th percentile of all edges' |dz|): 4, or 10 for YCB-V.
    pub edge_ratio: f64,
    /// Drop masked pixels whose depth stands off the surface around them (sensor depth) first.
    #[serde(default)]
    pub surface_filter: Option<SurfaceFilter>,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self {
            stride: 1,
            edge_ratio: 4.0,
            surface_filter: None,
        }
    }
}

/// Why no mesh could be built.
#[derive(Debug, Error)]
pub enum MeshError {
    /// The crop carries no depth.
    #[error("the reference crop has no depth: the reference must be an RGB-D frame")]
    NoDepth,
    /// Too few masked pixels with valid depth.
    #[error(
        "only {0} masked pixels have valid depth (need at least 3): the depth and the mask do not overlap; \
         check that depth is registered to the RGB image and the mask covers the object"
    )]
    TooFewPoints(usize),
    /// All triangles were removed.
    #[error("no triangle is left after the long-edge filter (ratio {0}); the depth is too noisy or too sparse")]
    NoTriangles(f64),
    /// Spade refused the points.
    #[error("triangulation failed: {0}")]
    Triangulation(String),
    /// A stride of 0.
    #[error("the mesh stride must be at least 1")]
    ZeroStride,
}

/// A triangle mesh with per-vertex attributes.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions (metres) in the mesh frame.
    pub positions: Vec<[f32; 3]>,
    /// Per-vertex attributes in [0, 1]: RGB then semantic.
    pub attributes: Vec<[f32; ATTRIBUTES]>,
    /// The crop pixel each vertex came from.
    pub pixels: Vec<[u32; 2]>,
    /// Triangles, counter-clockwise in pixel coordinates with y down ((b-a) x (c-a) > 0).
    pub triangles: Vec<[u32; 3]>,
}

struct GridPoint {
    position: Point2<f64>,
    index: u32,
}

impl HasPosition for GridPoint {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.position
    }
}

/// The `q`-quantile (0..1) of `values` by linear interpolation, as numpy's default.
fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_unstable_by(f64::total_cmp);
    let pos = q * (values.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    values[lo] + (values[hi] - values[lo]) * (pos - lo as f64)
}

/// Smallest depth-jump threshold (metres): keeps a flat, quantised depth map (75th percentile 0) from
/// dropping every triangle, where the paper's rule would.
const MIN_EDGE_THRESHOLD: f64 = 1e-4;

impl Mesh {
    /// The largest distance of a vertex from the mesh frame's origin (metres).
    pub fn radius(&self) -> f64 {
        self.positions
            .iter()
            .map(|p| glam::DVec3::from(p.map(f64::from)).length())
            .fold(0.0, f64::max)
    }

    /// Builds the mesh of a crop that carries depth (crop 1 of the reference), in its camera frame.
    pub fn build(crop: &Crop, opts: &MeshOptions) -> Result<Self, MeshError> {
        let depth = crop.depth.as_ref().ok_or(MeshError::NoDepth)?;
        if opts.stride == 0 {
            return Err(MeshError::ZeroStride);
        }
        let filtered = opts
            .surface_filter
            .map(|f| crate::surface_filter::filtered(depth, &crop.mask, &f));
        let depth = filtered.as_ref().unwrap_or(depth);
        let mut positions = Vec::new();
        let mut attributes = Vec::new();
        let mut pixels = Vec::new();
        for v in (0..crop.mask.height).step_by(opts.stride as usize) {
            for u in (0..crop.mask.width).step_by(opts.stride as usize) {
                let z = depth.get(u, v);
                if !crop.mask.get(u, v) || z <= 0.0 {
                    continue;
                }
                let p = crop.k.back_project(u as f64, v as f64, z as f64);
                positions.push(p.as_vec3().to_array());
                let [r, g, b] = crop.rgb.get(u, v);
                attributes.push([r, g, b, 0.0, 0.0, 0.0]);
                pixels.push([u, v]);
            }
        }
        if positions.len() < 3 {
            return Err(MeshError::TooFewPoints(positions.len()));
        }
        let points = pixels
            .iter()
            .enumerate()
            .map(|(i, &[u, v])| GridPoint {
                position: Point2::new(u as f64, v as f64),
                index: i as u32,
            })
            .collect();
        let dt = DelaunayTriangulation::<GridPoint>::bulk_load_stable(points)
            .map_err(|e| MeshError::Triangulation(format!("{e:?}")))?;
        let mut triangles: Vec<[u32; 3]> = dt
            .inner_faces()
            .map(|f| f.vertices().map(|v| v.data().index))
            .map(|[a, b, c]| {
                if ccw_y_down(&pixels, a, b, c) {
                    [a, b, c]
                } else {
                    [a, c, b]
                }
            })
            .collect();
        let dz =
            |a: u32, b: u32| (positions[a as usize][2] - positions[b as usize][2]).abs() as f64;
        let mut edges: Vec<f64> = triangles
            .iter()
            .flat_map(|&[a, b, c]| [dz(a, b), dz(b, c), dz(c, a)])
            .collect();
        if edges.is_empty() {
            return Err(MeshError::NoTriangles(opts.edge_ratio));
        }
        let threshold = opts.edge_ratio * quantile(&mut edges, 0.75).max(MIN_EDGE_THRESHOLD);
        triangles.retain(|&[a, b, c]| {
            dz(a, b) < threshold && dz(b, c) < threshold && dz(c, a) < threshold
        });
        if triangles.is_empty() {
            return Err(MeshError::NoTriangles(opts.edge_ratio));
        }
        Ok(Self {
            positions,
            attributes,
            pixels,
            triangles,
        })
    }

    /// Mean vertex position (metres, mesh frame); the origin for a mesh without vertices.
    pub fn centroid(&self) -> glam::DVec3 {
        let sum: glam::DVec3 = self
            .positions
            .iter()
            .map(|p| glam::Vec3::from(*p).as_dvec3())
            .sum();
        sum / self.positions.len().max(1) as f64
    }

    /// The same mesh with positions mapped by `pose` (e.g. into the object model frame).
    pub fn transformed(&self, pose: &Pose) -> Self {
        let mut out = self.clone();
        for p in &mut out.positions {
            *p = pose
                .apply(glam::Vec3::from(*p).as_dvec3())
                .as_vec3()
                .to_array();
        }
        out
    }

    /// Fills the semantic channels from a map at the crop's resolution (the vertex's own pixel).
    pub fn set_semantic(&mut self, map: &Rgb) {
        for (a, &[u, v]) in self.attributes.iter_mut().zip(&self.pixels) {
            a[3..].copy_from_slice(&map.get(u, v));
        }
    }
}

fn ccw_y_down(pixels: &[[u32; 2]], a: u32, b: u32, c: u32) -> bool {
    let p = |i: u32| {
        let [u, v] = pixels[i as usize];
        (u as f64, v as f64)
    };
    let (a, b, c) = (p(a), p(b), p(c));
    (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0) > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_matches_numpy_linear() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        assert!((quantile(&mut v, 0.75) - 3.25).abs() < 1e-12);
    }
}
