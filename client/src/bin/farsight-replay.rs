//! `farsight-replay`: replays datasets through the farsight pipeline (in-process) and
//! scores the results against hand labels; `farsight-replay synth ds1 --out DIR` writes a
//! synthetic dataset. See `farsight_client::replay`.

use clap::Parser;
use farsight_client::replay::EmbeddedProcessor;
use farsight_client::replay::args::{ReplayCli, ReplayCommand};
use farsight_client::replay::cli::{run_replay, run_synth};

fn main() -> anyhow::Result<()> {
    let cli = ReplayCli::parse();
    match &cli.command {
        Some(ReplayCommand::Synth(args)) => {
            run_synth(args)?;
        }
        None => {
            let mut processor = EmbeddedProcessor::new();
            run_replay(&cli.replay, &mut processor)?;
        }
    }
    Ok(())
}
