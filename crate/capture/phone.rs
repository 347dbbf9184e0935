//! Phone RGB-D captures (Record3D `.r3d`, Stray Scanner exports) as frames: any frame of a capture
//! becomes a reference (RGB, depth registered to it, K) or a query (RGB, K), decoded only when asked
//! for, and the phone's own camera poses give the relative rotation of two frames of a static object.

use super::files::Files;
use super::{decode, depth, record3d, stray, CaptureError, DepthMap, Frame, Mask};
use crate::geometry::{Affine2, Intrinsics, Pose};
use glam::{DMat3, DQuat, DVec2, DVec3};
use serde::Serialize;
use std::collections::BTreeMap;

/// Largest picture file read from a capture.
pub(crate) const MAX_PICTURE_BYTES: u64 = 64 << 20;
/// Largest metadata, pose or calibration file.
pub(crate) const MAX_TABLE_BYTES: u64 = 64 << 20;

/// The app that wrote a capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum App {
    /// Record3D's `.r3d` export.
    Record3d,
    /// Stray Scanner's export folder (or a zip of it).
    Stray,
}

impl App {
    /// The app's name as its users know it.
    pub fn name(self) -> &'static str {
        match self {
            App::Record3d => "Record3D",
            App::Stray => "Stray Scanner",
        }
    }
}

/// How the depth of a capture is filtered before it is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DepthOptions {
    /// Depth pixels whose confidence (ARKit: 0 low, 1 medium, 2 high) is below this are dropped.
    pub min_confidence: u8,
}

impl Default for DepthOptions {
    fn default() -> Self {
        Self { min_confidence: 2 }
    }
}

/// What a capture holds, as `refpose capture-info` prints it and the web app shows it.
#[derive(Debug, Clone, Serialize)]
pub struct CaptureInfo {
    /// The app that wrote it.
    pub app: App,
    /// The frame numbers that have depth, ascending.
    pub frames: Vec<u32>,
    /// Size of the RGB images K belongs to.
    pub rgb_size: (u32, u32),
    /// Size of the depth maps where the capture states it (old Record3D exports do not).
    pub depth_size: Option<(u32, u32)>,
    /// fx, fy, cx, cy for `rgb_size`.
    pub k: [f64; 4],
    /// How many frames have a camera pose.
    pub poses: usize,
    /// Whether the capture's RGB frames can be read from it (a Stray export keeps them in a video).
    pub rgb_in_capture: bool,
}

/// The format-specific part of a capture.
pub(crate) enum Layout {
    Record3d(record3d::Layout),
    Stray(stray::Layout),
}

/// A capture opened for reading frames.
pub struct PhoneCapture {
    files: Box<dyn Files>,
    layout: Layout,
    info: CaptureInfo,
    k: Intrinsics,
    /// Camera to world, OpenCV camera axes (x right, y down, z forward), per frame number.
    poses: BTreeMap<u32, Pose>,
    /// Depth filtering.
    pub depth_options: DepthOptions,
}

/// What a format module reads from a capture's tables.
pub(crate) struct Parsed {
    pub(crate) layout: Layout,
    pub(crate) frames: Vec<u32>,
    pub(crate) k: Intrinsics,
    pub(crate) depth_size: Option<(u32, u32)>,
    pub(crate) poses: BTreeMap<u32, Pose>,
    pub(crate) rgb_in_capture: bool,
}

impl PhoneCapture {
    /// Opens the files of a Record3D or Stray Scanner export, reading only its tables.
    pub fn open(mut files: Box<dyn Files>) -> Result<Self, CaptureError> {
        let parsed = if record3d::recognises(files.names()) {
            record3d::parse(files.as_mut())?
        } else if stray::recognises(files.names()) {
            stray::parse(files.as_mut())?
        } else {
            return Err(CaptureError::Invalid(format!(
                "{} is neither a Record3D export (.r3d: metadata and rgbd/N.depth) nor a Stray Scanner \
                 export (camera_matrix.csv, odometry.csv, depth/): export the capture from the app again",
                files.describe()
            )));
        };
        if parsed.frames.is_empty() {
            return Err(CaptureError::Invalid(format!(
                "{} has no frame with depth",
                files.describe()
            )));
        }
        let k = parsed.k;
        let info = CaptureInfo {
            app: match parsed.layout {
                Layout::Record3d(_) => App::Record3d,
                Layout::Stray(_) => App::Stray,
            },
            frames: parsed.frames,
            rgb_size: (k.width, k.height),
            depth_size: parsed.depth_size,
            k: [k.fx, k.fy, k.cx, k.cy],
            poses: parsed.poses.len(),
            rgb_in_capture: parsed.rgb_in_capture,
        };
        Ok(Self {
            files,
            layout: parsed.layout,
            info,
            k,
            poses: parsed.poses,
            depth_options: DepthOptions::default(),
        })
    }

    /// Opens a ZIP archive (`.r3d`, a zipped Stray export) held in memory.
    pub fn open_zip(bytes: Vec<u8>, name: &str) -> Result<Self, CaptureError> {
        Self::open(Box::new(super::files::Archive::open(bytes, name)?))
    }

    /// Opens a capture file or folder on disk.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn open_path(path: &std::path::Path) -> Result<Self, CaptureError> {
        if path.is_dir() {
            return Self::open(Box::new(super::files::Folder::open(path)?));
        }
        let size = std::fs::metadata(path)
            .map_err(|source| CaptureError::Io {
                path: path.display().to_string(),
                source,
            })?
            .len();
        if size > MAX_CAPTURE_BYTES {
            return Err(CaptureError::Invalid(format!(
                "{} is {size} bytes; captures of more than {MAX_CAPTURE_BYTES} bytes are not read whole: \
                 export a shorter capture",
                path.display()
            )));
        }
        Self::open_zip(decode::read_file(path)?, &path.display().to_string())
    }

    /// What the capture holds.
    pub fn info(&self) -> &CaptureInfo {
        &self.info
    }

    /// The capture's name in messages.
    pub fn describe(&self) -> &str {
        self.files.describe()
    }

    fn check_frame(&self, n: u32) -> Result<(), CaptureError> {
        let frames = &self.info.frames;
        if frames.binary_search(&n).is_ok() {
            return Ok(());
        }
        Err(CaptureError::Invalid(format!(
            "{} has no frame {n} with depth: its frames are {}..={} ({} of them)",
            self.describe(),
            frames[0],
            frames[frames.len() - 1],
            frames.len()
        )))
    }

    /// The encoded RGB picture of frame `n` as the capture stores it, or `None` where the capture keeps
    /// its colour in a video (a Stray export without exported frames).
    pub fn rgb_file(&mut self, n: u32) -> Result<Option<Vec<u8>>, CaptureError> {
        self.check_frame(n)?;
        let name = match &self.layout {
            Layout::Record3d(l) => Some(l.rgb_name(n)),
            Layout::Stray(l) => l.rgb_name(n, self.files.names()),
        };
        name.map(|name| self.files.read(&name, MAX_PICTURE_BYTES))
            .transpose()
    }

    /// Frame `n`'s depth in metres at the depth sensor's resolution, 0 where invalid or below the
    /// confidence threshold.
    pub fn depth(&mut self, n: u32) -> Result<DepthMap, CaptureError> {
        self.check_frame(n)?;
        let min_confidence = self.depth_options.min_confidence;
        match &self.layout {
            Layout::Record3d(l) => l.depth(self.files.as_mut(), n, min_confidence),
            Layout::Stray(l) => l.depth(self.files.as_mut(), n, min_confidence),
        }
    }

    /// Frame `n` as a query: its RGB (from the capture, or `rgb`, an encoded picture of that frame the
    /// user exported) and K for it. The mask is empty until one is given or segmented.
    pub fn query(&mut self, n: u32, rgb: Option<&[u8]>) -> Result<Frame, CaptureError> {
        let name = format!("{} frame {n}", self.describe());
        let bytes = match rgb {
            Some(b) => b.to_vec(),
            None => self.rgb_file(n)?.ok_or_else(|| {
                CaptureError::Invalid(format!(
                    "{} keeps its colour in rgb.mp4: export frame {n} as a picture (rgb/{n:06}.jpg beside \
                     depth/, or give it with --ref-rgb / --query-rgb; the web app takes it from the video)",
                    self.describe()
                ))
            })?,
        };
        let rgb = decode::rgb(&bytes, &format!("the RGB of {name}"))?;
        let k = k_for_size(&self.intrinsics(), rgb.dimensions(), &name)?;
        let (w, h) = rgb.dimensions();
        Ok(Frame {
            rgb,
            depth: None,
            k,
            mask: Mask::new(w, h),
            provenance: name,
        })
    }

    /// Frame `n` as a reference: the query's RGB and K with the depth brought to the RGB resolution.
    pub fn reference(&mut self, n: u32, rgb: Option<&[u8]>) -> Result<Frame, CaptureError> {
        let mut frame = self.query(n, rgb)?;
        let map = self.depth(n)?;
        let name = format!("the depth of {}", frame.provenance);
        let size = frame.rgb.dimensions();
        frame.depth = Some(depth::check(
            depth::resampled(map, &name, size)?,
            &name,
            size,
        )?);
        Ok(frame)
    }

    /// The capture's K (for the RGB size it states).
    pub fn intrinsics(&self) -> Intrinsics {
        self.k
    }

    /// The phone's camera pose of frame `n` (camera to world, OpenCV axes), where it has one.
    pub fn pose(&self, n: u32) -> Option<Pose> {
        self.poses.get(&n).copied()
    }

    /// The rotation from the camera of frame `reference` to the camera of frame `query` that the phone's
    /// tracking measured (R_q R_r^T of a static object's model-to-camera rotations), where both have a
    /// pose: for a static object, the answer the estimate should give.
    pub fn relative_rotation(&self, reference: u32, query: u32) -> Option<DMat3> {
        let (r, q) = (self.pose(reference)?, self.pose(query)?);
        Some(q.r.transpose() * r.r)
    }
}

/// Largest capture file read into memory (natively; the browser has its own bound).
#[cfg(not(target_arch = "wasm32"))]
const MAX_CAPTURE_BYTES: u64 = 3 << 30;

/// K for a picture of `size`: the capture's own, or scaled where the picture is a resized copy of the
/// same view (same aspect ratio within 1%).
fn k_for_size(k: &Intrinsics, size: (u32, u32), name: &str) -> Result<Intrinsics, CaptureError> {
    let (w, h) = size;
    if (w, h) == (k.width, k.height) {
        return Ok(*k);
    }
    let (sx, sy) = (w as f64 / k.width as f64, h as f64 / k.height as f64);
    if (sx / sy - 1.0).abs() > 0.01 {
        return Err(CaptureError::Invalid(format!(
            "the RGB of {name} is {w}x{h} but the capture's K is for {}x{}: a picture of another shape \
             (cropped or turned) is not this camera's view; export the frame at its own size",
            k.width, k.height
        )));
    }
    let a = Affine2 {
        scale: DVec2::new(sx, sy),
        offset: DVec2::new(0.5 * sx - 0.5, 0.5 * sy - 0.5),
    };
    Ok(k.warped(&a, w, h))
}

/// A camera-to-world pose from a unit quaternion (x, y, z, w) and a position, refused when not finite
/// or far from unit length; `flip` turns camera axes (ARKit's y up, z backward) into OpenCV's.
pub(crate) fn pose_of(q: [f64; 4], t: [f64; 3], flip: bool, what: &str) -> Result<Pose, String> {
    let [x, y, z, w] = q;
    let quat = DQuat::from_xyzw(x, y, z, w);
    let norm = quat.length();
    if !(norm.is_finite() && (norm - 1.0).abs() < 0.01 && t.iter().all(|v| v.is_finite())) {
        return Err(format!(
            "{what}: the pose {q:?}, {t:?} is not a unit quaternion and a finite position"
        ));
    }
    let axes = if flip {
        DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0))
    } else {
        DMat3::IDENTITY
    };
    Ok(Pose {
        r: DMat3::from_quat(quat.normalize()) * axes,
        t: DVec3::from_array(t),
    })
}

/// The frame numbers of the files `folder`N`ext` (N not necessarily zero-padded), ascending.
pub(crate) fn frame_numbers(names: &[String], folder: &str, ext: &str) -> Vec<u32> {
    let mut frames: Vec<u32> = names
        .iter()
        .filter_map(|n| n.strip_prefix(folder)?.strip_suffix(ext)?.parse().ok())
        .collect();
    frames.sort_unstable();
    frames
}

/// Zeroes `map`'s depth whose confidence is below `min`, where the capture has the confidence file
/// `name`: `decode` turns its bytes (at most `max_bytes`) into one value per depth pixel.
pub(crate) fn apply_confidence(
    files: &mut dyn Files,
    name: &str,
    max_bytes: u64,
    map: &mut DepthMap,
    min: u8,
    decode: impl FnOnce(&[u8], &str) -> Result<Vec<u8>, CaptureError>,
) -> Result<(), CaptureError> {
    if min == 0 || !files.names().iter().any(|n| n == name) {
        return Ok(());
    }
    let what = format!("{}: {name}", files.describe());
    let confidence = decode(&files.read(name, max_bytes)?, &what)?;
    if confidence.len() != map.data.len() {
        return Err(CaptureError::Invalid(format!(
            "{what} holds {} values for a {}x{} depth map; the capture is damaged",
            confidence.len(),
            map.width,
            map.height
        )));
    }
    for (z, &c) in map.data.iter_mut().zip(&confidence) {
        if c < min {
            *z = 0.0;
        }
    }
    Ok(())
}

/// K from a capture's numbers, checked as any user's K is.
pub(crate) fn intrinsics_of(
    k: [f64; 4],
    size: (u32, u32),
    what: &str,
) -> Result<Intrinsics, CaptureError> {
    super::upload::intrinsics(k, size.0, size.1)
        .map_err(|e| CaptureError::Invalid(format!("{what}: {e}")))
}

/// `path#N` as (path, Some(N)); a path without a frame number as (path, None).
pub fn split_frame(spec: &str) -> (&str, Option<u32>) {
    match spec.rsplit_once('#') {
        Some((path, n)) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => {
            (path, n.parse().ok())
        }
        _ => (spec, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_number_is_split_off_a_path() {
        assert_eq!(split_frame("a.r3d#12"), ("a.r3d", Some(12)));
        assert_eq!(split_frame("scan/"), ("scan/", None));
        assert_eq!(split_frame("odd#name.r3d"), ("odd#name.r3d", None));
    }

    #[test]
    fn k_follows_a_resized_picture_and_refuses_another_shape() {
        let k = Intrinsics {
            fx: 1400.0,
            fy: 1400.0,
            cx: 959.5,
            cy: 719.5,
            width: 1920,
            height: 1440,
        };
        let half = k_for_size(&k, (960, 720), "f").expect("same aspect");
        assert!((half.fx - 700.0).abs() < 1e-9 && (half.cx - 479.5).abs() < 1e-9);
        let e = k_for_size(&k, (1440, 1920), "f")
            .expect_err("turned")
            .to_string();
        assert!(e.contains("another shape"), "{e}");
    }

    #[test]
    fn arkit_camera_axes_become_opencv_axes() {
        // The identity ARKit pose looks down world -z with y up: in OpenCV axes the camera's z (forward)
        // is world -z and its y (down) is world -y.
        let p = pose_of([0.0, 0.0, 0.0, 1.0], [0.0; 3], true, "t").expect("unit");
        assert!((p.r * DVec3::Z - DVec3::NEG_Z).length() < 1e-12);
        assert!((p.r * DVec3::Y - DVec3::NEG_Y).length() < 1e-12);
        assert!(pose_of([0.0, 0.0, 0.0, 2.0], [0.0; 3], true, "t").is_err());
        assert!(pose_of([0.0, 0.0, 0.0, 1.0], [f64::NAN, 0.0, 0.0], true, "t").is_err());
    }
}
