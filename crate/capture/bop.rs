//! BOP scenes: `scene_camera.json` (cam_K, depth_scale), `scene_gt.json` (cam_R_m2c row-major, cam_t_m2c mm),
//! `rgb/`, `depth/` or `depth_render/`, `mask_visib/IMID_GTID.png`.

use super::{decode, CaptureError, Frame};
use crate::geometry::{Intrinsics, Pose};
use glam::DVec3;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Which depth folder of a scene to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthDir {
    /// `depth/`: the sensor's depth.
    #[default]
    Depth,
    /// `depth_render/`: depth rendered from the object models at the GT poses ("rendered depth").
    DepthRender,
}

impl DepthDir {
    fn folder(self) -> &'static str {
        match self {
            DepthDir::Depth => "depth",
            DepthDir::DepthRender => "depth_render",
        }
    }
}

impl std::str::FromStr for DepthDir {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "depth" => Ok(Self::Depth),
            "depth_render" => Ok(Self::DepthRender),
            _ => Err(format!(
                "unknown depth folder {s:?}: use depth or depth_render"
            )),
        }
    }
}

/// One object instance in one image, with its ground truth.
#[derive(Debug, Clone)]
pub struct BopFrame {
    /// The decoded frame (mask = `mask_visib` of the instance).
    pub frame: Frame,
    /// Ground-truth model-to-camera pose (metres).
    pub gt: Pose,
    /// Index of the instance in the image's `scene_gt` list.
    pub gt_index: usize,
}

/// A BOP scene folder with its parsed JSON.
#[derive(Debug)]
pub struct BopScene {
    dir: PathBuf,
    camera: serde_json::Map<String, Value>,
    gt: serde_json::Map<String, Value>,
    /// `scene_gt_info.json`, read when a box is first asked for.
    gt_info: std::sync::OnceLock<serde_json::Map<String, Value>>,
}

fn read_json(path: &Path) -> Result<serde_json::Map<String, Value>, CaptureError> {
    let bytes = decode::read_file(path)?;
    match serde_json::from_slice(&bytes) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(_) => Err(json_err(path, "expected a JSON object keyed by image id")),
        Err(e) => Err(json_err(path, &format!("not valid JSON: {e}"))),
    }
}

fn json_err(path: &Path, what: &str) -> CaptureError {
    CaptureError::Json {
        path: path.display().to_string(),
        what: what.into(),
    }
}

fn numbers<const N: usize>(
    v: Option<&Value>,
    path: &Path,
    field: &str,
) -> Result<[f64; N], CaptureError> {
    let arr = v
        .and_then(Value::as_array)
        .ok_or_else(|| json_err(path, &format!("field {field} is missing or not an array")))?;
    if arr.len() != N {
        return Err(json_err(
            path,
            &format!("field {field} has {} numbers, expected {N}", arr.len()),
        ));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x
            .as_f64()
            .ok_or_else(|| json_err(path, &format!("field {field} holds a non-number: {x}")))?;
    }
    Ok(out)
}

impl BopScene {
    /// Opens `root/test/NNNNNN` (or `root` itself if it already is a scene folder).
    pub fn open(root: &Path, scene: u32) -> Result<Self, CaptureError> {
        let dir = [root.join("test").join(format!("{scene:06}")), root.to_path_buf()]
            .into_iter()
            .find(|d| d.join("scene_gt.json").is_file())
            .ok_or_else(|| {
                CaptureError::Invalid(format!(
                    "{} is not a BOP dataset with scene {scene}: expected {}/test/{scene:06}/scene_gt.json",
                    root.display(),
                    root.display()
                ))
            })?;
        let camera = read_json(&dir.join("scene_camera.json"))?;
        let gt = read_json(&dir.join("scene_gt.json"))?;
        Ok(Self {
            dir,
            camera,
            gt,
            gt_info: std::sync::OnceLock::new(),
        })
    }

    /// The scene folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Image ids that have ground truth, sorted.
    pub fn image_ids(&self) -> Vec<u32> {
        let mut ids: Vec<u32> = self.gt.keys().filter_map(|k| k.parse().ok()).collect();
        ids.sort_unstable();
        ids
    }

    fn entry<'a>(
        map: &'a serde_json::Map<String, Value>,
        path: &Path,
        imid: u32,
    ) -> Result<&'a Value, CaptureError> {
        map.get(&imid.to_string())
            .ok_or_else(|| json_err(path, &format!("no entry for image {imid}")))
    }

    /// Intrinsics of image `imid` and its depth scale (raw depth * scale = millimetres).
    pub fn camera(
        &self,
        imid: u32,
        width: u32,
        height: u32,
    ) -> Result<(Intrinsics, f64), CaptureError> {
        let path = self.dir.join("scene_camera.json");
        let e = Self::entry(&self.camera, &path, imid)?;
        let k: [f64; 9] = numbers(e.get("cam_K"), &path, &format!("{imid}.cam_K"))?;
        if k[0] <= 0.0 || k[4] <= 0.0 {
            return Err(json_err(
                &path,
                &format!("{imid}.cam_K has a non-positive focal length"),
            ));
        }
        let scale = match e.get("depth_scale") {
            None => 1.0,
            Some(v) => v.as_f64().filter(|s| *s > 0.0).ok_or_else(|| {
                json_err(
                    &path,
                    &format!("{imid}.depth_scale must be a positive number"),
                )
            })?,
        };
        let k = Intrinsics {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            width,
            height,
        };
        Ok((k, scale))
    }

    /// The ground-truth pose of the (first) instance of `obj` in image `imid`, and its index.
    pub fn instance(&self, imid: u32, obj: u32) -> Result<(usize, Pose), CaptureError> {
        let path = self.dir.join("scene_gt.json");
        let list = Self::entry(&self.gt, &path, imid)?
            .as_array()
            .ok_or_else(|| json_err(&path, &format!("entry {imid} is not a list of instances")))?;
        let (i, e) = list
            .iter()
            .enumerate()
            .find(|(_, e)| e.get("obj_id").and_then(Value::as_u64) == Some(obj as u64))
            .ok_or_else(|| {
                let present: Vec<u64> = list
                    .iter()
                    .filter_map(|e| e.get("obj_id")?.as_u64())
                    .collect();
                CaptureError::Invalid(format!(
                    "object {obj} is not in image {imid} (objects there: {present:?})"
                ))
            })?;
        let r: [f64; 9] = numbers(e.get("cam_R_m2c"), &path, &format!("{imid}[{i}].cam_R_m2c"))?;
        let t: [f64; 3] = numbers(e.get("cam_t_m2c"), &path, &format!("{imid}[{i}].cam_t_m2c"))?;
        Ok((i, Pose::from_row_major(r, DVec3::from(t) / 1000.0)))
    }

    /// The box of the visible part of object `obj` in image `imid` (`bbox_visib` of `scene_gt_info.json`,
    /// x, y, w, h in pixels): what a user would drag around the object.
    pub fn visible_box(&self, imid: u32, obj: u32) -> Result<[f64; 4], CaptureError> {
        let (i, _) = self.instance(imid, obj)?;
        let path = self.dir.join("scene_gt_info.json");
        let info = match self.gt_info.get() {
            Some(m) => m,
            None => {
                let m = read_json(&path)?;
                self.gt_info.get_or_init(|| m)
            }
        };
        let e = Self::entry(info, &path, imid)?
            .as_array()
            .and_then(|list| list.get(i))
            .ok_or_else(|| json_err(&path, &format!("entry {imid} has no instance {i}")))?;
        numbers(
            e.get("bbox_visib"),
            &path,
            &format!("{imid}[{i}].bbox_visib"),
        )
    }

    /// Loads image `imid` for object `obj`: RGB, K, visible mask, GT pose and, if `depth` is given, depth in metres.
    pub fn frame(
        &self,
        imid: u32,
        obj: u32,
        depth: Option<DepthDir>,
    ) -> Result<BopFrame, CaptureError> {
        let (gt_index, gt) = self.instance(imid, obj)?;
        let rgb_path = self.dir.join("rgb").join(format!("{imid:06}.png"));
        let rgb = decode::rgb(
            &decode::read_file(&rgb_path)?,
            &rgb_path.display().to_string(),
        )?;
        let (k, depth_scale) = self.camera(imid, rgb.width(), rgb.height())?;
        let mask_path = self
            .dir
            .join("mask_visib")
            .join(format!("{imid:06}_{gt_index:06}.png"));
        let mask = decode::mask(
            &decode::read_file(&mask_path)?,
            &mask_path.display().to_string(),
        )?;
        if (mask.width, mask.height) != rgb.dimensions() {
            return Err(CaptureError::Invalid(format!(
                "{} is {}x{} but the RGB image is {}x{}: masks must be aligned with the RGB image",
                mask_path.display(),
                mask.width,
                mask.height,
                rgb.width(),
                rgb.height()
            )));
        }
        let depth = match depth {
            None => None,
            Some(d) => {
                let p = self.dir.join(d.folder()).join(format!("{imid:06}.png"));
                if !p.is_file() {
                    return Err(CaptureError::Invalid(format!(
                        "{} does not exist: image {imid} has no depth in {}/ (LM-O has sensor depth for few \
                         frames; --depth-dir depth_render uses depth rendered from the models)",
                        p.display(),
                        d.folder()
                    )));
                }
                let map = decode::depth_u16(
                    &decode::read_file(&p)?,
                    &p.display().to_string(),
                    depth_scale / 1000.0,
                )?;
                Some(super::depth::check(
                    map,
                    &p.display().to_string(),
                    rgb.dimensions(),
                )?)
            }
        };
        Ok(BopFrame {
            frame: Frame {
                rgb,
                depth,
                k,
                mask,
                provenance: format!("{} image {imid} object {obj}", self.dir.display()),
            },
            gt,
            gt_index,
        })
    }
}
