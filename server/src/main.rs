//! The farsight-server binary.
mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// farsight: per-frame self-supervised near-to-far traversability learning, as a service.
#[derive(Parser)]
#[command(version, args_conflicts_with_subcommands = true)]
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
    Serve(cli::serve::ServeArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Some(Command::Serve(args)) => cli::serve::run(args),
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
