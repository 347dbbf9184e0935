//! `refpose msssim X.png Y.png`: the MS-SSIM of a rendering X against a reference Y on the GPU or
//! the CPU twin, as one line of JSON, optionally with the gradient d(ms_ssim)/dX.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use serde::Serialize;
use thiserror::Error;

use refpose::cpu::msssim::{pyramid, Target, Variant, CHANNELS};
use refpose::gpu::msssim::{upload_atlas, AtlasBatch, MsSsim};
use refpose::gpu::{AtlasLayout, GpuContext, GpuError};

use super::CliResult;

/// Where the loss runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Device {
    /// The WGSL kernels (Vulkan natively; lavapipe without a GPU).
    Gpu,
    /// The CPU twin (f64).
    Cpu,
}

#[derive(Debug, Args)]
pub(crate) struct MsssimArgs {
    /// The rendered image X (PNG or JPEG); the gradient is taken with respect to it.
    x: PathBuf,
    /// The reference image Y, the same size as X.
    y: PathBuf,
    /// `standard` (pytorch-msssim) or `paper` (the paper's loss).
    #[arg(long, default_value = "standard")]
    variant: Variant,
    /// Where to compute.
    #[arg(long, value_enum, default_value = "gpu")]
    device: Device,
    /// Write d(ms_ssim)/dX here: little-endian f32, [channel][row][col], X scaled to [0, 1].
    #[arg(long, value_name = "FILE")]
    grad_out: Option<PathBuf>,
}

#[derive(Debug, Error)]
enum MsssimError {
    #[error("cannot read image {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error(
        "{} is {}x{} but {} is {}x{} (height x width): MS-SSIM compares images of the same size",
        x.display(), xs.0, xs.1, y.display(), ys.0, ys.1
    )]
    SizeMismatch {
        x: PathBuf,
        xs: (u32, u32),
        y: PathBuf,
        ys: (u32, u32),
    },
    #[error(
        "a {0}x{1} image does not fit one GPU texture (at most {2} px a side): use --device cpu"
    )]
    TooLarge(u32, u32, u32),
    #[error("cannot write the gradient to {}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// One line of output.
#[derive(Serialize)]
struct Report {
    ms_ssim: f64,
    variant: Variant,
    device: Device,
}

/// An image as `[3][h][w]` f32 in [0, 1], with its height and width.
struct Planar {
    data: Vec<f32>,
    height: u32,
    width: u32,
}

fn load_planar(path: &Path) -> Result<Planar, MsssimError> {
    let img = image::open(path)
        .map_err(|source| MsssimError::Read {
            path: path.to_path_buf(),
            source,
        })?
        .to_rgb8();
    let (width, height) = img.dimensions();
    let plane = (width * height) as usize;
    let mut data = vec![0.0; CHANNELS * plane];
    for (i, p) in img.pixels().enumerate() {
        for c in 0..CHANNELS {
            data[c * plane + i] = f32::from(p[c]) / 255.0;
        }
    }
    Ok(Planar {
        data,
        height,
        width,
    })
}

pub(crate) fn run(args: MsssimArgs) -> CliResult {
    let x = load_planar(&args.x)?;
    let y = load_planar(&args.y)?;
    if (x.height, x.width) != (y.height, y.width) {
        return Err(MsssimError::SizeMismatch {
            x: args.x,
            xs: (x.height, x.width),
            y: args.y,
            ys: (y.height, y.width),
        }
        .into());
    }
    pyramid(x.height as usize, x.width as usize)?;
    let want_grad = args.grad_out.is_some();
    let (value, grad) = match args.device {
        Device::Cpu => {
            let target = Target::new(&y.data, y.height as usize, y.width as usize)?;
            if want_grad {
                let (v, g) = target.ms_ssim_grad(&x.data, args.variant)?;
                (v, g.into_iter().map(|g| g as f32).collect())
            } else {
                (target.ms_ssim(&x.data, args.variant)?, Vec::new())
            }
        }
        Device::Gpu => gpu_score(&x, &y, args.variant, want_grad)?,
    };
    if let Some(path) = &args.grad_out {
        let bytes: Vec<u8> = grad.iter().flat_map(|g| g.to_le_bytes()).collect();
        std::fs::write(path, bytes).map_err(|source| MsssimError::Write {
            path: path.clone(),
            source,
        })?;
    }
    let report = Report {
        ms_ssim: value,
        variant: args.variant,
        device: args.device,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

/// The value (and, if asked, the gradient) of X against Y on the GPU.
fn gpu_score(
    x: &Planar,
    y: &Planar,
    variant: Variant,
    want_grad: bool,
) -> Result<(f64, Vec<f32>), Box<dyn std::error::Error>> {
    let ctx = GpuContext::new_blocking()?;
    let max = ctx.limits.max_texture_dimension_2d;
    let layout = AtlasLayout::fit(x.width, x.height, 1, max)
        .ok_or(MsssimError::TooLarge(x.height, x.width, max))?;
    let mut ms = MsSsim::new(&ctx, variant, x.height, x.width)?;
    ms.set_target(&ctx, &y.data)?;
    let atlas = upload_atlas(&ctx, layout, &[&x.data])?;
    let view = atlas.create_view(&Default::default());
    let batch = AtlasBatch {
        view: &view,
        layout,
        first: 0,
        count: 1,
    };
    let (values, grad) = if want_grad {
        pollster::block_on(ms.score_and_grad(&ctx, &batch))?
    } else {
        (pollster::block_on(ms.score(&ctx, &batch))?, Vec::new())
    };
    let value = values
        .first()
        .copied()
        .ok_or_else(|| GpuError::Readback("no value came back".into()))?;
    Ok((f64::from(value), grad))
}
