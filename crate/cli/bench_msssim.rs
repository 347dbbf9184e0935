//! `refpose bench msssim`: image pairs scored per second, GPU kernels and CPU twin, at the paper's
//! loss size and at half of it, for batches of 1, 100 and 1000. A pair is 6 channels (an RGB and a
//! semantic group, two 3-channel MS-SSIMs against their own targets), as in the loss.

use std::time::Instant;

use clap::Args;

use refpose::cpu::msssim::{pyramid, Target, Variant, CHANNELS};
use refpose::gpu::msssim::{upload_atlas, AtlasBatch, MsSsim, OutSlot};
use refpose::gpu::readback::read_f32;
use refpose::gpu::{AtlasLayout, GpuContext, GpuError};

use super::sample::median;
use super::CliResult;

/// Image sizes (height, width): the loss size, half of it, and 90x120, which is below the 5-level
/// minimum and is only reported as such.
const SIZES: [(u32, u32); 3] = [(360, 480), (180, 240), (90, 120)];
const BATCHES: [u32; 3] = [1, 100, 1000];
/// Groups per pair (RGB and semantic).
const GROUPS: usize = 2;

#[derive(Debug, Args)]
pub(crate) struct BenchMsssimArgs {
    /// Timed repetitions per GPU measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Largest batch the CPU twin is timed on (it is sequential: its rate does not depend on the
    /// batch; 1000 pairs at 360x480 take minutes).
    #[arg(long, default_value_t = 1000)]
    cpu_max_batch: u32,
    /// `standard` or `paper` (the same work).
    #[arg(long, default_value = "standard")]
    variant: Variant,
}

/// A deterministic textured `[3][h][w]` image in [0, 1] (the cost does not depend on content).
fn pattern(height: u32, width: u32, seed: u32) -> Vec<f32> {
    let (h, w) = (height as usize, width as usize);
    let s = seed as f32;
    let mut out = vec![0.0; CHANNELS * h * w];
    for c in 0..CHANNELS {
        for row in 0..h {
            for col in 0..w {
                let (r, q, k) = (row as f32, col as f32, c as f32);
                let v = 0.5
                    + 0.25 * (0.05 * r + 0.07 * q + s + k).sin()
                    + 0.2 * (0.31 * r * (1.0 + k) - 0.23 * q + s).cos();
                out[(c * h + row) * w + col] = v.clamp(0.0, 1.0);
            }
        }
    }
    out
}

pub(crate) fn run(args: BenchMsssimArgs) -> CliResult {
    let ctx = GpuContext::new_blocking()?;
    println!(
        "MS-SSIM, variant {}, {GROUPS} groups of {CHANNELS} channels per pair",
        args.variant
    );
    println!("GPU: {}", ctx.describe());
    println!(
        "{:<9} {:>6} {:<4} {:>5} {:>12} {:>10}",
        "size", "batch", "dev", "reps", "median s", "pairs/s"
    );
    for (h, w) in SIZES {
        if let Err(e) = pyramid(h as usize, w as usize) {
            println!("{:<9} skipped: {e}", format!("{h}x{w}"));
            continue;
        }
        let gpu = GpuBench::new(&ctx, args.variant, h, w)?;
        // First use compiles and warms the pipelines.
        gpu.time(&ctx, 1)?;
        for n in BATCHES {
            let times: Vec<f64> = (0..args.reps.max(1))
                .map(|_| gpu.time(&ctx, n))
                .collect::<Result<_, _>>()?;
            row(h, w, n, "gpu", times);
        }
        let cpu = CpuBench::new(h, w)?;
        for n in BATCHES.into_iter().filter(|&n| n <= args.cpu_max_batch) {
            let reps = if n >= 100 { 1 } else { args.reps.max(1) };
            let times: Vec<f64> = (0..reps)
                .map(|_| cpu.time(args.variant, n))
                .collect::<Result<_, _>>()?;
            row(h, w, n, "cpu", times);
        }
    }
    Ok(())
}

fn row(h: u32, w: u32, n: u32, dev: &str, times: Vec<f64>) {
    let reps = times.len();
    let t = median(times);
    println!(
        "{:<9} {n:>6} {dev:<4} {reps:>5} {t:>12.4} {:>10.1}",
        format!("{h}x{w}"),
        f64::from(n) / t
    );
}

/// Two groups, each with its target and an atlas of distinct images; a batch of n pairs is
/// scored as chunks over the atlas, all in one encoder and one submission, then read back.
struct GpuBench {
    groups: Vec<(MsSsim, wgpu::Texture)>,
    layout: AtlasLayout,
}

impl GpuBench {
    fn new(
        ctx: &GpuContext,
        variant: Variant,
        h: u32,
        w: u32,
    ) -> Result<Self, Box<dyn std::error::Error>> {
        let mut groups = Vec::new();
        let mut layout = None;
        for g in 0..GROUPS as u32 {
            let mut ms = MsSsim::new(ctx, variant, h, w)?;
            ms.set_target(ctx, &pattern(h, w, 1000 + g))?;
            let tiles = ms.chunk_size();
            let l = AtlasLayout::fit(w, h, tiles, ctx.limits.max_texture_dimension_2d).ok_or_else(
                || GpuError::Limits(format!("a {h}x{w} tile does not fit a texture")),
            )?;
            let images: Vec<Vec<f32>> = (0..l.capacity)
                .map(|i| pattern(h, w, g * 7919 + i))
                .collect();
            let refs: Vec<&[f32]> = images.iter().map(|v| v.as_slice()).collect();
            groups.push((ms, upload_atlas(ctx, l, &refs)?));
            layout = Some(l);
        }
        let layout = layout.ok_or_else(|| GpuError::Limits("no groups".into()))?;
        Ok(Self { groups, layout })
    }

    /// Seconds to score `n` pairs, recording to readback.
    fn time(&self, ctx: &GpuContext, n: u32) -> Result<f64, GpuError> {
        let total = n * GROUPS as u32;
        let out = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("bench values"),
            size: 4 * u64::from(total),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let views: Vec<wgpu::TextureView> = self
            .groups
            .iter()
            .map(|(_, t)| t.create_view(&Default::default()))
            .collect();
        let start = Instant::now();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let mut done = 0;
        while done < n {
            let count = self.layout.capacity.min(n - done);
            for (g, ((ms, _), view)) in self.groups.iter().zip(&views).enumerate() {
                let batch = AtlasBatch {
                    view,
                    layout: self.layout,
                    first: 0,
                    count,
                };
                let slot = OutSlot {
                    buffer: &out,
                    offset_elems: g as u32 * n + done,
                };
                ms.encode(ctx, &mut encoder, &batch, slot)?;
            }
            done += count;
        }
        ctx.queue.submit([encoder.finish()]);
        let values = pollster::block_on(read_f32(ctx, &out, total as usize))?;
        let elapsed = start.elapsed().as_secs_f64();
        if values.iter().any(|v| !v.is_finite()) {
            return Err(GpuError::Readback(
                "non-finite MS-SSIM in the benchmark".into(),
            ));
        }
        Ok(elapsed)
    }
}

/// The CPU twin on the same kind of pairs.
struct CpuBench {
    targets: Vec<Target>,
    images: Vec<Vec<f32>>,
}

impl CpuBench {
    fn new(h: u32, w: u32) -> Result<Self, Box<dyn std::error::Error>> {
        let targets = (0..GROUPS as u32)
            .map(|g| Target::new(&pattern(h, w, 1000 + g), h as usize, w as usize))
            .collect::<Result<_, _>>()?;
        let images = (0..8).map(|i| pattern(h, w, i)).collect();
        Ok(Self { targets, images })
    }

    fn time(&self, variant: Variant, n: u32) -> Result<f64, Box<dyn std::error::Error>> {
        let start = Instant::now();
        let mut sum = 0.0;
        for i in 0..n as usize {
            for (g, t) in self.targets.iter().enumerate() {
                sum += t.ms_ssim(&self.images[(i + g) % self.images.len()], variant)?;
            }
        }
        let elapsed = start.elapsed().as_secs_f64();
        std::hint::black_box(sum);
        Ok(elapsed)
    }
}
