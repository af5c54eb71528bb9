//! `farsight-server`: the traversability service and its file-based tools.
//!
//! Subcommands: `serve` (the default), `run-frame` (one cycle on files) and `disparity`
//! (the stereo matcher on a pair). `main` alone maps errors to the exit code.

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Far-field traversability from stereo, one self-supervised learning cycle per frame.
#[derive(Parser)]
#[command(
    name = "farsight-server",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// `serve` flags, for running without naming the subcommand.
    #[command(flatten)]
    serve: cli::serve::ServeArgs,
}

#[derive(Subcommand)]
enum Command {
    /// HTTP and Zenoh service (the default command).
    Serve(Box<cli::serve::ServeArgs>),
    /// Run one learning cycle on an image and its disparity map.
    RunFrame(cli::run_frame::RunFrameArgs),
    /// Compute the disparity of a rectified stereo pair (16-bit PNG, value = disparity x 256).
    Disparity(cli::disparity::DisparityArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Some(Command::Serve(args)) => cli::serve::run(*args),
        Some(Command::RunFrame(args)) => cli::run_frame::run(&args),
        Some(Command::Disparity(args)) => cli::disparity::run(&args),
        None => cli::serve::run(cli.serve),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("farsight-server: {e:#}");
            ExitCode::FAILURE
        }
    }
}
