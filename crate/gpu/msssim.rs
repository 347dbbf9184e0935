//! MS-SSIM on the GPU, batched: N rendered images, read from an atlas texture, against one target;
//! one value per image, and for a few images the gradient d(ms_ssim)/d(pixel). Everything is
//! recorded into the caller's command encoder, so rendering and loss go in one submission.
//!
//! Per chunk of images (sized so every buffer fits one storage binding, see `plan`): `gather`
//! copies the tiles into level 0 of a pyramid; per level `level_sums` blurs and reduces each
//! block of the cs/ssim map to a partial sum and `pool` makes the next level; `combine`
//! reduces the partials to means and applies the variant. Backward adds, from the last level
//! down, `level_grad` (per-pixel derivatives) and `grad_level` (transposed blur plus unpooling).
//! The CPU twin in `crate::cpu::msssim` does the same steps and precomputes the target's
//! statistics.
//!
//! Apart from bind groups, each call allocates only one small uniform buffer holding its chunks'
//! parameters: they must be ordered with the caller's other commands (two calls in one encoder,
//! e.g. an RGB and a semantic group, must not see each other's parameters), which
//! `queue.write_buffer` would not give. All intermediates are allocated once, in [`MsSsim::new`].

mod kernels;
mod plan;
mod upload;

pub use crate::cpu::msssim::Variant;
pub use upload::upload_atlas;

use self::kernels::Kernels;
use self::plan::{groups, ChunkUniform, Plan, BLOCK_H, BLOCK_W, SLOT, STATS, TILE};
use crate::cpu::msssim::{Target, CHANNELS, LEVELS};
use crate::gpu::readback::read_f32;
use crate::gpu::{AtlasLayout, GpuContext, GpuError};

/// Images in an atlas texture: tiles `first .. first + count` of `layout`. The texture is
/// Rgba32Float with TEXTURE_BINDING; channels `.rgb` are the image.
#[derive(Debug, Clone, Copy)]
pub struct AtlasBatch<'a> {
    /// A view of the whole atlas texture.
    pub view: &'a wgpu::TextureView,
    /// Its layout; tiles must be the size given to [`MsSsim::new`].
    pub layout: AtlasLayout,
    /// First tile.
    pub first: u32,
    /// Number of images.
    pub count: u32,
}

/// Where results go: f32 elements from `offset_elems` on in `buffer`.
#[derive(Debug, Clone, Copy)]
pub struct OutSlot<'a> {
    /// Values need STORAGE usage, gradients COPY_DST.
    pub buffer: &'a wgpu::Buffer,
    /// Offset in f32 elements.
    pub offset_elems: u32,
}

/// The kernels and buffers for one image size, variant and target.
pub struct MsSsim {
    plan: Plan,
    kernels: Kernels,
    target: wgpu::Buffer,
    grad: wgpu::Buffer,
    own_group: wgpu::BindGroup,
    target_set: bool,
}

/// One chunk of a call: `count` images from `start` images into the batch.
struct Chunk {
    start: u32,
    count: u32,
}

fn whole(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
}

fn storage(ctx: &GpuContext, label: &str, len: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        // A binding is never empty.
        size: 4 * len.max(1),
        usage: wgpu::BufferUsages::STORAGE | extra,
        mapped_at_creation: false,
    })
}

impl MsSsim {
    /// Kernels and buffers for `height` x `width` images; fails if the image is below the 5-level
    /// minimum (161 px a side) or does not fit the device's storage bindings.
    pub fn new(
        ctx: &GpuContext,
        variant: Variant,
        height: u32,
        width: u32,
    ) -> Result<Self, GpuError> {
        let max_binding = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let plan = Plan::new(height, width, max_binding)?;
        let kernels = Kernels::new(&ctx.device, variant);
        let none = wgpu::BufferUsages::empty();
        let pyr = storage(ctx, "msssim pyramid", plan.pyr_len, none);
        let target = storage(
            ctx,
            "msssim target",
            plan.target_len,
            wgpu::BufferUsages::COPY_DST,
        );
        let partials = storage(ctx, "msssim partials", plan.partials_len, none);
        let stats = storage(
            ctx,
            "msssim stats",
            u64::from(plan.forward_cap * STATS),
            none,
        );
        let gmap = storage(ctx, "msssim derivative maps", plan.gmap_len, none);
        let grad = storage(
            ctx,
            "msssim gradient",
            plan.grad_len,
            wgpu::BufferUsages::COPY_SRC,
        );
        let mut slots = vec![0u8; (SLOT as usize) * LEVELS];
        for (l, level) in plan.levels.iter().enumerate() {
            let at = l * SLOT as usize;
            slots[at..at + std::mem::size_of_val(level)].copy_from_slice(bytemuck::bytes_of(level));
        }
        let levels = ctx.buffer_with("msssim levels", &slots, wgpu::BufferUsages::UNIFORM);
        let own_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("msssim own"),
            layout: &kernels.own,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &levels,
                        offset: 0,
                        size: wgpu::BufferSize::new(
                            std::mem::size_of::<plan::LevelUniform>() as u64
                        ),
                    }),
                },
                whole(1, &pyr),
                whole(2, &target),
                whole(3, &partials),
                whole(4, &stats),
                whole(5, &gmap),
                whole(6, &grad),
                whole(7, &levels),
            ],
        });
        Ok(Self {
            plan,
            kernels,
            target,
            grad,
            own_group,
            target_set: false,
        })
    }

    /// Images per internal chunk of a forward call (intermediates are sized for this many).
    pub fn chunk_size(&self) -> u32 {
        self.plan.forward_cap
    }

    /// Sets the target, `[3][height][width]` in [0, 1]. Its statistics are computed on the CPU
    /// (the twin) and uploaded with `queue.write_buffer`, so it applies from the next submission.
    pub fn set_target(&mut self, ctx: &GpuContext, target: &[f32]) -> Result<(), GpuError> {
        let d = self.plan.dims[0];
        let t = Target::new(target, d.h, d.w).map_err(|e| GpuError::Limits(e.to_string()))?;
        ctx.queue
            .write_buffer(&self.target, 0, bytemuck::cast_slice(&t.packed()));
        self.target_set = true;
        Ok(())
    }

    /// Records the MS-SSIM of every image of `batch` against the target: image `i`'s value goes to
    /// `out.buffer[out.offset_elems + i]` (STORAGE usage).
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        batch: &AtlasBatch<'_>,
        out: OutSlot<'_>,
    ) -> Result<(), GpuError> {
        self.check(batch)?;
        check_slot(
            out,
            wgpu::BufferUsages::STORAGE,
            u64::from(batch.count),
            storage_reach(ctx),
            "values",
        )?;
        let chunks = chunks(batch.count, self.plan.forward_cap);
        let call_group = self.call_group(ctx, batch, out, &chunks);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("msssim"),
            timestamp_writes: None,
        });
        for (k, chunk) in chunks.iter().enumerate() {
            pass.set_bind_group(1, &call_group, &[(k as u64 * SLOT) as u32]);
            self.forward(&mut pass, chunk.count);
        }
        Ok(())
    }

    /// Records values (as [`MsSsim::encode`]) and gradients: d(ms_ssim)/d(pixel) of image `i`,
    /// `[3][h][w]` f32, at `grad.buffer[grad.offset_elems + i * 3 * h * w ..]` (COPY_DST usage).
    /// Meant for one or a few images (it runs in small chunks: the derivative maps are large).
    pub fn encode_grad(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        batch: &AtlasBatch<'_>,
        values: OutSlot<'_>,
        grad: OutSlot<'_>,
    ) -> Result<(), GpuError> {
        self.check(batch)?;
        let image_len = self.plan.image_len();
        check_slot(
            values,
            wgpu::BufferUsages::STORAGE,
            u64::from(batch.count),
            storage_reach(ctx),
            "values",
        )?;
        check_slot(
            grad,
            wgpu::BufferUsages::COPY_DST,
            u64::from(batch.count) * image_len,
            u64::MAX,
            "gradients",
        )?;
        let chunks = chunks(batch.count, self.plan.grad_cap);
        let call_group = self.call_group(ctx, batch, values, &chunks);
        for (k, chunk) in chunks.iter().enumerate() {
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("msssim grad"),
                    timestamp_writes: None,
                });
                pass.set_bind_group(1, &call_group, &[(k as u64 * SLOT) as u32]);
                self.forward(&mut pass, chunk.count);
                let z = chunk.count * CHANNELS as u32;
                for (l, lv) in self.plan.levels.iter().enumerate().rev() {
                    self.dispatch(
                        &mut pass,
                        &self.kernels.level_grad,
                        l,
                        [lv.tiles_x, lv.tiles_y, z],
                    );
                    let (gx, gy) = (
                        groups(lv.w as usize, BLOCK_W),
                        groups(lv.h as usize, BLOCK_H),
                    );
                    self.dispatch(&mut pass, &self.kernels.grad_level, l, [gx, gy, z]);
                }
            }
            // Level 0 of the gradient pyramid is [image][3][h][w] from offset 0.
            encoder.copy_buffer_to_buffer(
                &self.grad,
                0,
                grad.buffer,
                4 * (u64::from(grad.offset_elems) + u64::from(chunk.start) * image_len),
                4 * u64::from(chunk.count) * image_len,
            );
        }
        Ok(())
    }

    /// Convenience: submits [`MsSsim::encode`] on its own and reads the values back.
    pub async fn score(
        &self,
        ctx: &GpuContext,
        batch: &AtlasBatch<'_>,
    ) -> Result<Vec<f32>, GpuError> {
        let n = u64::from(batch.count);
        let out = storage(ctx, "msssim values", n, wgpu::BufferUsages::COPY_SRC);
        ctx.scoped(|| {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            let slot = OutSlot {
                buffer: &out,
                offset_elems: 0,
            };
            self.encode(ctx, &mut encoder, batch, slot)?;
            ctx.queue.submit([encoder.finish()]);
            Ok::<(), GpuError>(())
        })
        .await??;
        read_f32(ctx, &out, batch.count as usize).await
    }

    /// Convenience: submits [`MsSsim::encode_grad`] on its own and reads values and gradients
    /// (`[image][3][h][w]`) back.
    pub async fn score_and_grad(
        &self,
        ctx: &GpuContext,
        batch: &AtlasBatch<'_>,
    ) -> Result<(Vec<f32>, Vec<f32>), GpuError> {
        let n = u64::from(batch.count);
        let grad_len = n * self.plan.image_len();
        let values = storage(ctx, "msssim values", n, wgpu::BufferUsages::COPY_SRC);
        let grads = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("msssim gradients"),
            size: 4 * grad_len.max(1),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        ctx.scoped(|| {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            let slot = |buffer| OutSlot {
                buffer,
                offset_elems: 0,
            };
            self.encode_grad(ctx, &mut encoder, batch, slot(&values), slot(&grads))?;
            ctx.queue.submit([encoder.finish()]);
            Ok::<(), GpuError>(())
        })
        .await??;
        let v = read_f32(ctx, &values, batch.count as usize).await?;
        let g = read_f32(ctx, &grads, grad_len as usize).await?;
        Ok((v, g))
    }

    /// Gather, the levels and pooling, combine: values into `out`, coefficients into `stats`.
    fn forward(&self, pass: &mut wgpu::ComputePass<'_>, count: u32) {
        let k = &self.kernels;
        let lv0 = self.plan.levels[0];
        let z = count * CHANNELS as u32;
        self.dispatch(
            pass,
            &k.gather,
            0,
            [
                groups(lv0.w as usize, TILE),
                groups(lv0.h as usize, TILE),
                count,
            ],
        );
        for (l, lv) in self.plan.levels.iter().enumerate() {
            self.dispatch(pass, &k.level_sums, l, [lv.tiles_x, lv.tiles_y, z]);
            if l + 1 < LEVELS {
                self.dispatch(
                    pass,
                    &k.pool,
                    l,
                    [
                        groups(lv.nw as usize, TILE),
                        groups(lv.nh as usize, TILE),
                        z,
                    ],
                );
            }
        }
        self.dispatch(pass, &k.combine, 0, [count, 1, 1]);
    }

    fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        pipeline: &wgpu::ComputePipeline,
        level: usize,
        size: [u32; 3],
    ) {
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &self.own_group, &[(level as u64 * SLOT) as u32]);
        pass.dispatch_workgroups(size[0], size[1], size[2]);
    }

    /// The per-call bind group: chunk parameters (one slot per chunk), the atlas, the values buffer.
    fn call_group(
        &self,
        ctx: &GpuContext,
        batch: &AtlasBatch<'_>,
        out: OutSlot<'_>,
        chunks: &[Chunk],
    ) -> wgpu::BindGroup {
        let mut slots = vec![0u8; SLOT as usize * chunks.len().max(1)];
        for (k, chunk) in chunks.iter().enumerate() {
            let u = ChunkUniform {
                tile0: batch.first + chunk.start,
                count: chunk.count,
                out_off: out.offset_elems + chunk.start,
                columns: batch.layout.columns,
            };
            let at = k * SLOT as usize;
            slots[at..at + std::mem::size_of::<ChunkUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
        }
        let params = ctx.buffer_with("msssim chunks", &slots, wgpu::BufferUsages::UNIFORM);
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("msssim call"),
            layout: &self.kernels.call,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &params,
                        offset: 0,
                        size: wgpu::BufferSize::new(std::mem::size_of::<ChunkUniform>() as u64),
                    }),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(batch.view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: out.buffer,
                        offset: 0,
                        size: wgpu::BufferSize::new(out.buffer.size().min(storage_reach(ctx))),
                    }),
                },
            ],
        })
    }

    fn check(&self, batch: &AtlasBatch<'_>) -> Result<(), GpuError> {
        if !self.target_set {
            return Err(GpuError::Limits(
                "MsSsim::set_target must be called before scoring".into(),
            ));
        }
        let d = self.plan.dims[0];
        let l = batch.layout;
        if (l.tile_height as usize, l.tile_width as usize) != (d.h, d.w) {
            return Err(GpuError::Limits(format!(
                "atlas tiles are {}x{}, this MS-SSIM was made for {}x{} images",
                l.tile_height, l.tile_width, d.h, d.w
            )));
        }
        if u64::from(batch.first) + u64::from(batch.count) > u64::from(l.capacity) {
            return Err(GpuError::Limits(format!(
                "tiles {}..{} asked for, the atlas holds {}",
                batch.first,
                u64::from(batch.first) + u64::from(batch.count),
                l.capacity
            )));
        }
        Ok(())
    }
}

/// The batch cut into chunks of at most `cap` images.
fn chunks(count: u32, cap: u32) -> Vec<Chunk> {
    (0..count.div_ceil(cap))
        .map(|k| Chunk {
            start: k * cap,
            count: cap.min(count - k * cap),
        })
        .collect()
}

/// Checks that `len` values fit `slot` within its first `reach` bytes (the binding limit for
/// storage, the whole buffer for copies).
fn check_slot(
    slot: OutSlot<'_>,
    usage: wgpu::BufferUsages,
    len: u64,
    reach: u64,
    what: &str,
) -> Result<(), GpuError> {
    if !slot.buffer.usage().contains(usage) {
        return Err(GpuError::Limits(format!(
            "the {what} buffer needs {usage:?} usage"
        )));
    }
    let end = 4 * (u64::from(slot.offset_elems) + len);
    let usable = slot.buffer.size().min(reach);
    if end > usable {
        return Err(GpuError::Limits(format!(
            "the {what} buffer offers {usable} usable bytes, {end} needed ({len} values from offset {} elements)",
            slot.offset_elems
        )));
    }
    Ok(())
}

/// How much of an output buffer one storage binding reaches.
fn storage_reach(ctx: &GpuContext) -> u64 {
    ctx.limits.max_storage_buffer_binding_size & !3
}
