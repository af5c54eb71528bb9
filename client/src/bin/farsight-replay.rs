//! `farsight-replay`: replays datasets through the farsight pipeline — in-process, or
//! on a running service with `--server URL` or `--zenoh ENDPOINT` (`--ros2`: as ROS 2
//! topics) — and scores the
//! results against hand labels; `farsight-replay synth ds1 --out DIR` writes a synthetic
//! dataset. See `farsight_client::replay`. Exits 1 when a frame failed, unless
//! `--allow-failures`.

use anyhow::Context;
use clap::Parser;
use farsight_client::http::HttpClient;
use farsight_client::replay::args::{ReplayArgs, ReplayCli, ReplayCommand};
use farsight_client::replay::cli::{run_replay, run_synth};
use farsight_client::replay::{
    EmbeddedProcessor, FrameProcessor, RecordingProcessor, RemoteProcessor,
};
use farsight_record::{RecordOptions, Recorder};

/// The service named on the command line, if any.
fn remote(args: &ReplayArgs) -> anyhow::Result<Option<RemoteProcessor>> {
    let processor = if let Some(url) = &args.server {
        let mut client = HttpClient::new(url)?;
        if let Some(path) = &args.api_token_file {
            let token = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            client = client.with_token(token.trim());
        }
        RemoteProcessor::http(client, url)?
    } else if let Some(zenoh) = args.zenoh_session() {
        if args.ros2 {
            let names = farsight_proto::ros2::names::Ros2Names::new(
                args.ros2_domain_id,
                &args.ros2_namespace,
            )?;
            RemoteProcessor::ros2(&zenoh, names)?
        } else {
            RemoteProcessor::zenoh(&zenoh, args.mode == "pubsub")?
        }
    } else {
        return Ok(None);
    };
    Ok(Some(processor.with_rate(args.rate)))
}

/// Runs the replay through `processor`; with `--record`, every result goes to the file,
/// which is finished (summary and footer) before the replay's outcome is returned.
fn replay(args: &ReplayArgs, processor: &mut (dyn FrameProcessor + 'static)) -> anyhow::Result<()> {
    let Some(path) = &args.record else {
        return run_replay(args, processor).map(drop);
    };
    let recorder = Recorder::create(path, RecordOptions::default())?;
    let replayed = run_replay(
        args,
        &mut RecordingProcessor::new(processor, recorder.handle()),
    );
    let summary = recorder.finish()?;
    eprintln!(
        "recorded {} frames ({} messages) to {}",
        summary.frames,
        summary.messages,
        path.display()
    );
    replayed.map(drop)
}

fn main() -> anyhow::Result<()> {
    let cli = ReplayCli::parse();
    match &cli.command {
        Some(ReplayCommand::Synth(args)) => {
            run_synth(args)?;
        }
        None => match remote(&cli.replay)? {
            Some(mut processor) => {
                // The latency report comes before a failed replay's error.
                let replayed = replay(&cli.replay, &mut processor);
                if let Some(r) = processor.latency_report() {
                    eprintln!(
                        "{}: {} frames, latency p50 {:.1} ms, p95 {:.1} ms, p99 {:.1} ms, throughput {:.1} frames/s",
                        processor.describe(),
                        r.frames,
                        r.p50_ms,
                        r.p95_ms,
                        r.p99_ms,
                        r.throughput_hz
                    );
                }
                replayed?;
            }
            None => {
                replay(&cli.replay, &mut EmbeddedProcessor::new())?;
            }
        },
    }
    Ok(())
}
