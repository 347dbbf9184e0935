//! Product mode's query translation, from what a user has: both masks, the reference's depth and both K.
//! The object's centre is put on the ray through the query mask's centroid, at the distance where the
//! reference's surface would cover the query mask's area. Apparent size goes as f / z, so
//! z_q = z_r * (f_q / f_r) * sqrt(A_r / A_q). Refinement then corrects it with the rotation.

use crate::capture::Frame;
use crate::crop::CropError;
use glam::DVec3;

/// Where the query camera sees the object's centre, given the reference camera's `centre` of the
/// object's visible surface (metres, z > 0).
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
