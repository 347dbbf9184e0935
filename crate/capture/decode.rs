//! Image decoding with limits, so a corrupt, truncated or huge file gives an error instead of a panic or
//! an out-of-memory abort.

use super::{CaptureError, DepthMap, Mask};
use image::metadata::Orientation;
use image::{DynamicImage, ImageDecoder, ImageError, ImageReader, Limits};
use std::io::Cursor;

/// Largest side accepted for any input image (pixels).
pub const MAX_SIDE: u32 = 8192;
/// Largest decoded allocation accepted (bytes).
const MAX_ALLOC: u64 = 512 << 20;

/// A picture format people meet that refpose does not decode, told by its first bytes: what it is and
/// what to do.
fn unsupported_format(bytes: &[u8]) -> Option<(&'static str, &'static str)> {
    const SAVE: &str = "save it as PNG, or a colour picture as JPEG";
    let brand = |brands: &[&[u8; 4]]| {
        bytes.get(4..8) == Some(b"ftyp") && brands.iter().any(|b| bytes.get(8..12) == Some(&b[..]))
    };
    if brand(&[
        b"heic", b"heix", b"hevc", b"hevx", b"heim", b"heis", b"mif1", b"msf1",
    ]) {
        return Some((
            "a HEIC/HEIF picture (an iPhone's own format)",
            "share or export it as JPEG (on an iPhone, Settings > Camera > Formats > Most Compatible takes JPEGs from then on)",
        ));
    }
    if brand(&[b"avif", b"avis"]) {
        return Some(("an AVIF picture", SAVE));
    }
    if bytes.starts_with(b"RIFF") && bytes.get(8..12) == Some(b"WEBP") {
        return Some(("a WebP picture", SAVE));
    }
    if bytes.starts_with(b"GIF8") {
        return Some(("a GIF", SAVE));
    }
    if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        return Some(("a TIFF", SAVE));
    }
    None
}

/// Refuses a file of a format refpose does not decode, naming the format.
fn known_format(bytes: &[u8], name: &str) -> Result<(), CaptureError> {
    match unsupported_format(bytes) {
        Some((what, todo)) => Err(CaptureError::Image {
            path: name.into(),
            reason: format!("it is {what}, which refpose does not decode: {todo}"),
        }),
        None => Ok(()),
    }
}

fn decode(bytes: &[u8], name: &str) -> Result<DynamicImage, CaptureError> {
    known_format(bytes, name)?;
    let bad = |e: ImageError| CaptureError::Image {
        path: name.into(),
        reason: format!("{e}; is the file complete? Save it again as PNG or JPEG"),
    };
    let mut reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(ImageError::IoError(e)))?;
    let mut limits = Limits::default();
    limits.max_alloc = Some(MAX_ALLOC);
    reader.limits(limits.clone());
    let mut decoder = reader.into_decoder().map_err(bad)?;
    let (w, h) = decoder.dimensions();
    if w.max(h) > MAX_SIDE {
        return Err(CaptureError::Image {
            path: name.into(),
            reason: format!(
                "it is {w}x{h} pixels, more than the {MAX_SIDE} a side refpose reads; scale it down (with its K)"
            ),
        });
    }
    // The pixels' buffer, refused before it is allocated when it is too big.
    limits.reserve(decoder.total_bytes()).map_err(bad)?;
    // Phones store pictures in the sensor's axis with an EXIF orientation: frames are upright.
    let orientation = decoder.orientation().map_err(bad)?;
    let mut img = DynamicImage::from_decoder(decoder).map_err(bad)?;
    img.apply_orientation(orientation);
    Ok(img)
}

/// The size of an encoded picture once turned upright by its EXIF orientation, as [`rgb`] would decode
/// it, from its header alone (the pixels are not decoded).
pub fn upright_size(bytes: &[u8], name: &str) -> Result<(u32, u32), CaptureError> {
    known_format(bytes, name)?;
    let bad = |e: ImageError| CaptureError::Image {
        path: name.into(),
        reason: e.to_string(),
    };
    let mut decoder = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(ImageError::IoError(e)))?
        .into_decoder()
        .map_err(bad)?;
    let (w, h) = decoder.dimensions();
    let turned = matches!(
        decoder.orientation().map_err(bad)?,
        Orientation::Rotate90
            | Orientation::Rotate270
            | Orientation::Rotate90FlipH
            | Orientation::Rotate270FlipH
    );
    Ok(if turned { (h, w) } else { (w, h) })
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

/// Decodes an 8-bit single-channel image (colour is converted to grey).
pub fn grey(bytes: &[u8], name: &str) -> Result<image::GrayImage, CaptureError> {
    Ok(decode(bytes, name)?.to_luma8())
}

/// Decodes a mask: a pixel is set where its value is > 0.
pub fn mask(bytes: &[u8], name: &str) -> Result<Mask, CaptureError> {
    let img = grey(bytes, name)?;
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
                "depth must be a 16-bit single-channel PNG, this one is {:?}; save the depth itself, not a picture of it",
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

#[cfg(test)]
mod tests {
    use super::*;
    use image::ImageEncoder;

    /// A 3x2 grey PNG (values 0, 40, ..., 200 row by row) with an EXIF orientation tag.
    fn png_with_orientation(orientation: u8) -> Vec<u8> {
        // Little-endian TIFF header, one IFD entry: tag 0x0112 (Orientation), SHORT, count 1.
        let mut exif =
            b"II\x2a\x00\x08\x00\x00\x00\x01\x00\x12\x01\x03\x00\x01\x00\x00\x00".to_vec();
        exif.extend_from_slice(&[orientation, 0, 0, 0, 0, 0, 0, 0]);
        let mut out = Vec::new();
        let mut enc = image::codecs::png::PngEncoder::new(&mut out);
        enc.set_exif_metadata(exif).expect("exif");
        enc.write_image(
            &[0, 40, 80, 120, 160, 200],
            3,
            2,
            image::ExtendedColorType::L8,
        )
        .expect("encode");
        out
    }

    #[test]
    fn pictures_of_formats_refpose_does_not_decode_are_named() {
        let cases: [(&[u8], &str); 5] = [
            (b"\0\0\0\x18ftypheic\0\0\0\0mif1heic", "HEIC/HEIF"),
            (b"\0\0\0\x1cftypavif\0\0\0\0avifmif1", "AVIF"),
            (b"RIFF\x24\0\0\0WEBPVP8 ", "WebP"),
            (b"GIF89a\x01\0\x01\0", "GIF"),
            (b"MM\0*\0\0\0\x08", "TIFF"),
        ];
        for (bytes, what) in cases {
            for e in [
                rgb(bytes, "photo").expect_err("refused").to_string(),
                upright_size(bytes, "photo")
                    .expect_err("refused")
                    .to_string(),
            ] {
                assert!(
                    e.starts_with("photo is not a readable image: it is ")
                        && e.contains(what)
                        && e.contains("JPEG"),
                    "{e}"
                );
            }
        }
        // A PNG is not taken for any of them.
        assert!(unsupported_format(&png_with_orientation(1)).is_none());
    }

    #[test]
    fn a_picture_taken_sideways_is_decoded_upright() {
        // Orientation 6: the stored pixels must be turned 90 degrees clockwise to be upright.
        let img = decode(&png_with_orientation(6), "sideways.png").expect("decodes");
        assert_eq!((img.width(), img.height()), (2, 3));
        let g = img.to_luma8();
        // The stored bottom-left pixel (120) is the upright top-left one.
        assert_eq!(g.get_pixel(0, 0).0[0], 120);
        assert_eq!(g.get_pixel(1, 0).0[0], 0);
        let plain = decode(&png_with_orientation(1), "plain.png").expect("decodes");
        assert_eq!((plain.width(), plain.height()), (3, 2));
        assert_eq!(
            upright_size(&png_with_orientation(6), "s").expect("header"),
            (2, 3)
        );
        assert_eq!(
            upright_size(&png_with_orientation(1), "p").expect("header"),
            (3, 2)
        );
    }
}
