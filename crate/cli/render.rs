//! `refpose render`: the reference mesh rendered at another image's GT pose, beside that image's real crop.

use super::pair_args::PairArgs;
use super::CliResult;
use clap::{Args, ValueEnum};
use refpose::gpu::raster::{GpuMesh, Rasterizer};
use refpose::gpu::GpuContext;
use refpose::picture;
use refpose::protocol::PaperPair;
use refpose::render::{CameraUniform, Culling, PoseUniform, Rendered};
use std::path::PathBuf;

/// Which rasterizer draws.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum Device {
    /// wgpu (Vulkan natively).
    Gpu,
    /// The CPU twin.
    Cpu,
}

#[derive(Args, Debug)]
pub(crate) struct RenderArgs {
    #[command(flatten)]
    pair: PairArgs,
    /// Reference image id (its depth builds the mesh).
    #[arg(long = "ref")]
    reference: u32,
    /// Image id whose GT pose the mesh is rendered at.
    #[arg(long)]
    pose_from: u32,
    /// Output PNG: render | real crop 2 of `pose_from`.
    #[arg(long)]
    out: PathBuf,
    /// Back-face rule: paper, true or none.
    #[arg(long, default_value = "paper")]
    culling: Culling,
    /// Rasterizer.
    #[arg(long, value_enum, default_value = "gpu")]
    device: Device,
}

/// Renders the pair's mesh at the query's GT pose (model frame mesh, pose = query GT) at the loss size.
pub(crate) fn render_at_gt(
    pair: &PaperPair,
    culling: Culling,
    device: Device,
) -> Result<Rendered, refpose::Error> {
    let k = pair.loss_k();
    match device {
        Device::Cpu => Ok(refpose::cpu::raster::render(
            &pair.mesh,
            &CameraUniform::new(&k, culling),
            &PoseUniform::from(&pair.query_gt),
            culling,
        )),
        Device::Gpu => {
            let ctx = GpuContext::new_blocking()?;
            let raster = Rasterizer::new(&ctx, culling);
            let mesh = GpuMesh::new(&ctx, &pair.mesh);
            let mut out = pollster::block_on(raster.render(&ctx, &mesh, &k, &[pair.query_gt]))?;
            Ok(out.remove(0))
        }
    }
}

pub(crate) fn run(a: RenderArgs) -> CliResult {
    let pair = a.pair.load(a.reference, a.pose_from)?;
    let r = render_at_gt(&pair, a.culling, a.device)?;
    let iou = r.coverage().iou(&pair.query.crop2.mask);
    let img = picture::side_by_side(&[&r.rgb_image(), &picture::to_image(&pair.query.crop2.rgb)]);
    picture::save(&img, &a.out)?;
    println!(
        "{{\"out\": {:?}, \"vertices\": {}, \"triangles\": {}, \"iou_with_query_mask\": {iou:.4}}}",
        a.out.display().to_string(),
        pair.mesh.positions.len(),
        pair.mesh.triangles.len()
    );
    Ok(())
}
