//! Subcommands. Each lives in its own file; this one only parses and dispatches.

mod bench_msssim;
mod msssim;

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
    /// Benchmarks (renders or loss evaluations per second).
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
    /// MS-SSIM image pairs per second, GPU and CPU twin.
    Msssim(bench_msssim::BenchMsssimArgs),
}

pub(crate) fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Bench { target } => match target {
            BenchTarget::Msssim(args) => bench_msssim::run(args),
        },
        Command::Msssim { args } => msssim::run(args),
    }
}
