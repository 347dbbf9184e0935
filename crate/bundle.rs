//! Reproduction bundles: one ZIP holding a run's inputs as the estimate used them (both frames decoded:
//! RGB, the reference's depth in metres, the masks, K), how the pair was placed, the mesh options, the
//! configuration, the backend, the refpose version and the result. Rerunning it needs nothing else, and
//! a result that does not come out again (an edited result, a changed input) is reported as such.

use crate::capture::files::{Archive, Files};
use crate::capture::{decode, depth, CaptureError, Frame};
use crate::features::ExtractorOptions;
use crate::geometry::rotation::rows;
use crate::geometry::{geodesic_deg, Intrinsics, Pose};
use crate::mesh::MeshOptions;
use crate::pack::{self, PngColour, ZipEntry};
use crate::protocol::{Pair, Placement};
use crate::solve::estimate::Estimate;
use crate::solve::SearchConfig;
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// The bundle format this build writes and reads.
pub const FORMAT: u32 = 1;
/// The manifest's name inside the ZIP.
const MANIFEST: &str = "refpose-bundle.json";
/// Largest manifest read (a configuration and a result are a few kB).
const MAX_MANIFEST_BYTES: u64 = 1 << 20;
/// Largest picture or depth entry read.
const MAX_ENTRY_BYTES: u64 = 256 << 20;

/// Another backend's rotation may differ from the recorded one by this much (degrees) and still count
/// as reproduced (the same backend must give the identical rotation).
pub const CROSS_BACKEND_DEG: f64 = 1.0;
/// ... and its loss by this fraction of the recorded loss.
pub const CROSS_BACKEND_LOSS: f64 = 0.02;

/// A backend as bundles and links record it: its name and the machine code that ran it. The CPU twins
/// and the feature extractor's kernels round differently on wasm32 and on x86_64 with and without FMA
/// (the tab's CPU twins against the native ones: 0.006 degrees apart on the sample), so "the same
/// backend", which must give the identical result, is the same name on the same kind of machine.
pub fn backend_id(name: &str) -> String {
    format!("{name} on {}", machine())
}

/// The architecture and the CPU features its kernels are chosen by.
fn machine() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let features = [
            ("avx2", std::arch::is_x86_feature_detected!("avx2")),
            ("fma", std::arch::is_x86_feature_detected!("fma")),
            ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
        ];
        let on: Vec<&str> = features.iter().filter(|f| f.1).map(|f| f.0).collect();
        format!(
            "x86_64 ({})",
            if on.is_empty() {
                "sse2".to_owned()
            } else {
                on.join(", ")
            }
        )
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_owned()
    }
}

/// What a frame's files do not say.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Intrinsics of the RGB image.
    pub k: Intrinsics,
    /// Where the frame came from (as the run described it).
    pub provenance: String,
    /// Whether the frame has depth (`*_depth.f32`: float32 little-endian metres, row-major).
    pub depth: bool,
}

/// One reported hypothesis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordedHypothesis {
    /// Relative rotation (reference camera -> query camera), rows.
    pub relative_rotation: [[f64; 3]; 3],
    /// Its loss.
    pub loss: f32,
}

/// A run's result as a bundle records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordedResult {
    /// The final relative rotation (reference camera -> query camera), rows.
    pub relative_rotation: [[f64; 3]; 3],
    /// The mesh's final pose in the query camera.
    pub pose: Pose,
    /// The final loss.
    pub loss: f32,
    /// The search's distinct hypotheses, best first.
    pub top: Vec<RecordedHypothesis>,
}

impl RecordedResult {
    /// The result of `est` on `pair`.
    pub fn of(pair: &Pair, est: &Estimate) -> Self {
        let relative = |r: &DMat3| rows(&pair.relative_rotation(r));
        Self {
            relative_rotation: relative(&est.rotation()),
            pose: est.pose(),
            loss: est.loss(),
            top: est
                .search
                .top
                .iter()
                .map(|h| RecordedHypothesis {
                    relative_rotation: relative(&h.rotation),
                    loss: h.loss,
                })
                .collect(),
        }
    }
}

/// Everything but the frames' pixels.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: u32,
    /// The refpose version that wrote it.
    pub refpose: String,
    /// The backend that ran ([`backend_id`]).
    pub backend: String,
    /// The search configuration as run.
    pub config: SearchConfig,
    /// How the mesh and the query translation were placed.
    pub placement: Placement,
    /// How the mesh was built.
    pub mesh: MeshOptions,
    /// The feature model's file name when the semantic maps were on (None: the RGB loss alone).
    pub model: Option<String>,
    /// How the feature model was loaded (its layers, working size, ...) when the semantic maps were
    /// on; bundles written before it was recorded read as None, which reruns with the defaults.
    #[serde(default)]
    pub extractor: Option<ExtractorOptions>,
    /// The reference frame.
    pub reference: FrameRecord,
    /// The query frame.
    pub query: FrameRecord,
    /// What the run gave.
    pub result: RecordedResult,
}

/// A bundle: the manifest and both frames.
#[derive(Debug, Clone)]
pub struct Bundle {
    /// Settings and result.
    pub manifest: Manifest,
    /// The reference as the estimate used it.
    pub reference: Frame,
    /// The query as the estimate used it.
    pub query: Frame,
}

fn bad_picture(e: String) -> CaptureError {
    CaptureError::Invalid(format!("cannot encode a bundle picture: {e}"))
}

fn rgb_png(img: &image::RgbImage) -> Result<Vec<u8>, CaptureError> {
    pack::png(img.width(), img.height(), PngColour::Rgb, img.as_raw()).map_err(bad_picture)
}

fn mask_png(frame: &Frame) -> Result<Vec<u8>, CaptureError> {
    let m = &frame.mask;
    let grey: Vec<u8> = (0..m.height)
        .flat_map(|y| (0..m.width).map(move |x| 255 * u8::from(m.get(x, y))))
        .collect();
    pack::png(m.width, m.height, PngColour::Grey, &grey).map_err(bad_picture)
}

/// A result as a link or a bundle states it, to check a rerun against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expected {
    /// The relative rotation (reference camera -> query camera), rows.
    pub relative_rotation: [[f64; 3]; 3],
    /// The final loss.
    pub loss: f32,
    /// The backend that gave it ([`backend_id`]).
    pub backend: String,
}

impl Expected {
    /// `result`, as `backend` gave it.
    pub fn of(result: &RecordedResult, backend: &str) -> Self {
        Self {
            relative_rotation: result.relative_rotation,
            loss: result.loss,
            backend: backend.to_owned(),
        }
    }

    /// How `new` compares with this: on the same backend it must be identical, on another within
    /// [`CROSS_BACKEND_DEG`] and [`CROSS_BACKEND_LOSS`].
    pub fn compare(&self, new: &Expected) -> Agreement {
        let rotation = |e: &Expected| DMat3::from_cols_array_2d(&e.relative_rotation).transpose();
        let rotation_deg = geodesic_deg(&rotation(self), &rotation(new));
        let loss_change =
            (f64::from(new.loss) - f64::from(self.loss)).abs() / f64::from(self.loss).max(1e-12);
        let same_backend = new.backend == self.backend;
        let reproduced = if same_backend {
            new.relative_rotation == self.relative_rotation && new.loss == self.loss
        } else {
            rotation_deg <= CROSS_BACKEND_DEG && loss_change <= CROSS_BACKEND_LOSS
        };
        Agreement {
            rotation_deg,
            loss_change,
            same_backend,
            reproduced,
        }
    }
}

/// How a rerun compares with the recorded result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Agreement {
    /// Degrees between the recorded and the new rotation.
    pub rotation_deg: f64,
    /// |new loss - recorded loss| / recorded loss.
    pub loss_change: f64,
    /// Whether the rerun ran on the recorded backend.
    pub same_backend: bool,
    /// Whether it counts as reproduced: identical on the same backend, within
    /// [`CROSS_BACKEND_DEG`] and [`CROSS_BACKEND_LOSS`] on another.
    pub reproduced: bool,
}

impl Agreement {
    /// The rule the rerun was held to, for a user.
    pub fn rule(&self) -> String {
        if self.same_backend {
            "the same backend must give the identical result".to_owned()
        } else {
            format!(
                "another backend must come within {CROSS_BACKEND_DEG} deg and {}% of the loss",
                100.0 * CROSS_BACKEND_LOSS
            )
        }
    }
}

impl Bundle {
    /// A bundle of a finished run on `backend` (the solver's name for it); `model` is the feature
    /// model's file name and how it was loaded, where the semantic maps were on.
    #[allow(clippy::too_many_arguments)] // a run's inputs, its settings and its result, each a plain value
    pub fn new(
        reference: &Frame,
        query: &Frame,
        placement: Placement,
        mesh: MeshOptions,
        config: &SearchConfig,
        backend: &str,
        model: Option<(String, ExtractorOptions)>,
        result: RecordedResult,
    ) -> Self {
        let record = |f: &Frame| FrameRecord {
            k: f.k,
            provenance: f.provenance.clone(),
            depth: f.depth.is_some(),
        };
        Self {
            manifest: Manifest {
                format: FORMAT,
                refpose: env!("CARGO_PKG_VERSION").to_owned(),
                backend: backend_id(backend),
                config: config.clone(),
                placement,
                mesh,
                extractor: model.as_ref().map(|m| m.1),
                model: model.map(|m| m.0),
                reference: record(reference),
                query: record(query),
                result,
            },
            reference: reference.clone(),
            query: query.clone(),
        }
    }

    /// The bundle as a ZIP (the pictures stored, as PNG compresses them already).
    pub fn to_zip(&self) -> Result<Vec<u8>, CaptureError> {
        let manifest = serde_json::to_vec_pretty(&self.manifest)
            .map_err(|e| CaptureError::Invalid(format!("cannot write the manifest: {e}")))?;
        let mut files: Vec<(String, Vec<u8>, bool)> = vec![(MANIFEST.into(), manifest, true)];
        for (name, f) in [("reference", &self.reference), ("query", &self.query)] {
            files.push((format!("{name}_rgb.png"), rgb_png(&f.rgb)?, false));
            files.push((format!("{name}_mask.png"), mask_png(f)?, false));
            if let Some(d) = &f.depth {
                let raw = d.data.iter().flat_map(|z| z.to_le_bytes()).collect();
                files.push((format!("{name}_depth.f32"), raw, true));
            }
        }
        let entries: Vec<ZipEntry> = files
            .iter()
            .map(|(name, data, deflate)| ZipEntry {
                name,
                data,
                deflate: *deflate,
            })
            .collect();
        pack::zip(&entries)
            .map_err(|e| CaptureError::Invalid(format!("cannot write the bundle: {e}")))
    }

    /// Reads a bundle, every entry checked against the manifest.
    pub fn from_zip(bytes: Vec<u8>, name: &str) -> Result<Self, CaptureError> {
        let mut zip = Archive::open(bytes, name)?;
        let text = zip.read(MANIFEST, MAX_MANIFEST_BYTES).map_err(|e| {
            CaptureError::Invalid(format!(
                "{name} is not a refpose bundle (no readable {MANIFEST}: {e})"
            ))
        })?;
        // The format first, alone, so that another format's manifest is refused for what it is.
        #[derive(Deserialize)]
        struct Format {
            format: Option<serde_json::Value>,
        }
        let format = serde_json::from_slice::<Format>(&text)
            .map_err(|e| CaptureError::Json {
                path: format!("{name}: {MANIFEST}"),
                what: format!("not JSON ({e})"),
            })?
            .format
            .and_then(|f| f.as_u64());
        if format != Some(u64::from(FORMAT)) {
            let written = format.map_or("no format number".to_string(), |f| format!("format {f}"));
            return Err(CaptureError::Invalid(format!(
                "{name} is a bundle of {written}; this refpose ({}) reads format {FORMAT}: rerun it with the refpose that wrote it",
                env!("CARGO_PKG_VERSION")
            )));
        }
        let manifest: Manifest = serde_json::from_slice(&text).map_err(|e| CaptureError::Json {
            path: format!("{name}: {MANIFEST}"),
            what: format!("not a bundle manifest ({e})"),
        })?;
        // A bundle comes from anyone: its configuration is held to what a run can do.
        manifest.config.validate().map_err(|e| {
            CaptureError::Invalid(format!("{name}: its configuration cannot run: {e}"))
        })?;
        let reference = read_frame(&mut zip, "reference", &manifest.reference)?;
        let query = read_frame(&mut zip, "query", &manifest.query)?;
        Ok(Self {
            manifest,
            reference,
            query,
        })
    }

    /// The pair the run estimated, prepared again from the bundle's frames.
    pub fn pair(&self) -> Result<Pair, crate::Error> {
        let m = &self.manifest;
        Pair::prepare(&self.reference, &self.query, &m.mesh, m.placement)
    }

    /// The recorded result as a link states it.
    pub fn expected(&self) -> Expected {
        Expected::of(&self.manifest.result, &self.manifest.backend)
    }

    /// How `new`, a rerun on `backend` (the solver's name for it), compares with the recorded result (on
    /// the same backend its hypotheses and pose must be identical too).
    pub fn compare(&self, new: &RecordedResult, backend: &str) -> Agreement {
        let new_expected = Expected::of(new, &backend_id(backend));
        let mut agreement = self.expected().compare(&new_expected);
        agreement.reproduced &= !agreement.same_backend || *new == self.manifest.result;
        agreement
    }
}

/// Frame `name`'s pictures and depth from the bundle, checked against its record.
fn read_frame(zip: &mut Archive, name: &str, record: &FrameRecord) -> Result<Frame, CaptureError> {
    let archive = zip.describe().to_owned();
    let what = |file: &str| format!("{archive}: {file}");
    let rgb_name = format!("{name}_rgb.png");
    let rgb = decode::rgb(&zip.read(&rgb_name, MAX_ENTRY_BYTES)?, &what(&rgb_name))?;
    let (w, h) = rgb.dimensions();
    if (record.k.width, record.k.height) != (w, h) {
        return Err(CaptureError::Invalid(format!(
            "{}: the manifest's K is for {}x{} but the picture is {w}x{h}; the bundle was altered",
            what(&rgb_name),
            record.k.width,
            record.k.height
        )));
    }
    let k = crate::capture::upload::intrinsics(
        [record.k.fx, record.k.fy, record.k.cx, record.k.cy],
        w,
        h,
    )?;
    let mask_name = format!("{name}_mask.png");
    let mask = decode::mask(&zip.read(&mask_name, MAX_ENTRY_BYTES)?, &what(&mask_name))?;
    if (mask.width, mask.height) != (w, h) {
        return Err(CaptureError::Invalid(format!(
            "{} is {}x{} but its picture is {w}x{h}; the bundle was altered",
            what(&mask_name),
            mask.width,
            mask.height
        )));
    }
    let depth = if record.depth {
        let depth_name = format!("{name}_depth.f32");
        let raw = zip.read(&depth_name, 4 * u64::from(w) * u64::from(h))?;
        let map = depth::from_f32_le(&raw, w, h).ok_or_else(|| {
            CaptureError::Invalid(format!(
                "{} holds {} bytes, not the {w}x{h} float32 values of its picture; the bundle was altered",
                what(&depth_name),
                raw.len()
            ))
        })?;
        Some(depth::check(map, &what(&depth_name), (w, h))?)
    } else {
        None
    };
    Ok(Frame {
        rgb,
        depth,
        k,
        mask,
        provenance: record.provenance.clone(),
    })
}
