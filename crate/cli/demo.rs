//! `refpose demo`: the whole pipeline on the bundled sample pair, each stage written as a PNG.

use super::features::ModelArgs;
use super::render::{render_at, Device};
use super::sample::{SampleArgs, SAMPLE_OBJECT};
use super::CliResult;
use clap::Args;
use refpose::clock::now_s;
use refpose::geometry::{geodesic_deg, Pose};
use refpose::picture;
use refpose::render::Culling;
use refpose::solve::estimate::estimate;
use refpose::solve::SearchConfig;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct DemoArgs {
    #[command(flatten)]
    sample: SampleArgs,
    /// Where the pictures go.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Search configuration: fast, paper or a JSON file (the "config" of a --json result).
    #[arg(long, default_value = "fast")]
    config: String,
    /// Who renders and scores.
    #[arg(long, value_enum, default_value = "auto")]
    device: Device,
}

pub(crate) fn run(a: DemoArgs) -> CliResult {
    let (reference, query, obj) = (a.sample.reference, a.sample.query, SAMPLE_OBJECT);
    let cfg = SearchConfig::named(&a.config)?;
    eprintln!("demo: LM-O scene 2, object {obj}, reference {reference} -> query {query}");
    let pair = a.sample.load(1)?;
    eprintln!(
        "demo: mesh {} vertices, {} triangles; semantic maps ...",
        pair.mesh.positions.len(),
        pair.mesh.triangles.len()
    );
    let pair = pair.with_semantic(&a.model.load(None)?)?;
    let ctx = a.device.context()?;
    let backend = a.device.backend(ctx.as_ref());
    eprintln!(
        "demo: searching {} rotations ({} config, {}) and refining ...",
        refpose::solve::search::candidates(&cfg.sampler).len(),
        cfg.name,
        backend.name()
    );
    let t0 = now_s();
    let est = pollster::block_on(estimate(backend, &pair, &cfg))?;
    let seconds = now_s() - t0;
    let at = |r| Pose {
        r,
        t: pair.query_gt.t,
    };
    let gt = render_at(&pair, &pair.query_gt, Culling::Paper, ctx.as_ref())?;
    let found = render_at(&pair, &at(est.rotation()), Culling::Paper, ctx.as_ref())?;
    let maps = pair.semantic.as_ref().ok_or("semantic maps missing")?;
    let query_img = picture::to_image(&pair.query.crop2.rgb);
    let files = [
        (
            "reference_crop1.png",
            picture::to_image(&pair.reference.crop1.rgb),
        ),
        ("query_crop2.png", query_img.clone()),
        (
            "mesh.png",
            picture::wireframe(&pair.mesh, &pair.reference.crop1.rgb, 4),
        ),
        ("semantic_reference.png", picture::to_image(&maps.reference)),
        ("semantic_query.png", picture::to_image(&maps.query)),
        (
            "render_at_gt.png",
            picture::side_by_side(&[&gt.rgb_image(), &query_img]),
        ),
        (
            "render_at_estimate.png",
            picture::side_by_side(&[&found.rgb_image(), &query_img]),
        ),
    ];
    for (name, img) in &files {
        picture::save(img, &a.out.join(name))?;
        println!("wrote {}", a.out.join(name).display());
    }
    let err = |r: &glam::DMat3| geodesic_deg(r, &pair.query_gt.r);
    println!(
        "rotation error {:.2} deg (init {:.2} deg) of a {:.1} deg relative rotation; loss {:.4}; {seconds:.1} s \
         (search + refine); render at the GT pose overlaps the query mask with IoU {:.3}",
        err(&est.rotation()),
        err(&est.search.best.rotation),
        geodesic_deg(&pair.reference_gt.r, &pair.query_gt.r),
        est.loss(),
        gt.coverage().iou(&pair.query.crop2.mask)
    );
    Ok(())
}
