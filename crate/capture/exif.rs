//! An approximate K from a photo's EXIF focal length, for a query taken with a phone or camera whose
//! calibration the user does not have: the 35 mm equivalent focal length (defined on the frame's
//! diagonal), or the focal length in mm with the focal plane's resolution. The principal point is taken
//! at the image centre, so the result is labelled approximate wherever it is used.

use serde::Serialize;

/// The diagonal of a 36 x 24 mm frame, which the 35 mm equivalent focal length refers to.
const FULL_FRAME_DIAGONAL_MM: f64 = 43.266_615;

/// The EXIF tags read here (TIFF/EXIF 2.3 numbers).
mod tag {
    pub(super) const EXIF_IFD: u16 = 0x8769;
    pub(super) const FOCAL_LENGTH: u16 = 0x920a;
    pub(super) const PIXEL_X_DIMENSION: u16 = 0xa002;
    pub(super) const PIXEL_Y_DIMENSION: u16 = 0xa003;
    pub(super) const FOCAL_PLANE_X_RESOLUTION: u16 = 0xa20e;
    pub(super) const FOCAL_PLANE_RESOLUTION_UNIT: u16 = 0xa210;
    pub(super) const FOCAL_LENGTH_IN_35MM_FILM: u16 = 0xa405;
}

/// K guessed from EXIF and how.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApproximateK {
    /// fx, fy, cx, cy in pixels of the upright image.
    pub k: [f64; 4],
    /// What it came from, for the result's label.
    pub how: String,
}

/// The EXIF block (a TIFF structure) of a JPEG's APP1 segment or a PNG's eXIf chunk.
fn exif_block(bytes: &[u8]) -> Option<&[u8]> {
    let be16 = |at: usize| Some(u16::from_be_bytes(bytes.get(at..at + 2)?.try_into().ok()?));
    let be32 = |at: usize| Some(u32::from_be_bytes(bytes.get(at..at + 4)?.try_into().ok()?));
    if bytes.starts_with(&[0xff, 0xd8]) {
        let mut at = 2;
        // Segments until the scan starts: a marker (0xff, kind) and, for all but the standalone
        // kinds, a big-endian length that counts itself.
        while let (Some(&0xff), Some(&kind)) = (bytes.get(at), bytes.get(at + 1)) {
            if kind == 0xda || kind == 0xd9 {
                return None;
            }
            if kind == 0x01 || (0xd0..=0xd7).contains(&kind) || kind == 0xff {
                at += if kind == 0xff { 1 } else { 2 };
                continue;
            }
            let len = usize::from(be16(at + 2)?);
            let payload = bytes.get(at + 4..(at + 2).checked_add(len)?)?;
            if kind == 0xe1 && payload.starts_with(b"Exif\0\0") {
                return Some(&payload[6..]);
            }
            at += 2 + len;
        }
        return None;
    }
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        let mut at = 8;
        while let Some(len) = be32(at) {
            let data_at = at + 8;
            let data = bytes.get(data_at..data_at.checked_add(len as usize)?)?;
            match bytes.get(at + 4..at + 8)? {
                b"eXIf" => return Some(data),
                b"IEND" | b"IDAT" => return None,
                _ => at = data_at + len as usize + 4,
            }
        }
    }
    None
}

/// A TIFF structure's fields: the first value of a tag in IFD0 or the EXIF IFD it points to.
struct Tiff<'a> {
    bytes: &'a [u8],
    little_endian: bool,
}

impl<'a> Tiff<'a> {
    fn new(bytes: &'a [u8]) -> Option<Self> {
        let little_endian = match bytes.get(..4)? {
            b"II\x2a\x00" => true,
            b"MM\x00\x2a" => false,
            _ => return None,
        };
        Some(Self {
            bytes,
            little_endian,
        })
    }

    fn u16_at(&self, at: usize) -> Option<u16> {
        let b: [u8; 2] = self.bytes.get(at..at.checked_add(2)?)?.try_into().ok()?;
        Some(if self.little_endian {
            u16::from_le_bytes(b)
        } else {
            u16::from_be_bytes(b)
        })
    }

    fn u32_at(&self, at: usize) -> Option<u32> {
        let b: [u8; 4] = self.bytes.get(at..at.checked_add(4)?)?.try_into().ok()?;
        Some(if self.little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    /// The first value of `tag` in the IFD at `ifd`: BYTE, SHORT, LONG or RATIONAL (a zero
    /// denominator gives none).
    fn in_ifd(&self, ifd: usize, tag: u16) -> Option<f64> {
        let count = usize::from(self.u16_at(ifd)?);
        let entry = (0..count)
            .map_while(|i| ifd.checked_add(2 + 12 * i))
            .find(|&e| self.u16_at(e) == Some(tag))?;
        let (kind, field) = (self.u16_at(entry.checked_add(2)?)?, entry.checked_add(8)?);
        match kind {
            1 => self.bytes.get(field).map(|&b| f64::from(b)),
            3 => self.u16_at(field).map(f64::from),
            4 => self.u32_at(field).map(f64::from),
            5 => {
                let at = self.u32_at(field)? as usize;
                let (n, d) = (self.u32_at(at)?, self.u32_at(at.checked_add(4)?)?);
                (d != 0).then(|| f64::from(n) / f64::from(d))
            }
            _ => None,
        }
    }

    /// The first value of `tag` in IFD0 or else in the EXIF IFD.
    fn field(&self, tag: u16) -> Option<f64> {
        let ifd0 = self.u32_at(4)? as usize;
        self.in_ifd(ifd0, tag).or_else(|| {
            let exif = self.in_ifd(ifd0, tag::EXIF_IFD)? as usize;
            self.in_ifd(exif, tag)
        })
    }
}

/// The approximate K of an encoded picture whose upright size is `width` x `height`, or `None` when
/// its EXIF has no usable focal length.
pub fn approximate_k(bytes: &[u8], width: u32, height: u32) -> Option<ApproximateK> {
    let exif = Tiff::new(exif_block(bytes)?)?;
    let positive = |tag| exif.field(tag).filter(|f| f.is_finite() && *f > 0.0);
    let (w, h) = (f64::from(width), f64::from(height));
    let centred = |f: f64| [f, f, (w - 1.0) / 2.0, (h - 1.0) / 2.0];
    let plausible = |f: f64| f.is_finite() && f > 0.05 * w.max(h) && f < 20.0 * w.max(h);
    if let Some(f35) = positive(tag::FOCAL_LENGTH_IN_35MM_FILM) {
        let f = f35 * w.hypot(h) / FULL_FRAME_DIAGONAL_MM;
        if plausible(f) {
            return Some(ApproximateK {
                k: centred(f),
                how: format!("approximate K: EXIF 35 mm equivalent focal length {f35} mm"),
            });
        }
    }
    let f_mm = positive(tag::FOCAL_LENGTH)?;
    let per_unit = positive(tag::FOCAL_PLANE_X_RESOLUTION)?;
    // The unit is a SHORT: 2 inch, 3 cm, 4 mm, 5 um.
    let unit_mm = match exif
        .field(tag::FOCAL_PLANE_RESOLUTION_UNIT)
        .map(|u| u as u32)
    {
        None | Some(2) => 25.4,
        Some(3) => 10.0,
        Some(4) => 1.0,
        Some(5) => 0.001,
        Some(_) => return None,
    };
    // The resolution is in pixels of the image as the camera wrote it; a smaller copy scales it.
    let written = [tag::PIXEL_X_DIMENSION, tag::PIXEL_Y_DIMENSION].map(&positive);
    let scale = match written {
        [Some(a), Some(b)] => w.max(h) / a.max(b),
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

    /// A grey 4 x 3 picture written by `encoder` with `exif`.
    fn encoded_with(mut encoder: impl image::ImageEncoder, exif: Vec<u8>) {
        encoder.set_exif_metadata(exif).expect("exif");
        encoder
            .write_image(&[128; 4 * 3 * 3], 4, 3, image::ExtendedColorType::Rgb8)
            .expect("encode");
    }

    fn jpeg_with(exif: Vec<u8>) -> Vec<u8> {
        let mut out = Vec::new();
        encoded_with(image::codecs::jpeg::JpegEncoder::new(&mut out), exif);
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

    #[test]
    fn a_png_exif_chunk_and_a_big_endian_block_are_read() {
        // The 35 mm test's block, big-endian: IFD0 at 8 with the pointer to the EXIF IFD at 26, which
        // holds FocalLengthIn35mmFilm, SHORT 26.
        let mut be = b"MM\x00\x2a\x00\x00\x00\x08".to_vec();
        be.extend([0, 1, 0x87, 0x69, 0, 4, 0, 0, 0, 1, 0, 0, 0, 26, 0, 0, 0, 0]);
        be.extend([0, 1, 0xa4, 0x05, 0, 3, 0, 0, 0, 1, 0, 26, 0, 0, 0, 0, 0, 0]);
        let mut png = Vec::new();
        encoded_with(image::codecs::png::PngEncoder::new(&mut png), be);
        let k = approximate_k(&png, 4032, 3024).expect("has a focal length");
        assert!((k.k[0] - 3028.6).abs() < 1.0, "{:?}", k.k);
    }
}
