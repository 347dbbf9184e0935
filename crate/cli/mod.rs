//! Subcommands. Each lives in its own file; this one only parses and dispatches.

use clap::{Parser, Subcommand};

/// Errors of the command line: any layer's error, shown with its message.
pub(crate) type CliResult = Result<(), Box<dyn std::error::Error>>;

#[derive(Parser)]
#[command(name = "refpose", version, about = "Relative 3D rotation of an unseen object from one RGB-D reference and one RGB query")]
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
}

#[derive(Subcommand)]
enum BenchTarget {}

pub(crate) fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Bench { target } => match target {},
    }
}
