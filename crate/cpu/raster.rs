//! CPU twin of `shaders/raster.wgsl` plus the fixed-function steps the GPU does for it (clip -> viewport,
//! edge functions with a top-left rule at pixel centres, depth test `Less`, facing).
//!
//! Written to read like the shader (same names, same float order), so GPU-vs-CPU differences come only
//! from the GPU's fixed-point vertex snapping and its tie-breaking on edges through pixel centres.
//! One deliberate difference: a triangle with a vertex in front of the near plane is dropped whole
//! instead of being clipped (objects are never that close to the camera).
#![allow(clippy::needless_range_loop)] // index loops mirror the WGSL

use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::render::{CameraUniform, Culling, PoseUniform, Rendered};
use glam::{Vec2, Vec3, Vec4};

/// As `to_clip` in the shader.
fn to_clip(camera: &CameraUniform, p: Vec3) -> Vec4 {
    let u = camera.fx * p.x / p.z + camera.cx;
    let v = camera.fy * p.y / p.z + camera.cy;
    let ndc_x = 2.0 * (u + 0.5) / camera.width - 1.0;
    let ndc_y = 1.0 - 2.0 * (v + 0.5) / camera.height;
    let ndc_z = camera.far / (camera.far - camera.near) * (1.0 - camera.near / p.z);
    Vec4::new(ndc_x * p.z, ndc_y * p.z, ndc_z * p.z, p.z)
}

/// As `vs_main`: the clip position of one vertex.
fn vs_main(camera: &CameraUniform, pose: &PoseUniform, position: Vec3) -> Vec4 {
    to_clip(camera, pose.apply(position))
}

/// Clip -> framebuffer (y down, pixel (i, j) centred at (i + 0.5, j + 0.5)) and depth.
fn viewport(camera: &CameraUniform, clip: Vec4) -> (Vec2, f32) {
    let ndc = clip / clip.w;
    let fb = Vec2::new(
        (ndc.x + 1.0) * 0.5 * camera.width,
        (1.0 - ndc.y) * 0.5 * camera.height,
    );
    (fb, ndc.z)
}

/// Edge function of p against edge a -> b; positive on the inner side of a triangle with positive area.
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Top-left rule: of the two triangles sharing an edge (a -> b in one, b -> a in the other), exactly one
/// owns the pixel centres that lie on it.
fn owns_edge(a: Vec2, b: Vec2) -> bool {
    (a.y == b.y && b.x > a.x) || b.y < a.y
}

/// Renders `mesh` under `pose` with the camera, like one tile of the GPU atlas.
pub fn render(
    mesh: &Mesh,
    camera: &CameraUniform,
    pose: &PoseUniform,
    culling: Culling,
) -> Rendered {
    render_with_ids(mesh, camera, pose, culling).0
}

/// `render` with the uniforms made from intrinsics and a pose, as the GPU rasterizer makes them.
pub fn render_at(mesh: &Mesh, k: &Intrinsics, pose: &Pose, culling: Culling) -> Rendered {
    render(
        mesh,
        &CameraUniform::new(k, culling),
        &PoseUniform::from(pose),
        culling,
    )
}

/// As `render`, plus per pixel the shaded triangle's index + 1 (0 where background), as `fs_ids` writes.
pub fn render_with_ids(
    mesh: &Mesh,
    camera: &CameraUniform,
    pose: &PoseUniform,
    culling: Culling,
) -> (Rendered, Vec<u32>) {
    let (w, h) = (camera.width, camera.height);
    let mut out = Rendered::blank(w as u32, h as u32);
    let mut ids = vec![0u32; out.rgb.len()];
    let whole = Canvas {
        x0: 0,
        y0: 0,
        w: w as usize,
        h: h as usize,
    };
    let clips = clip_positions(mesh, camera, pose);
    rasterize(mesh, &clips, camera, culling, whole, |i, t, (rgb, sem)| {
        (out.rgb[i], out.sem[i]) = (rgb, sem);
        ids[i] = if rgb[3] > 0.0 { t as u32 + 1 } else { 0 };
    });
    (out, ids)
}

/// A render cut to the box its vertices project into: planar `[3][rows][cols]` RGB and semantic
/// channels of rows `y0..` and columns `x0..` of the image, which is background elsewhere. What the
/// search scores: its buffers follow the object, not the image.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxRender {
    /// First row and column of the box in the image.
    pub y0: usize,
    /// First column.
    pub x0: usize,
    /// Rows and columns of the box (0 when nothing projects into the image).
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Planar RGB of the box.
    pub rgb: Vec<f32>,
    /// Planar semantic channels of the box.
    pub sem: Vec<f32>,
}

/// [`render_at`] cut to the box its vertices project into; pixel for pixel the same render.
pub fn render_box_at(mesh: &Mesh, k: &Intrinsics, pose: &Pose, culling: Culling) -> BoxRender {
    let camera = CameraUniform::new(k, culling);
    let pose = PoseUniform::from(pose);
    let clips = clip_positions(mesh, &camera, &pose);
    let canvas = projected_box(&clips, &camera);
    let n = canvas.w * canvas.h;
    let (mut rgb, mut sem) = (vec![0.0f32; 3 * n], vec![0.0f32; 3 * n]);
    rasterize(mesh, &clips, &camera, culling, canvas, |i, _, (r, s)| {
        for c in 0..3 {
            rgb[c * n + i] = r[c];
            sem[c * n + i] = s[c];
        }
    });
    BoxRender {
        y0: canvas.y0,
        x0: canvas.x0,
        rows: canvas.h,
        cols: canvas.w,
        rgb,
        sem,
    }
}

/// The pixels a rasterization writes to: columns `x0..x0 + w`, rows `y0..y0 + h` of the image.
#[derive(Debug, Clone, Copy)]
struct Canvas {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
}

/// Each vertex's clip position, as `vs_main` gives it.
fn clip_positions(mesh: &Mesh, camera: &CameraUniform, pose: &PoseUniform) -> Vec<Vec4> {
    mesh.positions
        .iter()
        .map(|&p| vs_main(camera, pose, Vec3::from(p)))
        .collect()
}

/// Along one axis of an image `size` pixels long, the first and the last pixel (last < first where
/// there is none) whose centre lies in `lo..=hi`.
fn centres(lo: f32, hi: f32, size: usize) -> (usize, i64) {
    (
        (lo - 0.5).ceil().max(0.0) as usize,
        ((hi - 0.5).floor() as i64).min(size as i64 - 1),
    )
}

/// The pixels whose centres lie within the bounding box of the vertices in front of the near plane:
/// every triangle `rasterize` draws covers only these ([`centres`] of a triangle's bounds lie within
/// those of all vertices'). Empty, at the image's edge, where none is in view.
fn projected_box(clips: &[Vec4], camera: &CameraUniform) -> Canvas {
    let (mut lo, mut hi) = (Vec2::splat(f32::MAX), Vec2::splat(f32::MIN));
    for &c in clips {
        if c.w > camera.near {
            let (s, _) = viewport(camera, c);
            (lo, hi) = (lo.min(s), hi.max(s));
        }
    }
    let span = |lo: f32, hi: f32, size: usize| {
        let (first, last) = centres(lo, hi, size);
        let first = first.min(size);
        (
            first,
            (last + 1).saturating_sub(first as i64).max(0) as usize,
        )
    };
    let ((x0, w), (y0, h)) = (
        span(lo.x, hi.x, camera.width as usize),
        span(lo.y, hi.y, camera.height as usize),
    );
    Canvas { x0, y0, w, h }
}

/// Rasterizes `mesh`, its vertices at `clips` ([`clip_positions`]), into `canvas`: `write(i, t, (rgb,
/// sem))` for each pixel that passes the depth test, `i` its index in the canvas (row-major), `t` the
/// triangle; a later write to a pixel replaces an earlier one.
fn rasterize(
    mesh: &Mesh,
    clips: &[Vec4],
    camera: &CameraUniform,
    culling: Culling,
    canvas: Canvas,
    mut write: impl FnMut(usize, usize, ([f32; 4], [f32; 4])),
) {
    let mut depth_buffer = vec![1.0f32; canvas.w * canvas.h];
    let (right, bottom) = (canvas.x0 + canvas.w, canvas.y0 + canvas.h);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let c = tri.map(|i| clips[i as usize]);
        if c.iter().any(|c| c.w <= camera.near) {
            continue;
        }
        let mut s = [Vec2::ZERO; 3];
        let mut d = [0.0f32; 3];
        for k in 0..3 {
            (s[k], d[k]) = viewport(camera, c[k]);
        }
        let area = edge(s[0], s[1], s[2]);
        if area == 0.0 {
            continue;
        }
        // Positive area in y-down framebuffer coordinates is the mesh's front side.
        let front = area > 0.0;
        if culling == Culling::True && !front {
            continue;
        }
        // Orient the triangle positively so the inside test is one sign.
        let (order, area) = if front {
            ([0, 1, 2], area)
        } else {
            ([0, 2, 1], -area)
        };
        let v = order.map(|k| s[k]);
        let bounds = |axis: fn(&Vec2) -> f32| {
            let coords = v.iter().map(axis);
            let lo = coords.clone().fold(f32::MAX, f32::min);
            (lo, coords.fold(f32::MIN, f32::max))
        };
        let ((xl, xh), (yl, yh)) = (bounds(|p| p.x), bounds(|p| p.y));
        let ((x0, x1), (y0, y1)) = (centres(xl, xh, right), centres(yl, yh, bottom));
        let (x0, y0) = (x0.max(canvas.x0), y0.max(canvas.y0));
        if x1 < 0 || y1 < 0 {
            continue;
        }
        let owns = [
            owns_edge(v[1], v[2]),
            owns_edge(v[2], v[0]),
            owns_edge(v[0], v[1]),
        ];
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let e = [
                    edge(v[1], v[2], p),
                    edge(v[2], v[0], p),
                    edge(v[0], v[1], p),
                ];
                if (0..3).any(|k| e[k] < 0.0 || (e[k] == 0.0 && !owns[k])) {
                    continue;
                }
                // Barycentrics of the original vertex order.
                let mut b = [0.0f32; 3];
                for k in 0..3 {
                    b[order[k]] = e[k] / area;
                }
                let z = b[0] * d[0] + b[1] * d[1] + b[2] * d[2];
                let i = (y - canvas.y0) * canvas.w + x - canvas.x0;
                if !(0.0..=1.0).contains(&z) || z >= depth_buffer[i] {
                    continue;
                }
                depth_buffer[i] = z;
                write(i, t, fs_main(camera, mesh, tri, b, front));
            }
        }
    }
}

/// As `fs_main`: affine (screen-space) interpolation of the attributes; background where back-facing.
fn fs_main(
    camera: &CameraUniform,
    mesh: &Mesh,
    tri: &[u32; 3],
    b: [f32; 3],
    front: bool,
) -> ([f32; 4], [f32; 4]) {
    if !(front || camera.shade_back == 1) {
        return ([0.0; 4], [0.0; 4]);
    }
    let mut a = [0.0f32; 6];
    for k in 0..3 {
        let attr = mesh.attributes[tri[k] as usize];
        for c in 0..6 {
            a[c] += b[k] * attr[c];
        }
    }
    ([a[0], a[1], a[2], 1.0], [a[3], a[4], a[5], 1.0])
}
