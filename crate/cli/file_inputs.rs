//! The reference and the query from a user's own files: a phone capture's frame (`CAPTURE#N`: a
//! Record3D `.r3d`, a Stray Scanner folder or zip) or plain pictures (RGB, a 16-bit depth PNG and K), with
//! a mask file or a box to segment in.

use clap::Args;
use refpose::capture::exif::approximate_k;
use refpose::capture::phone::{split_frame, PhoneCapture};
use refpose::capture::{decode, upload, Frame};
use refpose::segment::semantic::SemanticPrior;
use refpose::segment::{segment_frame, BoxPx, Hints, SegmentOptions};
use std::path::{Path, PathBuf};

/// Where the inputs come from when they are not a BOP pair.
#[derive(Args, Debug, Clone)]
pub(crate) struct FileArgs {
    /// The reference's mask (PNG, white = object), instead of --ref-box.
    #[arg(long)]
    pub(crate) ref_mask: Option<PathBuf>,
    /// The query's mask (PNG, white = object), instead of --query-box.
    #[arg(long)]
    pub(crate) query_mask: Option<PathBuf>,
    /// A plain reference's 16-bit depth PNG, registered to its RGB (any lower resolution of the same
    /// view is brought to the RGB's).
    #[arg(long)]
    pub(crate) ref_depth: Option<PathBuf>,
    /// Metres per raw value of --ref-depth (0.001 for millimetres).
    #[arg(long, default_value_t = 0.001)]
    pub(crate) depth_unit: f64,
    /// A plain reference's K: fx,fy,cx,cy in pixels of its RGB.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    pub(crate) ref_k: Option<String>,
    /// A plain query's K: fx,fy,cx,cy; without it, a JPEG's EXIF focal length gives an approximate K.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    pub(crate) query_k: Option<String>,
    /// The picture of the reference frame, for a Stray capture whose colour is only in rgb.mp4.
    #[arg(long)]
    pub(crate) ref_rgb: Option<PathBuf>,
    /// The picture of the query frame, for a Stray capture whose colour is only in rgb.mp4.
    #[arg(long)]
    pub(crate) query_rgb: Option<PathBuf>,
    /// Phone depth below this ARKit confidence is dropped (0 low, 1 medium, 2 high).
    #[arg(long, default_value_t = 2)]
    pub(crate) min_confidence: u8,
}

/// Parses "fx,fy,cx,cy" given to `flag`.
pub(crate) fn parse_k(s: &str, flag: &str) -> Result<[f64; 4], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{flag} {s:?} is not four numbers: give fx,fy,cx,cy in pixels"))?;
    <[f64; 4]>::try_from(v)
        .map_err(|v| format!("{flag} {s:?} has {} numbers: give fx,fy,cx,cy", v.len()))
}

/// Whether `path` names a phone capture rather than a picture.
fn is_capture(path: &Path) -> bool {
    path.is_dir()
        || path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| ["r3d", "zip"].contains(&e.to_ascii_lowercase().as_str()))
}

/// A frame of a capture: the capture (kept open for the other frame and for its poses) and the number.
pub(crate) struct CaptureFrame {
    pub(crate) path: String,
    pub(crate) capture: PhoneCapture,
    pub(crate) frame: u32,
}

/// The two frames as the estimate takes them, and what a report should say about them.
pub(crate) struct FilePair {
    pub(crate) reference: Frame,
    pub(crate) query: Frame,
    /// The phone's own relative rotation where both frames are of one capture with poses.
    pub(crate) phone_rotation: Option<glam::DMat3>,
    /// How the query's K was found where it is a guess (EXIF).
    pub(crate) approximate_k: Option<String>,
}

fn read_optional(path: &Option<PathBuf>) -> Result<Option<Vec<u8>>, refpose::Error> {
    Ok(path.as_deref().map(decode::read_file).transpose()?)
}

fn open_capture(spec: &str, a: &FileArgs) -> Result<Option<CaptureFrame>, refpose::Error> {
    let (path, frame) = split_frame(spec);
    if !is_capture(Path::new(path)) {
        return Ok(None);
    }
    let mut capture = PhoneCapture::open_path(Path::new(path))?;
    capture.depth_options.min_confidence = a.min_confidence;
    let frame = frame.unwrap_or(capture.info().frames[0]);
    Ok(Some(CaptureFrame {
        path: path.to_owned(),
        capture,
        frame,
    }))
}

/// Gives `frame` its mask: the mask file, or the segmentation inside the box (with `prior`, the query's
/// foreground prior learnt from the reference, where given).
fn set_mask(
    frame: &mut Frame,
    mask: &Option<PathBuf>,
    bbox: Option<BoxPx>,
    which: &str,
    phone_depth: bool,
    prior: Option<(&SemanticPrior<'_>, &Frame)>,
) -> Result<(), refpose::Error> {
    match (mask, bbox) {
        (Some(path), _) => upload::set_mask(frame, &decode::read_file(path)?, which)?,
        (None, Some(b)) => {
            // Phone depth is coarser than the picture: its mask is refined on colour.
            let opts = SegmentOptions {
                refine_reference: phone_depth,
                ..SegmentOptions::default()
            };
            let mut hints = Hints::none();
            if let Some((sp, reference)) = prior {
                hints.prior = sp
                    .for_query(&reference.rgb, &reference.mask, &frame.rgb, &b)
                    .map_err(|e| {
                        refpose::Error::Config(format!(
                            "the {which}'s prior inside the box {b}: {e}"
                        ))
                    })?;
            }
            let seg = segment_frame(frame, b, &hints, &opts).map_err(|e| {
                refpose::Error::Config(format!("the {which} inside the box {b}: {e}"))
            })?;
            frame.mask = seg.mask;
        }
        (None, None) => {
            return Err(refpose::Error::Config(format!(
            "the {which} needs its object marked: --{0}-box x,y,w,h around it or --{0}-mask FILE",
            if which == "reference" { "ref" } else { "query" }
        )))
        }
    }
    Ok(())
}

/// Reads both frames and their masks; a query segmented from its box is helped by `prior`, learnt
/// from the reference's mask, where given.
pub(crate) fn load(
    reference: &str,
    query: &str,
    a: &FileArgs,
    boxes: [Option<BoxPx>; 2],
    prior: Option<&SemanticPrior<'_>>,
) -> Result<FilePair, refpose::Error> {
    let ref_rgb = read_optional(&a.ref_rgb)?;
    let mut capture = open_capture(reference, a)?;
    let mut reference_frame = match &mut capture {
        Some(c) => c.capture.reference(c.frame, ref_rgb.as_deref())?,
        None => {
            let need = |what: &str| {
                refpose::Error::Config(format!(
                    "{reference} is a picture, not a phone capture (.r3d, a Stray folder or zip): a plain \
                     reference also needs {what}"
                ))
            };
            let depth = a
                .ref_depth
                .as_ref()
                .ok_or_else(|| need("--ref-depth DEPTH.png"))?;
            let k = a
                .ref_k
                .as_deref()
                .ok_or_else(|| need("--ref-k fx,fy,cx,cy"))?;
            let k = parse_k(k, "--ref-k").map_err(refpose::Error::Config)?;
            upload::reference_image(
                &decode::read_file(Path::new(reference))?,
                &decode::read_file(depth)?,
                a.depth_unit,
                k,
            )?
        }
    };
    set_mask(
        &mut reference_frame,
        &a.ref_mask,
        boxes[0],
        "reference",
        capture.is_some(),
        None,
    )?;
    let query_rgb = read_optional(&a.query_rgb)?;
    let (query_path, query_n) = split_frame(query);
    let reference_at = capture.as_ref().map(|c| (c.path.clone(), c.frame));
    let (mut query_frame, phone_rotation, approximate) = if is_capture(Path::new(query_path)) {
        // Two frames of one capture share it (and its poses); another capture is opened.
        let mut c = match capture.take() {
            Some(c) if c.path == query_path => c,
            _ => open_capture(query, a)?
                .ok_or_else(|| refpose::Error::Config(format!("{query_path} is not a capture")))?,
        };
        let n = query_n.unwrap_or(c.frame);
        let frame = c.capture.query(n, query_rgb.as_deref())?;
        let rotation = reference_at
            .filter(|(path, _)| *path == c.path)
            .and_then(|(_, r)| c.capture.relative_rotation(r, n));
        (frame, rotation, None)
    } else {
        let bytes = decode::read_file(Path::new(query))?;
        let (k, how) = match &a.query_k {
            Some(k) => (
                parse_k(k, "--query-k").map_err(refpose::Error::Config)?,
                None,
            ),
            None => {
                let (w, h) = decode::upright_size(&bytes, query)?;
                let guess = approximate_k(&bytes, w, h).ok_or_else(|| {
                    refpose::Error::Config(format!(
                        "{query} has no K: give --query-k fx,fy,cx,cy (its EXIF has no focal length to \
                         guess one from)"
                    ))
                })?;
                (guess.k, Some(guess.how))
            }
        };
        (upload::query_image(&bytes, k, "query")?, None, how)
    };
    set_mask(
        &mut query_frame,
        &a.query_mask,
        boxes[1],
        "query",
        false,
        prior.map(|p| (p, &reference_frame)),
    )?;
    Ok(FilePair {
        reference: reference_frame,
        query: query_frame,
        phone_rotation,
        approximate_k: approximate,
    })
}
