//! `farsight-server`: the traversability service and its file-based tools.
//!
//! Subcommands: `serve` (the default), `run-frame` (one cycle on files) and `disparity`
//! (the stereo matcher on a pair). `main` alone maps errors to the exit code.

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Far-field traversability from stereo, one self-supervised learning cycle per frame.
#[derive(Debug, Parser)]
#[command(name = "farsight-server", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one learning cycle on an image and its disparity map.
    RunFrame(cli::run_frame::RunFrameArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match &cli.command {
        Command::RunFrame(args) => cli::run_frame::run(args),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("farsight-server: {e:#}");
            ExitCode::FAILURE
        }
    }
}
