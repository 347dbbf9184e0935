//! `refpose bench render`: renders per second of the LM-O can mesh, unbatched (one pose per submission)
//! and batched (one atlas of poses per submission), at the loss size 360x480 and at 90x120.

use super::sample::{median, SampleArgs};
use super::CliResult;
use clap::Args;
use refpose::geometry::rotation::random_rotations;
use refpose::geometry::Pose;
use refpose::gpu::raster::{GpuMesh, Rasterizer, RenderTargets};
use refpose::gpu::GpuContext;
use refpose::render::Culling;
use std::time::Instant;

#[derive(Args, Debug)]
pub(crate) struct BenchRenderArgs {
    #[command(flatten)]
    sample: SampleArgs,
    /// Mesh pixel stride (the coarse search stage uses a sparser mesh).
    #[arg(long, default_value_t = 1)]
    stride: u32,
    /// Repetitions per configuration (the median is reported).
    #[arg(long, default_value_t = 5)]
    reps: usize,
}

pub(crate) fn run(a: BenchRenderArgs) -> CliResult {
    let pair = a.sample.load(a.stride)?;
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
