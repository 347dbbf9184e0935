//! The wasm-bindgen API of the result drawn: the mesh at any hypothesis over the whole query picture with
//! the object's axes, and the mesh seen from a camera orbiting it, the query camera marked, so that a
//! person can look at what the estimate means instead of reading a matrix.

use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::picture::byte;
use crate::web::{js_error, pose_of, Session};
use glam::{DMat3, DVec3};
use wasm_bindgen::prelude::*;

/// RGBA (alpha = coverage) of `mesh` at `pose` in a picture with intrinsics `k`, by the CPU rasterizer.
pub(crate) fn rgba_render(
    mesh: &Mesh,
    k: &Intrinsics,
    pose: &Pose,
    culling: crate::render::Culling,
) -> Vec<u8> {
    let img = crate::cpu::raster::render_at(mesh, k, pose, culling);
    img.rgb.iter().flat_map(|p| p.map(byte)).collect()
}

/// The object's axes from the mesh frame's origin (the object's centre), 0.8 of the mesh's `radius` long,
/// projected: the origin, then the x, y and z ends, pixels.
pub(crate) fn axes(k: &Intrinsics, pose: &Pose, radius: f64) -> Vec<[f64; 2]> {
    let length = 0.8 * radius;
    [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z]
        .iter()
        .map(|a| k.project(pose.apply(*a * length)).to_array())
        .collect()
}

/// Half the orbit view's field of view.
const ORBIT_HALF_FOV_DEG: f64 = 20.0;

/// The orbit camera: the mesh turned by `yaw` (about the view's vertical) and `pitch` (about its
/// horizontal) from how the estimate `at` shows it, at a distance that fits the mesh in `size` pixels.
fn orbit_view(mesh: &Mesh, at: &Pose, (yaw, pitch): (f64, f64), size: u32) -> (Pose, Intrinsics) {
    let half = ORBIT_HALF_FOV_DEG.to_radians();
    let f = f64::from(size) / 2.0 / half.tan();
    let c = (f64::from(size) - 1.0) / 2.0;
    let k = Intrinsics {
        fx: f,
        fy: f,
        cx: c,
        cy: c,
        width: size,
        height: size,
    };
    let turn =
        DMat3::from_rotation_x(pitch.to_radians()) * DMat3::from_rotation_y(yaw.to_radians());
    let distance = 1.15 * mesh.radius().max(1e-6) / half.sin();
    let pose = Pose {
        r: turn * at.r,
        t: DVec3::new(0.0, 0.0, distance),
    };
    (pose, k)
}

/// A view of the mesh from an orbiting camera ([`Session::orbit`]).
#[wasm_bindgen]
pub struct OrbitView {
    rgba: Vec<u8>,
    marks: Vec<f64>,
}

#[wasm_bindgen]
impl OrbitView {
    /// Its RGBA (alpha = coverage).
    pub fn rgba(&self) -> Vec<u8> {
        self.rgba.clone()
    }

    /// Where the query camera is in it: its pixel and its depth (negative: behind the orbit camera),
    /// then the mesh centre's pixel (5 numbers).
    pub fn marks(&self) -> Vec<f64> {
        self.marks.clone()
    }
}

#[wasm_bindgen]
impl Session {
    /// RGBA (alpha = coverage) of the mesh at a mesh pose (`rotation`: 9 numbers, row-major;
    /// `translation`: 3, metres) over the whole query picture, at its size and with its K.
    #[wasm_bindgen(js_name = queryOverlay)]
    pub fn query_overlay(&self, rotation: &[f64], translation: &[f64]) -> Result<Vec<u8>, JsValue> {
        let pose = pose_of(rotation, translation)?;
        let culling = crate::render::Culling::Paper;
        Ok(rgba_render(&self.pair.mesh, &self.query.k, &pose, culling))
    }

    /// The object's axes at a mesh pose in the whole query picture ([`axes`]): origin, x, y and z ends
    /// (8 numbers, pixels).
    #[wasm_bindgen(js_name = queryAxes)]
    pub fn query_axes(&self, rotation: &[f64], translation: &[f64]) -> Result<Vec<f64>, JsValue> {
        let pose = pose_of(rotation, translation)?;
        Ok(axes(&self.query.k, &pose, self.pair.mesh.radius()).concat())
    }

    /// RGBA of the query's whole picture: [width, height] from `querySize`.
    #[wasm_bindgen(js_name = queryPicture)]
    pub fn query_picture(&self) -> Vec<u8> {
        self.query
            .rgb
            .pixels()
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect()
    }

    /// Side lengths of the query's whole picture: [width, height].
    #[wasm_bindgen(js_name = querySize)]
    pub fn query_size(&self) -> Vec<u32> {
        vec![self.query.k.width, self.query.k.height]
    }

    /// The mesh from a camera orbiting it: a `size` x `size` view turned by `yaw` and `pitch` degrees
    /// from how the estimate at a mesh pose (`rotation`, `translation`) shows it, with the query camera
    /// of that estimate marked.
    pub fn orbit(
        &self,
        yaw: f64,
        pitch: f64,
        size: u32,
        rotation: &[f64],
        translation: &[f64],
    ) -> Result<OrbitView, JsValue> {
        let at = pose_of(rotation, translation)?;
        if !(16..=1024).contains(&size) {
            return Err(js_error(format!(
                "an orbit view is 16 to 1024 pixels wide, not {size}"
            )));
        }
        let mesh = &self.pair.mesh;
        let (pose, k) = orbit_view(mesh, &at, (yaw, pitch), size);
        // The query camera's centre in mesh coordinates, then in the orbit camera's.
        let camera = pose.apply(-(at.r.transpose() * at.t));
        let seen = k.project(camera);
        let centre = k.project(pose.t);
        Ok(OrbitView {
            // Back faces are drawn too, so the 2.5D mesh's open side shows from behind.
            rgba: rgba_render(mesh, &k, &pose, crate::render::Culling::None),
            marks: vec![seen.x, seen.y, camera.z, centre.x, centre.y],
        })
    }
}
