//! Scorers: render rotations of the mesh and compare them with the query, L = w_rgb (1 - MS-SSIM(rgb)) +
//! w_sem (1 - MS-SSIM(sem)). The GPU scorer renders a batch into an atlas and runs the loss kernels on it in
//! the same submission, reading back only the scores; the CPU scorer is its twin.

use super::config::SearchConfig;
use super::refine::GradientScorer;
use super::search::Scorer;
use super::target::{planar, LossTarget};
use crate::cpu::msssim::{ImageBox, Target};
use crate::cpu::raster::{render_box_at, BoxRender};
use crate::cpu::raster_backward::PoseGradient;
use crate::geometry::{Intrinsics, Pose};
use crate::gpu::msssim::{AtlasBatch, MsSsim, OutSlot};
use crate::gpu::raster::{GpuMesh, Rasterizer, RenderTargets};
use crate::gpu::raster_backward::{RasterBackward, TERMS};
use crate::gpu::readback::read_f32;
use crate::gpu::{GpuContext, GpuError};
use crate::mesh::Mesh;
use crate::protocol::Pair;
use crate::render::{CameraUniform, PoseUniform};
use crate::Error;
use std::future::Future;
use std::pin::Pin;

/// What a scorer needs besides the device: mesh, camera, target and loss weights.
#[derive(Debug, Clone)]
pub struct ScoreSetup<'a> {
    /// The mesh to render.
    pub mesh: &'a Mesh,
    /// Intrinsics at the target's size.
    pub k: Intrinsics,
    /// The query images.
    pub target: &'a LossTarget,
    /// Loss variant and weights, culling rule.
    pub config: &'a SearchConfig,
}

impl<'a> ScoreSetup<'a> {
    /// The setup of a pair's full-size loss: its mesh at the loss size's K against `target` (the pair's
    /// [`LossTarget::of_pair`]).
    pub fn of_pair(pair: &'a Pair, target: &'a LossTarget, config: &'a SearchConfig) -> Self {
        Self {
            mesh: &pair.mesh,
            k: pair.loss_k(),
            target,
            config,
        }
    }

    fn weights(&self) -> (f32, Option<f32>) {
        let sem = self.target.sem.as_ref().map(|_| self.config.w_sem);
        (self.config.w_rgb, sem)
    }

    fn loss(&self, ms_rgb: f32, ms_sem: Option<f32>) -> f32 {
        let (w_rgb, w_sem) = self.weights();
        w_rgb * (1.0 - ms_rgb) + w_sem.zip(ms_sem).map_or(0.0, |(w, m)| w * (1.0 - m))
    }
}

/// Bytes of one atlas texture per tile.
fn tile_bytes(setup: &ScoreSetup<'_>) -> u64 {
    u64::from(setup.target.width) * u64::from(setup.target.height) * 16
}

/// Poses per batch: as many tiles as fit `budget` bytes of one atlas.
pub(super) fn batch_size(setup: &ScoreSetup<'_>, budget: u64) -> u32 {
    (budget / tile_bytes(setup)).clamp(1, 1024) as u32
}

/// The MS-SSIM kernels of the RGB group and, when the target has one, the semantic group.
fn loss_groups(
    ctx: &GpuContext,
    setup: &ScoreSetup<'_>,
) -> Result<(MsSsim, Option<MsSsim>), GpuError> {
    let (w, h) = (setup.target.width, setup.target.height);
    let group = |target: &[f32]| -> Result<MsSsim, GpuError> {
        let mut m = MsSsim::new(ctx, setup.config.variant, h, w)?;
        m.set_target(ctx, target)?;
        Ok(m)
    };
    Ok((
        group(&setup.target.rgb)?,
        setup.target.sem.as_deref().map(group).transpose()?,
    ))
}

pub(super) fn check_size(setup: &ScoreSetup<'_>) -> Result<(), Error> {
    let (w, h) = (setup.target.width, setup.target.height);
    if (setup.k.width, setup.k.height) != (w, h) {
        return Err(Error::Config(format!(
            "intrinsics are for {}x{} but the loss target is {w}x{h}",
            setup.k.width, setup.k.height
        )));
    }
    Ok(())
}

/// What both GPU scorers hold: the mesh and pipelines, render targets for `tiles` poses, the MS-SSIM
/// kernels with their targets, and a buffer of 2 values (RGB, semantic) per tile.
struct GpuLoss<'a> {
    ctx: &'a GpuContext,
    setup: ScoreSetup<'a>,
    raster: Rasterizer,
    mesh: GpuMesh,
    targets: RenderTargets,
    rgb: MsSsim,
    sem: Option<MsSsim>,
    values: wgpu::Buffer,
}

impl<'a> GpuLoss<'a> {
    /// Allocates outside any error scope: a caller that retries after running out of memory opens one.
    fn new(ctx: &'a GpuContext, setup: ScoreSetup<'a>, tiles: u32) -> Result<Self, Error> {
        check_size(&setup)?;
        let (w, h) = (setup.target.width, setup.target.height);
        let targets = RenderTargets::new(ctx, w, h, tiles)?;
        let (rgb, sem) = loss_groups(ctx, &setup)?;
        let values = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("loss values"),
            size: 8 * u64::from(targets.layout.capacity),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Ok(Self {
            ctx,
            raster: Rasterizer::new(ctx, setup.config.culling),
            mesh: GpuMesh::new(ctx, setup.mesh),
            setup,
            targets,
            rgb,
            sem,
            values,
        })
    }

    /// Records `record` into one encoder inside the error scopes, with views of the RGB and the
    /// semantic targets, and submits it.
    async fn submit(
        &self,
        record: impl FnOnce(&mut wgpu::CommandEncoder, [&wgpu::TextureView; 2]) -> Result<(), GpuError>,
    ) -> Result<(), Error> {
        let ctx = self.ctx;
        let rgb_view = self.targets.rgb.create_view(&Default::default());
        let sem_view = self.targets.sem.create_view(&Default::default());
        ctx.scoped(|| -> Result<(), GpuError> {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            record(&mut enc, [&rgb_view, &sem_view])?;
            ctx.queue.submit([enc.finish()]);
            Ok(())
        })
        .await??;
        Ok(())
    }

    /// Tiles `0..count` of the targets as an MS-SSIM batch.
    fn batch<'v>(&self, view: &'v wgpu::TextureView, count: u32) -> AtlasBatch<'v> {
        AtlasBatch {
            view,
            layout: self.targets.layout,
            first: 0,
            count,
        }
    }
}

/// Scores on the GPU.
pub struct GpuScorer<'a>(GpuLoss<'a>);

impl<'a> GpuScorer<'a> {
    /// Uploads the mesh and the target and builds the pipelines inside the error scopes, with render
    /// targets for as many poses as the device's batch budget holds: where they find no memory, for half
    /// as many, down to one.
    pub async fn new(ctx: &'a GpuContext, setup: ScoreSetup<'a>) -> Result<Self, Error> {
        loop {
            let tiles = batch_size(&setup, ctx.batch_bytes());
            let built = ctx.scoped(|| GpuLoss::new(ctx, setup.clone(), tiles)).await;
            match built.map_err(Error::Gpu).and_then(|b| b) {
                Err(Error::Gpu(GpuError::OutOfMemory(why))) => {
                    ctx.shrink_batches(tiles, tile_bytes(&setup), &why)?;
                }
                built => return built.map(Self),
            }
        }
    }

    /// Renders one batch (at most the atlas capacity) and runs the loss on it in one submission.
    async fn batch(&self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
        let core = &self.0;
        let ctx = core.ctx;
        let cap = core.targets.layout.capacity;
        let count = poses.len() as u32;
        core.submit(|enc, [rgb_view, sem_view]| {
            let (mesh, k) = (&core.mesh, &core.setup.k);
            core.raster
                .encode(ctx, enc, mesh, k, poses, &core.targets)?;
            let slot = |offset_elems| OutSlot {
                buffer: &core.values,
                offset_elems,
            };
            core.rgb
                .encode(ctx, enc, &core.batch(rgb_view, count), slot(0))?;
            if let Some(sem) = &core.sem {
                sem.encode(ctx, enc, &core.batch(sem_view, count), slot(cap))?;
            }
            Ok(())
        })
        .await?;
        let v = read_f32(ctx, &core.values, 2 * cap as usize).await?;
        let sem = core.sem.as_ref().map(|_| &v[cap as usize..]);
        Ok((0..count as usize)
            .map(|i| core.setup.loss(v[i], sem.map(|s| s[i])))
            .collect())
    }
}

impl Scorer for GpuScorer<'_> {
    /// Batch by batch; a batch the device finds no memory for is scored again in smaller ones.
    async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
        let mut out = Vec::with_capacity(poses.len());
        while out.len() < poses.len() {
            let rest = &poses[out.len()..];
            let chunk = &rest[..rest.len().min(self.report_every())];
            match self.batch(chunk).await {
                Err(Error::Gpu(GpuError::OutOfMemory(why))) => {
                    let core = &self.0;
                    let tiles = core.targets.layout.capacity;
                    core.ctx
                        .shrink_batches(tiles, tile_bytes(&core.setup), &why)?;
                    core.targets.destroy();
                    *self = Self::new(core.ctx, core.setup.clone()).await?;
                }
                scored => out.extend(scored?),
            }
        }
        Ok(out)
    }

    fn report_every(&self) -> usize {
        self.0.targets.layout.capacity as usize
    }
}

/// Loss and pose gradient on the GPU: id render, MS-SSIM backward, rasterizer backward, one submission,
/// 14 floats read back.
pub struct GpuGradientScorer<'a> {
    core: GpuLoss<'a>,
    grads: wgpu::Buffer,
    backward: RasterBackward,
}

impl<'a> GpuGradientScorer<'a> {
    /// Uploads the mesh and the target and builds the pipelines.
    pub fn new(ctx: &'a GpuContext, setup: ScoreSetup<'a>) -> Result<Self, Error> {
        let (w, h) = (setup.target.width, setup.target.height);
        Ok(Self {
            core: GpuLoss::new(ctx, setup, 1)?,
            grads: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("attribute gradients"),
                size: 24 * u64::from(w * h),
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            backward: RasterBackward::new(ctx, w, h),
        })
    }
}

impl GradientScorer for GpuGradientScorer<'_> {
    async fn loss_and_gradient(&mut self, pose: &Pose) -> Result<(f32, PoseGradient), Error> {
        let core = &self.core;
        let ctx = core.ctx;
        let plane = core.setup.target.width * core.setup.target.height;
        let (w_rgb, w_sem) = core.setup.weights();
        core.submit(|enc, [rgb_view, sem_view]| {
            let (mesh, k) = (&core.mesh, &core.setup.k);
            core.raster
                .encode_ids(ctx, enc, mesh, k, pose, &core.targets)?;
            let slot = |buffer, offset_elems| OutSlot {
                buffer,
                offset_elems,
            };
            core.rgb.encode_grad(
                ctx,
                enc,
                &core.batch(rgb_view, 1),
                slot(&core.values, 0),
                slot(&self.grads, 0),
            )?;
            if let Some(sem) = &core.sem {
                sem.encode_grad(
                    ctx,
                    enc,
                    &core.batch(sem_view, 1),
                    slot(&core.values, 1),
                    slot(&self.grads, 3 * plane),
                )?;
            }
            let scale = [-w_rgb, -w_sem.unwrap_or(0.0)];
            self.backward
                .encode(ctx, enc, mesh, k, pose, &core.targets, &self.grads, scale)?;
            Ok(())
        })
        .await?;
        let v = read_f32(ctx, &core.values, 2).await?;
        let g = read_f32(ctx, &self.backward.total, TERMS).await?;
        let loss = core.setup.loss(v[0], core.sem.as_ref().map(|_| v[1]));
        let mut grad = PoseGradient::default();
        for i in 0..3 {
            for j in 0..3 {
                grad.d_r[i][j] = g[3 * i + j] as f64;
            }
            grad.d_t[i] = g[9 + i] as f64;
        }
        Ok((loss, grad))
    }
}

/// The loss of a rendered image on the CPU (the twin of the MS-SSIM kernels).
pub(crate) struct CpuLoss {
    rgb: Target,
    sem: Option<Target>,
}

impl CpuLoss {
    pub(crate) fn new(setup: &ScoreSetup<'_>) -> Result<Self, Error> {
        let (w, h) = (setup.target.width as usize, setup.target.height as usize);
        Ok(Self {
            rgb: Target::new(&setup.target.rgb, h, w)?,
            sem: setup
                .target
                .sem
                .as_deref()
                .map(|t| Target::new(t, h, w))
                .transpose()?,
        })
    }

    /// Each group's MS-SSIM of a render given as the boxes of its RGB and semantic images: the RGB
    /// group's, and the semantic group's when the target has one.
    pub(crate) fn groups(
        &self,
        setup: &ScoreSetup<'_>,
        [rgb, sem]: [ImageBox<'_>; 2],
    ) -> Result<(f32, Option<f32>), Error> {
        let variant = setup.config.variant;
        let ms = |t: &Target, x: &ImageBox<'_>| -> Result<f32, Error> {
            Ok(t.ms_ssim_f32_box(x, variant)? as f32)
        };
        let ms_rgb = ms(&self.rgb, &rgb)?;
        let ms_sem = self.sem.as_ref().map(|t| ms(t, &sem)).transpose()?;
        Ok((ms_rgb, ms_sem))
    }

    /// The loss of a render given as planar `[3][h][w]` RGB and semantic images.
    #[cfg(not(target_arch = "wasm32"))]
    pub(super) fn loss(
        &self,
        setup: &ScoreSetup<'_>,
        images: &[Vec<f32>; 2],
    ) -> Result<f32, Error> {
        let (h, w) = (setup.target.height as usize, setup.target.width as usize);
        let boxes = images.each_ref().map(|x| ImageBox::whole(x, h, w));
        let (ms_rgb, ms_sem) = self.groups(setup, boxes)?;
        Ok(setup.loss(ms_rgb, ms_sem))
    }
}

/// The CPU twin of `GpuScorer`: the CPU rasterizer and the CPU MS-SSIM.
pub struct CpuScorer<'a> {
    setup: ScoreSetup<'a>,
    loss: CpuLoss,
}

impl<'a> CpuScorer<'a> {
    /// Precomputes the target statistics.
    pub fn new(setup: ScoreSetup<'a>) -> Result<Self, Error> {
        Ok(Self {
            loss: CpuLoss::new(&setup)?,
            setup,
        })
    }
}

/// One render's group MS-SSIMs: RGB, and semantic where the loss has it.
pub(crate) type Groups = (f32, Option<f32>);

/// The CPU twins' group MS-SSIMs ([`CpuLoss::groups`]) of `poses` under `setup`, whose target's
/// statistics `loss` holds, each with what `also` reads from the same render.
pub(crate) fn cpu_groups<R: Send>(
    setup: &ScoreSetup<'_>,
    loss: &CpuLoss,
    poses: &[Pose],
    also: impl Fn(&BoxRender) -> R + Sync,
) -> Result<Vec<(Groups, R)>, Error> {
    crate::parallel::map(poses, |pose| {
        let r = render_box_at(setup.mesh, &setup.k, pose, setup.config.culling);
        let cut = |data| ImageBox {
            r0: r.y0,
            c0: r.x0,
            rows: r.rows,
            cols: r.cols,
            data,
        };
        Ok((loss.groups(setup, [cut(&r.rgb), cut(&r.sem)])?, also(&r)))
    })
}

/// The CPU twins' losses of `poses` under `setup`, whose target's statistics `loss` holds.
pub(crate) fn cpu_losses(
    setup: &ScoreSetup<'_>,
    loss: &CpuLoss,
    poses: &[Pose],
) -> Result<Vec<f32>, Error> {
    let groups = cpu_groups(setup, loss, poses, |_| ())?;
    Ok(groups
        .into_iter()
        .map(|((r, s), ())| setup.loss(r, s))
        .collect())
}

/// One group's MS-SSIM of a render (RGB or semantic, interleaved with coverage) and the loss's
/// gradient with respect to its pixels, `[3][h][w]`, `weight` the group's loss weight. Only covered
/// pixels carry a pose gradient, and the lit box holds all of them but covered pixels of pure black at
/// its edge, whose triangles (black corners) have none.
fn group_gradient(
    target: &Target,
    weight: f32,
    image: &[[f32; 4]],
    variant: crate::cpu::msssim::Variant,
) -> Result<(f32, Vec<f32>), Error> {
    let (m, g) = target.ms_ssim_grad_lit(&planar(image), variant)?;
    Ok((m as f32, g.iter().map(|g| -weight * *g as f32).collect()))
}

/// A group's MS-SSIM and gradient computed elsewhere (a helper worker's semantic group).
pub type GroupGradient<'a> = Pin<Box<dyn Future<Output = Result<(f32, Vec<f32>), Error>> + 'a>>;

impl CpuLoss {
    /// The semantic group's [`group_gradient`] of a render, when the loss has one.
    pub(crate) fn semantic_gradient(
        &self,
        setup: &ScoreSetup<'_>,
        image: &crate::render::Rendered,
    ) -> Result<Option<(f32, Vec<f32>)>, Error> {
        let (_, w_sem) = setup.weights();
        self.sem
            .as_ref()
            .zip(w_sem)
            .map(|(t, w)| group_gradient(t, w, &image.sem, setup.config.variant))
            .transpose()
    }
}

impl CpuScorer<'_> {
    /// Whether the loss has a semantic group (the setup's target has a semantic map).
    pub(crate) fn has_semantic(&self) -> bool {
        self.setup.weights().1.is_some()
    }

    /// The loss and its pose gradient at `pose`; the semantic group's part from `semantic` when given
    /// (computed elsewhere meanwhile), else here, beside the RGB group on a second core.
    pub(crate) async fn gradient_sharing(
        &self,
        pose: &Pose,
        semantic: Option<GroupGradient<'_>>,
    ) -> Result<(f32, PoseGradient), Error> {
        let setup = &self.setup;
        let culling = setup.config.culling;
        let camera = CameraUniform::new(&setup.k, culling);
        let pose_u = PoseUniform::from(pose);
        let (img, ids) = crate::cpu::raster::render_with_ids(setup.mesh, &camera, &pose_u, culling);
        let (variant, (w_rgb, _)) = (setup.config.variant, setup.weights());
        let rgb = || group_gradient(&self.loss.rgb, w_rgb, &img.rgb, variant);
        let groups = match semantic {
            Some(sem) => {
                let rgb = rgb()?;
                vec![rgb, sem.await?]
            }
            None => {
                let jobs = [true, false];
                let out = crate::parallel::map(&jobs, |&is_rgb| {
                    if is_rgb {
                        rgb().map(Some)
                    } else {
                        self.loss.semantic_gradient(setup, &img)
                    }
                })?;
                out.into_iter().flatten().collect()
            }
        };
        let plane = img.rgb.len();
        let mut d_attr = vec![0.0f32; 6 * plane];
        for ((_, d), out) in groups.iter().zip(d_attr.chunks_exact_mut(3 * plane)) {
            if d.len() != out.len() {
                return Err(Error::Helper(format!(
                    "a gradient of {} values for {} pixels",
                    d.len(),
                    plane
                )));
            }
            out.copy_from_slice(d);
        }
        let ms_rgb = groups[0].0;
        let ms_sem = groups.get(1).map(|g| g.0);
        let grad =
            crate::cpu::raster_backward::pose_gradient(&camera, &pose_u, setup.mesh, &ids, &d_attr);
        Ok((setup.loss(ms_rgb, ms_sem), grad))
    }
}

impl GradientScorer for CpuScorer<'_> {
    async fn loss_and_gradient(&mut self, pose: &Pose) -> Result<(f32, PoseGradient), Error> {
        self.gradient_sharing(pose, None).await
    }
}

impl Scorer for CpuScorer<'_> {
    async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
        cpu_losses(&self.setup, &self.loss, poses)
    }
}
