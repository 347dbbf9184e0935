//! An approximate K from a photo's EXIF focal length, for a query taken with a phone or camera whose
//! calibration the user does not have: the 35 mm equivalent focal length (defined on the frame's
//! diagonal), or the focal length in mm with the focal plane's resolution. The principal point is taken
//! at the image centre, so the result is labelled approximate wherever it is used.

use exif::{In, Tag, Value};
use serde::Serialize;

/// The diagonal of a 36 x 24 mm frame, which the 35 mm equivalent focal length refers to.
const FULL_FRAME_DIAGONAL_MM: f64 = 43.266_615;

/// K guessed from EXIF and how.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApproximateK {
    /// fx, fy, cx, cy in pixels of the upright image.
    pub k: [f64; 4],
    /// What it came from, for the result's label.
    pub how: String,
}

fn rational(v: &Value) -> Option<f64> {
    match v {
        Value::Rational(r) => r.first().map(|r| r.to_f64()),
        _ => v.get_uint(0).map(f64::from),
    }
    .filter(|f| f.is_finite() && *f > 0.0)
}

/// The approximate K of an encoded picture whose upright size is `width` x `height`, or `None` when
/// its EXIF has no usable focal length.
pub fn approximate_k(bytes: &[u8], width: u32, height: u32) -> Option<ApproximateK> {
    let exif = exif::Reader::new()
        .read_from_container(&mut std::io::Cursor::new(bytes))
        .ok()?;
    let field = |tag| exif.get_field(tag, In::PRIMARY).map(|f| &f.value);
    let (w, h) = (f64::from(width), f64::from(height));
    let centred = |f: f64| [f, f, (w - 1.0) / 2.0, (h - 1.0) / 2.0];
    let plausible = |f: f64| f.is_finite() && f > 0.05 * w.max(h) && f < 20.0 * w.max(h);
    if let Some(f35) = field(Tag::FocalLengthIn35mmFilm).and_then(rational) {
        let f = f35 * w.hypot(h) / FULL_FRAME_DIAGONAL_MM;
        if plausible(f) {
            return Some(ApproximateK {
                k: centred(f),
                how: format!("approximate K: EXIF 35 mm equivalent focal length {f35} mm"),
            });
        }
    }
    let f_mm = field(Tag::FocalLength).and_then(rational)?;
    let per_unit = field(Tag::FocalPlaneXResolution).and_then(rational)?;
    let unit_mm = match field(Tag::FocalPlaneResolutionUnit).and_then(|v| v.get_uint(0)) {
        None | Some(2) => 25.4,
        Some(3) => 10.0,
        Some(4) => 1.0,
        Some(5) => 0.001,
        Some(_) => return None,
    };
    // The resolution is in pixels of the image as the camera wrote it; a smaller copy scales it.
    let written = [Tag::PixelXDimension, Tag::PixelYDimension]
        .map(|t| field(t).and_then(|v| v.get_uint(0)).map(f64::from));
    let scale = match written {
        [Some(a), Some(b)] if a > 0.0 && b > 0.0 => w.max(h) / a.max(b),
        _ => 1.0,
    };
    let f = f_mm * per_unit / unit_mm * scale;
    plausible(f).then(|| ApproximateK {
        k: centred(f),
        how: format!(
            "approximate K: EXIF focal length {f_mm} mm at {:.0} pixels per mm",
            per_unit / unit_mm
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A TIFF-structured EXIF block (little-endian) with an EXIF sub-IFD holding `entries`: (tag, type,
    /// value) with type 3 SHORT or 5 RATIONAL (numerator; denominator 1).
    fn exif_block(entries: &[(u16, u16, u32)]) -> Vec<u8> {
        let mut b = b"II\x2a\x00\x08\x00\x00\x00".to_vec();
        // IFD0: one entry, the pointer to the EXIF IFD at offset 26.
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&0x8769u16.to_le_bytes());
        b.extend_from_slice(&4u16.to_le_bytes());
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&26u32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        let data_at = 26 + 2 + 12 * entries.len() as u32 + 4;
        let mut data = Vec::new();
        b.extend_from_slice(&(entries.len() as u16).to_le_bytes());
        for &(tag, ty, value) in entries {
            b.extend_from_slice(&tag.to_le_bytes());
            b.extend_from_slice(&ty.to_le_bytes());
            b.extend_from_slice(&1u32.to_le_bytes());
            if ty == 5 {
                b.extend_from_slice(&(data_at + data.len() as u32).to_le_bytes());
                data.extend_from_slice(&value.to_le_bytes());
                data.extend_from_slice(&1u32.to_le_bytes());
            } else {
                b.extend_from_slice(&(value as u16).to_le_bytes());
                b.extend_from_slice(&[0, 0]);
            }
        }
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&data);
        b
    }

    fn jpeg_with(exif: Vec<u8>) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new(&mut out);
        image::ImageEncoder::set_exif_metadata(&mut enc, exif).expect("exif");
        image::ImageEncoder::write_image(
            enc,
            &[128; 4 * 3 * 3],
            4,
            3,
            image::ExtendedColorType::Rgb8,
        )
        .expect("encode");
        out
    }

    #[test]
    fn the_35mm_equivalent_gives_fx_on_the_diagonal() {
        let jpeg = jpeg_with(exif_block(&[(0xa405, 3, 26)]));
        let k = approximate_k(&jpeg, 4032, 3024).expect("has a focal length");
        // 26 mm equivalent on a 4032x3024 image: 26 / 43.27 of its 5040 px diagonal, 3028 px.
        assert!((k.k[0] - 3028.6).abs() < 1.0, "{:?}", k.k);
        assert_eq!(k.k[2], 2015.5);
        assert!(k.how.contains("35 mm"), "{}", k.how);
    }

    #[test]
    fn the_focal_length_with_the_focal_plane_resolution() {
        // 4 mm at 1000 pixels per cm (unit 3), the image written at 4000x3000 and given at 2000x1500.
        let exif = exif_block(&[
            (0x920a, 5, 4),
            (0xa002, 3, 4000),
            (0xa003, 3, 3000),
            (0xa20e, 5, 1000),
            (0xa210, 3, 3),
        ]);
        let k = approximate_k(&jpeg_with(exif), 2000, 1500).expect("has a focal length");
        assert!((k.k[0] - 200.0).abs() < 1e-9, "{:?}", k.k);
        assert!(approximate_k(&jpeg_with(exif_block(&[(0x920a, 5, 4)])), 20, 15).is_none());
        assert!(approximate_k(b"not a picture", 20, 15).is_none());
    }
}
