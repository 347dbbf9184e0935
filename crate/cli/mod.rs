//! Subcommands. Each lives in its own file; this one only parses and dispatches.

mod bench_features;
mod bench_render;
mod demo;
mod features;
mod pair_args;
mod render;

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
    /// The semantic map of one image (paper crop 1 around its mask), PCA fitted on itself.
    Features(features::FeaturesArgs),
    /// Benchmarks (renders or loss evaluations per second, feature extraction time).
    Bench {
        #[command(subcommand)]
        target: BenchTarget,
    },
}

#[derive(Subcommand)]
enum BenchTarget {
    /// Renders per second of an LM-O mesh, batched and unbatched.
    Render(bench_render::BenchRenderArgs),
    /// Milliseconds per image of the feature extractor and the PCA, at several working sizes.
    Features(bench_features::BenchFeaturesArgs),
}

pub(crate) fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Render(a) => render::run(a),
        Command::Features(a) => features::run(a),
        Command::Bench { target } => match target {
            BenchTarget::Render(a) => bench_render::run(a),
            BenchTarget::Features(a) => bench_features::run(a),
        },
    }
}
