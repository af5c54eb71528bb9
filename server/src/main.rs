//! The farsight-server binary.
mod cli;

use clap::{Parser, Subcommand};

/// farsight-server: per-frame near-to-far traversability learning.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
enum Command {
    /// Compute the disparity of a rectified stereo pair (16-bit PNG, value = disparity x 256).
    Disparity(cli::disparity::DisparityArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Disparity(args) => cli::disparity::run(&args),
    }
}
