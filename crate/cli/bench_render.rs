//! `refpose bench render`: renders per second of the LM-O can mesh, unbatched (one pose per submission)
//! and batched (one atlas of poses per submission), at the loss size 360x480 and at 90x120.

use super::pair_args::PairArgs;
use super::CliResult;
use clap::Args;
use refpose::capture::bop::DepthDir;
use refpose::geometry::rotation::random_rotations;
use refpose::geometry::Pose;
use refpose::gpu::raster::{GpuMesh, Rasterizer, RenderTargets};
use refpose::gpu::GpuContext;
use refpose::render::Culling;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub(crate) struct BenchRenderArgs {
    /// BOP folder with the can (object 5); the bundled sample by default.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/www/sample"))]
    bop: PathBuf,
    /// Reference image id.
    #[arg(long = "ref", default_value_t = 1107)]
    reference: u32,
    /// Query image id (its crop K and GT translation are used).
    #[arg(long, default_value_t = 79)]
    query: u32,
    /// Mesh pixel stride (the coarse search stage uses a sparser mesh).
    #[arg(long, default_value_t = 1)]
    stride: u32,
    /// Repetitions per configuration (the median is reported).
    #[arg(long, default_value_t = 5)]
    reps: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub(crate) fn run(a: BenchRenderArgs) -> CliResult {
    let pair = PairArgs {
        bop: a.bop.clone(),
        scene: 2,
        obj: 5,
        depth_dir: DepthDir::DepthRender,
        stride: a.stride,
        edge_ratio: 4.0,
    }
    .load(a.reference, a.query)?;
    let ctx = GpuContext::new_blocking()?;
    let raster = Rasterizer::new(&ctx, Culling::Paper);
    let mesh = GpuMesh::new(&ctx, &pair.mesh);
    println!("adapter: {}", ctx.describe());
    println!(
        "mesh: {} vertices, {} triangles; median of {} reps",
        pair.mesh.positions.len(),
        pair.mesh.triangles.len(),
        a.reps
    );
    println!(
        "{:>9} {:>7} {:>7} {:>12}",
        "size", "batch", "poses", "renders/s"
    );
    for (scale, batch) in [(1.0, 1u32), (1.0, 100), (0.25, 1), (0.25, 1000)] {
        let k = pair.loss_k().scaled(scale);
        let n = batch.max(20) as usize;
        let poses: Vec<Pose> = random_rotations(n, 7)
            .into_iter()
            .map(|r| Pose {
                r,
                t: pair.query_gt.t,
            })
            .collect();
        let targets = RenderTargets::new(&ctx, k.width, k.height, batch)?;
        let per_submit = targets.layout.capacity as usize;
        let mut rates = Vec::with_capacity(a.reps);
        for _ in 0..a.reps {
            let start = Instant::now();
            for chunk in poses.chunks(per_submit) {
                let mut enc = ctx.device.create_command_encoder(&Default::default());
                raster.encode(&ctx, &mut enc, &mesh, &k, chunk, &targets)?;
                ctx.queue.submit([enc.finish()]);
                pollster::block_on(ctx.wait_idle())?;
            }
            rates.push(n as f64 / start.elapsed().as_secs_f64());
        }
        println!(
            "{:>9} {:>7} {:>7} {:>12.1}",
            format!("{}x{}", k.height, k.width),
            per_submit,
            n,
            median(rates)
        );
    }
    Ok(())
}
