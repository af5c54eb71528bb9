//! A fleet on loopback: a Zenoh router (a session in router mode) and server processes
//! (`fleet-node`, the real service with the fake processor) joined to it as clients,
//! 12 vehicles publishing. Every (vehicle, seq) is answered once; a server killed with
//! SIGKILL hands its vehicles on within the stated gap and gets them back when it
//! restarts; a restarted router is rejoined by everyone without a restart.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufRead as _, BufReader};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use farsight_client::zenoh::{ZenohClient, ZenohError};
use farsight_proto::keys::Channel;
use farsight_server::service::fleet::{Member, owner};
use farsight_tests::*;
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};
use zenoh::query::{ConsolidationMode, QueryTarget};

const VEHICLES: usize = 12;
/// Time between two rounds of frames (one frame per vehicle a round).
const ROUND: Duration = Duration::from_millis(40);
/// The fake processor's time per frame.
const DELAY_MS: u64 = 2;
/// The stated worst-case failover gap on one host (docs/API.md, "Scaling out: a fleet"): frames of a
/// killed server's vehicles published later than this after the kill are served.
const GAP_BOUND: Duration = Duration::from_secs(1);

/// A router (a session in router mode) on `endpoint`, patient with its queues.
async fn open_router(endpoint: &str) -> zenoh::Session {
    let args = ZenohArgs {
        listen: vec![endpoint.to_owned()],
        overrides: vec![PATIENT_TX.to_owned()],
        ..ZenohArgs::default()
    };
    let config = build_config(&args, ZenohMode::Router, &[]).unwrap();
    within("router open", zenoh::open(config)).await.unwrap()
}

/// A client of `endpoint`, patient with its queues.
async fn client(endpoint: &str) -> ZenohClient {
    let args = ZenohArgs {
        connect: vec![endpoint.to_owned()],
        overrides: vec![PATIENT_TX.to_owned()],
        ..ZenohArgs::default()
    };
    open_zenoh_client(&args)
        .await
        .unwrap()
        .with_timeout(Duration::from_secs(10))
}

fn vehicle(i: usize) -> String {
    format!("ugv{i:02}")
}

/// A `fleet-node` process; killed (SIGKILL) when dropped, so none outlives its test.
struct Node {
    child: Child,
    _stdin: ChildStdin,
    member: Member,
    url: String,
}

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts a node joined to `router` with Zenoh id `id`, and waits for its `ready` line.
async fn spawn_node(router: &str, id: &str, workers: u32) -> Node {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet-node"))
        .args(["--connect", router, "--id", id, "--workers"])
        .arg(workers.to_string())
        .args(["--delay-ms", &DELAY_MS.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("fleet-node starts");
    let stdin = child.stdin.take().expect("piped stdin");
    let stdout = child.stdout.take().expect("piped stdout");
    let line = within(
        "fleet-node ready",
        tokio::task::spawn_blocking(move || {
            let mut line = String::new();
            BufReader::new(stdout).read_line(&mut line).map(|_| line)
        }),
    )
    .await
    .unwrap()
    .unwrap();
    let (url, fleet_id) = line
        .trim()
        .strip_prefix("ready ")
        .and_then(|rest| rest.split_once(' '))
        .unwrap_or_else(|| panic!("unexpected fleet-node output `{line}`"));
    Node {
        child,
        _stdin: stdin,
        url: url.to_owned(),
        member: Member {
            id: fleet_id.to_owned(),
            workers,
            vehicles: None,
        },
    }
}

/// The value of the unlabelled or fully labelled series `series` in `url`'s metrics.
async fn metric(http: &reqwest::Client, url: &str, series: &str) -> f64 {
    let text = within(
        "metrics",
        http.get(format!("{url}/metrics"))
            .send()
            .await
            .unwrap()
            .text(),
    )
    .await
    .unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no {series} in {text}"))
}

/// Polls until every node sees `n` servers.
async fn wait_for_fleet(http: &reqwest::Client, nodes: &[&Node], n: usize) -> Duration {
    let start = Instant::now();
    within("fleet membership", async {
        for node in nodes {
            while metric(http, &node.url, "farsight_fleet_servers").await != n as f64 {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    })
    .await;
    start.elapsed()
}

/// One received result.
#[derive(Debug, Clone)]
struct Got {
    seq: u64,
    skipped: u32,
    at: Instant,
}

/// Every result published on `farsight/*/traversability`, by vehicle.
type Results = Arc<Mutex<HashMap<String, Vec<Got>>>>;

fn collect(client: &ZenohClient) -> (Results, tokio::task::JoinHandle<()>) {
    let results: Results = Arc::default();
    let client = client.clone();
    let sink = Arc::clone(&results);
    let task = tokio::spawn(async move {
        let subscriber = client.subscribe("*").await.unwrap();
        loop {
            match subscriber.recv().await {
                Ok(r) => sink
                    .lock()
                    .unwrap()
                    .entry(r.vehicle)
                    .or_default()
                    .push(Got {
                        seq: r.seq,
                        skipped: r.skipped_frames,
                        at: Instant::now(),
                    }),
                Err(ZenohError::Timeout(_)) => {}
                Err(e) => panic!("result subscriber: {e}"),
            }
        }
    });
    (results, task)
}

fn answered(results: &Results, v: &str, seq: u64) -> bool {
    results
        .lock()
        .unwrap()
        .get(v)
        .is_some_and(|got| got.iter().any(|g| g.seq == seq))
}

/// Publishes seq 0 of every vehicle until each has one result: the routes between the
/// publisher, the router, every server and the subscriber are then in place.
async fn warm_up(client: &ZenohClient, results: &Results) {
    within("warm-up", async {
        loop {
            let waiting: Vec<String> = (0..VEHICLES)
                .map(vehicle)
                .filter(|v| !answered(results, v, 0))
                .collect();
            if waiting.is_empty() {
                return;
            }
            for v in &waiting {
                client.publish(&raw_frame(v, 0, 4, 4)).await.unwrap();
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    })
    .await;
}

/// Publishes rounds `seqs` (one frame per vehicle a round, [`ROUND`] apart), calling
/// `before(seq)` ahead of each round; returns each round's publication time.
async fn stream(
    client: &ZenohClient,
    seqs: std::ops::RangeInclusive<u64>,
    mut before: impl AsyncFnMut(u64),
) -> BTreeMap<u64, Instant> {
    let mut sent = BTreeMap::new();
    let mut next = tokio::time::Instant::now();
    for seq in seqs {
        before(seq).await;
        tokio::time::sleep_until(next).await;
        next += ROUND;
        sent.insert(seq, Instant::now());
        for i in 0..VEHICLES {
            client
                .publish(&raw_frame(&vehicle(i), seq, 4, 4))
                .await
                .unwrap();
        }
    }
    sent
}

/// Waits until no result has arrived for 500 ms.
async fn settle(results: &Results) {
    let total = || {
        results
            .lock()
            .unwrap()
            .values()
            .map(Vec::len)
            .sum::<usize>()
    };
    within("results settle", async {
        let mut last = total();
        loop {
            tokio::time::sleep(Duration::from_millis(500)).await;
            let now = total();
            if now == last {
                return;
            }
            last = now;
        }
    })
    .await;
}

/// Asserts that no frame of `seqs` was answered twice; returns the frames lost (neither
/// answered nor superseded), per vehicle that lost any.
fn check_once(
    results: &Results,
    vehicles: &[String],
    seqs: std::ops::RangeInclusive<u64>,
) -> BTreeMap<String, Vec<u64>> {
    let mut lost_by_vehicle = BTreeMap::new();
    for v in vehicles {
        let (duplicates, lost) = account(results, v, seqs.clone());
        assert_eq!(duplicates, 0, "{v}: frames of {seqs:?} answered twice");
        if !lost.is_empty() {
            lost_by_vehicle.insert(v.clone(), lost);
        }
    }
    lost_by_vehicle
}

/// What happened to the frames `seqs` of `v`: how many were answered twice, and which
/// were lost (neither answered nor counted as superseded by a later result).
fn account(results: &Results, v: &str, seqs: std::ops::RangeInclusive<u64>) -> (usize, Vec<u64>) {
    let got: Vec<Got> = results
        .lock()
        .unwrap()
        .get(v)
        .map(|g| {
            g.iter()
                .filter(|g| seqs.contains(&g.seq))
                .cloned()
                .collect()
        })
        .unwrap_or_default();
    let mut seen = BTreeMap::new();
    for g in &got {
        *seen.entry(g.seq).or_insert(0usize) += 1;
    }
    let duplicates = seen.values().filter(|&&n| n > 1).count();
    let mut lost = Vec::new();
    let mut previous = *seqs.start() - 1;
    let mut by_seq: Vec<&Got> = got.iter().collect();
    by_seq.sort_by_key(|g| g.seq);
    by_seq.dedup_by_key(|g| g.seq);
    for g in by_seq {
        // The latest `skipped` frames before this one were superseded, not lost.
        let missing: Vec<u64> = (previous + 1..g.seq).collect();
        let superseded = (g.skipped as usize).min(missing.len());
        lost.extend_from_slice(&missing[..missing.len() - superseded]);
        previous = g.seq;
    }
    lost.extend(previous + 1..=*seqs.end());
    (duplicates, lost)
}

/// Counts the replies of one raw query (every queryable asked), to the end of the query.
async fn replies_to_one_query(client: &ZenohClient, v: &str, seq: u64) -> usize {
    let replies = within(
        "raw query",
        client
            .session()
            .get(Channel::Process.key(v))
            .payload(cbor(&raw_frame(v, seq, 4, 4)))
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(10)),
    )
    .await
    .unwrap();
    let mut n = 0;
    while within("raw replies", replies.recv_async()).await.is_ok() {
        n += 1;
    }
    n
}

#[tokio::test(flavor = "multi_thread")]
async fn three_servers_serve_each_frame_once_through_a_kill_and_a_restart() {
    let router_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = open_router(&router_endpoint).await;
    let http = reqwest::Client::new();
    let a = spawn_node(&router_endpoint, "a1", 1).await;
    let mut b = spawn_node(&router_endpoint, "b2", 1).await;
    let c = spawn_node(&router_endpoint, "c3", 1).await;
    wait_for_fleet(&http, &[&a, &b, &c], 3).await;
    let client = client(&router_endpoint).await;
    let (results, collector) = collect(&client);
    warm_up(&client, &results).await;

    let vehicles: Vec<String> = (0..VEHICLES).map(vehicle).collect();
    let members = [a.member.clone(), b.member.clone(), c.member.clone()];
    let of_b: Vec<String> = vehicles
        .iter()
        .filter(|v| owner(&members, v).unwrap().id == b.member.id)
        .cloned()
        .collect();
    assert!(!of_b.is_empty() && of_b.len() < VEHICLES, "b owns {of_b:?}");

    // Steady state: every frame exactly once, every query answered by one server.
    stream(&client, 1..=15, async |_| {}).await;
    settle(&results).await;
    let steady_lost = check_once(&results, &vehicles, 1..=15);
    assert!(
        steady_lost.is_empty(),
        "lost in the steady state: {steady_lost:?}"
    );
    for v in &vehicles {
        assert_eq!(replies_to_one_query(&client, v, 1).await, 1, "{v}");
    }

    // Kill -9 of b before round 25.
    let mut killed = None;
    let sent = stream(&client, 16..=60, async |seq| {
        if seq == 25 {
            b.child.kill().unwrap();
            killed = Some(Instant::now());
        }
    })
    .await;
    let killed = killed.unwrap();
    settle(&results).await;
    // A query of one of b's vehicles is answered by its new owner.
    let queried = within(
        "query after the kill",
        client.process(&raw_frame(&of_b[0], 99, 4, 4)),
    )
    .await
    .unwrap();
    assert_eq!(queried.seq, 99);
    // Only b's vehicles lose frames, and only those b held when it died (sent within two
    // rounds before the kill) or sent before the survivors saw it go.
    let lost = check_once(&results, &vehicles, 16..=60);
    for (v, seqs) in &lost {
        assert!(of_b.contains(v), "{v}, not b's, lost {seqs:?}");
        for seq in seqs {
            let sent_at = sent[seq];
            assert!(
                sent_at + ROUND * 2 >= killed && sent_at <= killed + GAP_BOUND,
                "{v}: frame {seq} lost outside the failover gap"
            );
        }
    }
    let lost_total: usize = lost.values().map(Vec::len).sum();
    let takeover = of_b
        .iter()
        .filter_map(|v| {
            let got = results.lock().unwrap();
            got[v]
                .iter()
                .filter(|g| (25..=60).contains(&g.seq) && sent[&g.seq] >= killed)
                .map(|g| g.at.duration_since(killed))
                .min()
        })
        .max()
        .unwrap();
    println!(
        "failover: {} vehicles of b; {lost_total} frames unanswered in rounds 16-60 \
         ({lost:?}); b's vehicles answered again {takeover:?} after the kill",
        of_b.len(),
    );
    assert!(
        takeover <= GAP_BOUND + ROUND * 2,
        "takeover took {takeover:?}"
    );
    let gained = metric(
        &http,
        &a.url,
        "farsight_ownership_changes_total{change=\"gained\"}",
    )
    .await
        + metric(
            &http,
            &c.url,
            "farsight_ownership_changes_total{change=\"gained\"}",
        )
        .await;
    assert_eq!(gained, of_b.len() as f64, "a and c took b's vehicles");
    assert!(
        metric(
            &http,
            &a.url,
            "farsight_dropped_frames_total{reason=\"not_owned\"}"
        )
        .await
            > 0.0
    );

    // b comes back with the same id and gets the same vehicles back.
    drop(b);
    let b = spawn_node(&router_endpoint, "b2", 1).await;
    let rejoin = wait_for_fleet(&http, &[&a, &b, &c], 3).await;
    stream(&client, 61..=75, async |_| {}).await;
    settle(&results).await;
    // The fleet saw b come back before these rounds: none lost, none twice.
    let rejoined_lost = check_once(&results, &vehicles, 61..=75);
    assert!(
        rejoined_lost.is_empty(),
        "lost after the rejoin: {rejoined_lost:?}"
    );
    let answered_by_b: usize = of_b
        .iter()
        .map(|v| {
            results.lock().unwrap()[v]
                .iter()
                .filter(|g| g.seq >= 61)
                .count()
        })
        .sum();
    let b_frames = metric(
        &http,
        &b.url,
        "farsight_frames_total{transport=\"zenoh_pubsub\"}",
    )
    .await;
    assert!(
        b_frames >= answered_by_b as f64 && answered_by_b > 0,
        "the restarted b serves its vehicles: {b_frames} frames, {answered_by_b} answers"
    );
    println!("rejoin: the fleet saw the restarted b within {rejoin:?}");

    collector.abort();
    within("client close", client.close()).await.unwrap();
    drop((a, b, c));
    within("router close", router.close()).await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn servers_and_clients_rejoin_a_restarted_router() {
    let router_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = open_router(&router_endpoint).await;
    let http = reqwest::Client::new();
    let a = spawn_node(&router_endpoint, "d4", 1).await;
    let b = spawn_node(&router_endpoint, "e5", 1).await;
    wait_for_fleet(&http, &[&a, &b], 2).await;
    let client = client(&router_endpoint).await;
    let (results, collector) = collect(&client);
    warm_up(&client, &results).await;
    let vehicles: Vec<String> = (0..VEHICLES).map(vehicle).collect();
    stream(&client, 1..=5, async |_| {}).await;
    settle(&results).await;

    within("router close", router.close()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let router = open_router(&router_endpoint).await;
    let restarted = Instant::now();
    // Publish until every vehicle is answered again.
    let mut seq = 100;
    within("service after the router restart", async {
        loop {
            seq += 1;
            for v in &vehicles {
                client.publish(&raw_frame(v, seq, 4, 4)).await.unwrap();
            }
            tokio::time::sleep(ROUND).await;
            if vehicles
                .iter()
                .all(|v| results.lock().unwrap()[v].iter().any(|g| g.seq > 100))
            {
                return;
            }
        }
    })
    .await;
    let resumed = restarted.elapsed();
    let settled = wait_for_fleet(&http, &[&a, &b], 2).await + resumed;
    println!(
        "router restart: every vehicle answered again {resumed:?} after the router came back, \
         both servers in one fleet again after {settled:?}"
    );
    // Once the fleet is whole again, every frame is answered once.
    let from = seq + 1;
    stream(&client, from..=from + 9, async |_| {}).await;
    settle(&results).await;
    let lost = check_once(&results, &vehicles, from..=from + 9);
    assert!(lost.is_empty(), "lost after the router restart: {lost:?}");
    collector.abort();
    within("client close", client.close()).await.unwrap();
    drop((a, b));
    within("router close", router.close()).await.unwrap();
}
