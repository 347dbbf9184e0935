//! Stray Scanner's export (a folder, or a zip of it): `camera_matrix.csv` (K of the 1920x1440 RGB, rows
//! "fx, 0, cx"), `odometry.csv` (columns by header name: timestamp, frame, x, y, z, qx, qy, qz, qw; camera
//! to world in OpenCV axes), `depth/%06d.png` (16-bit millimetres, 256x192), `confidence/%06d.png` (8-bit
//! 0/1/2) and `rgb.mp4`. The colour lives in the video: natively the user exports the frames they want
//! as `rgb/%06d.jpg` or `.png`, or gives one file; the browser takes them from the video.

use super::files::Files;
use super::phone::{self, intrinsics_of, pose_of, Parsed, MAX_PICTURE_BYTES, MAX_TABLE_BYTES};
use super::{decode, CaptureError, DepthMap};
use crate::geometry::Pose;
use std::collections::BTreeMap;

/// The RGB size Stray Scanner's K is for.
const RGB_SIZE: (u32, u32) = (1920, 1440);

/// Where a Stray export's files are.
pub(crate) struct Layout {
    /// Folder prefix of the files ("" for the folder itself, "scan/" inside a zip of it).
    prefix: String,
}

/// Whether `names` look like a Stray export.
pub(crate) fn recognises(names: &[String]) -> bool {
    prefix_of(names).is_some()
}

fn prefix_of(names: &[String]) -> Option<String> {
    names.iter().find_map(|n| {
        let prefix = n.strip_suffix("camera_matrix.csv")?;
        (prefix.is_empty() || prefix.ends_with('/')).then(|| prefix.to_owned())
    })
}

fn numbers(line: &str) -> Result<Vec<f64>, std::num::ParseFloatError> {
    line.split(',').map(|v| v.trim().parse::<f64>()).collect()
}

/// K from the three rows of `camera_matrix.csv`.
fn camera_matrix(text: &str, what: &str) -> Result<[f64; 4], CaptureError> {
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(numbers)
        .collect::<Result<_, _>>()
        .map_err(|e| CaptureError::Invalid(format!("{what}: not numbers ({e})")))?;
    match rows.as_slice() {
        [a, b, _] if a.len() == 3 && b.len() == 3 => Ok([a[0], b[1], a[2], b[2]]),
        _ => Err(CaptureError::Invalid(format!(
            "{what}: expected three rows of three numbers (fx, 0, cx / 0, fy, cy / 0, 0, 1)"
        ))),
    }
}

/// Camera poses per frame number from `odometry.csv`, its columns found by their header names.
fn odometry(text: &str, what: &str) -> Result<BTreeMap<u32, Pose>, CaptureError> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<String> = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(|h| h.trim().to_ascii_lowercase())
        .collect();
    let names = ["frame", "x", "y", "z", "qx", "qy", "qz", "qw"];
    let columns: Vec<usize> = names
        .iter()
        .map(|name| header.iter().position(|h| h == name))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            CaptureError::Invalid(format!(
                "{what}: the header {header:?} lacks one of the columns {names:?}"
            ))
        })?;
    let mut poses = BTreeMap::new();
    for (i, line) in lines.enumerate() {
        let bad = |why: String| CaptureError::Invalid(format!("{what}, row {}: {why}", i + 2));
        let values = numbers(line).map_err(|e| bad(format!("not numbers ({e})")))?;
        let v: Vec<f64> = columns
            .iter()
            .map(|&c| values.get(c).copied())
            .collect::<Option<_>>()
            .ok_or_else(|| {
                bad(format!(
                    "{} values for {} columns",
                    values.len(),
                    header.len()
                ))
            })?;
        if !(v[0] >= 0.0 && v[0] <= f64::from(u32::MAX) && v[0].fract() == 0.0) {
            return Err(bad(format!(
                "the frame number {} is not a frame number",
                v[0]
            )));
        }
        let pose =
            pose_of([v[4], v[5], v[6], v[7]], [v[1], v[2], v[3]], false, what).map_err(bad)?;
        poses.insert(v[0] as u32, pose);
    }
    Ok(poses)
}

/// Reads K and the odometry and lists the frames.
pub(crate) fn parse(files: &mut dyn Files) -> Result<Parsed, CaptureError> {
    let prefix = prefix_of(files.names()).unwrap_or_default();
    let read_text = |files: &mut dyn Files, name: &str| -> Result<(String, String), CaptureError> {
        let what = format!("{}: {name}", files.describe());
        let bytes = files.read(&format!("{prefix}{name}"), MAX_TABLE_BYTES)?;
        let text = String::from_utf8(bytes)
            .map_err(|_| CaptureError::Invalid(format!("{what} is not text")))?;
        Ok((text, what))
    };
    let (text, what) = read_text(files, "camera_matrix.csv")?;
    let k = intrinsics_of(camera_matrix(&text, &what)?, RGB_SIZE, &what)?;
    let odometry_name = format!("{prefix}odometry.csv");
    let poses = if files.names().contains(&odometry_name) {
        let (text, what) = read_text(files, "odometry.csv")?;
        odometry(&text, &what)?
    } else {
        BTreeMap::new()
    };
    let frames = phone::frame_numbers(files.names(), &format!("{prefix}depth/"), ".png");
    let layout = Layout { prefix };
    let rgb_in_capture = frames
        .first()
        .is_some_and(|&n| layout.rgb_name(n, files.names()).is_some());
    // The depth size from the first depth map's header (the app writes them all alike).
    let depth_size = match frames.first() {
        Some(&n) => {
            let name = layout.depth_name(n);
            let what = format!("{}: {name}", files.describe());
            Some(decode::upright_size(
                &files.read(&name, MAX_PICTURE_BYTES)?,
                &what,
            )?)
        }
        None => None,
    };
    Ok(Parsed {
        layout: phone::Layout::Stray(layout),
        frames,
        k,
        depth_size,
        poses,
        rgb_in_capture,
    })
}

impl Layout {
    /// The exported picture of frame `n` (`rgb/%06d.jpg` or `.png`), where there is one.
    pub(crate) fn rgb_name(&self, n: u32, names: &[String]) -> Option<String> {
        ["jpg", "jpeg", "png"]
            .iter()
            .map(|ext| format!("{}rgb/{n:06}.{ext}", self.prefix))
            .find(|name| names.contains(name))
    }

    fn depth_name(&self, n: u32) -> String {
        format!("{}depth/{n:06}.png", self.prefix)
    }

    /// Frame `n`'s depth (millimetres to metres), confidence below `min_confidence` dropped.
    pub(crate) fn depth(
        &self,
        files: &mut dyn Files,
        n: u32,
        min_confidence: u8,
    ) -> Result<DepthMap, CaptureError> {
        let name = self.depth_name(n);
        let what = format!("{}: {name}", files.describe());
        let mut map = decode::depth_u16(&files.read(&name, MAX_PICTURE_BYTES)?, &what, 0.001)?;
        let conf_name = format!("{}confidence/{n:06}.png", self.prefix);
        phone::apply_confidence(
            files,
            &conf_name,
            MAX_PICTURE_BYTES,
            &mut map,
            min_confidence,
            |png, what| Ok(decode::grey(png, what)?.into_raw()),
        )?;
        Ok(map)
    }
}
