//! `farsight-replay` against the real service: the LAGR fixture replayed over HTTP and
//! over Zenoh (request/reply and pub/sub) scores exactly as the embedded pipeline does.

use clap::Parser;
use farsight_client::http::HttpClient;
use farsight_client::replay::args::ReplayCli;
use farsight_client::replay::cli::run_replay;
use farsight_client::replay::{EmbeddedProcessor, FrameProcessor, RemoteProcessor, Row};
use farsight_tests::start;
use farsight_zenoh_config::{ZenohArgs, ZenohMode};

const LAGR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
);

/// G-means (all, far) and mean support vectors per row of a replay's summary, replayed
/// with `concurrency` frames in flight.
fn scores(
    processor: &mut dyn FrameProcessor,
    concurrency: u16,
) -> Vec<(Option<f64>, Option<f64>, Option<f64>)> {
    let concurrency = concurrency.to_string();
    let cli = ReplayCli::parse_from([
        "farsight-replay",
        LAGR,
        "--ablation",
        "--no-progress",
        "--json",
        "--concurrency",
        &concurrency,
    ]);
    let summary = run_replay(&cli.replay, processor).expect("replay runs");
    summary.datasets[0]
        .rows
        .iter()
        .map(|r| {
            assert_eq!((r.ok, r.errors), (2, 0), "{}: {r:?}", r.row);
            (r.g_mean_all, r.g_mean_far, r.mean_support_vectors)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn replays_over_http_and_zenoh_score_as_embedded() {
    let server = start(2).await;
    let url = server.url();
    let endpoint = server.zenoh_endpoint.clone().expect("a zenoh listener");
    // The replay is synchronous and drives its own runtime: run it off the test's.
    let outcome = tokio::task::spawn_blocking(move || {
        let embedded = scores(&mut EmbeddedProcessor::new(), 1);
        assert_eq!(
            scores(&mut EmbeddedProcessor::new(), 2),
            embedded,
            "2 lanes"
        );
        let mut http = RemoteProcessor::http(HttpClient::new(&url).unwrap(), &url).unwrap();
        // The server's model memory starts empty, as the embedded one did: every row,
        // the model-memory rows too, scores the same.
        assert_eq!(scores(&mut http, 1), embedded, "HTTP");
        let report = http.latency_report().expect("latencies");
        // The LAGR fixture's 2 frames, once per ablation row.
        assert_eq!(report.frames, 2 * Row::ablation().len());
        assert!(report.p50_ms <= report.p95_ms && report.p95_ms <= report.p99_ms);
        assert!(report.throughput_hz > 0.0);
        // From here on the server remembers the earlier replays' models: the paper's rows
        // (no memory) must still score the same.
        let paper = |s: Vec<_>| s[..3].to_vec();
        // Three lanes: their latencies are pooled in the one report.
        assert_eq!(
            paper(scores(&mut http, 3)),
            paper(embedded.clone()),
            "HTTP, 3 lanes"
        );
        // Two replays of the 2 frames through this client, once per row each.
        assert_eq!(
            http.latency_report().expect("latencies").frames,
            2 * 2 * Row::ablation().len()
        );
        let zenoh = ZenohArgs {
            mode: Some(ZenohMode::Client),
            connect: vec![endpoint],
            ..ZenohArgs::default()
        };
        for (pubsub, concurrency) in [(false, 1), (true, 1), (false, 2), (true, 2)] {
            let mut remote = RemoteProcessor::zenoh(&zenoh, pubsub)
                .unwrap()
                .with_rate(Some(50.0));
            assert_eq!(
                paper(scores(&mut remote, concurrency)),
                paper(embedded.clone()),
                "Zenoh, pubsub = {pubsub}, {concurrency} lanes"
            );
        }
    });
    tokio::time::timeout(std::time::Duration::from_secs(240), outcome)
        .await
        .expect("replays finish in time")
        .expect("replays pass");
    server.shutdown().await;
}

#[test]
fn the_compose_replay_command_parses() {
    let compose = include_str!("../../docker/compose.yaml");
    let line = compose
        .lines()
        .find(|l| l.trim_start().starts_with("command:") && l.contains("synth:ds1"))
        .expect("the replay job's command");
    let list = line.split_once("command:").unwrap().1.trim();
    let words: Vec<String> = serde_json::from_str(list).expect("a JSON list of words");
    let cli =
        ReplayCli::try_parse_from(std::iter::once("farsight-replay".to_string()).chain(words))
            .expect("farsight-replay accepts the compose command");
    assert_eq!(cli.replay.zenoh.as_deref(), Some("tcp/zenohd:7447"));
    // It logs in to the router with the servers' zenoh client config.
    let session = cli.replay.zenoh_session().expect("a Zenoh session");
    assert_eq!(session.connect, ["tcp/zenohd:7447"]);
    assert_eq!(
        session.config_file.as_deref(),
        Some(std::path::Path::new("/run/secrets/zenoh_client"))
    );
}
