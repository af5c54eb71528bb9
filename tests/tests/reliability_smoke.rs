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
use farsight_server::pipeline::FrameLimits;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::reliability::{
    ServerProcess, Upload, binary, check_answer, metric, metrics, run_load,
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
    let state = server.service.state();
    assert_eq!(state.pool.in_flight() + state.pool.queue_depth(), 0);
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
