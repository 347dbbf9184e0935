//! Image decoding with limits, so a corrupt, truncated or huge file gives an error instead of a panic or
//! an out-of-memory abort.

use super::{CaptureError, DepthMap, Mask};
use image::{DynamicImage, ImageReader, Limits};
use std::io::Cursor;

/// Largest side accepted for any input image (pixels).
pub const MAX_SIDE: u32 = 8192;
/// Largest decoded allocation accepted (bytes).
const MAX_ALLOC: u64 = 512 << 20;

fn decode(bytes: &[u8], name: &str) -> Result<DynamicImage, CaptureError> {
    let mut reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| CaptureError::Image {
            path: name.into(),
            reason: e.to_string(),
        })?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_ALLOC);
    reader.limits(limits);
    reader.decode().map_err(|e| CaptureError::Image {
        path: name.into(),
        reason: e.to_string(),
    })
}

/// Reads a whole file, naming it in the error.
pub fn read_file(path: &std::path::Path) -> Result<Vec<u8>, CaptureError> {
    std::fs::read(path).map_err(|source| CaptureError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Decodes an 8-bit RGB image (grey or RGBA are converted).
pub fn rgb(bytes: &[u8], name: &str) -> Result<image::RgbImage, CaptureError> {
    Ok(decode(bytes, name)?.to_rgb8())
}

/// Decodes a mask: a pixel is set where its value is > 0.
pub fn mask(bytes: &[u8], name: &str) -> Result<Mask, CaptureError> {
    let img = decode(bytes, name)?.to_luma8();
    Ok(Mask {
        width: img.width(),
        height: img.height(),
        data: img.as_raw().iter().map(|&v| v > 0).collect(),
    })
}

/// Decodes a 16-bit depth PNG whose values times `to_metres` are metres (0 = invalid).
pub fn depth_u16(bytes: &[u8], name: &str, to_metres: f64) -> Result<DepthMap, CaptureError> {
    let img = decode(bytes, name)?;
    let DynamicImage::ImageLuma16(img) = img else {
        return Err(CaptureError::Image {
            path: name.into(),
            reason: format!(
                "depth must be a 16-bit single-channel PNG, this one is {:?}",
                img.color()
            ),
        });
    };
    Ok(DepthMap {
        width: img.width(),
        height: img.height(),
        data: img
            .as_raw()
            .iter()
            .map(|&v| (v as f64 * to_metres) as f32)
            .collect(),
    })
}
