//! `refpose render`: the reference mesh rendered at another image's GT pose, beside that image's real crop.

use super::pair_args::PairArgs;
use super::CliResult;
use clap::{Args, ValueEnum};
use refpose::geometry::Pose;
use refpose::gpu::raster::{GpuMesh, Rasterizer};
use refpose::gpu::GpuContext;
use refpose::picture;
use refpose::protocol::BopPair;
use refpose::render::{Culling, Rendered};
use refpose::solve::estimate::Backend;
use std::path::PathBuf;

/// Who renders (and, for the solver, scores).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Device {
    /// The GPU kernels on a hardware adapter; the CPU twins on a software one (lavapipe) or when
    /// there is no adapter.
    Auto,
    /// wgpu (Vulkan natively) renders and scores.
    Gpu,
    /// wgpu renders, the CPU scores.
    Hybrid,
    /// The CPU twins.
    Cpu,
}

impl Device {
    /// The GPU context this choice needs: none for `cpu`; for `auto` none (with a note) if no adapter is found.
    pub(crate) fn context(self) -> Result<Option<GpuContext>, refpose::gpu::GpuError> {
        match self {
            Device::Cpu => Ok(None),
            Device::Gpu | Device::Hybrid => GpuContext::new_blocking().map(Some),
            Device::Auto => match GpuContext::new_blocking() {
                Ok(c) => Ok(Some(c)),
                Err(e) => {
                    eprintln!("note: {e}\nnote: falling back to the CPU twins");
                    Ok(None)
                }
            },
        }
    }

    /// The solver backend for this choice and context.
    pub(crate) fn backend(self, ctx: Option<&GpuContext>) -> Backend<'_> {
        match (self, ctx) {
            (Device::Gpu, Some(c)) => Backend::Gpu(c),
            (Device::Hybrid, Some(c)) => Backend::Hybrid(c),
            (_, ctx) => Backend::auto(ctx),
        }
    }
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
    /// Rasterizer: gpu or cpu (the CPU twin); auto and hybrid render on the GPU.
    #[arg(long, value_enum, default_value = "auto")]
    device: Device,
}

/// Renders the pair's mesh (model frame) at `pose` at the loss size: on the GPU when a context is given,
/// else with the CPU twin.
pub(crate) fn render_at(
    pair: &BopPair,
    pose: &Pose,
    culling: Culling,
    ctx: Option<&GpuContext>,
) -> Result<Rendered, refpose::Error> {
    let k = pair.loss_k();
    match ctx {
        None => Ok(refpose::cpu::raster::render_at(
            &pair.mesh, &k, pose, culling,
        )),
        Some(ctx) => {
            let raster = Rasterizer::new(ctx, culling);
            let mesh = GpuMesh::new(ctx, &pair.mesh);
            let mut out =
                pollster::block_on(raster.render(ctx, &mesh, &k, std::slice::from_ref(pose)))?;
            Ok(out.remove(0))
        }
    }
}

pub(crate) fn run(a: RenderArgs) -> CliResult {
    let pair = a.pair.load(a.reference, a.pose_from)?;
    let ctx = match a.device {
        Device::Cpu => None,
        _ => Some(GpuContext::new_blocking()?),
    };
    let r = render_at(&pair, &pair.gt_pose(), a.culling, ctx.as_ref())?;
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
