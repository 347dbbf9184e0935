//! CPU twin of `shaders/raster_backward.wgsl`: the gradient of the loss with respect to the pose through
//! the rasterizer's attribute interpolation (as nvdiffrast's `interpolate`; no silhouette term).
//!
//! A covered pixel P shows A = sum_k b_k a_k with barycentrics b = M^-1 (P, 1), M = [s_0 s_1 s_2; 1 1 1] the
//! projected vertices. Moving vertex k by ds_k changes b by db = -M^-1 (b_k ds_k, 0), so with
//! gamma = sum_j dL/db_j M^-1[j][0..2] we get dL/ds_k = -b_k gamma; then the projection's Jacobian gives
//! dL/dp_k for the camera-frame vertex p_k = R X_k + t, and dL/dR = sum dL/dp_k X_k^T, dL/dt = sum dL/dp_k.
#![allow(clippy::needless_range_loop)] // index loops mirror the WGSL

use crate::mesh::Mesh;
use crate::render::{CameraUniform, PoseUniform, Rendered};
use glam::{Mat3, Vec2, Vec3};

/// Gradient of the loss with respect to the pose's R (row-major 3x3, unconstrained) and t.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseGradient {
    /// dL/dR[i][j], row-major.
    pub d_r: [[f64; 3]; 3],
    /// dL/dt.
    pub d_t: [f64; 3],
}

/// The inverse of [[a.x, b.x, c.x], [a.y, b.y, c.y], [1, 1, 1]], row-major; None if degenerate.
fn barycentric_matrix_inverse(a: Vec2, b: Vec2, c: Vec2) -> Option<[[f32; 3]; 3]> {
    let m = Mat3::from_cols(
        Vec3::new(a.x, a.y, 1.0),
        Vec3::new(b.x, b.y, 1.0),
        Vec3::new(c.x, c.y, 1.0),
    );
    if m.determinant().abs() < 1e-12 {
        return None;
    }
    let inv = m.inverse();
    Some([
        inv.row(0).to_array(),
        inv.row(1).to_array(),
        inv.row(2).to_array(),
    ])
}

/// The first loop of `pixel_gradient` in the shader: model-frame corners X_k, camera-frame p_k and pixel
/// positions s_k.
fn project_triangle(
    camera: &CameraUniform,
    pose: &PoseUniform,
    mesh: &Mesh,
    tri: [u32; 3],
) -> ([Vec3; 3], [Vec3; 3], [Vec2; 3]) {
    let mut x = [Vec3::ZERO; 3];
    let mut p = [Vec3::ZERO; 3];
    let mut s = [Vec2::ZERO; 3];
    for k in 0..3 {
        x[k] = Vec3::from(mesh.positions[tri[k] as usize]);
        p[k] = pose.apply(x[k]);
        s[k] = Vec2::new(
            camera.fx * p[k].x / p[k].z + camera.cx,
            camera.fy * p[k].y / p[k].z + camera.cy,
        );
    }
    (x, p, s)
}

/// Barycentrics of pixel `px` from the rows of M^-1.
fn barycentrics(minv: &[[f32; 3]; 3], px: Vec2) -> [f32; 3] {
    let mut b = [0.0f32; 3];
    for j in 0..3 {
        b[j] = minv[j][0] * px.x + minv[j][1] * px.y + minv[j][2];
    }
    b
}

/// The attribute images of a FIXED pixel-to-triangle assignment `ids` at `pose` (barycentrics may leave
/// [0, 1]): the function whose derivative `pose_gradient` is. Finite differences of it check the backward
/// pass without the visibility changes that the gradient ignores by design.
pub fn interpolate_fixed(
    camera: &CameraUniform,
    pose: &PoseUniform,
    mesh: &Mesh,
    ids: &[u32],
) -> Rendered {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut out = Rendered::blank(w as u32, h as u32);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if ids[i] == 0 {
                continue;
            }
            let tri = mesh.triangles[ids[i] as usize - 1];
            let (_, _, s) = project_triangle(camera, pose, mesh, tri);
            let Some(minv) = barycentric_matrix_inverse(s[0], s[1], s[2]) else {
                continue;
            };
            let b = barycentrics(&minv, Vec2::new(x as f32, y as f32));
            let mut a = [0.0f32; 6];
            for k in 0..3 {
                let attr = mesh.attributes[tri[k] as usize];
                for c in 0..6 {
                    a[c] += b[k] * attr[c];
                }
            }
            out.rgb[i] = [a[0], a[1], a[2], 1.0];
            out.sem[i] = [a[3], a[4], a[5], 1.0];
        }
    }
    out
}

/// As `pixel_gradient` in the shader: the 12 pose-gradient terms of one covered pixel.
fn pixel_gradient(
    camera: &CameraUniform,
    pose: &PoseUniform,
    mesh: &Mesh,
    tri: [u32; 3],
    px: Vec2,
    g: &[f32; 6],
) -> Option<([[f32; 3]; 3], [f32; 3])> {
    let (x, p, s) = project_triangle(camera, pose, mesh, tri);
    let minv = barycentric_matrix_inverse(s[0], s[1], s[2])?;
    let b = barycentrics(&minv, px);
    let mut d_b = [0.0f32; 3];
    for j in 0..3 {
        let a = mesh.attributes[tri[j] as usize];
        for c in 0..6 {
            d_b[j] += g[c] * a[c];
        }
    }
    let mut gamma = Vec2::ZERO;
    for j in 0..3 {
        gamma += d_b[j] * Vec2::new(minv[j][0], minv[j][1]);
    }
    let mut d_r = [[0.0f32; 3]; 3];
    let mut d_t = [0.0f32; 3];
    for k in 0..3 {
        let d_s = -b[k] * gamma;
        let z = p[k].z;
        let d_p = Vec3::new(
            d_s.x * camera.fx / z,
            d_s.y * camera.fy / z,
            -(d_s.x * camera.fx * p[k].x + d_s.y * camera.fy * p[k].y) / (z * z),
        );
        for i in 0..3 {
            for j in 0..3 {
                d_r[i][j] += d_p[i] * x[k][j];
            }
            d_t[i] += d_p[i];
        }
    }
    Some((d_r, d_t))
}

/// dL/dR and dL/dt of a render: `ids` from `render_with_ids`, `grad` = dL/d(attribute) as planar
/// `[6][h][w]` (RGB then semantic).
pub fn pose_gradient(
    camera: &CameraUniform,
    pose: &PoseUniform,
    mesh: &Mesh,
    ids: &[u32],
    grad: &[f32],
) -> PoseGradient {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let plane = w * h;
    let mut out = PoseGradient::default();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if ids[i] == 0 {
                continue;
            }
            let mut g = [0.0f32; 6];
            for c in 0..6 {
                g[c] = grad[c * plane + i];
            }
            let tri = mesh.triangles[ids[i] as usize - 1];
            if let Some((d_r, d_t)) =
                pixel_gradient(camera, pose, mesh, tri, Vec2::new(x as f32, y as f32), &g)
            {
                for a in 0..3 {
                    for b in 0..3 {
                        out.d_r[a][b] += d_r[a][b] as f64;
                    }
                    out.d_t[a] += d_t[a] as f64;
                }
            }
        }
    }
    out
}
