//! A planner's side of farsight over Zenoh, with [`ZenohClient`]: it subscribes to a
//! vehicle's results (`farsight/<vehicle>/traversability`) and cost grids
//! (`farsight/<vehicle>/costmap`), runs one frame by request/reply
//! (`farsight/<vehicle>/process`), publishes another (`farsight/<vehicle>/frame`) and
//! prints the result and the grid that come back on the subscriptions.
//!
//! `cargo run -p farsight-client --example zenoh_planner -- [ENDPOINT [VEHICLE]]`
//!
//! Defaults: `tcp/127.0.0.1:7447` (a server started with `--zenoh-listen
//! tcp/127.0.0.1:7447`, or a router it connects to) and vehicle `ugv1`. The frames are
//! synthetic (image + disparity, 320x240, [`SynthDataset`]). Exits non-zero on any error.

use std::time::Duration;

use anyhow::Context;
use farsight_client::datasets::Dataset;
use farsight_client::datasets::synth::{Scenario, SynthDataset, SynthFrameKind, SynthOptions};
use farsight_client::zenoh::{DEFAULT_CONNECT, ZenohClient};
use farsight_proto::keys::Channel;
use farsight_proto::{Costmap, FrameResult};
use farsight_zenoh_config::ZenohArgs;

/// How long each answer may take.
const TIMEOUT: Duration = Duration::from_secs(60);

fn describe(how: &str, result: &FrameResult) -> String {
    format!(
        "{how}: {} seq {} {:?}, {} support vectors, {:.0} ms",
        result.vehicle, result.seq, result.status, result.support_vectors, result.timings_ms.total
    )
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let endpoint = args.first().map_or(DEFAULT_CONNECT, String::as_str);
    let vehicle = args.get(1).map_or("ugv1", String::as_str);

    let mut synth = SynthDataset::new(
        Scenario::Ds1,
        SynthOptions {
            kind: SynthFrameKind::Disparity,
            width: 320,
            height: 240,
            ..SynthOptions::default()
        },
    );
    let mut frame = |seq: u64| -> anyhow::Result<farsight_proto::Frame> {
        let mut frame = synth.frame(seq as usize)?.frame;
        frame.vehicle = vehicle.to_owned();
        frame.seq = seq;
        Ok(frame)
    };

    let args = ZenohArgs {
        connect: vec![endpoint.to_owned()],
        ..ZenohArgs::default()
    };
    let client = ZenohClient::open(&args).await?.with_timeout(TIMEOUT);
    // Subscribe first: results of published frames go to whoever listens then.
    let results = client.subscribe(vehicle).await?;
    let grids = client
        .session()
        .declare_subscriber(Channel::Costmap.key(vehicle))
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;

    // Request/reply: the answer is the query's reply.
    let answer = client.process(&frame(1)?).await?;
    println!("{}", describe("query", &answer));

    // Publish and subscribe: the result and its grid come out on the subscriptions.
    client.publish(&frame(2)?).await?;
    let published = results.recv().await?;
    println!("{}", describe("published", &published));
    let sample = tokio::time::timeout(TIMEOUT, grids.recv_async())
        .await
        .context("no cost grid in time")?
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let grid: Costmap = ciborium::from_reader(sample.payload().reader())
        .context("the cost grid does not decode")?;
    let obstacles = grid.data.iter().filter(|&&c| c >= 50).count();
    println!(
        "cost grid on {}: {}x{} cells of {} m in {}, {obstacles} obstacle cells",
        sample.key_expr(),
        grid.width,
        grid.height,
        grid.resolution_m,
        grid.frame_id
    );
    client.close().await?;
    Ok(())
}
