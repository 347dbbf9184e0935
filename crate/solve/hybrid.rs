//! The hybrid scorer (native only): the GPU renders, the CPU cores score. On software adapters
//! (lavapipe), whose compute runs on one thread, this beats the GPU loss kernels. The browser takes the CPU
//! twins on a software adapter and the GPU kernels on a hardware one, so the wasm does not carry it.

use super::score::{batch_size, check_size, CpuLoss, ScoreSetup};
use super::search::Scorer;
use crate::geometry::Pose;
use crate::gpu::raster::{GpuMesh, Rasterizer, RenderTargets, TargetReaders};
use crate::gpu::GpuContext;
use crate::Error;

/// Bytes of one atlas texture a batch may use: the scorer copies every batch to the CPU, so small enough that the copy
/// stays in cache and the adapter renders the next batch while the cores score this one.
const HYBRID_ATLAS_BUDGET: u64 = 8 << 20;

/// Renders on the GPU, reads the batch back and computes the loss on the CPU cores. On software
/// adapters (lavapipe, SwiftShader), whose compute runs on one thread, this beats the GPU loss kernels.
pub struct HybridScorer<'a> {
    ctx: &'a GpuContext,
    setup: ScoreSetup<'a>,
    raster: Rasterizer,
    mesh: GpuMesh,
    targets: RenderTargets,
    readers: TargetReaders,
    loss: CpuLoss,
}

impl<'a> HybridScorer<'a> {
    /// Uploads the mesh and precomputes the target statistics.
    pub fn new(ctx: &'a GpuContext, setup: ScoreSetup<'a>) -> Result<Self, Error> {
        check_size(&setup)?;
        let targets = RenderTargets::new(
            ctx,
            setup.target.width,
            setup.target.height,
            batch_size(&setup, HYBRID_ATLAS_BUDGET),
        )?;
        Ok(Self {
            ctx,
            raster: Rasterizer::new(ctx, setup.config.culling),
            mesh: GpuMesh::new(ctx, setup.mesh),
            readers: targets.readers(ctx),
            targets,
            loss: CpuLoss::new(&setup)?,
            setup,
        })
    }
}

impl HybridScorer<'_> {
    /// Records and submits the render of `poses` and the copy of the atlases; returns at once.
    async fn submit(&self, poses: &[Pose]) -> Result<(), Error> {
        let ctx = self.ctx;
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped(|| {
            self.raster.encode(
                ctx,
                &mut enc,
                &self.mesh,
                &self.setup.k,
                poses,
                &self.targets,
            )
        })
        .await??;
        self.targets.submit_with_copy(ctx, enc, &self.readers);
        Ok(())
    }
}

impl Scorer for HybridScorer<'_> {
    /// Pipelined: the adapter renders batch k + 1 while the CPU cores score batch k.
    async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
        let mut out = Vec::with_capacity(poses.len());
        let chunks: Vec<&[Pose]> = poses
            .chunks(self.targets.layout.capacity as usize)
            .collect();
        if let Some(first) = chunks.first() {
            self.submit(first).await?;
        }
        for (k, chunk) in chunks.iter().enumerate() {
            let images = self.readers.collect(self.ctx, self.targets.layout).await?;
            if let Some(next) = chunks.get(k + 1) {
                self.submit(next).await?;
            }
            let tiles: Vec<u32> = (0..chunk.len() as u32).collect();
            let (loss, setup) = (&self.loss, &self.setup);
            out.extend(crate::parallel::map(&tiles, |&i| {
                loss.loss(setup, &images.tile_planar(i))
            })?);
        }
        Ok(out)
    }
}
