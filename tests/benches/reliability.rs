//! The reliability suite (issue 13): the real `farsight-server` binary under load and
//! through faults, on loopback.
//!
//! ```sh
//! cargo build --release -p farsight-server -p farsight-client
//! cargo bench -p farsight-tests --bench reliability
//! ```
//!
//! - **Load**: one server (default workers, Zenoh off), 16 clients (each its own
//!   connection and vehicle) posting the KITTI 2015 stereo pair as multipart in a closed
//!   loop for `FARSIGHT_LOAD_SECONDS` (120); a 503 is waited out for its `Retry-After`
//!   and sent again. Throughput, p50/p99 of answered frames, 503s, every other error
//!   (must be 0), the server's RSS before, during (`VmHWM`), at the end and after 10 s
//!   idle. `FARSIGHT_LOAD_FRAME=disparity` sends the KITTI image + ground-truth
//!   disparity instead (no stereo matching).
//! - **Faults**: SIGKILL of the server during a `farsight-replay --server` run (the replay
//!   must exit non-zero, naming the cause, within a bound); SIGTERM with frames in flight
//!   (all answered 200, exit 0); restarts of a Zenoh router between the server and a
//!   query client (queries succeed again without restarting either).
//!
//! `FARSIGHT_RELIABILITY=load` or `=faults` runs one part. The bench exits 1 if any
//! check fails, after printing every table.

use std::time::{Duration, Instant};

use farsight_client::zenoh::ZenohClient;
use farsight_tests::reliability::{
    LoadReport, Memory, ReplayProcess, ServerProcess, Upload, binary, metric, metrics, mib,
    percentile, run_load,
};
use farsight_tests::{free_port, png_frame, zenoh_client, zenoh_router};

const CLIENTS: usize = 16;
const IDLE_AFTER: Duration = Duration::from_secs(10);
const REQUEST_TIMEOUT: Duration = Duration::from_secs(120);
/// Frames of the replay killed mid-way, and the answered frames after which it is killed.
const REPLAY_FRAMES: usize = 20;
const KILL_AFTER: f64 = 5.0;
/// The replay must have exited this long after its server's SIGKILL (it stops after 5
/// failed frames in a row, its default, each generated first: about a second each for
/// DS1, and failed at once).
const REPLAY_EXIT_BOUND: Duration = Duration::from_secs(60);
/// Frames in flight at the SIGTERM (2 workers + 6 queued of the default 8).
const IN_FLIGHT: usize = 8;
/// Router outages, each followed by a restart on the same port.
const OUTAGES: [Duration; 2] = [Duration::from_millis(300), Duration::from_secs(5)];
const RECONNECT_BOUND: Duration = Duration::from_secs(60);

/// One line of the faults table, and whether its checks passed.
struct Outcome {
    fault: String,
    outcome: String,
    timing: String,
    pass: bool,
}

fn main() {
    let part = std::env::var("FARSIGHT_RELIABILITY").unwrap_or_default();
    let seconds: u64 = std::env::var("FARSIGHT_LOAD_SECONDS")
        .ok()
        .map(|s| s.parse().expect("FARSIGHT_LOAD_SECONDS: whole seconds"))
        .unwrap_or(120);
    let server = binary("farsight-server");
    let replay = binary("farsight-replay");
    println!(
        "reliability: {} ({:?} old), {} cores",
        server.display(),
        std::fs::metadata(&server)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .map(|d| Duration::from_secs(d.as_secs()))
            .unwrap_or_default(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    let mut failed = Vec::new();
    runtime.block_on(async {
        if part.is_empty() || part == "load" {
            let upload = match std::env::var("FARSIGHT_LOAD_FRAME").as_deref() {
                Ok("disparity") => Upload::kitti_disparity("000000_10"),
                _ => Upload::kitti_stereo("000000_10"),
            };
            failed.extend(load(&server, &upload, Duration::from_secs(seconds)).await);
        }
        if part.is_empty() || part == "faults" {
            let outcomes = vec![
                kill_during_replay(&server, &replay).await,
                sigterm_in_flight(&server).await,
            ]
            .into_iter()
            .chain(router_restarts(&server).await)
            .collect::<Vec<_>>();
            println!("\n### Faults\n");
            println!("| fault | outcome | timing | pass |\n|---|---|---|---|");
            for o in &outcomes {
                println!(
                    "| {} | {} | {} | {} |",
                    o.fault,
                    o.outcome,
                    o.timing,
                    if o.pass { "yes" } else { "**NO**" }
                );
                if !o.pass {
                    failed.push(format!("{}: {}", o.fault, o.outcome));
                }
            }
        }
    });
    if !failed.is_empty() {
        eprintln!("\nreliability: FAILED");
        for f in &failed {
            eprintln!("  - {f}");
        }
        std::process::exit(1);
    }
}

/// The load run; returns its failed checks.
async fn load(binary: &std::path::Path, upload: &Upload, duration: Duration) -> Vec<String> {
    let server = ServerProcess::spawn(binary, &["--zenoh-enabled", "false"]);
    let http = reqwest::Client::new();
    let text = metrics(&http, &server.url).await.expect("metrics");
    let workers = metric(&text, "farsight_workers").unwrap_or(0.0) as usize;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let started = server.memory();
    // One frame per worker at once: every worker's scratch is allocated, as in service.
    let warm: Vec<_> = (0..workers.max(1))
        .map(|i| {
            let (upload, url) = (upload.clone(), server.url.clone());
            tokio::spawn(async move {
                let http = reqwest::Client::new();
                let vehicle = format!("warm{i}");
                let response = upload
                    .post(&http, &url, &vehicle, 1)
                    .await
                    .expect("warm-up");
                assert_eq!(response.status(), 200, "warm-up frame");
            })
        })
        .collect();
    for task in warm {
        task.await.expect("warm-up");
    }
    let warmed = server.memory();
    println!(
        "\nload: {CLIENTS} clients x {:?}, {}, {workers} workers ...",
        duration, upload.label
    );
    let report = run_load(&server.url, CLIENTS, duration, upload, REQUEST_TIMEOUT).await;
    let at_end = server.memory();
    tokio::time::sleep(IDLE_AFTER).await;
    let idle = server.memory();
    // The server still answers, and its own counters agree.
    let after = upload
        .post(&http, &server.url, "after", 1)
        .await
        .map(|r| r.status().as_u16());
    let text = metrics(&http, &server.url).await.expect("metrics");
    let server_errors: Vec<String> = text
        .lines()
        .filter(|l| l.starts_with("farsight_errors_total{") && !l.ends_with(" 0"))
        .map(str::to_owned)
        .collect();
    print_load(&report, upload, workers, [started, warmed, at_end, idle]);
    println!(
        "server counters after the load: {}; a frame after it: {after:?}",
        if server_errors.is_empty() {
            "no errors".to_owned()
        } else {
            server_errors.join(", ")
        }
    );
    let mut failed = Vec::new();
    if report.errors > 0 {
        failed.push(format!(
            "load: {} errors other than 503, first: {:#?}",
            report.errors, report.first_errors
        ));
    }
    if report.overloaded_without_retry_after > 0 {
        failed.push(format!(
            "load: {} 503s without Retry-After",
            report.overloaded_without_retry_after
        ));
    }
    if after.as_ref().ok() != Some(&200) {
        failed.push(format!("load: the frame after the load got {after:?}"));
    }
    // Memory returns: after the idle time, no more than the warm server plus half of
    // what the load added on top of it.
    let limit = warmed.rss_kib + at_end.rss_kib.saturating_sub(warmed.rss_kib) / 2;
    if idle.rss_kib > limit.max(warmed.rss_kib * 3 / 2) {
        failed.push(format!(
            "load: RSS after {IDLE_AFTER:?} idle {:.0} MiB, warm {:.0} MiB, end {:.0} MiB",
            mib(idle.rss_kib),
            mib(warmed.rss_kib),
            mib(at_end.rss_kib)
        ));
    }
    if !failed.is_empty() {
        println!("server stderr (last lines):\n{}", server.stderr_tail(20));
    }
    failed
}

fn print_load(report: &LoadReport, upload: &Upload, workers: usize, memory: [Memory; 4]) {
    let [started, warmed, at_end, idle] = memory;
    println!("\n### Load\n");
    println!(
        "{} clients, {:.0} s, {}, {workers} workers (queue {}).\n",
        report.clients,
        report.elapsed.as_secs_f64(),
        upload.label,
        4 * workers
    );
    println!("| figure | value |\n|---|---|");
    let rows: Vec<(&str, String)> = vec![
        ("frames answered (200)", report.answered.to_string()),
        ("throughput", format!("{:.2} frames/s", report.throughput())),
        (
            "latency of an answered request p50 / p99",
            format!(
                "{:.0} / {:.0} ms",
                percentile(&report.latencies_ms, 0.5),
                percentile(&report.latencies_ms, 0.99)
            ),
        ),
        (
            "frame latency with 503 waits p50 / p99",
            format!(
                "{:.0} / {:.0} ms",
                percentile(&report.with_retries_ms, 0.5),
                percentile(&report.with_retries_ms, 0.99)
            ),
        ),
        (
            "503 (queue full, Retry-After waited)",
            format!(
                "{} ({} without Retry-After)",
                report.overloaded, report.overloaded_without_retry_after
            ),
        ),
        ("other errors", report.errors.to_string()),
        (
            "RSS idle at start",
            format!("{:.0} MiB", mib(started.rss_kib)),
        ),
        (
            "RSS after one frame per worker",
            format!("{:.0} MiB", mib(warmed.rss_kib)),
        ),
        (
            "peak RSS (VmHWM)",
            format!("{:.0} MiB", mib(at_end.peak_kib)),
        ),
        (
            "RSS at the end of the load",
            format!("{:.0} MiB", mib(at_end.rss_kib)),
        ),
        (
            "RSS after 10 s idle",
            format!("{:.0} MiB", mib(idle.rss_kib)),
        ),
    ];
    for (name, value) in rows {
        println!("| {name} | {value} |");
    }
    if !report.first_errors.is_empty() {
        println!("\nfirst errors:");
        for e in &report.first_errors {
            println!("- {e}");
        }
    }
}

/// SIGKILL of the server while `farsight-replay --server` streams to it.
async fn kill_during_replay(server_bin: &std::path::Path, replay_bin: &std::path::Path) -> Outcome {
    let fault = format!(
        "SIGKILL of the server during `farsight-replay synth:ds1 --frames {REPLAY_FRAMES} --server`"
    );
    let mut server = ServerProcess::spawn(server_bin, &["--zenoh-enabled", "false"]);
    let dir = std::env::temp_dir().join(format!("farsight-reliability-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch directory");
    let frames = REPLAY_FRAMES.to_string();
    let mut replay = ReplayProcess::spawn(
        replay_bin,
        &[
            "synth:ds1",
            "--frames",
            &frames,
            "--server",
            &server.url,
            "--no-progress",
        ],
        &dir,
    );
    let http = reqwest::Client::new();
    let series = "farsight_frames_total{transport=\"http\"}";
    let waited = Instant::now();
    let mut answered = 0.0;
    while answered < KILL_AFTER {
        if let Some(status) = replay.wait_within(Duration::ZERO) {
            return Outcome {
                fault,
                outcome: format!(
                    "the replay ended before the kill: {status}; {}",
                    replay.stderr_tail(5)
                ),
                timing: String::new(),
                pass: false,
            };
        }
        assert!(
            waited.elapsed() < Duration::from_secs(300),
            "the replay makes no progress"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
        let text = metrics(&http, &server.url).await.unwrap_or_default();
        answered = metric(&text, series).unwrap_or(0.0);
    }
    server.kill();
    let killed = Instant::now();
    let status = tokio::task::block_in_place(|| replay.wait_within(REPLAY_EXIT_BOUND));
    let exit = killed.elapsed();
    // Let the reader thread take the last lines of the pipe.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _ = std::fs::remove_dir_all(&dir);
    let tail = replay.stderr_tail(40);
    let cause = tail
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("(no stderr)")
        .trim()
        .to_owned();
    println!("replay stderr after the kill (last lines):\n{tail}");
    let left = REPLAY_FRAMES as f64 - answered;
    match status {
        Some(status) => Outcome {
            fault,
            outcome: format!(
                "killed after {answered:.0} answered frames; replay exit {}: `{}`",
                status
                    .code()
                    .map_or("by a signal".into(), |c| c.to_string()),
                cause.replace('|', "\\|")
            ),
            timing: format!(
                "replay exited {:.1} s after the kill ({left:.0} frames were left)",
                exit.as_secs_f64(),
            ),
            pass: !status.success()
                && status.code().is_some()
                && tail.contains("frames in a row failed"),
        },
        None => Outcome {
            fault,
            outcome: format!("the replay hangs: no exit {REPLAY_EXIT_BOUND:?} after the kill"),
            timing: format!("> {REPLAY_EXIT_BOUND:?}"),
            pass: false,
        },
    }
}

/// SIGTERM while [`IN_FLIGHT`] KITTI stereo frames are being processed or queued.
async fn sigterm_in_flight(server_bin: &std::path::Path) -> Outcome {
    let fault = format!("SIGTERM with {IN_FLIGHT} KITTI stereo frames in flight");
    let mut server = ServerProcess::spawn(server_bin, &["--zenoh-enabled", "false"]);
    let upload = Upload::kitti_stereo("000000_10");
    let signalled = std::sync::Arc::new(std::sync::OnceLock::<Instant>::new());
    let tasks: Vec<_> = (0..IN_FLIGHT)
        .map(|i| {
            let (upload, url, signalled) = (upload.clone(), server.url.clone(), signalled.clone());
            tokio::spawn(async move {
                let http = reqwest::Client::new();
                let vehicle = format!("term{i}");
                let status = match upload.post(&http, &url, &vehicle, 1).await {
                    Ok(r) => {
                        let status = r.status().as_u16();
                        let body = r.bytes().await.map(|b| b.to_vec()).unwrap_or_default();
                        if status == 200 {
                            farsight_tests::reliability::check_answer(&body, &vehicle, 1)
                                .map(|_| 200)
                                .unwrap_or(0)
                        } else {
                            status
                        }
                    }
                    Err(_) => 0,
                };
                (status, signalled.get().map(|t| t.elapsed()))
            })
        })
        .collect();
    // Every frame accepted (in a worker or in the queue) before the signal.
    let http = reqwest::Client::new();
    let waited = Instant::now();
    loop {
        let text = metrics(&http, &server.url).await.unwrap_or_default();
        let held = metric(&text, "farsight_frames_in_flight").unwrap_or(0.0)
            + metric(&text, "farsight_queue_depth").unwrap_or(0.0);
        if held as usize >= IN_FLIGHT {
            break;
        }
        assert!(
            waited.elapsed() < Duration::from_secs(60),
            "the frames never got in"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    server.signal(libc::SIGTERM);
    let at = Instant::now();
    signalled.set(at).expect("signalled once");
    let mut statuses = Vec::new();
    let mut last_answer = Duration::ZERO;
    for task in tasks {
        let (status, after) = task.await.expect("a frame task");
        statuses.push(status);
        last_answer = last_answer.max(after.unwrap_or_default());
    }
    let status = tokio::task::block_in_place(|| server.wait_within(Duration::from_secs(60)));
    let exit = at.elapsed();
    let ok = statuses.iter().filter(|&&s| s == 200).count();
    Outcome {
        fault,
        outcome: format!(
            "{ok}/{IN_FLIGHT} answered 200 (statuses {statuses:?}); exit {}",
            status.map_or("none (hangs)".into(), |s| s.to_string())
        ),
        timing: format!(
            "last answer {:.2} s, exit {:.2} s after the signal (drain 1 s included)",
            last_answer.as_secs_f64(),
            exit.as_secs_f64()
        ),
        pass: ok == IN_FLIGHT && status.is_some_and(|s| s.success()),
    }
}

/// Restarts of a router between the server (a Zenoh client of it) and a query client.
async fn router_restarts(server_bin: &std::path::Path) -> Vec<Outcome> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut router = zenoh_router(&endpoint).await;
    let server = ServerProcess::spawn(
        server_bin,
        &["--zenoh-mode", "client", "--zenoh-connect", &endpoint],
    );
    let client = zenoh_client(&endpoint, Duration::from_secs(2)).await;
    let http = reqwest::Client::new();
    let mut seq = 0;
    let first = answered_within(&client, &mut seq, RECONNECT_BOUND).await;
    let mut outcomes = Vec::new();
    for outage in OUTAGES {
        let fault = format!("Zenoh router down {outage:?}, restarted on its port");
        if first.is_none() {
            outcomes.push(Outcome {
                fault,
                outcome: "no query answered before the restart".into(),
                timing: String::new(),
                pass: false,
            });
            continue;
        }
        router.close().await.expect("router close");
        tokio::time::sleep(outage).await;
        router = zenoh_router(&endpoint).await;
        let restarted = Instant::now();
        let answered = answered_within(&client, &mut seq, RECONNECT_BOUND).await;
        let first_answer = restarted.elapsed();
        // The server's own view (its router count is checked every second).
        let mut routers = 0.0;
        while routers < 1.0 && restarted.elapsed() < RECONNECT_BOUND {
            let text = metrics(&http, &server.url).await.unwrap_or_default();
            routers = metric(&text, "farsight_zenoh_routers").unwrap_or(0.0);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        outcomes.push(match answered {
            Some(attempts) => Outcome {
                fault,
                outcome: format!(
                    "queries answered again (attempt {attempts}, 2 s timeout each), neither \
                     the server nor the client restarted"
                ),
                timing: format!(
                    "first answer {:.2} s after the router came back; the server's \
                     farsight_zenoh_routers back to 1 after {:.2} s",
                    first_answer.as_secs_f64(),
                    restarted.elapsed().as_secs_f64()
                ),
                pass: routers >= 1.0,
            },
            None => Outcome {
                fault,
                outcome: format!("no answer within {RECONNECT_BOUND:?}"),
                timing: format!("> {RECONNECT_BOUND:?}"),
                pass: false,
            },
        });
    }
    client.close().await.expect("client close");
    drop(server);
    router.close().await.expect("router close");
    outcomes
}

/// Queries a small frame until one is answered; the attempts, or `None` past `bound`.
async fn answered_within(client: &ZenohClient, seq: &mut u64, bound: Duration) -> Option<u32> {
    let started = Instant::now();
    let mut attempts = 0;
    while started.elapsed() < bound {
        attempts += 1;
        *seq += 1;
        if client
            .process(&png_frame("zr", *seq, 160, 120))
            .await
            .is_ok()
        {
            return Some(attempts);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    None
}
