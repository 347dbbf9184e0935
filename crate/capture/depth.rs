//! Depth maps as the pipeline takes them: registered to the RGB camera, in metres, at plausible distances.

use super::{CaptureError, DepthMap};

/// Depth at another resolution of the same camera brought to `rgb_size` through K: a depth pixel covers
/// the RGB pixels whose centres fall inside it (nearest, never interpolated across depth edges). The
/// aspect ratios must agree (within 1%), or the two images are not the same view.
pub fn resampled(
    map: DepthMap,
    name: &str,
    rgb_size: (u32, u32),
) -> Result<DepthMap, CaptureError> {
    let (w, h) = rgb_size;
    if (map.width, map.height) == rgb_size {
        return Ok(map);
    }
    let aspect = |a: u32, b: u32| a as f64 / b as f64;
    if (aspect(map.width, map.height) / aspect(w, h) - 1.0).abs() > 0.01 {
        return Err(CaptureError::Invalid(format!(
            "{name} is {}x{} but the RGB image is {w}x{h}: the aspect ratios differ, so the depth is not \
             registered to the RGB camera; register it first",
            map.width, map.height
        )));
    }
    let (sx, sy) = (aspect(map.width, w), aspect(map.height, h));
    let mut out = DepthMap::new(w, h);
    for y in 0..h {
        // Pixel centres are integers in both images: x_d + 0.5 = (x + 0.5) * w_d / w.
        let yd = (((y as f64 + 0.5) * sy - 0.5).round() as u32).min(map.height - 1);
        for x in 0..w {
            let xd = (((x as f64 + 0.5) * sx - 0.5).round() as u32).min(map.width - 1);
            out.set(x, y, map.get(xd, yd));
        }
    }
    Ok(out)
}

/// Depth from `width` x `height` float32 little-endian metres, row-major (NaN, infinities and values
/// <= 0 become 0, invalid); `None` when `raw` does not hold exactly that many values.
pub fn from_f32_le(raw: &[u8], width: u32, height: u32) -> Option<DepthMap> {
    if raw.len() != 4 * width as usize * height as usize {
        return None;
    }
    let data = raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .map(|z| if z.is_finite() && z > 0.0 { z } else { 0.0 })
        .collect();
    Some(DepthMap {
        width,
        height,
        data,
    })
}

/// Rejects depth whose size does not match the RGB image or whose values are implausible in metres.
pub fn check(map: DepthMap, name: &str, rgb_size: (u32, u32)) -> Result<DepthMap, CaptureError> {
    if (map.width, map.height) != rgb_size {
        return Err(CaptureError::Invalid(format!(
            "{name} is {}x{} but the RGB image is {}x{}: register depth to the RGB camera first",
            map.width, map.height, rgb_size.0, rgb_size.1
        )));
    }
    let mut valid: Vec<f32> = map.data.iter().copied().filter(|&z| z > 0.0).collect();
    if valid.is_empty() {
        return Err(CaptureError::Invalid(format!(
            "{name} has no valid depth (all zeros)"
        )));
    }
    let mid = valid.len() / 2;
    let median = *valid.select_nth_unstable_by(mid, f32::total_cmp).1;
    if !(0.05..=50.0).contains(&median) {
        return Err(CaptureError::Invalid(format!(
            "{name}: the median depth is {median} m, which is not a plausible distance; check the depth \
             unit (raw value x unit = metres: 0.001 for millimetres; BOP's depth_scale is in millimetres)"
        )));
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_resolution_depth_is_spread_over_the_rgb_pixels_it_covers() {
        let mut d = DepthMap::new(2, 2);
        d.data = vec![1.0, 2.0, 3.0, 4.0];
        let up = resampled(d.clone(), "d", (4, 4)).expect("same aspect");
        assert_eq!(up.get(0, 0), 1.0);
        assert_eq!(up.get(1, 1), 1.0);
        assert_eq!(up.get(2, 1), 2.0);
        assert_eq!(up.get(3, 3), 4.0);
        let e = resampled(d, "d", (4, 3)).expect_err("aspect").to_string();
        assert!(e.contains("aspect ratios differ"), "{e}");
    }

    #[test]
    fn millimetres_read_as_metres_are_named() {
        let mut d = DepthMap::new(2, 1);
        d.data = vec![800.0, 810.0];
        let e = check(d, "depth.png", (2, 1))
            .expect_err("units")
            .to_string();
        assert!(e.contains("depth unit"), "{e}");
    }
}
