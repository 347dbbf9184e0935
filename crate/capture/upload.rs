//! Frames from a user's files, as the web app receives them: RGB, a 16-bit depth PNG with its unit, an
//! object mask and the camera's K (fx, fy, cx, cy for the RGB resolution, pixel centres at integers).

use super::{decode, depth, CaptureError, Frame, Mask};
use crate::geometry::Intrinsics;

/// The shortest plausible focal length, in image sides (the longer side).
const MIN_FOCAL: f64 = 0.05;
/// The longest plausible focal length, in image sides.
const MAX_FOCAL: f64 = 100.0;

/// K for an RGB image of `width` x `height`, checked: positive focal lengths, principal point inside.
pub fn intrinsics(k: [f64; 4], width: u32, height: u32) -> Result<Intrinsics, CaptureError> {
    let [fx, fy, cx, cy] = k;
    if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
        return Err(CaptureError::Invalid(format!(
            "focal lengths fx = {fx}, fy = {fy} are not positive: give K in pixels for the RGB image"
        )));
    }
    let (w, h) = (width as f64, height as f64);
    if width == 0 || height == 0 {
        return Err(CaptureError::Invalid(format!(
            "K is for a {width}x{height} image: an image has pixels; give K for the RGB image's size"
        )));
    }
    // A focal length of a twentieth of the image (a 170-degree view) to a hundred images (half a degree)
    // covers every real camera; outside it K is in other units or mistyped.
    let side = w.max(h);
    if !(fx.max(fy) <= MAX_FOCAL * side && fx.min(fy) >= MIN_FOCAL * side) {
        return Err(CaptureError::Invalid(format!(
            "focal lengths fx = {fx}, fy = {fy} are implausible for a {width}x{height} image (expected \
             {:.0}-{:.0} pixels): give K in pixels of the RGB image",
            MIN_FOCAL * side,
            MAX_FOCAL * side
        )));
    }
    if !((0.0..=w).contains(&cx) && (0.0..=h).contains(&cy)) {
        return Err(CaptureError::Invalid(format!(
            "the principal point ({cx}, {cy}) is outside the {width}x{height} RGB image: K must be for the \
             RGB image's resolution (scale it if the image was resized)"
        )));
    }
    Ok(Intrinsics {
        fx,
        fy,
        cx,
        cy,
        width,
        height,
    })
}

/// The query: RGB, its object mask and K.
pub fn query(rgb: &[u8], mask: &[u8], k: [f64; 4], name: &str) -> Result<Frame, CaptureError> {
    let mut frame = query_image(rgb, k, name)?;
    set_mask(&mut frame, mask, name)?;
    Ok(frame)
}

/// The query's RGB and K, checked, before it has a mask: the frame's mask is empty until [`set_mask`]
/// (an uploaded mask) or a segmentation from a box fills it.
pub fn query_image(rgb: &[u8], k: [f64; 4], name: &str) -> Result<Frame, CaptureError> {
    let rgb_img = decode::rgb(rgb, &format!("the {name} RGB image"))?;
    let (w, h) = rgb_img.dimensions();
    Ok(Frame {
        rgb: rgb_img,
        depth: None,
        k: intrinsics(k, w, h)?,
        mask: Mask::new(w, h),
        provenance: format!("the {name}"),
    })
}

/// Decodes an uploaded mask and gives it to `frame` (the frame called `name`), checked to be aligned
/// with the frame's RGB image.
pub fn set_mask(frame: &mut Frame, mask: &[u8], name: &str) -> Result<(), CaptureError> {
    let mask = decode::mask(mask, &format!("the {name} mask"))?;
    let (w, h) = frame.rgb.dimensions();
    if (mask.width, mask.height) != (w, h) {
        return Err(CaptureError::Invalid(format!(
            "the {name} mask is {}x{} but its RGB image is {w}x{h}: masks must be aligned with the RGB image",
            mask.width, mask.height
        )));
    }
    frame.mask = mask;
    Ok(())
}

/// The reference: the query's inputs plus depth, whose raw values times `unit_m` are metres (0 = invalid).
/// Depth of a lower resolution (a phone's depth map) is brought to the RGB resolution through K.
pub fn reference(
    rgb: &[u8],
    depth_png: &[u8],
    unit_m: f64,
    mask: &[u8],
    k: [f64; 4],
) -> Result<Frame, CaptureError> {
    let mut frame = reference_image(rgb, depth_png, unit_m, k)?;
    set_mask(&mut frame, mask, "reference")?;
    Ok(frame)
}

/// The reference's RGB, depth and K, checked, before it has a mask (see [`query_image`]).
pub fn reference_image(
    rgb: &[u8],
    depth_png: &[u8],
    unit_m: f64,
    k: [f64; 4],
) -> Result<Frame, CaptureError> {
    if !(unit_m.is_finite() && unit_m > 0.0) {
        return Err(CaptureError::Invalid(format!(
            "the depth unit {unit_m} is not positive: give metres per raw value (0.001 for millimetres)"
        )));
    }
    let mut frame = query_image(rgb, k, "reference")?;
    let name = "the reference depth";
    let map = decode::depth_u16(depth_png, name, unit_m)?;
    let size = frame.rgb.dimensions();
    frame.depth = Some(depth::check(
        depth::resampled(map, name, size)?,
        name,
        size,
    )?);
    Ok(frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(img: image::DynamicImage) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png)
            .expect("encode");
        out.into_inner()
    }

    #[test]
    fn a_reference_with_quarter_resolution_depth_and_the_errors_a_user_can_make() {
        let rgb = png(image::RgbImage::new(8, 6).into());
        let mut m = image::GrayImage::new(8, 6);
        m.put_pixel(3, 3, image::Luma([255]));
        let mask = png(m.into());
        let depth =
            png(
                image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(4, 3, image::Luma([700]))
                    .into(),
            );
        let k = [10.0, 10.0, 3.5, 2.5];
        let f = reference(&rgb, &depth, 0.001, &mask, k).expect("valid");
        let d = f.depth.expect("depth");
        assert_eq!((d.width, d.height), (8, 6));
        assert!((d.get(7, 5) - 0.7).abs() < 1e-6);
        let err = |r: Result<Frame, CaptureError>| r.expect_err("invalid").to_string();
        assert!(err(reference(&rgb, &depth, 1.0, &mask, k)).contains("depth unit"));
        assert!(err(reference(
            &rgb,
            &depth,
            0.001,
            &mask,
            [10.0, 10.0, 30.0, 2.5]
        ))
        .contains("principal point"));
        assert!(err(reference(&rgb, &depth, 0.0, &mask, k)).contains("not positive"));
        let tiny = [1e-300, 1e-300, 3.5, 2.5];
        assert!(err(reference(&rgb, &depth, 0.001, &mask, tiny)).contains("implausible"));
        assert!(intrinsics(k, 0, 0).is_err());
        assert!(err(reference(&rgb, &rgb, 0.001, &mask, k)).contains("16-bit"));
        let bare = query_image(&rgb, k, "query").expect("valid");
        assert_eq!(
            (bare.mask.width, bare.mask.height, bare.mask.count()),
            (8, 6, 0)
        );
        let small_mask = png(image::GrayImage::new(4, 3).into());
        assert!(err(query(&rgb, &small_mask, k, "query")).contains("aligned"));
        assert!(
            err(query(&rgb[..rgb.len() / 2], &mask, k, "query")).contains("not a readable image")
        );
    }
}
