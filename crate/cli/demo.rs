//! `refpose demo`: the whole pipeline so far on the bundled sample, written as PNGs.

use super::pair_args::PairArgs;
use super::render::{render_at_gt, Device};
use super::CliResult;
use clap::Args;
use refpose::capture::bop::DepthDir;
use refpose::picture;
use refpose::render::Culling;
use std::path::PathBuf;

/// Reference and query of the bundled sample (LM-O scene 2, object 5).
const SAMPLE_PAIR: (u32, u32, u32) = (1107, 79, 5);

#[derive(Args, Debug)]
pub(crate) struct DemoArgs {
    /// The bundled sample (a small BOP scene).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/www/sample"))]
    sample: PathBuf,
    /// Where the pictures go.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
}

pub(crate) fn run(a: DemoArgs) -> CliResult {
    let (reference, query, obj) = SAMPLE_PAIR;
    let args = PairArgs {
        bop: a.sample.clone(),
        scene: 2,
        obj,
        depth_dir: DepthDir::DepthRender,
        stride: 1,
        edge_ratio: 4.0,
    };
    let pair = args.load(reference, query)?;
    let render = render_at_gt(&pair, Culling::Paper, Device::Gpu)?;
    let files = [
        (
            "reference_crop1.png",
            picture::to_image(&pair.reference.crop1.rgb),
        ),
        (
            "reference_crop2.png",
            picture::to_image(&pair.reference.crop2.rgb),
        ),
        ("query_crop2.png", picture::to_image(&pair.query.crop2.rgb)),
        (
            "mesh.png",
            picture::wireframe(&pair.mesh, &pair.reference.crop1.rgb, 4),
        ),
        (
            "render_at_gt.png",
            picture::side_by_side(&[
                &render.rgb_image(),
                &picture::to_image(&pair.query.crop2.rgb),
            ]),
        ),
    ];
    for (name, img) in &files {
        picture::save(img, &a.out.join(name))?;
        println!("wrote {}", a.out.join(name).display());
    }
    println!(
        "sample: LM-O scene 2, object {obj}, reference {reference} -> query {query}; mesh {} vertices, {} triangles; \
         render at the GT pose overlaps the query mask with IoU {:.3}",
        pair.mesh.positions.len(),
        pair.mesh.triangles.len(),
        render.coverage().iou(&pair.query.crop2.mask)
    );
    Ok(())
}
