//! `refpose bench refine`: seconds per refinement evaluation (render with ids, MS-SSIM and its gradient,
//! rasterizer backward) at 360x480, on the GPU and on the CPU twins, with and without semantic maps.

use super::features::ModelArgs;
use super::pair_args::PairArgs;
use super::CliResult;
use clap::Args;
use refpose::capture::bop::DepthDir;
use refpose::geometry::Pose;
use refpose::gpu::GpuContext;
use refpose::solve::refine::GradientScorer;
use refpose::solve::score::{CpuScorer, GpuGradientScorer, ScoreSetup};
use refpose::solve::target::LossTarget;
use refpose::solve::SearchConfig;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub(crate) struct BenchRefineArgs {
    /// BOP folder with the can (object 5); the bundled sample by default.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/www/sample"))]
    bop: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Evaluations timed per configuration (the median is reported).
    #[arg(long, default_value_t = 7)]
    reps: usize,
}

fn median_seconds(
    reps: usize,
    mut f: impl FnMut() -> Result<(), refpose::Error>,
) -> Result<f64, refpose::Error> {
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

pub(crate) fn run(a: BenchRefineArgs) -> CliResult {
    let args = PairArgs {
        bop: a.bop.clone(),
        scene: 2,
        obj: 5,
        depth_dir: DepthDir::DepthRender,
        stride: 1,
        edge_ratio: 4.0,
    };
    let plain = args.load(1107, 79)?;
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
        let target = LossTarget::new(
            &pair.query.crop2.rgb,
            pair.semantic.as_ref().map(|m| &m.query),
        );
        let setup = ScoreSetup {
            mesh: &pair.mesh,
            k: pair.loss_k(),
            t: pair.query_gt.t,
            target: &target,
            config: &cfg,
        };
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
