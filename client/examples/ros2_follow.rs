//! farsight on ROS 2 topics, without ROS installed: the server's ROS 2 node speaks
//! rmw_zenoh, so a Zenoh session is enough. [`Ros2Client`] plays the robot (it publishes
//! a synthetic frame as `sensor_msgs/Image`, `CameraInfo` and
//! `stereo_msgs/DisparityImage` under `/<vehicle>/`, with a ROS 2 node's liveliness
//! tokens) and this example follows the node's answers itself, as a planner would:
//! `/<vehicle>/farsight/costmap` (`nav_msgs/OccupancyGrid`) and `/<vehicle>/farsight/stats`
//! (`std_msgs/String`, the result's JSON summary), on the keys [`Ros2Names`] makes, decoded from CDR with the
//! message types of `farsight_proto::ros2::msg`.
//!
//! `cargo run -p farsight-client --example ros2_follow -- [ENDPOINT [VEHICLE [DOMAIN_ID]]]`
//!
//! Defaults: `tcp/127.0.0.1:7447`, vehicle `ugv1`, domain 0 (a server started with its
//! ROS 2 node on, `ros2_enabled = true`, and the same domain and namespace). Exits
//! non-zero on any error.

use std::time::Duration;

use anyhow::{Context, anyhow};
use farsight_client::datasets::Dataset;
use farsight_client::datasets::synth::{Scenario, SynthDataset, SynthFrameKind, SynthOptions};
use farsight_client::ros2::Ros2Client;
use farsight_client::zenoh::DEFAULT_CONNECT;
use farsight_proto::ros2::convert;
use farsight_proto::ros2::msg::{OccupancyGrid, StringMsg, from_cdr};
use farsight_proto::ros2::names::{Output, Ros2Names};
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};

/// How long each answer may take.
const TIMEOUT: Duration = Duration::from_secs(60);

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let endpoint = args.first().map_or(DEFAULT_CONNECT, String::as_str);
    let vehicle = args.get(1).map_or("ugv1", String::as_str);
    let domain: u32 = args.get(2).map_or(Ok(0), |d| d.parse())?;
    let names = Ros2Names::new(domain, "")?;

    let config = build_config(
        &ZenohArgs {
            connect: vec![endpoint.to_owned()],
            ..ZenohArgs::default()
        },
        ZenohMode::Client,
        &[],
    )?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    // The planner's subscriptions, on rmw_zenoh's data keys of the node's outputs.
    let key =
        |output: Output| names.key(&names.topic(vehicle, output.suffix()), output.topic_type());
    let grids = session
        .declare_subscriber(key(Output::Costmap))
        .await
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    let stats = session
        .declare_subscriber(key(Output::Stats))
        .await
        .map_err(|e| anyhow!("zenoh: {e}"))?;

    // The robot: one frame as ROS 2 topics; `process` waits for the node's answer.
    let mut synth = SynthDataset::new(
        Scenario::Ds1,
        SynthOptions {
            kind: SynthFrameKind::Disparity,
            width: 320,
            height: 240,
            ..SynthOptions::default()
        },
    );
    let mut frame = synth.frame(0)?.frame;
    frame.vehicle = vehicle.to_owned();
    let robot = Ros2Client::new(session.clone(), names.clone(), TIMEOUT);
    let result = robot.process(&frame).await?;
    println!(
        "robot: {} answered {:?}, {} support vectors",
        result.vehicle, result.status, result.support_vectors
    );

    let sample = tokio::time::timeout(TIMEOUT, stats.recv_async())
        .await
        .context("no stats message in time")?
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    let message: StringMsg = from_cdr(&sample.payload().to_bytes())?;
    let summary = convert::read_stats(&message)?;
    println!(
        "stats on {}: stamp {} ns, {:?}, {} support vectors",
        sample.key_expr(),
        summary.stamp.as_nanos(),
        summary.result.status,
        summary.result.support_vectors
    );
    let sample = tokio::time::timeout(TIMEOUT, grids.recv_async())
        .await
        .context("no cost grid message in time")?
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    let grid: OccupancyGrid = from_cdr(&sample.payload().to_bytes())?;
    println!(
        "costmap on {}: {}x{} cells of {} m in frame {}, {} occupied",
        sample.key_expr(),
        grid.info.width,
        grid.info.height,
        grid.info.resolution,
        grid.header.frame_id,
        grid.data.iter().filter(|&&c| c >= 50).count()
    );
    session.close().await.map_err(|e| anyhow!("zenoh: {e}"))?;
    Ok(())
}
