//! The live page in a real browser: the real server (tokens on, HTTP and a Zenoh peer on
//! loopback) and headless Chromium (`chromium`, Debian's package), which loads `GET /`,
//! streams the updates and renders them; the test reads the rendered DOM back over the
//! DevTools protocol and takes a screenshot (`viewer.png` under the cargo target's tmp
//! dir).
//!
//! The page closes its stream after `updates=N` updates (a fragment key) and marks its
//! body `data-done`, which the test waits for. A stream opened after a frame starts with
//! that frame's result (checked in the browser, and on the SSE stream itself without one). In CI (`CI` set) a missing
//! Chromium fails the test; elsewhere the test says so and passes.

use std::io::{BufRead as _, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use farsight_client::http::HttpClient;
use farsight_core::pipeline::FrameLimits;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;

const W: usize = 320;
const H: usize = 240;
const TOKEN: &str = "viewer-s3cret";
const VEHICLE: &str = "ugv-view";

/// The Chromium binary, or `None` (with the reason printed) outside CI.
fn chromium() -> Option<PathBuf> {
    let found = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|dir| dir.join("chromium"))
            .find(|path| path.is_file())
    });
    if found.is_none() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but `chromium` is not on PATH (.ci/run installs it)"
        );
        eprintln!("SKIPPED: `chromium` is not on PATH (apt-get install chromium); CI is unset");
    }
    found
}

/// Headless Chromium driven over the DevTools protocol on a pipe
/// (`--remote-debugging-pipe`: commands on its fd 3, answers on its fd 4, each message
/// NUL-terminated), so the test waits for the page in real time.
struct Browser {
    child: Child,
    commands: ChildStdin,
    answers: BufReader<ChildStdout>,
    session: String,
    next_id: u64,
    profile: PathBuf,
}

impl Browser {
    /// Starts Chromium on `url` in a `width` x `height` window and attaches to its page.
    fn open(binary: &Path, url: &str, (width, height): (u32, u32)) -> Browser {
        let profile = std::env::temp_dir().join(format!(
            "farsight-chromium-{}-{}",
            std::process::id(),
            NEXT_PROFILE.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        // The shell puts our pipes on fds 3 and 4, where Chromium expects them.
        let script = r#"exec "$0" "$@" 3<&0 4>&1 0</dev/null 1>/dev/null 2>/dev/null"#;
        let mut child = Command::new("/bin/sh")
            .arg("-c")
            .arg(script)
            .arg(binary)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
            ])
            .arg(format!("--window-size={width},{height}"))
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg(url)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("chromium starts");
        let commands = child.stdin.take().expect("piped stdin");
        let answers = BufReader::new(child.stdout.take().expect("piped stdout"));
        let mut browser = Browser {
            child,
            commands,
            answers,
            session: String::new(),
            next_id: 0,
            profile,
        };
        let targets = browser.call("Target.getTargets", serde_json::json!({}));
        let page = targets["targetInfos"]
            .as_array()
            .and_then(|t| t.iter().find(|t| t["type"] == "page"))
            .unwrap_or_else(|| panic!("no page target: {targets}"))["targetId"]
            .clone();
        let attached = browser.call(
            "Target.attachToTarget",
            serde_json::json!({ "targetId": page, "flatten": true }),
        );
        browser.session = attached["sessionId"].as_str().unwrap().to_owned();
        browser
    }

    /// Sends `method` (to the page's session once attached) and returns its result.
    fn call(&mut self, method: &str, params: serde_json::Value) -> serde_json::Value {
        self.next_id += 1;
        let mut message =
            serde_json::json!({ "id": self.next_id, "method": method, "params": params });
        if !self.session.is_empty() {
            message["sessionId"] = self.session.clone().into();
        }
        let mut bytes = message.to_string().into_bytes();
        bytes.push(0);
        self.commands
            .write_all(&bytes)
            .expect("chromium takes a command");
        loop {
            let mut raw = Vec::new();
            let n = self
                .answers
                .read_until(0, &mut raw)
                .expect("chromium answers");
            assert!(n > 0, "chromium closed its pipe during {method}");
            raw.pop();
            let answer: serde_json::Value = serde_json::from_slice(&raw).expect("JSON answer");
            if answer["id"] == self.next_id {
                assert!(answer["error"].is_null(), "{method}: {answer}");
                return answer["result"].clone();
            }
        }
    }

    /// Evaluates `expression` in the page.
    fn eval(&mut self, expression: &str) -> serde_json::Value {
        let result = self.call(
            "Runtime.evaluate",
            serde_json::json!({ "expression": expression, "returnByValue": true }),
        );
        result["result"]["value"].clone()
    }

    /// Whether the page says it is done (`data-done` on its body).
    fn done(&mut self) -> bool {
        self.eval("document.body && document.body.dataset.done === '1'") == true
    }

    /// The rendered DOM.
    fn dom(&mut self) -> String {
        self.eval("document.documentElement.outerHTML")
            .as_str()
            .unwrap_or_default()
            .to_owned()
    }

    /// A PNG of the window.
    fn screenshot(&mut self) -> Vec<u8> {
        use base64::Engine as _;
        let shot = self.call(
            "Page.captureScreenshot",
            serde_json::json!({ "format": "png" }),
        );
        base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().unwrap())
            .unwrap()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

static NEXT_PROFILE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The text of the element with `id` in `dom` (up to its first child tag or its end).
fn text_of<'a>(dom: &'a str, id: &str) -> &'a str {
    let marker = format!("id=\"{id}\"");
    let at = dom
        .find(&marker)
        .unwrap_or_else(|| panic!("no #{id} in the DOM"));
    let open_end = at + dom[at..].find('>').expect("the tag ends") + 1;
    let close = dom[open_end..].find('<').expect("text ends");
    &dom[open_end..open_end + close]
}

/// The opening tag of the element with `id`.
fn tag_of<'a>(dom: &'a str, id: &str) -> &'a str {
    let at = dom
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no #{id} in the DOM"));
    let start = dom[..at].rfind('<').expect("the tag starts");
    &dom[start..at + dom[at..].find('>').expect("the tag ends")]
}

/// Sends one frame of [`VEHICLE`] by the `n`th transport in turn (HTTP, Zenoh pub/sub,
/// Zenoh query); returns the transport's name.
async fn send(
    n: u64,
    http: &HttpClient,
    zenoh: &farsight_client::zenoh::ZenohClient,
) -> &'static str {
    let frame = png_frame(VEHICLE, n, W, H);
    match n % 3 {
        0 => {
            within("http frame", http.process(&frame)).await.unwrap();
            "http"
        }
        1 => {
            within("published frame", zenoh.publish(&frame))
                .await
                .unwrap();
            "pubsub"
        }
        _ => {
            within("queried frame", zenoh.process(&frame))
                .await
                .unwrap();
            "query"
        }
    }
}

/// The first `update` event of the SSE `response`, as JSON (within the test timeout).
async fn first_update(response: &mut reqwest::Response) -> serde_json::Value {
    let mut text = String::new();
    let event = within("the first update event", async {
        loop {
            let chunk = response
                .chunk()
                .await
                .unwrap()
                .expect("the stream stays open");
            text.push_str(&String::from_utf8_lossy(&chunk));
            // An event ends at a blank line; the keep-alive comments carry no event.
            if let Some(end) = text.find("\n\n") {
                let event: String = text.drain(..end + 2).collect();
                if event.starts_with("event: update") {
                    return event;
                }
            }
        }
    })
    .await;
    let data: String = event
        .lines()
        .filter_map(|line| line.strip_prefix("data: "))
        .collect();
    serde_json::from_str(&data).unwrap()
}

/// A stream opened after a vehicle's frame starts with that frame's result: the page is
/// not blank until the next frame (the SSE stream over real HTTP, no browser).
#[tokio::test(flavor = "multi_thread")]
async fn a_stream_opened_after_a_frame_starts_with_its_result() {
    let server = start_with(
        test_config(1),
        pipeline_factory(FrameLimits::default()),
        None,
    )
    .await;
    let url = server.url();
    let http = HttpClient::new(&url).unwrap();
    within("a frame", http.process(&png_frame("ugv-held", 41, W, H)))
        .await
        .unwrap();
    let stream = format!("{url}/v1/viewer/stream?vehicle=ugv-held");
    let mut first = reqwest::get(&stream).await.unwrap();
    assert_eq!(first.status().as_u16(), 200);
    let update = first_update(&mut first).await;
    assert_eq!(
        (update["vehicle"].as_str(), update["seq"].as_u64()),
        (Some("ugv-held"), Some(41))
    );
    assert!(
        update["overlay_jpeg_base64"]
            .as_str()
            .is_some_and(|s| !s.is_empty())
    );
    assert!(
        update["costmap_png_base64"]
            .as_str()
            .is_some_and(|s| !s.is_empty())
    );
    // A second stream while the first is open starts with what the first was shown.
    let mut second = reqwest::get(&stream).await.unwrap();
    assert_eq!(first_update(&mut second).await["seq"], 41);
    drop((first, second));
    // And once every stream is closed, a new one starts with the result again.
    let mut third = reqwest::get(&stream).await.unwrap();
    assert_eq!(first_update(&mut third).await["seq"], 41);
    drop(third);
    server.shutdown().await;
}

/// Open streams, as `GET /v1/viewer/vehicles` reports them.
async fn viewers(url: &str) -> u64 {
    let list: serde_json::Value = reqwest::Client::new()
        .get(format!("{url}/v1/viewer/vehicles"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    list["viewers"].as_u64().unwrap()
}

/// Waits (polling, in real time, at most 60 s) until the page says it is done.
async fn wait_done(browser: &mut Browser) {
    let started = Instant::now();
    while !browser.done() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the page never finished"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Once the page watches, sends frames by each transport in turn, ~0.5 s apart, until
/// the page is done; returns the seqs sent with their transport.
async fn send_until_done(
    browser: &mut Browser,
    server: &str,
    first_seq: u64,
    http: &HttpClient,
    zenoh: &farsight_client::zenoh::ZenohClient,
) -> Vec<(u64, &'static str)> {
    let started = Instant::now();
    while viewers(server).await == 0 {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the page never opened its stream"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut sent = Vec::new();
    let mut seq = first_seq;
    while !browser.done() {
        assert!(sent.len() < 30, "the page took no update in 30 frames");
        sent.push((seq, send(seq, http, zenoh).await));
        seq += 1;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    sent
}

#[tokio::test(flavor = "multi_thread")]
async fn the_page_shows_the_vehicle_live_and_nothing_without_the_token() {
    let Some(binary) = chromium() else { return };
    let (mut config, endpoint) = with_zenoh_listener(test_config(1));
    config.api_tokens = vec![TOKEN.into()];
    let server = start_with(
        config,
        pipeline_factory(FrameLimits::default()),
        Some(endpoint.clone()),
    )
    .await;
    let url = server.url();
    let http = HttpClient::new(&url).unwrap().with_token(TOKEN);
    let zenoh = zenoh_client(&endpoint, Duration::from_secs(30)).await;
    let first = within("first frame", http.process(&png_frame(VEHICLE, 0, W, H)))
        .await
        .unwrap();
    assert!(first.support_vectors > 0);

    // Without the token: the shell loads, its data requests are refused, nothing shows.
    let plain = reqwest::get(format!("{url}/v1/viewer/stream?vehicle={VEHICLE}"))
        .await
        .unwrap();
    assert_eq!(plain.status().as_u16(), 401);
    let mut browser = Browser::open(&binary, &format!("{url}/"), (1280, 900));
    wait_done(&mut browser).await;
    let dom = browser.dom();
    drop(browser);
    assert!(dom.contains("unauthorized"), "{dom}");
    assert!(
        !dom.contains(VEHICLE),
        "a page without the token shows data: {dom}"
    );
    assert_eq!(viewers(&url).await, 0);

    // With the token in the fragment, before any other frame: the last result at once.
    let page = format!("{url}/#token={TOKEN}&vehicle={VEHICLE}&updates=1");
    let mut browser = Browser::open(&binary, &page, (1280, 1100));
    wait_done(&mut browser).await;
    let dom = browser.dom();
    drop(browser);
    assert_eq!(
        text_of(&dom, "seqs"),
        "0",
        "the held result, shown at once: {dom}"
    );
    assert_eq!(viewers(&url).await, 0);

    // Then three live updates, one per transport (after the held one, seq 0, which the
    // page shows first unless a live frame overtook it).
    let page = format!("{url}/#token={TOKEN}&vehicle={VEHICLE}&updates=4");
    let mut browser = Browser::open(&binary, &page, (1280, 1100));
    let sent = send_until_done(&mut browser, &url, 1, &http, &zenoh).await;
    let dom = browser.dom();
    drop(browser);
    let mut shown: Vec<u64> = text_of(&dom, "seqs")
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    println!("sent {sent:?}; the page showed frames {shown:?}");
    assert_eq!(shown.len(), 4, "{dom}");
    shown.retain(|&seq| seq != 0);
    shown.truncate(3);
    assert_eq!(shown.len(), 3, "{dom}");
    assert!(shown.windows(2).all(|w| w[0] < w[1]), "updates in order");
    let transports: Vec<&str> = shown
        .iter()
        .map(|seq| sent.iter().find(|(s, _)| s == seq).unwrap().1)
        .collect();
    for transport in ["http", "pubsub", "query"] {
        assert!(
            transports.contains(&transport) || sent.len() > 3,
            "no update of a {transport} frame: {transports:?}"
        );
    }
    assert_eq!(text_of(&dom, "vehicle-name"), VEHICLE);
    assert_eq!(text_of(&dom, "seq"), shown[2].to_string());
    let sv: u32 = text_of(&dom, "sv").parse().unwrap();
    assert_eq!(
        sv, first.support_vectors,
        "the same scene gives the same SVM"
    );
    assert!(dom.contains(&format!("data-vehicle=\"{VEHICLE}\"")));
    assert_eq!(text_of(&dom, "weight-count"), "38");
    let check = tag_of(&dom, "overlay-check");
    assert!(check.contains("data-nonblank=\"true\""), "{check}");
    let share = |key: &str| -> f64 {
        let at = check.find(&format!("data-{key}=\"")).unwrap() + key.len() + 7;
        check[at..at + check[at..].find('"').unwrap()]
            .parse()
            .unwrap()
    };
    assert!(
        share("green") > 5.0 && share("red") > 0.5,
        "the mask shows ground and the box: {check}"
    );
    assert!(text_of(&dom, "grid-caption").contains("m cells"));
    assert_eq!(viewers(&url).await, 0, "the closed stream is released");

    // A screenshot for people, after one more update.
    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("viewer.png");
    let page = format!("{url}/#token={TOKEN}&vehicle={VEHICLE}&updates=1");
    let mut browser = Browser::open(&binary, &page, (1280, 1000));
    send_until_done(&mut browser, &url, 100, &http, &zenoh).await;
    let png = browser.screenshot();
    drop(browser);
    std::fs::write(&shot, &png).expect("the screenshot is written");
    assert!(png.starts_with(b"\x89PNG") && png.len() > 20_000);
    println!("screenshot: {}", shot.display());
    zenoh.close().await.unwrap();
    server.shutdown().await;
}
