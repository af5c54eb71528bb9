//! `farsight-replay synth:ds1 --frames 6 --ros2 --zenoh <router>` against a server whose
//! ROS 2 node is on, both clients of one Zenoh router on loopback (scouting off): the
//! topology of issue 23, item 5, where one run in three lost a frame and the lost frame
//! failed the run. Every frame must now be answered or, at most one a run, reported lost
//! (counted, the run going on): never an error.

use std::time::Duration;

use clap::Parser;

use farsight_client::replay::RemoteProcessor;
use farsight_client::replay::args::ReplayCli;
use farsight_client::replay::cli::run_replay;
use farsight_core::pipeline::FrameLimits;
use farsight_server::service::config::Ros2Config;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;
use farsight_zenoh_config::{ZenohArgs, ZenohMode};

/// Zenoh client arguments towards `router`.
fn client_of(router: &str) -> ZenohArgs {
    ZenohArgs {
        mode: Some(ZenohMode::Client),
        connect: vec![router.to_owned()],
        ..ZenohArgs::default()
    }
}

/// How many runs of six frames (`FARSIGHT_ROS2_RUNS`, default 3: the issue saw a loss
/// in about one run in three).
fn runs() -> usize {
    std::env::var("FARSIGHT_ROS2_RUNS")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(3)
}

#[tokio::test(flavor = "multi_thread")]
async fn a_replay_through_a_router_gets_every_frame_answered() {
    let router_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _router = zenoh_router(&router_endpoint).await;
    let mut config = test_config(1);
    config.zenoh = Some(client_of(&router_endpoint));
    config.ros2 = Some(Ros2Config {
        names: farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap(),
        stamp_tolerance: Duration::ZERO,
        tf_topic: "/tf".into(),
        trinary_costmap: false,
    });
    let server = start_with(config, pipeline_factory(FrameLimits::default()), None).await;
    let router = router_endpoint.clone();
    let outcome = tokio::task::spawn_blocking(move || {
        let cli = ReplayCli::parse_from([
            "farsight-replay",
            "synth:ds1",
            "--frames",
            "6",
            "--no-progress",
            "--json",
        ]);
        let mut lost = Vec::new();
        for run in 0..runs() {
            let names = farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap();
            let mut remote = RemoteProcessor::ros2(&client_of(&router), names).unwrap();
            let summary = run_replay(&cli.replay, &mut remote).expect("the replay runs");
            let row = &summary.datasets[0].rows[0];
            lost.push((run, row.ok, row.errors, row.lost));
        }
        lost
    });
    let lost = tokio::time::timeout(Duration::from_secs(900), outcome)
        .await
        .expect("the replays finish in time")
        .expect("the replays pass");
    for (run, ok, errors, lost) in &lost {
        eprintln!("run {run}: {ok} ok, {errors} errors, {lost} lost");
    }
    assert!(
        lost.iter()
            .all(|&(_, ok, errors, lost)| ok + lost == 6 && errors == 0 && lost <= 1),
        "(run, ok, errors, lost): {lost:?}"
    );
    server.shutdown().await;
}
