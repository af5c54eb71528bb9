//! The fast part of the reliability suite (the full one is `cargo bench -p farsight-tests
//! --bench reliability`): 16 HTTP clients for a few seconds against a small queue get
//! only answers and 503s with `Retry-After`, and the server answers afterwards; the real
//! `farsight-server` binary stopped by SIGTERM with frames in flight answers them all and
//! exits 0.
//!
//! The second test runs `target/debug/farsight-server`, which `cargo test --workspace`
//! builds (for the server's own tests); alone, build it first with `cargo build -p
//! farsight-server`.
//!
//! The load's bodies are large enough (a 640x480 frame, about a megabyte) that a 503
//! sent while a client still writes would reach it as a broken pipe if the server closed
//! the connection on the unread body.

use std::time::{Duration, Instant};

use farsight_client::http::HttpClient;
use farsight_core::pipeline::FrameLimits;
use farsight_proto::keys::Channel;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::reliability::{
    ServerProcess, Upload, binary, check_answer, metric, metrics, mib, run_load,
};
use farsight_tests::*;

#[tokio::test(flavor = "multi_thread")]
async fn sixteen_clients_get_answers_or_503s_and_the_server_answers_after() {
    let mut config = test_config(2);
    // Far fewer places than clients: most requests meet a full queue.
    config.queue_capacity = 2;
    let server = start_with(config, pipeline_factory(FrameLimits::default()), None).await;
    let url = server.url();
    let frame = png_frame("smoke", 1, 640, 480);
    let upload = Upload::from_frame(&frame, "640x480 image + disparity");
    let report = within(
        "the load",
        run_load(
            &url,
            16,
            Duration::from_secs(5),
            &upload,
            Duration::from_secs(30),
        ),
    )
    .await;
    println!(
        "{} answered, {} 503s, {} other errors in {:?}",
        report.answered, report.overloaded, report.errors, report.elapsed
    );
    assert_eq!(
        report.errors, 0,
        "errors other than 503: {:#?}",
        report.first_errors
    );
    assert_eq!(
        report.overloaded_without_retry_after, 0,
        "503s without Retry-After"
    );
    assert!(report.answered >= 16, "too few answers: {report:?}");
    assert!(
        report.overloaded > 0,
        "a queue of 2 for 16 clients was never full"
    );
    // Still serving, with nothing left behind.
    let client = HttpClient::new(&url).unwrap();
    let result = within(
        "a frame after the load",
        client.process(&png_frame("after", 7, 96, 72)),
    )
    .await
    .expect("the server answers after the load");
    assert_eq!((result.vehicle.as_str(), result.seq), ("after", 7));
    // The worker counts a frame done just after it sends the answer: wait for that.
    let state = server.service.state();
    within("an empty pool after the load", async {
        while state.pool.in_flight() + state.pool.queue_depth() > 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await;
    server.shutdown().await;
}

/// Frames posted at once to a one-worker server; all are held (one in the worker, the
/// others queued) when the signal comes.
const IN_FLIGHT: usize = 4;

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_with_frames_in_flight_answers_them_all_and_exits_0() {
    let bin = binary("farsight-server");
    let mut server = tokio::task::spawn_blocking(move || {
        ServerProcess::spawn(
            &bin,
            &[
                "--zenoh-enabled",
                "false",
                "--workers",
                "1",
                "--queue-capacity",
                "4",
            ],
        )
    })
    .await
    .unwrap();
    // The KITTI image with its disparity: long enough a frame (no stereo matching, though)
    // that the last is still queued when the signal comes.
    let upload = Upload::kitti_disparity("000000_10");
    let tasks: Vec<_> = (0..IN_FLIGHT)
        .map(|i| {
            let (upload, url) = (upload.clone(), server.url.clone());
            tokio::spawn(async move {
                let http = reqwest::Client::new();
                let vehicle = format!("term{i}");
                let response = upload.post(&http, &url, &vehicle, 1).await?;
                let status = response.status();
                let body = response.bytes().await?;
                Ok::<_, reqwest::Error>((status, check_answer(&body, &vehicle, 1).is_ok()))
            })
        })
        .collect();
    let http = reqwest::Client::new();
    within("every frame held by the server", async {
        loop {
            let text = metrics(&http, &server.url).await.unwrap();
            let held = metric(&text, "farsight_frames_in_flight").unwrap()
                + metric(&text, "farsight_queue_depth").unwrap();
            if held as usize >= IN_FLIGHT {
                return;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await;
    server.signal(libc::SIGTERM);
    let signalled = Instant::now();
    for task in tasks {
        let (status, decoded) = within("an answer", task).await.unwrap().unwrap();
        assert_eq!(status, 200, "a frame in flight at the SIGTERM");
        assert!(decoded, "its own result");
    }
    let exit = tokio::task::block_in_place(|| server.wait_within(Duration::from_secs(60)));
    let exit = exit.unwrap_or_else(|| panic!("no exit after SIGTERM: {}", server.stderr_tail(20)));
    assert!(exit.success(), "{exit}: {}", server.stderr_tail(20));
    println!(
        "{IN_FLIGHT} frames in flight answered, exit 0 {:?} after SIGTERM",
        signalled.elapsed()
    );
}

/// Distinct vehicle names sent over Zenoh pub/sub: past every per-vehicle ceiling of the
/// server first (the largest, the fleet's `MAX_SEEN_VEHICLES`), then four times as many,
/// the server's memory read after every `NAMES_STEP`.
const WARM_UP_NAMES: usize = 70_000;
const NAMES: usize = 330_000;
const NAMES_STEP: usize = 65_000;
const _: () = assert!(WARM_UP_NAMES > farsight_server::service::fleet::MAX_SEEN_VEHICLES);
/// How far the server's RSS may rise over the warm-up's once every per-vehicle map the
/// frames reach (skipped counts, recorder channels, the live view, the fleet's ownership)
/// is full. Measured, it moves by a few MiB either way from step to step (the allocator,
/// frames in the queues); any one map left unbounded would grow by at least 25 MiB over
/// the 260 000 names after the warm-up (64 bytes of name and a table slot each).
const NAMES_GROWTH_BOUND_MIB: f64 = 12.0;

/// Frames the server has taken off Zenoh pub/sub so far: processed, refused or dropped.
fn pubsub_frames_seen(text: &str) -> f64 {
    text.lines()
        .filter(|line| {
            (line.starts_with("farsight_frames_total{")
                || line.starts_with("farsight_errors_total{"))
                && line.contains("transport=\"zenoh_pubsub\"")
                || line.starts_with("farsight_dropped_frames_total{")
        })
        .filter_map(|line| line.rsplit_once(' ')?.1.parse::<f64>().ok())
        .sum()
}

/// Waits until the server has taken `sent` frames off Zenoh and nothing is queued or in
/// a worker.
async fn settle(http: &reqwest::Client, url: &str, sent: usize) {
    within("the server to take every frame", async {
        loop {
            let text = metrics(http, url).await.unwrap();
            let idle = metric(&text, "farsight_frames_in_flight") == Some(0.0)
                && metric(&text, "farsight_queue_depth") == Some(0.0);
            if idle && pubsub_frames_seen(&text) as usize >= sent {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
}

#[tokio::test(flavor = "multi_thread")]
async fn vehicle_names_past_every_ceiling_leave_the_servers_memory_flat() {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let scratch = std::env::temp_dir().join(format!("farsight-names-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let recording = scratch.join("names.mcap");
    let (bin, listen, record) = (
        binary("farsight-server"),
        endpoint.clone(),
        recording.display().to_string(),
    );
    let server = tokio::task::spawn_blocking(move || {
        ServerProcess::spawn(
            &bin,
            &[
                "--zenoh-listen",
                &listen,
                "--workers",
                "1",
                "--queue-capacity",
                "2",
                "--record",
                &record,
            ],
        )
    })
    .await
    .unwrap();
    let client = zenoh_client(&endpoint, Duration::from_secs(30)).await;
    let http = reqwest::Client::new();
    // Tiny frames (degenerate results: no model to keep; the model memory's byte
    // ceilings are `server/core/src/model_bank.rs`'s tests).
    let frame_of = |i: usize| raw_frame(&format!("v{i:063}"), 1, 16, 12);
    let steps: Vec<std::ops::Range<usize>> = std::iter::once(0..WARM_UP_NAMES)
        .chain(
            (WARM_UP_NAMES..NAMES)
                .step_by(NAMES_STEP)
                .map(|start| start..(start + NAMES_STEP).min(NAMES)),
        )
        .collect();
    let mut rss_mib = Vec::new();
    for range in steps {
        let sent = range.end;
        for i in range {
            let frame = frame_of(i);
            // Blocking, not dropping, when the server's side is full: every name arrives.
            client
                .session()
                .put(Channel::Frame.key(&frame.vehicle), cbor(&frame))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap();
        }
        settle(&http, &server.url, sent).await;
        rss_mib.push(mib(server.memory().rss_kib));
    }
    let growth = rss_mib[1..].iter().copied().fold(f64::MIN, f64::max) - rss_mib[0];
    let text = metrics(&http, &server.url).await.unwrap();
    println!(
        "{NAMES} vehicle names over Zenoh pub/sub, all taken ({} processed); server RSS \
         after {WARM_UP_NAMES} names and every {NAMES_STEP} more: {} MiB (at most {growth:+.1} MiB over the first), peak {:.1} MiB",
        metric(&text, "farsight_frames_total{transport=\"zenoh_pubsub\"}").unwrap(),
        rss_mib
            .iter()
            .map(|m| format!("{m:.1}"))
            .collect::<Vec<_>>()
            .join(" / "),
        mib(server.memory().peak_kib),
    );
    assert!(
        growth < NAMES_GROWTH_BOUND_MIB,
        "RSS rose {growth:.1} MiB over {} vehicle names past the ceilings",
        NAMES - WARM_UP_NAMES
    );
    // Still serving.
    let answer = within("a query after the names", client.process(&frame_of(7))).await;
    assert_eq!(answer.unwrap().vehicle, frame_of(7).vehicle);
    drop(server);
    let _ = std::fs::remove_dir_all(&scratch);
}
