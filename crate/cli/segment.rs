//! `refpose segment`: an object mask from a box, from RGB alone (a query) or RGB-D (a reference).

use super::features::ModelArgs;
use super::file_inputs::parse_k;
use super::CliResult;
use clap::Args;
use refpose::capture::{decode, depth, upload, Mask};
use refpose::clock::now_s;
use refpose::segment::semantic::SemanticPrior;
use refpose::segment::{
    segment_query, segment_reference, BoxPx, Hints, PriorOptions, SegmentOptions,
};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub(crate) struct SegmentArgs {
    /// RGB image (PNG or JPEG).
    image: PathBuf,
    /// The box around the object: x,y,w,h (left, top, width, height in pixels).
    #[arg(long = "box", value_name = "X,Y,W,H")]
    bbox: BoxPx,
    /// 16-bit depth PNG registered to the image (a reference): the object is found in depth, then
    /// refined on colour. Without it, the RGB-only segmentation runs.
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Metres per raw depth value (0.001 for millimetres; for BOP, depth_scale / 1000).
    #[arg(long, default_value_t = 0.001)]
    depth_scale: f64,
    /// Intrinsics of the RGB image, fx,fy,cx,cy in pixels (needed with --depth).
    #[arg(long, value_name = "FX,FY,CX,CY")]
    k: Option<String>,
    /// With --depth: also refine the depth's mask on colour (for depth coarser than the image, as
    /// phones give; on LM-O's registered depth it does not help).
    #[arg(long)]
    refine: bool,
    /// A mask of pixels that are object (white = include).
    #[arg(long)]
    include: Option<PathBuf>,
    /// A mask of pixels that are not object (white = exclude).
    #[arg(long)]
    exclude: Option<PathBuf>,
    /// A reference picture of the same object (with --reference-mask): the query's cut is helped by a
    /// foreground prior learnt from the semantic features of its mask (RGB only).
    #[arg(long, requires = "reference_mask", conflicts_with = "depth")]
    reference: Option<PathBuf>,
    /// The reference's mask (PNG, white = object), for --reference.
    #[arg(long, requires = "reference")]
    reference_mask: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    /// Output mask PNG (white = object).
    #[arg(long)]
    out: PathBuf,
    /// Also write the image with the mask drawn over it.
    #[arg(long)]
    overlay: Option<PathBuf>,
}

fn read_mask(path: &Path) -> Result<Mask, refpose::Error> {
    Ok(decode::mask(
        &decode::read_file(path)?,
        &path.display().to_string(),
    )?)
}

fn create_parent(path: &Path) -> Result<(), String> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display())),
        None => Ok(()),
    }
}

pub(crate) fn run(a: SegmentArgs) -> CliResult {
    let name = |p: &PathBuf| p.display().to_string();
    let rgb = decode::rgb(&decode::read_file(&a.image)?, &name(&a.image))?;
    let (w, h) = rgb.dimensions();
    let mut hints = Hints {
        include: a.include.as_deref().map(read_mask).transpose()?,
        exclude: a.exclude.as_deref().map(read_mask).transpose()?,
        prior: None,
    };
    let opts = SegmentOptions {
        refine_reference: a.refine,
        ..SegmentOptions::default()
    };
    let mut prior_note = "null".to_string();
    if let (Some(rp), Some(mp)) = (&a.reference, &a.reference_mask) {
        let reference = decode::rgb(&decode::read_file(rp)?, &name(rp))?;
        let mask = read_mask(mp)?;
        if mask.width != reference.width() || mask.height != reference.height() {
            return Err(format!(
                "the reference mask {} is {}x{} but the reference {} is {}x{}: give the mask of that picture",
                name(mp),
                mask.width,
                mask.height,
                name(rp),
                reference.width(),
                reference.height()
            )
            .into());
        }
        let extractor = a.model.load(None)?;
        let sp = SemanticPrior {
            extractor: &extractor,
            options: PriorOptions::default(),
        };
        let t = now_s();
        match sp.for_query(&reference, &mask, &rgb, &a.bbox)? {
            Some(prior) => {
                hints.prior = Some(prior);
                prior_note = format!("{{\"ms\": {:.1}}}", (now_s() - t) * 1e3);
            }
            None => {
                eprintln!(
                    "the reference's object covers too few feature cells to learn a prior from: colour alone"
                );
            }
        }
    }
    let start = now_s();
    let seg = match &a.depth {
        None => segment_query(&rgb, a.bbox, &hints, &opts)?,
        Some(dp) => {
            let k = a.k.as_deref().ok_or(
                "--depth needs --k fx,fy,cx,cy (the RGB image's intrinsics) to find the supporting plane",
            )?;
            let k = upload::intrinsics(parse_k(k, "--k")?, w, h)?;
            if !(a.depth_scale.is_finite() && a.depth_scale > 0.0) {
                return Err(format!(
                    "--depth-scale {} is not positive: give metres per raw value (0.001 for millimetres)",
                    a.depth_scale
                )
                .into());
            }
            let map = decode::depth_u16(&decode::read_file(dp)?, &name(dp), a.depth_scale)?;
            let map = depth::check(depth::resampled(map, &name(dp), (w, h))?, &name(dp), (w, h))?;
            segment_reference(&rgb, &map, &k, a.bbox, &hints, &opts)?
        }
    };
    let ms = (now_s() - start) * 1e3;
    let mask = &seg.mask;
    let grey =
        image::GrayImage::from_fn(w, h, |x, y| image::Luma([255 * u8::from(mask.get(x, y))]));
    create_parent(&a.out)?;
    grey.save(&a.out)
        .map_err(|e| format!("cannot write {}: {e}", a.out.display()))?;
    if let Some(path) = &a.overlay {
        let mut over = rgb.clone();
        for (x, y, p) in over.enumerate_pixels_mut() {
            if mask.get(x, y) {
                p.0 = [p.0[0] / 2 + 127, p.0[1] / 2, p.0[2] / 2];
            }
        }
        refpose::picture::save(&over, path)?;
    }
    let tight = BoxPx::of_mask(mask).map_or("null".to_string(), |b| format!("\"{b}\""));
    let plane = seg.plane.map_or("null".to_string(), |p| {
        format!(
            "{{\"normal\": [{:.3}, {:.3}, {:.3}], \"distance_m\": {:.3}, \"sigma_mm\": {:.1}}}",
            p.normal.x,
            p.normal.y,
            p.normal.z,
            p.offset,
            p.sigma * 1e3
        )
    });
    println!(
        "{{\"out\": {:?}, \"pixels\": {}, \"mask_box\": {tight}, \"box\": \"{}\", \"mode\": \"{}\", \
         \"plane\": {plane}, \"semantic_prior\": {prior_note}, \"ms\": {ms:.1}}}",
        name(&a.out),
        mask.count(),
        seg.bbox,
        match (&a.depth, a.refine) {
            (None, _) if hints.prior.is_some() => "query (colour and the reference's semantic prior)",
            (None, _) => "query (colour)",
            (Some(_), false) => "reference (depth)",
            (Some(_), true) => "reference (depth, refined on colour)",
        },
    );
    Ok(())
}
