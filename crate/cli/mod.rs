//! Subcommands. Each lives in its own file; this one only parses and dispatches.

mod bench_estimate;
mod bench_features;
mod bench_msssim;
mod bench_refine;
mod bench_render;
mod capture_info;
mod demo;
mod estimate;
mod eval;
mod features;
mod file_inputs;
mod link;
mod msssim;
mod pair_args;
mod render;
mod reproduce;
mod sample;
mod segment;
mod sequence;
mod track;

use clap::{Parser, Subcommand};

/// Errors of the command line: any layer's error, shown with its message.
pub(crate) type CliResult = Result<(), Box<dyn std::error::Error>>;

#[derive(Parser)]
#[command(
    name = "refpose",
    version,
    about = "Relative 3D rotation of an unseen object from one RGB-D reference and one RGB query"
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run on the bundled sample pair and write the pictures of each stage.
    Demo(demo::DemoArgs),
    /// Render a reference mesh at another image's ground-truth pose, beside that image's crop.
    Render(render::RenderArgs),
    /// Estimate the rotation of a query relative to a reference: a BOP pair (paper or product
    /// protocol), phone captures' frames or plain pictures.
    Estimate(estimate::EstimateArgs),
    /// Rerun a reproduction bundle (`estimate --bundle-out`) and check its recorded result.
    Reproduce(reproduce::ReproduceArgs),
    /// The web app's address that reruns a bundle published at a URL and checks its result.
    Link(link::LinkArgs),
    /// What a phone capture (Record3D .r3d, Stray Scanner folder or zip) holds: frames, K, depth.
    CaptureInfo(capture_info::CaptureInfoArgs),
    /// Evaluate on BOP pairs under the paper or product protocol: table, JSON, CSV.
    Eval(eval::EvalArgs),
    /// Join the JSON reports of `eval --shard` runs.
    EvalMerge(eval::EvalMergeArgs),
    /// The semantic map of one image (paper crop 1 around its mask), PCA fitted on itself.
    Features(features::FeaturesArgs),
    /// An object mask from a box around it (RGB alone, or RGB-D with --depth and --k).
    Segment(segment::SegmentArgs),
    /// Track an object through a video (YUV4MPEG2) from one reference: a full estimate on the first
    /// frame, then a few refinement steps per frame; scored against a `sequence` truth when given.
    Track(track::TrackArgs),
    /// Render a tracking test video with known poses from a BOP object model (see `track`).
    Sequence(sequence::SequenceArgs),
    /// Benchmarks (renders or loss evaluations per second, feature extraction time).
    Bench {
        #[command(subcommand)]
        target: BenchTarget,
    },
    /// MS-SSIM of a rendering X against a reference Y, as one line of JSON.
    Msssim {
        #[command(flatten)]
        args: msssim::MsssimArgs,
    },
}

#[derive(Subcommand)]
enum BenchTarget {
    /// Renders per second of an LM-O mesh, batched and unbatched.
    Render(bench_render::BenchRenderArgs),
    /// MS-SSIM image pairs per second, GPU and CPU twin.
    Msssim(bench_msssim::BenchMsssimArgs),
    /// Seconds per refinement evaluation at 360x480, GPU and CPU twin.
    Refine(bench_refine::BenchRefineArgs),
    /// Milliseconds per image of the feature extractor and the PCA, at several working sizes.
    Features(bench_features::BenchFeaturesArgs),
    /// Seconds of each stage of whole estimates: the bundled sample and held-in pairs.
    Estimate(bench_estimate::BenchEstimateArgs),
}

pub(crate) fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Render(a) => render::run(a),
        Command::Estimate(a) => estimate::run(a),
        Command::CaptureInfo(a) => capture_info::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Link(a) => link::run(a),
        Command::Eval(a) => eval::run(a),
        Command::EvalMerge(a) => eval::merge(a),
        Command::Features(a) => features::run(a),
        Command::Msssim { args } => msssim::run(args),
        Command::Segment(a) => segment::run(a),
        Command::Track(a) => track::run(a),
        Command::Sequence(a) => sequence::run(a),
        Command::Bench { target } => match target {
            BenchTarget::Render(a) => bench_render::run(a),
            BenchTarget::Msssim(args) => bench_msssim::run(args),
            BenchTarget::Features(a) => bench_features::run(a),
            BenchTarget::Refine(a) => bench_refine::run(a),
            BenchTarget::Estimate(a) => bench_estimate::run(a),
        },
    }
}
