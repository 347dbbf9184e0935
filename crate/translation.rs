//! Product mode's placement, from what a user has: both masks, the reference's depth and both K.
//!
//! The search turns the mesh about one point and puts that point on the query mask's centroid ray, so the
//! point should be the object's centre, not the centroid of its visible surface: after a turn of 50
//! degrees the surface's centroid has moved sideways by a good part of the object's radius, and every
//! candidate would be scored off-centre. The centre is estimated behind the surface as for a sphere whose
//! visible side projects onto the mask: a disc of radius rho (rho^2 = 2 * mean squared distance from
//! the centroid across the ray), seen pixel by pixel, has its mean depth 2 rho / 3 in front of the centre.
//!
//! The distance is where the reference's view would cover the query mask's area. Apparent size goes as
//! f / z, so z_q = z_r * (f_q / f_r) * sqrt(A_r / A_q). Refinement then corrects it with the rotation.

use crate::capture::Frame;
use crate::crop::CropError;
use crate::mesh::Mesh;
use glam::DVec3;

/// The object's centre behind the visible surface of a camera-frame mesh (see the module's note).
pub fn object_centre(mesh: &Mesh) -> DVec3 {
    let c = mesh.centroid();
    let ray = c.normalize_or(DVec3::Z);
    let n = mesh.positions.len().max(1) as f64;
    let across: f64 = mesh
        .positions
        .iter()
        .map(|p| {
            let d = glam::Vec3::from(*p).as_dvec3() - c;
            (d - ray * d.dot(ray)).length_squared()
        })
        .sum::<f64>()
        / n;
    let rho = (2.0 * across).sqrt();
    c + ray * (2.0 * rho / 3.0)
}

/// Where the query camera sees the object's centre, given the reference camera's `centre` of the
/// object (metres, z > 0).
pub fn from_masks(reference: &Frame, centre: DVec3, query: &Frame) -> Result<DVec3, CropError> {
    let empty = |f: &Frame| CropError::EmptyMask(f.provenance.clone());
    let uv = query.mask.centroid().ok_or_else(|| empty(query))?;
    let (a_r, a_q) = (reference.mask.count(), query.mask.count());
    if a_r == 0 {
        return Err(empty(reference));
    }
    let focal = |f: &Frame| (f.k.fx * f.k.fy).sqrt();
    let z = centre.z * focal(query) / focal(reference) * (a_r as f64 / a_q as f64).sqrt();
    Ok(query.k.back_project(uv.x, uv.y, z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::Mask;
    use crate::geometry::Intrinsics;

    fn frame(k: Intrinsics, disc: (f64, f64, f64)) -> Frame {
        let mut mask = Mask::new(k.width, k.height);
        for y in 0..k.height {
            for x in 0..k.width {
                let (dx, dy) = (x as f64 - disc.0, y as f64 - disc.1);
                mask.set(x, y, dx * dx + dy * dy <= disc.2 * disc.2);
            }
        }
        Frame {
            rgb: image::RgbImage::new(k.width, k.height),
            depth: None,
            k,
            mask,
            provenance: "test".into(),
        }
    }

    #[test]
    fn the_centre_of_a_sphere_is_found_behind_its_visible_side() {
        let (centre, rho) = (DVec3::new(0.1, -0.05, 0.8), 0.04);
        let mut positions = Vec::new();
        for i in -40..=40 {
            for j in -40..=40 {
                let (x, y) = (i as f64 / 1000.0, j as f64 / 1000.0);
                if x * x + y * y <= rho * rho {
                    let p = centre + DVec3::new(x, y, -(rho * rho - x * x - y * y).sqrt());
                    positions.push(p.as_vec3().to_array());
                }
            }
        }
        let mesh = Mesh {
            positions,
            attributes: Vec::new(),
            pixels: Vec::new(),
            triangles: Vec::new(),
        };
        let found = object_centre(&mesh);
        // The grid is parallel to the image plane, not across the (slightly oblique) ray: a few mm.
        assert!((found - centre).length() < 0.004, "{found} vs {centre}");
    }

    #[test]
    fn a_disc_seen_from_twice_as_far_is_placed_twice_as_far_on_its_ray() {
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 159.5,
            cy: 119.5,
            width: 320,
            height: 240,
        };
        let reference = frame(k, (159.5, 119.5, 40.0));
        let query = frame(k, (220.0, 90.0, 20.0));
        let t = from_masks(&reference, DVec3::new(0.0, 0.0, 0.5), &query).expect("masks");
        assert!((t.z - 1.0).abs() < 0.02, "{t}");
        let uv = k.project(t);
        assert!(
            (uv.x - 220.0).abs() < 0.5 && (uv.y - 90.0).abs() < 0.5,
            "{uv}"
        );
        let empty = frame(k, (-100.0, -100.0, 1.0));
        assert!(from_masks(&reference, DVec3::Z, &empty)
            .expect_err("empty")
            .to_string()
            .contains("empty"));
    }
}
