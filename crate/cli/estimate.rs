//! `refpose estimate`: the rotation of a query relative to a reference. A BOP pair (`--bop`) runs under
//! the paper protocol (GT masks, GT query translation) or the product protocol (masks only) and is
//! scored against the GT relative rotation; a user's own files (phone captures, plain pictures) run
//! under the product protocol, checked against the phone's tracking where both frames are of one
//! capture.

use super::features::ModelArgs;
use super::file_inputs::{self, FileArgs};
use super::pair_args::PairArgs;
use super::render::Device;
use super::CliResult;
use clap::Args;
use refpose::bundle::{Bundle, RecordedResult};
use refpose::capture::Frame;
use refpose::clock::now_s;
use refpose::eval::metrics::translation_error;
use refpose::features::FeatureExtractor;
use refpose::geometry::geodesic_deg;
use refpose::geometry::rotation::rows;
use refpose::protocol::{Pair, Placement, Protocol};
use refpose::solve::agreement::{agreements, Agreement};
use refpose::solve::estimate::{estimate, Estimate};
use refpose::solve::Hypothesis;
use refpose::solve::{QueryMask, SearchConfig};
use serde_json::json;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct EstimateArgs {
    #[command(flatten)]
    pair: PairArgs,
    #[command(flatten)]
    files: FileArgs,
    /// The reference (RGB-D): an image id with --bop; otherwise a phone capture's frame, CAPTURE#N
    /// (a Record3D .r3d, a Stray Scanner folder or zip; the first frame without #N), or an RGB picture
    /// with --ref-depth and --ref-k.
    #[arg(long = "ref")]
    reference: String,
    /// The query (RGB): an image id with --bop; otherwise CAPTURE#N or a picture (PNG, JPEG).
    #[arg(long)]
    query: String,
    #[command(flatten)]
    solve: SolveArgs,
    /// Skip the gradient refinement (init only).
    #[arg(long)]
    no_refine: bool,
    /// Also write the full result as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write a reproduction bundle (a ZIP of the inputs as used, the settings and the result) that
    /// `refpose reproduce` reruns.
    #[arg(long)]
    bundle_out: Option<PathBuf>,
}

/// How an estimate runs: its search, its device and its semantic maps (`estimate` and `track`).
#[derive(Args, Debug)]
pub(crate) struct SolveArgs {
    /// Search configuration: paper (4200 candidates at 360x480), fast (coarse-to-fine) or a JSON
    /// file (the "config" object of a --json result).
    #[arg(long, default_value = "fast")]
    pub(crate) config: String,
    /// Rasterizer and loss: gpu or cpu (the CPU twins; slow).
    #[arg(long, value_enum, default_value = "auto")]
    pub(crate) device: Device,
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Leave out the semantic maps (RGB loss only; a query's box is then cut on colour alone).
    #[arg(long)]
    pub(crate) no_semantic: bool,
}

impl SolveArgs {
    /// The feature extractor, unless --no-semantic (the semantic maps and the box prior need it).
    pub(crate) fn extractor(&self) -> Result<Option<FeatureExtractor>, refpose::Error> {
        (!self.no_semantic)
            .then(|| self.model.load(None))
            .transpose()
    }
}

impl EstimateArgs {
    /// Writes the run's reproduction bundle where --bundle-out asks for one.
    fn write_bundle(
        &self,
        frames: [&Frame; 2],
        placement: Placement,
        pair: &Pair,
        run: (&Estimate, &SearchConfig, &str),
    ) -> CliResult {
        let Some(path) = &self.bundle_out else {
            return Ok(());
        };
        let (est, cfg, device) = run;
        let model = pair
            .semantic
            .as_ref()
            .map(|s| (self.solve.model.model.display().to_string(), s.extractor));
        let bundle = Bundle::new(
            frames[0],
            frames[1],
            placement,
            pair.mesh_options,
            cfg,
            device,
            model,
            RecordedResult::of(pair, est),
        );
        std::fs::write(path, bundle.to_zip()?)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        println!("  reproduction bundle: {}", path.display());
        Ok(())
    }

    /// The feature extractor, unless --no-semantic.
    fn extractor(&self) -> Result<Option<FeatureExtractor>, refpose::Error> {
        self.solve.extractor()
    }

    fn config(&self, protocol: Protocol, query_mask: QueryMask) -> Result<SearchConfig, String> {
        let mut cfg = SearchConfig::named(&self.solve.config)?.for_inputs(protocol, query_mask);
        if self.no_refine {
            cfg.refine = None;
        }
        Ok(cfg)
    }
}

/// The agreement of the estimate and then of each hypothesis in `top` (the flip check).
fn top_agreements(
    pair: &Pair,
    cfg: &SearchConfig,
    est: &Estimate,
    top: &[Hypothesis],
) -> Result<Vec<Agreement>, refpose::Error> {
    let poses: Vec<_> = std::iter::once(est.pose())
        .chain(top.iter().map(Hypothesis::pose))
        .collect();
    agreements(pair, cfg, &poses)
}

pub(crate) fn run(a: EstimateArgs) -> CliResult {
    if a.pair.bop.is_none() {
        return run_files(a);
    }
    let id = |s: &str, what: &str| {
        s.parse::<u32>()
            .map_err(|_| format!("with --bop, --{what} is an image id, not {s:?}"))
    };
    let (reference, query) = (id(&a.reference, "ref")?, id(&a.query, "query")?);
    let cfg = a.config(a.pair.protocol, a.pair.mask_sources()[1].as_query_mask())?;
    let extractor = a.extractor()?;
    let t0 = now_s();
    let mut pair = a.pair.load_with(reference, query, extractor.as_ref())?;
    let prepare = now_s() - t0;
    let (est, features, device) = solve(&a, extractor.as_ref(), &mut pair.pair, &cfg)?;
    let result = &est.search;
    let relative = |r: &glam::DMat3| rows(&pair.relative_rotation(r));
    let err = |r: &glam::DMat3| geodesic_deg(&pair.query_rotation(r), &pair.query_gt.r);
    let agreed = top_agreements(&pair, &cfg, &est, &result.top)?;
    let top: Vec<_> = result
        .top
        .iter()
        .zip(&agreed[1..])
        .map(|(h, a)| {
            json!({"relative_rotation": relative(&h.rotation), "loss": h.loss, "agreement": a,
                             "error_deg": err(&h.rotation)})
        })
        .collect();
    let t_final = est.pose().t;
    let gt_t = pair.gt_pose().t;
    let final_error = translation_error(t_final, gt_t);
    let out = json!({
        "pair": {"bop": a.pair.bop, "scene": a.pair.scene, "obj": a.pair.obj, "ref": reference, "query": query,
                 "depth_dir": a.pair.depth_dir, "protocol": a.pair.protocol, "masks": a.pair.mask_sources().map(|m| format!("{m:?}"))},
        "config": cfg,
        "device": device,
        "device_note": est.device_note(),
        "relative_rotation": relative(&est.rotation()),
        "loss": est.loss(),
        "agreement": agreed[0],
        "error_deg": err(&est.rotation()),
        "init": {"relative_rotation": relative(&result.best.rotation), "loss": result.best.loss,
                 "error_deg": err(&result.best.rotation)},
        "refine_history": est.refined.as_ref().map(|r| &r.history),
        "mask_iou": pair.mask_iou,
        "translation": {"start": pair.translation.to_array(), "final": t_final.to_array(),
                        "gt": gt_t.to_array(), "final_error_mm": 1e3 * final_error.0,
                        "final_error_pct": final_error.1},
        "gt_angle_deg": geodesic_deg(&pair.reference_gt.r, &pair.query_gt.r),
        "top_k": top,
        "semantic": !a.solve.no_semantic,
        "seconds": {"prepare": prepare, "features": features, "stages": result.stages, "refine": est.refine_seconds},
    });
    println!(
        "object {} {} -> {}: error {:.2} deg (GT rotation {:.1} deg), loss {:.4}, config {}",
        a.pair.obj.unwrap_or_default(),
        reference,
        query,
        err(&est.rotation()),
        geodesic_deg(&pair.reference_gt.r, &pair.query_gt.r),
        est.loss(),
        cfg.name
    );
    if est.refined.is_some() {
        println!(
            "  init: error {:.2} deg, loss {:.4}; refined: error {:.2} deg, loss {:.4}",
            err(&result.best.rotation),
            result.best.loss,
            err(&est.rotation()),
            est.loss()
        );
    }
    if a.pair.protocol == Protocol::Product {
        println!(
            "  translation from the masks: error {:.1} mm, estimated {:.1} mm",
            1e3 * translation_error(pair.translation, gt_t).0,
            1e3 * final_error.0
        );
    }
    if let Some(m) = pair.mask_iou {
        println!(
            "  masks from boxes: IoU against the GT visible masks {:.3} (reference), {:.3} (query)",
            m.reference, m.query
        );
    }
    print_rotation_and_stages(&relative(&est.rotation()), &est, prepare, features, &err);
    let [r, q] = &pair.frames;
    a.write_bundle([r, q], pair.placement(), &pair, (&est, &cfg, &device))?;
    write_json(&a.json, &out)
}

/// The semantic maps (with `extractor`, None under --no-semantic), then the estimate; with the features'
/// seconds and the device that ran it.
fn solve(
    a: &EstimateArgs,
    extractor: Option<&FeatureExtractor>,
    pair: &mut Pair,
    cfg: &SearchConfig,
) -> Result<(Estimate, f64, String), Box<dyn std::error::Error>> {
    let t = now_s();
    if let Some(e) = extractor {
        pair.add_semantic(e)?;
    }
    let features = now_s() - t;
    let ctx = a.solve.device.context()?;
    let backend = a.solve.device.backend(ctx.as_ref());
    let est = pollster::block_on(estimate(backend, pair, cfg))?;
    if let Some(why) = est.device_note() {
        eprintln!("note: {why}");
    }
    let device = est.device(backend);
    Ok((est, features, device))
}

/// The relative rotation, the top hypotheses (with `error` where it is known) and the stage times.
fn print_rotation_and_stages(
    rel: &[[f64; 3]; 3],
    est: &Estimate,
    prepare: f64,
    features: f64,
    error: &dyn Fn(&glam::DMat3) -> f64,
) {
    println!(
        "  relative rotation (reference camera -> query camera), rows: {:?}",
        rel.map(|r| r.map(|v| (v * 1e6).round() / 1e6))
    );
    for (i, h) in est.search.top.iter().enumerate() {
        let e = error(&h.rotation);
        print!("  top {}: loss {:.4}", i + 1, h.loss);
        if e.is_finite() {
            print!(", error {e:.2} deg");
        }
        println!();
    }
    print!("  seconds: prepare {prepare:.2}, features {features:.2}");
    for s in &est.search.stages {
        print!(
            ", {} {:.2} ({} rotations)",
            s.stage, s.seconds, s.candidates
        );
    }
    println!();
}

fn write_json(path: &Option<PathBuf>, out: &serde_json::Value) -> CliResult {
    if let Some(path) = path {
        std::fs::write(path, serde_json::to_string_pretty(out)?)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}

/// A user's own files: no ground truth; the phone's tracking is the check where there is one.
fn run_files(a: EstimateArgs) -> CliResult {
    if a.pair.masks != refpose::protocol::Masks::Gt {
        return Err(
            "--masks applies to BOP pairs: give --ref-box/--query-box or --ref-mask/--query-mask"
                .into(),
        );
    }
    let cfg = a.config(Protocol::Product, a.pair.mask_sources()[1].as_query_mask())?;
    let extractor = a.extractor()?;
    let t0 = now_s();
    let inputs = file_inputs::load(
        &a.reference,
        &a.query,
        &a.files,
        [a.pair.ref_box, a.pair.query_box],
        a.pair.box_prior(extractor.as_ref()).as_ref(),
    )?;
    let opts = a.pair.mesh_options();
    let mut pair = Pair::prepare(&inputs.reference, &inputs.query, &opts, Placement::Product)?;
    let prepare = now_s() - t0;
    let (est, features, device) = solve(&a, extractor.as_ref(), &mut pair, &cfg)?;
    let relative = |r: &glam::DMat3| pair.relative_rotation(r);
    let phone = inputs.phone_rotation;
    let vs_phone = |r: &glam::DMat3| phone.map_or(f64::NAN, |p| geodesic_deg(&relative(r), &p));
    println!(
        "{} -> {}: loss {:.4}, config {}",
        inputs.reference.provenance,
        inputs.query.provenance,
        est.loss(),
        cfg.name
    );
    if let Some(p) = &phone {
        println!(
            "  against the phone's own tracking ({:.1} deg between the frames): {:.2} deg",
            geodesic_deg(&glam::DMat3::IDENTITY, p),
            vs_phone(&est.rotation())
        );
    }
    if let Some(how) = &inputs.approximate_k {
        println!("  the query's K is a guess ({how}): the rotation is approximate too");
    }
    // The mesh frame's origin is the object's estimated centre.
    let t_query = est.pose().t;
    println!(
        "  the object's centre in the query camera: {:?} m",
        t_query.to_array().map(|v| (v * 1e4).round() / 1e4)
    );
    print_rotation_and_stages(
        &rows(&relative(&est.rotation())),
        &est,
        prepare,
        features,
        &vs_phone,
    );
    let agreed = top_agreements(&pair, &cfg, &est, &est.search.top)?;
    let top: Vec<_> = est
        .search
        .top
        .iter()
        .zip(&agreed[1..])
        .map(|(h, a)| json!({"relative_rotation": rows(&relative(&h.rotation)), "loss": h.loss, "agreement": a}))
        .collect();
    let out = json!({
        "inputs": {"ref": a.reference, "query": a.query, "reference": inputs.reference.provenance,
                   "query_provenance": inputs.query.provenance, "query_k": inputs.query.k,
                   "query_k_approximate": inputs.approximate_k},
        "config": cfg,
        "device": device,
        "device_note": est.device_note(),
        "relative_rotation": rows(&relative(&est.rotation())),
        "translation": t_query.to_array(),
        "loss": est.loss(),
        "agreement": agreed[0],
        "phone_relative_rotation": phone.map(|p| rows(&p)),
        "error_vs_phone_deg": phone.map(|_| vs_phone(&est.rotation())),
        "refine_history": est.refined.as_ref().map(|r| &r.history),
        "top_k": top,
        "semantic": !a.solve.no_semantic,
        "seconds": {"prepare": prepare, "features": features, "stages": est.search.stages, "refine": est.refine_seconds},
    });
    let frames = [&inputs.reference, &inputs.query];
    a.write_bundle(frames, Placement::Product, &pair, (&est, &cfg, &device))?;
    write_json(&a.json, &out)
}
