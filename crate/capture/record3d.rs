//! Record3D's `.r3d` export: a ZIP of `metadata` (JSON: `K` column-major for the `w` x `h` RGB, `poses`
//! per frame as [qx, qy, qz, qw, tx, ty, tz] camera to world in ARKit axes, optional depth size `dw`,
//! `dh`), and per frame N (not zero-padded) `rgbd/N.jpg`, `rgbd/N.depth` (an LZFSE stream of float32
//! metres, NaN where unknown) and `rgbd/N.conf` (an LZFSE stream of uint8 confidence 0/1/2).

use super::files::Files;
use super::phone::{self, intrinsics_of, pose_of, Parsed, MAX_TABLE_BYTES};
use super::{depth, CaptureError, DepthMap};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::io::Read;

/// Largest compressed depth or confidence stream read.
const MAX_PACKED_BYTES: u64 = 64 << 20;
/// Most depth pixels a frame may have (a 4K depth map; phones give 256x192).
const MAX_DEPTH_PIXELS: u64 = 4096 * 3072;

#[derive(Deserialize)]
struct Metadata {
    #[serde(rename = "K")]
    k: [f64; 9],
    w: u32,
    h: u32,
    dw: Option<u32>,
    dh: Option<u32>,
    #[serde(default)]
    poses: Vec<[f64; 7]>,
}

/// Where a Record3D capture's files are and the sizes of its images.
pub(crate) struct Layout {
    /// Folder prefix of the files inside the archive ("" for the app's own export).
    prefix: String,
    /// RGB size (portrait on a phone held upright).
    rgb_size: (u32, u32),
    /// Depth size from the metadata, where the export has it.
    depth_size: Option<(u32, u32)>,
}

/// Whether `names` look like a Record3D export.
pub(crate) fn recognises(names: &[String]) -> bool {
    metadata_prefix(names).is_some()
}

/// The prefix of the `metadata` file that has `rgbd/` files beside it.
fn metadata_prefix(names: &[String]) -> Option<String> {
    names.iter().find_map(|n| {
        let prefix = n.strip_suffix("metadata")?;
        let rgbd = format!("{prefix}rgbd/");
        (prefix.is_empty() || prefix.ends_with('/'))
            .then_some(())
            .filter(|_| names.iter().any(|m| m.starts_with(&rgbd)))
            .map(|_| prefix.to_owned())
    })
}

/// Reads the metadata and lists the frames.
pub(crate) fn parse(files: &mut dyn Files) -> Result<Parsed, CaptureError> {
    let prefix = metadata_prefix(files.names()).unwrap_or_default();
    let what = format!("{}: metadata", files.describe());
    let text = files.read(&format!("{prefix}metadata"), MAX_TABLE_BYTES)?;
    let meta: Metadata = serde_json::from_slice(&text).map_err(|e| CaptureError::Json {
        path: what.clone(),
        what: format!("not Record3D's metadata ({e}); it needs K (9 numbers), w and h"),
    })?;
    // Column-major [fx, 0, 0, 0, fy, 0, cx, cy, 1]; a row-major K (cx, cy at 2 and 5) is read as well.
    let m = meta.k;
    let (cx, cy) = if m[6] == 0.0 && m[7] == 0.0 {
        (m[2], m[5])
    } else {
        (m[6], m[7])
    };
    let k = intrinsics_of([m[0], m[4], cx, cy], (meta.w, meta.h), &what)?;
    let depth_size = match (meta.dw, meta.dh) {
        (Some(w), Some(h)) if w > 0 && h > 0 && u64::from(w) * u64::from(h) <= MAX_DEPTH_PIXELS => {
            Some((w, h))
        }
        (None, None) => None,
        (w, h) => {
            return Err(CaptureError::Invalid(format!(
                "{what}: the depth size dw = {w:?}, dh = {h:?} is not a plausible depth map size"
            )))
        }
    };
    let mut poses = BTreeMap::new();
    for (n, p) in meta.poses.iter().enumerate() {
        let [qx, qy, qz, qw, tx, ty, tz] = *p;
        let pose = pose_of(
            [qx, qy, qz, qw],
            [tx, ty, tz],
            true,
            &format!("{what}, pose {n}"),
        )
        .map_err(CaptureError::Invalid)?;
        poses.insert(n as u32, pose);
    }
    let frames = phone::frame_numbers(files.names(), &format!("{prefix}rgbd/"), ".depth");
    Ok(Parsed {
        layout: phone::Layout::Record3d(Layout {
            prefix,
            rgb_size: (meta.w, meta.h),
            depth_size,
        }),
        frames,
        k,
        depth_size,
        poses,
        rgb_in_capture: true,
    })
}

/// An LZFSE stream expanded to at most `max` bytes.
pub(crate) fn lzfse(packed: &[u8], max: u64, what: &str) -> Result<Vec<u8>, CaptureError> {
    let mut decoder = lzfse_rust::LzfseRingDecoder::default();
    let mut out = Vec::new();
    decoder
        .reader_bytes(packed)
        .take(max + 1)
        .read_to_end(&mut out)
        .map_err(|e| {
            CaptureError::Invalid(format!(
                "{what} is not a valid LZFSE stream ({e}); the capture is damaged, export it again"
            ))
        })?;
    if out.len() as u64 > max {
        return Err(CaptureError::Invalid(format!(
            "{what} expands to more than {max} bytes, more than a depth map of this capture can be"
        )));
    }
    Ok(out)
}

impl Layout {
    pub(crate) fn rgb_name(&self, n: u32) -> String {
        format!("{}rgbd/{n}.jpg", self.prefix)
    }

    /// The depth size: the metadata's, or the one of the RGB's aspect ratio that holds `pixels`.
    fn depth_size(&self, pixels: usize, what: &str) -> Result<(u32, u32), CaptureError> {
        if let Some((w, h)) = self.depth_size {
            if w as usize * h as usize == pixels {
                return Ok((w, h));
            }
            return Err(CaptureError::Invalid(format!(
                "{what} holds {pixels} values but the metadata says {w}x{h}; the capture is damaged"
            )));
        }
        let (w, h) = self.rgb_size;
        let dh = (pixels as f64 * h as f64 / w as f64).sqrt().round() as usize;
        match (dh > 0).then(|| pixels / dh) {
            Some(dw) if dw * dh == pixels && ((dw * h as usize) as f64 / (dh * w as usize) as f64 - 1.0).abs() < 0.01 => {
                Ok((dw as u32, dh as u32))
            }
            _ => Err(CaptureError::Invalid(format!(
                "{what} holds {pixels} values, which is no depth map of the RGB's {w}x{h} shape; the \
                 export has no dw/dh to say otherwise"
            ))),
        }
    }

    /// Frame `n`'s depth at its own resolution, confidence below `min_confidence` dropped.
    pub(crate) fn depth(
        &self,
        files: &mut dyn Files,
        n: u32,
        min_confidence: u8,
    ) -> Result<DepthMap, CaptureError> {
        let name = format!("{}rgbd/{n}.depth", self.prefix);
        let what = format!("{}: {name}", files.describe());
        let packed = files.read(&name, MAX_PACKED_BYTES)?;
        let raw = lzfse(&packed, 4 * MAX_DEPTH_PIXELS, &what)?;
        if raw.len() % 4 != 0 {
            return Err(CaptureError::Invalid(format!(
                "{what} holds {} bytes, not a whole number of float32 values",
                raw.len()
            )));
        }
        let (w, h) = self.depth_size(raw.len() / 4, &what)?;
        // The size was found from the length, so the values fill it.
        let mut map = depth::from_f32_le(&raw, w, h).ok_or_else(|| {
            CaptureError::Invalid(format!("{what}: {} bytes for {w}x{h} depth", raw.len()))
        })?;
        let conf_name = format!("{}rgbd/{n}.conf", self.prefix);
        phone::apply_confidence(
            files,
            &conf_name,
            MAX_PACKED_BYTES,
            &mut map,
            min_confidence,
            |packed, what| lzfse(packed, MAX_DEPTH_PIXELS, what),
        )?;
        Ok(map)
    }
}
