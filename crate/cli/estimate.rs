//! `refpose estimate`: the rotation of a BOP query relative to a BOP reference, under the paper protocol
//! (GT masks, GT query translation) or the product protocol (masks only), with the error against the GT
//! relative rotation.

use super::features::ModelArgs;
use super::pair_args::PairArgs;
use super::render::Device;
use super::CliResult;
use clap::Args;
use refpose::clock::now_s;
use refpose::eval::metrics::translation_error;
use refpose::geometry::geodesic_deg;
use refpose::geometry::rotation::rows;
use refpose::protocol::Protocol;
use refpose::solve::estimate::estimate;
use refpose::solve::SearchConfig;
use serde_json::json;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct EstimateArgs {
    #[command(flatten)]
    pair: PairArgs,
    /// Reference image id (RGB-D).
    #[arg(long = "ref")]
    reference: u32,
    /// Query image id (RGB).
    #[arg(long)]
    query: u32,
    /// Search configuration: paper (4200 candidates at 360x480), fast (coarse-to-fine) or a JSON
    /// file (the "config" object of a --json result).
    #[arg(long, default_value = "fast")]
    config: String,
    /// Rasterizer and loss: gpu or cpu (the CPU twins; slow).
    #[arg(long, value_enum, default_value = "auto")]
    device: Device,
    #[command(flatten)]
    model: ModelArgs,
    /// Leave out the semantic maps (RGB loss only).
    #[arg(long)]
    no_semantic: bool,
    /// Skip the gradient refinement (init only).
    #[arg(long)]
    no_refine: bool,
    /// Also write the full result as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub(crate) fn run(a: EstimateArgs) -> CliResult {
    let mut cfg = SearchConfig::named(&a.config)?.for_protocol(a.pair.protocol);
    if a.no_refine {
        cfg.refine = None;
    }
    let t0 = now_s();
    let mut pair = a.pair.load(a.reference, a.query)?;
    let prepare = now_s() - t0;
    let t1 = now_s();
    if !a.no_semantic {
        pair = pair.with_semantic(&a.model.load(None)?)?;
    }
    let features = now_s() - t1;
    let ctx = a.device.context()?;
    let backend = a.device.backend(ctx.as_ref());
    let est = pollster::block_on(estimate(backend, &pair, &cfg))?;
    let result = &est.search;
    let relative = |r: &glam::DMat3| rows(&pair.relative_rotation(r));
    let err = |r: &glam::DMat3| geodesic_deg(&pair.query_rotation(r), &pair.query_gt.r);
    let top: Vec<_> = result
        .top
        .iter()
        .map(|h| json!({"relative_rotation": relative(&h.rotation), "loss": h.loss, "error_deg": err(&h.rotation)}))
        .collect();
    let t_final = est.pose().t;
    let gt_t = pair.gt_pose().t;
    let final_error = translation_error(t_final, gt_t);
    let out = json!({
        "pair": {"bop": a.pair.bop, "scene": a.pair.scene, "obj": a.pair.obj, "ref": a.reference, "query": a.query,
                 "depth_dir": a.pair.depth_dir, "protocol": a.pair.protocol, "masks": a.pair.mask_sources().map(|m| format!("{m:?}"))},
        "config": cfg,
        "device": backend.name(),
        "relative_rotation": relative(&est.rotation()),
        "loss": est.loss(),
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
        "semantic": !a.no_semantic,
        "seconds": {"prepare": prepare, "features": features, "stages": result.stages, "refine": est.refine_seconds},
    });
    println!(
        "object {} {} -> {}: error {:.2} deg (GT rotation {:.1} deg), loss {:.4}, config {}",
        a.pair.obj,
        a.reference,
        a.query,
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
    let rel = relative(&est.rotation());
    println!(
        "  relative rotation (reference camera -> query camera), rows: {:?}",
        rel.map(|r| r.map(|v| (v * 1e6).round() / 1e6))
    );
    for (i, h) in result.top.iter().enumerate() {
        println!(
            "  top {}: loss {:.4}, error {:.2} deg",
            i + 1,
            h.loss,
            err(&h.rotation)
        );
    }
    print!("  seconds: prepare {prepare:.2}, features {features:.2}");
    for s in &result.stages {
        print!(
            ", {} {:.2} ({} rotations)",
            s.stage, s.seconds, s.candidates
        );
    }
    println!();
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&out)?)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}
