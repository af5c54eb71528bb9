//! Transport overhead and worker scaling of the farsight service, on loopback.
//!
//! `cargo bench -p farsight-tests --bench transport`
//!
//! - Overhead: for 640x480 image + disparity frames (PNG-encoded), the round trip seen by
//!   the client minus the pipeline's own `timings_ms.total`, for CBOR over HTTP and for
//!   Zenoh request/reply. Median and p90 of `ROUNDS` frames after a warm-up.
//! - Floor: a bare Zenoh get between two sessions configured as the server's and the
//!   client's, carrying a payload of the frame's CBOR size and answered at once with one
//!   of the result's size — what Zenoh itself costs, beside the service's overhead.
//! - Scaling: frames per second through HTTP with 1 and with 2 workers, `CONCURRENCY`
//!   requests in flight; `SCALING_ROUNDS` rounds alternating between the two servers,
//!   and the ratio of the medians.
//!
//! The machine is shared: run it several times and take the medians.

use std::time::{Duration, Instant};

use farsight_client::http::HttpClient;
use farsight_core::pipeline::FrameLimits;
use farsight_proto::Frame;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::{free_port, png_frame, start, start_with, test_config, zenoh_client};
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};

const ROUNDS: usize = 30;
const SCALING_FRAMES: usize = 24;
const SCALING_ROUNDS: usize = 7;
const CONCURRENCY: usize = 4;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn report(name: &str, mut overheads_ms: Vec<f64>, mut round_trips_ms: Vec<f64>) {
    overheads_ms.sort_by(f64::total_cmp);
    round_trips_ms.sort_by(f64::total_cmp);
    println!(
        "{name:<22} overhead median {:6.2} ms  p90 {:6.2} ms   (round trip median {:7.2} ms)",
        percentile(&overheads_ms, 0.5),
        percentile(&overheads_ms, 0.9),
        percentile(&round_trips_ms, 0.5),
    );
}

async fn overhead() {
    let server = start(1).await;
    let frame = png_frame("bench", 1, 640, 480);
    let http = HttpClient::new(&server.url()).expect("url");
    let zenoh = zenoh_client(
        server.zenoh_endpoint.as_deref().expect("zenoh"),
        Duration::from_secs(60),
    )
    .await;
    for _ in 0..3 {
        http.process(&frame).await.expect("warm-up over HTTP");
        zenoh.process(&frame).await.expect("warm-up over Zenoh");
    }
    let mut http_over = Vec::new();
    let mut http_rtt = Vec::new();
    let mut zenoh_over = Vec::new();
    let mut zenoh_rtt = Vec::new();
    for _ in 0..ROUNDS {
        let t = Instant::now();
        let result = http.process(&frame).await.expect("HTTP frame");
        let rtt = t.elapsed().as_secs_f64() * 1e3;
        http_rtt.push(rtt);
        http_over.push(rtt - result.timings_ms.total);
        let t = Instant::now();
        let result = zenoh.process(&frame).await.expect("Zenoh frame");
        let rtt = t.elapsed().as_secs_f64() * 1e3;
        zenoh_rtt.push(rtt);
        zenoh_over.push(rtt - result.timings_ms.total);
    }
    let mut request = Vec::new();
    ciborium::into_writer(&frame, &mut request).expect("CBOR frame");
    let mut reply = Vec::new();
    let result = zenoh.process(&frame).await.expect("Zenoh frame");
    ciborium::into_writer(&result, &mut reply).expect("CBOR result");
    zenoh.close().await.expect("close");
    server.service.shutdown().await.expect("shutdown");
    println!("640x480 image + disparity PNG frames, {ROUNDS} rounds, 1 worker");
    report("CBOR over HTTP", http_over, http_rtt);
    report("Zenoh request/reply", zenoh_over, zenoh_rtt);
    let mut floor = bare_zenoh_round_trips(request.len(), reply.len()).await;
    floor.sort_by(f64::total_cmp);
    println!(
        "{:<22} round trip median {:6.2} ms  p90 {:6.2} ms   ({} KB there, {} KB back)",
        "bare Zenoh get",
        percentile(&floor, 0.5),
        percentile(&floor, 0.9),
        request.len() / 1000,
        reply.len() / 1000,
    );
}

/// Round trips (ms) of a bare Zenoh get carrying `request` bytes, answered at once with
/// `reply` bytes, between a peer listening on loopback and a client.
async fn bare_zenoh_round_trips(request: usize, reply: usize) -> Vec<f64> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let listen = ZenohArgs {
        listen: vec![endpoint.clone()],
        ..ZenohArgs::default()
    };
    let connect = ZenohArgs {
        connect: vec![endpoint],
        ..ZenohArgs::default()
    };
    let server = zenoh::open(build_config(&listen, ZenohMode::Peer, &[]).expect("config"))
        .await
        .expect("server session");
    let client = zenoh::open(build_config(&connect, ZenohMode::Client, &[]).expect("config"))
        .await
        .expect("client session");
    let queryable = server
        .declare_queryable("bench/*/process")
        .await
        .expect("queryable");
    let answer = zenoh::bytes::ZBytes::from(vec![7u8; reply]);
    let answering = tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let received = query.payload().map_or(0, |p| p.len());
            assert_eq!(received, request);
            let sent = query.reply(query.key_expr().clone(), answer.clone()).await;
            sent.expect("reply");
        }
    });
    let payload = zenoh::bytes::ZBytes::from(vec![1u8; request]);
    let mut round_trips = Vec::new();
    for round in 0..ROUNDS + 3 {
        let started = Instant::now();
        let replies = client
            .get("bench/v/process")
            .payload(payload.clone())
            .consolidation(zenoh::query::ConsolidationMode::None)
            .await
            .expect("get");
        let sample = replies.recv_async().await.expect("a reply");
        let received = sample.into_result().expect("an answer").payload().len();
        assert_eq!(received, reply);
        if round >= 3 {
            round_trips.push(started.elapsed().as_secs_f64() * 1e3);
        }
    }
    client.close().await.expect("close");
    server.close().await.expect("close");
    answering.abort();
    round_trips
}

/// A server with `workers` workers and a client for it that retries 503s quickly.
async fn scaling_server(workers: usize) -> (farsight_tests::TestServer, HttpClient) {
    let mut config = test_config(workers);
    config.queue_capacity = CONCURRENCY;
    let server = start_with(config, pipeline_factory(FrameLimits::default()), None).await;
    let client = HttpClient::new(&server.url())
        .expect("url")
        .with_retries(100)
        .with_max_retry_delay(Duration::from_millis(5));
    (server, client)
}

/// Frames per second of `SCALING_FRAMES` frames sent `CONCURRENCY` at a time.
async fn frames_per_second(client: &HttpClient, frame: &Frame) -> f64 {
    let started = Instant::now();
    let per_task = SCALING_FRAMES / CONCURRENCY;
    let tasks: Vec<_> = (0..CONCURRENCY)
        .map(|_| {
            let client = client.clone();
            let frame = frame.clone();
            tokio::spawn(async move {
                for _ in 0..per_task {
                    client.process(&frame).await.expect("frame");
                }
            })
        })
        .collect();
    for task in tasks {
        task.await.expect("task");
    }
    (per_task * CONCURRENCY) as f64 / started.elapsed().as_secs_f64()
}

/// One and two workers measured in alternation, `SCALING_ROUNDS` times each, so that
/// both medians come from the same stretch of a shared machine's load.
async fn scaling() {
    let frame = png_frame("bench", 1, 640, 480);
    let (one_server, one_client) = scaling_server(1).await;
    let (two_server, two_client) = scaling_server(2).await;
    for client in [&one_client, &two_client] {
        client.process(&frame).await.expect("warm-up");
    }
    let (mut one, mut two) = (Vec::new(), Vec::new());
    for _ in 0..SCALING_ROUNDS {
        one.push(frames_per_second(&one_client, &frame).await);
        two.push(frames_per_second(&two_client, &frame).await);
    }
    one.sort_by(f64::total_cmp);
    two.sort_by(f64::total_cmp);
    let (one, two) = (percentile(&one, 0.5), percentile(&two, 0.5));
    println!(
        "throughput over HTTP, {SCALING_ROUNDS} alternating rounds of {SCALING_FRAMES} frames, \
         {CONCURRENCY} in flight: 1 worker {one:.1} frames/s, 2 workers {two:.1} frames/s \
         (medians), ratio {:.2}x",
        two / one
    );
    one_server.service.shutdown().await.expect("shutdown");
    two_server.service.shutdown().await.expect("shutdown");
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    runtime.block_on(async {
        overhead().await;
        scaling().await;
    });
}
