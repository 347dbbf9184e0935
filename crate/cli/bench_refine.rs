//! `refpose bench refine`: seconds per refinement evaluation (render with ids, MS-SSIM and its gradient,
//! rasterizer backward) at 360x480, on the GPU and on the CPU twins, with and without semantic maps.

use super::features::ModelArgs;
use super::sample::{median_seconds, SampleArgs};
use super::CliResult;
use clap::Args;
use refpose::geometry::Pose;
use refpose::gpu::GpuContext;
use refpose::solve::refine::GradientScorer;
use refpose::solve::score::{CpuScorer, GpuGradientScorer, ScoreSetup};
use refpose::solve::target::LossTarget;
use refpose::solve::SearchConfig;

#[derive(Args, Debug)]
pub(crate) struct BenchRefineArgs {
    #[command(flatten)]
    sample: SampleArgs,
    #[command(flatten)]
    model: ModelArgs,
    /// Evaluations timed per configuration (the median is reported).
    #[arg(long, default_value_t = 7)]
    reps: usize,
}

pub(crate) fn run(a: BenchRefineArgs) -> CliResult {
    let plain = a.sample.load(1)?;
    let semantic = plain.clone().with_semantic(&a.model.load(None)?)?;
    let ctx = GpuContext::new_blocking()?;
    let cfg = SearchConfig::paper();
    let pose = Pose {
        r: glam::DMat3::from_rotation_y(0.1) * plain.query_gt.r,
        t: plain.query_gt.t,
    };
    println!("adapter: {}", ctx.describe());
    println!("{:>10} {:>9} {:>14}", "device", "semantic", "s/evaluation");
    for (name, pair) in [("no", &plain), ("yes", &semantic)] {
        let target = LossTarget::of_pair(pair);
        let setup = ScoreSetup::of_pair(pair, &target, &cfg);
        let mut gpu = GpuGradientScorer::new(&ctx, setup.clone())?;
        let mut cpu = CpuScorer::new(setup)?;
        let g = median_seconds(a.reps, || {
            pollster::block_on(gpu.loss_and_gradient(&pose)).map(|_| ())
        })?;
        let c = median_seconds(a.reps, || {
            pollster::block_on(cpu.loss_and_gradient(&pose)).map(|_| ())
        })?;
        println!("{:>10} {name:>9} {g:>14.3}", "gpu");
        println!("{:>10} {name:>9} {c:>14.3}", "cpu");
    }
    Ok(())
}
