//! Throughput of a fleet on loopback: a Zenoh router (in-process), N `fleet-node`
//! server processes running the real learning cycle, 12 vehicles publishing 320x240
//! image + disparity frames, one frame in flight per vehicle (the next is published when
//! the previous result arrives, so nothing is superseded).
//!
//! `cargo bench -p farsight-tests --bench fleet`
//!
//! Each fleet (N servers x 1 worker) is measured beside one server with the same total
//! workers (1 x N), in alternating rounds; the ratio of their median throughputs shows
//! the cost of distribution (every server receives every frame). On a 2-core machine
//! neither can pass 2 cores' worth of frames.

use std::collections::HashMap;
use std::io::{BufRead as _, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use farsight_client::zenoh::ZenohError;
use farsight_proto::Frame;
use farsight_tests::{free_port, png_frame, zenoh_client, zenoh_router};

const VEHICLES: usize = 12;
const WARM_UP: Duration = Duration::from_secs(2);
const WINDOW: Duration = Duration::from_secs(5);
const ROUNDS: usize = 3;

/// Server processes, killed when dropped.
struct Fleet(Vec<Child>);

impl Drop for Fleet {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn spawn(router: &str, servers: usize, workers: usize) -> Fleet {
    Fleet(
        (0..servers)
            .map(|i| {
                let mut child = Command::new(env!("CARGO_BIN_EXE_fleet-node"))
                    .args(["--connect", router, "--id", &format!("f{i}")])
                    .args(["--workers", &workers.to_string(), "--delay-ms", "0"])
                    .arg("--pipeline")
                    .stdin(Stdio::piped())
                    .stdout(Stdio::piped())
                    .spawn()
                    .expect("fleet-node starts");
                let mut line = String::new();
                BufReader::new(child.stdout.take().expect("stdout"))
                    .read_line(&mut line)
                    .expect("fleet-node ready");
                assert!(line.starts_with("ready "), "{line}");
                child
            })
            .collect(),
    )
}

/// Frames per second answered through a fleet of `servers` x `workers`.
async fn throughput(servers: usize, workers: usize, frames: &[Frame]) -> f64 {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = zenoh_router(&endpoint).await;
    let fleet = spawn(&endpoint, servers, workers);
    let client = zenoh_client(&endpoint, Duration::from_secs(2)).await;
    let results = client.subscribe("*").await.expect("subscribe");
    // Let the servers see each other before the clock starts.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let index: HashMap<&str, usize> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| (f.vehicle.as_str(), i))
        .collect();
    for frame in frames {
        client.publish(frame).await.expect("publish");
    }
    let start = Instant::now();
    let mut counted = 0usize;
    loop {
        let elapsed = start.elapsed();
        if elapsed >= WARM_UP + WINDOW {
            break;
        }
        match results.recv().await {
            Ok(result) => {
                if elapsed >= WARM_UP {
                    counted += 1;
                }
                let frame = &frames[index[result.vehicle.as_str()]];
                client.publish(frame).await.expect("publish");
            }
            // A frame lost while the routes settle: send every vehicle's again.
            Err(ZenohError::Timeout(_)) => {
                for frame in frames {
                    client.publish(frame).await.expect("publish");
                }
            }
            Err(e) => panic!("results: {e}"),
        }
    }
    client.close().await.expect("close");
    drop(fleet);
    router.close().await.expect("router close");
    counted as f64 / WINDOW.as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let frames: Vec<Frame> = (0..VEHICLES)
        .map(|i| png_frame(&format!("ugv{i:02}"), 1, 320, 240))
        .collect();
    println!("fleet throughput, frames/s (median of {ROUNDS} alternating rounds)");
    let single = median({
        let mut v = Vec::new();
        for _ in 0..ROUNDS {
            v.push(throughput(1, 1, &frames).await);
        }
        v
    });
    println!("1 server x 1 worker : {single:6.1}");
    for n in [2, 3] {
        let (mut fleet, mut one) = (Vec::new(), Vec::new());
        for _ in 0..ROUNDS {
            fleet.push(throughput(n, 1, &frames).await);
            one.push(throughput(1, n, &frames).await);
        }
        let (fleet, one) = (median(fleet), median(one));
        println!(
            "{n} servers x 1 worker: {fleet:6.1}   1 server x {n} workers: {one:6.1}   \
             ratio {:.2}   (vs 1 x 1: {:.2}x)",
            fleet / one,
            fleet / single
        );
    }
}
