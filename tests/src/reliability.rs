//! Helpers of the reliability bench (`tests/benches/reliability.rs`) and its smoke test
//! (`tests/tests/reliability_smoke.rs`): the real `farsight-server` and `farsight-replay`
//! binaries as child processes, their memory read from `/proc`, and a closed-loop HTTP
//! load of N clients that counts 503s apart from every other error.
//!
//! The binaries are those of the same build profile as the running test or bench, found
//! beside it (`target/<profile>/`); cargo builds them only for their own crates' tests, so
//! build them first: `cargo build [--release] -p farsight-server -p farsight-client`.
//! `FARSIGHT_BIN_DIR` names another directory.

use std::collections::VecDeque;
use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use farsight_proto::{Camera, Frame, FrameImages, FrameResult, ImageData};
use reqwest::StatusCode;
use reqwest::header::{ACCEPT, RETRY_AFTER};
use reqwest::multipart::{Form, Part};

/// The KITTI 2015 fixtures: `image_2` (left), `image_3` (right), `disp_occ_0`.
pub const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/stereo/kitti2015");

/// The KITTI 2015 camera (README's curl example).
pub const KITTI_CAMERA: Camera = Camera::new(721.5377, 0.5327);

/// `name` (e.g. `farsight-server`) in the binaries' directory; panics, saying how to
/// build it, when it is not there.
pub fn binary(name: &str) -> PathBuf {
    let dir = match std::env::var_os("FARSIGHT_BIN_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => {
            // A test or bench runs as target/<profile>/deps/<name>-<hash>.
            let exe = std::env::current_exe().expect("the running executable's path");
            let deps = exe.parent().expect("the executable's directory");
            deps.parent().unwrap_or(deps).to_path_buf()
        }
    };
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: build it first (`cargo build {}-p farsight-server -p farsight-client`) \
         or name its directory in FARSIGHT_BIN_DIR",
        path.display(),
        if dir.ends_with("release") {
            "--release "
        } else {
            ""
        }
    );
    path
}

/// Lines a child wrote to stderr, the last [`LOG_LINES`] of them.
type Log = Arc<Mutex<VecDeque<String>>>;

/// Lines of a child's stderr kept for reports.
pub const LOG_LINES: usize = 200;

fn keep_lines(reader: impl std::io::Read + Send + 'static, log: Log) {
    std::thread::spawn(move || {
        for line in BufReader::new(reader).lines().map_while(Result::ok) {
            let mut log = log.lock().unwrap();
            if log.len() == LOG_LINES {
                log.pop_front();
            }
            log.push_back(line);
        }
    });
}

/// A `farsight-server serve` child process; killed (SIGKILL) when dropped.
pub struct ServerProcess {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    stderr: Log,
}

impl ServerProcess {
    /// Starts `binary serve --http-addr 127.0.0.1:0 ARGS` (logging at `warn`) and waits
    /// (at most 60 s) for its `listening on http://ADDR` line, which names the port the
    /// system chose: no port is picked in advance, so none can be taken in between.
    pub fn spawn(binary: &Path, args: &[&str]) -> ServerProcess {
        let mut child = Command::new(binary)
            .args(["serve", "--http-addr", "127.0.0.1:0"])
            .args(args)
            .env("RUST_LOG", "warn,zenoh=error")
            .env("RUST_BACKTRACE", "0")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{} starts: {e}", binary.display()));
        let stderr: Log = Arc::default();
        keep_lines(child.stderr.take().expect("piped stderr"), stderr.clone());
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines().map_while(Result::ok);
            let addr = lines.find_map(|line| {
                line.split_once("listening on http://")
                    .map(|(_, addr)| addr.trim().to_owned())
            });
            let _ = tx.send(addr);
            // Keep reading, so that the child never blocks on a full pipe.
            lines.for_each(drop);
        });
        let addr = rx.recv_timeout(Duration::from_secs(60)).ok().flatten();
        let mut server = ServerProcess {
            child,
            url: String::new(),
            stderr,
        };
        match addr {
            Some(addr) => server.url = format!("http://{addr}"),
            None => {
                let _ = server.child.kill();
                panic!(
                    "the server did not say where it listens; its stderr:\n{}",
                    server.stderr_tail(40)
                );
            }
        }
        server
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` (e.g. `libc::SIGTERM`).
    pub fn signal(&self, signal: i32) {
        // SAFETY: `kill` with our child's pid and a signal number has no memory effects.
        let sent = unsafe { libc::kill(self.child.id() as i32, signal) };
        assert_eq!(sent, 0, "kill({}, {signal})", self.child.id());
    }

    /// SIGKILL, then reaps the process.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The exit status, waiting at most `bound`; `None` if it is still running.
    pub fn wait_within(&mut self, bound: Duration) -> Option<ExitStatus> {
        wait_within(&mut self.child, bound)
    }

    /// Its memory now, from `/proc/<pid>/status`.
    pub fn memory(&self) -> Memory {
        Memory::of(self.child.id())
    }

    /// The last `n` lines it wrote to stderr.
    pub fn stderr_tail(&self, n: usize) -> String {
        tail(&self.stderr, n)
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

fn tail(log: &Log, n: usize) -> String {
    let log = log.lock().unwrap();
    let skip = log.len().saturating_sub(n);
    log.iter()
        .skip(skip)
        .cloned()
        .collect::<Vec<_>>()
        .join("\n")
}

/// `child`'s exit status, waiting at most `bound` (polling every 10 ms).
pub fn wait_within(child: &mut Child, bound: Duration) -> Option<ExitStatus> {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("waitpid") {
            return Some(status);
        }
        if started.elapsed() >= bound {
            return None;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A `farsight-replay` child process, its stderr kept; killed when dropped.
pub struct ReplayProcess {
    child: Child,
    stderr: Log,
}

impl ReplayProcess {
    /// Starts `binary ARGS` in `dir`, stdout discarded.
    pub fn spawn(binary: &Path, args: &[&str], dir: &Path) -> ReplayProcess {
        let mut child = Command::new(binary)
            .args(args)
            .current_dir(dir)
            // An error's message, not its backtrace, ends the output.
            .env("RUST_BACKTRACE", "0")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{} starts: {e}", binary.display()));
        let stderr: Log = Arc::default();
        keep_lines(child.stderr.take().expect("piped stderr"), stderr.clone());
        ReplayProcess { child, stderr }
    }

    /// The exit status, waiting at most `bound`.
    pub fn wait_within(&mut self, bound: Duration) -> Option<ExitStatus> {
        wait_within(&mut self.child, bound)
    }

    /// The last `n` lines it wrote to stderr (once it has exited, all of them have been
    /// read after a moment: the reader thread drains the pipe).
    pub fn stderr_tail(&self, n: usize) -> String {
        tail(&self.stderr, n)
    }
}

impl Drop for ReplayProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A process's resident memory, KiB: now (`VmRSS`) and its peak (`VmHWM`).
#[derive(Debug, Clone, Copy)]
pub struct Memory {
    /// `VmRSS`.
    pub rss_kib: u64,
    /// `VmHWM`, the peak of `VmRSS` since the start.
    pub peak_kib: u64,
}

impl Memory {
    /// The memory of process `pid` (zero for a field it does not show).
    pub fn of(pid: u32) -> Memory {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let field = |name: &str| {
            status
                .lines()
                .find_map(|l| l.strip_prefix(name))
                .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
                .unwrap_or(0)
        };
        Memory {
            rss_kib: field("VmRSS:"),
            peak_kib: field("VmHWM:"),
        }
    }
}

/// MiB from KiB, for tables.
pub fn mib(kib: u64) -> f64 {
    kib as f64 / 1024.0
}

/// A frame as the parts of a `multipart/form-data` upload (the curl form): its PNG or
/// JPEG files and its camera, sent with a fresh `meta` each time.
#[derive(Clone)]
pub struct Upload {
    parts: [(&'static str, &'static [u8]); 2],
    camera: Camera,
    /// What the frame is, for reports: e.g. `KITTI 000000 stereo pair, 1242x375`.
    pub label: String,
}

impl Upload {
    /// The KITTI 2015 stereo pair `index` (e.g. `000000_10`): `left` and `right` PNGs.
    pub fn kitti_stereo(index: &str) -> Upload {
        let read = |dir: &str| -> &'static [u8] {
            let path = format!("{KITTI}/{dir}/{index}.png");
            let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            bytes.leak()
        };
        Upload {
            parts: [("left", read("image_2")), ("right", read("image_3"))],
            camera: KITTI_CAMERA,
            label: format!("KITTI {index} stereo pair"),
        }
    }

    /// The KITTI 2015 image `index` with its ground-truth disparity (`disp_occ_0`): no
    /// stereo matching on the server.
    pub fn kitti_disparity(index: &str) -> Upload {
        let read = |dir: &str| -> &'static [u8] {
            let path = format!("{KITTI}/{dir}/{index}.png");
            let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            bytes.leak()
        };
        Upload {
            parts: [
                ("image", read("image_2")),
                ("disparity", read("disp_occ_0")),
            ],
            camera: KITTI_CAMERA,
            label: format!("KITTI {index} image + disparity"),
        }
    }

    /// `frame`'s encoded images (PNG or JPEG parts only) and camera.
    pub fn from_frame(frame: &Frame, label: &str) -> Upload {
        let file = |image: &ImageData| -> &'static [u8] {
            match image {
                ImageData::Png { data } | ImageData::Jpeg { data } => data.clone().leak(),
                other => panic!("multipart needs encoded parts, not {}", other.format_name()),
            }
        };
        let parts = match &frame.images {
            FrameImages::Stereo { left, right } => [("left", file(left)), ("right", file(right))],
            FrameImages::Disparity { image, disparity } => {
                [("image", file(image)), ("disparity", file(disparity))]
            }
        };
        Upload {
            parts,
            camera: frame.camera,
            label: label.to_owned(),
        }
    }

    /// The multipart form of this frame as `vehicle`'s frame `seq`.
    pub fn form(&self, vehicle: &str, seq: u64) -> Form {
        let meta = serde_json::json!({ "vehicle": vehicle, "seq": seq, "camera": self.camera });
        self.parts.iter().fold(
            Form::new().text("meta", meta.to_string()),
            |form, (name, data)| {
                form.part(*name, Part::bytes(*data).file_name(format!("{name}.png")))
            },
        )
    }

    /// Posts this frame to `url` once (multipart in, CBOR out).
    pub async fn post(
        &self,
        http: &reqwest::Client,
        url: &str,
        vehicle: &str,
        seq: u64,
    ) -> reqwest::Result<reqwest::Response> {
        http.post(format!("{url}/v1/frames"))
            .header(ACCEPT, "application/cbor")
            .multipart(self.form(vehicle, seq))
            .send()
            .await
    }
}

/// Checks that a 200 body is the CBOR result of `vehicle`'s frame `seq`.
pub fn check_answer(body: &[u8], vehicle: &str, seq: u64) -> Result<FrameResult, String> {
    let result: FrameResult =
        ciborium::from_reader(body).map_err(|e| format!("undecodable 200 body: {e}"))?;
    if result.vehicle != vehicle || result.seq != seq {
        return Err(format!(
            "answer of {}#{} to {vehicle}#{seq}",
            result.vehicle, result.seq
        ));
    }
    Ok(result)
}

/// What a load run saw.
#[derive(Debug, Default)]
pub struct LoadReport {
    /// Clients.
    pub clients: usize,
    /// From the start until the last client's last answer.
    pub elapsed: Duration,
    /// Frames answered 200 with their own result.
    pub answered: u64,
    /// Round trip of each answered request (the attempt that got the 200), ms, sorted.
    pub latencies_ms: Vec<f64>,
    /// From a frame's first attempt to its answer, 503 waits included, ms, sorted.
    pub with_retries_ms: Vec<f64>,
    /// 503 answers (each followed by a wait of its `Retry-After`).
    pub overloaded: u64,
    /// 503s without a `Retry-After` header (an error of the server's contract).
    pub overloaded_without_retry_after: u64,
    /// Every other outcome: other statuses, transport errors, bad bodies.
    pub errors: u64,
    /// The first few of those errors, described.
    pub first_errors: Vec<String>,
}

impl LoadReport {
    /// Answered frames per second.
    pub fn throughput(&self) -> f64 {
        self.answered as f64 / self.elapsed.as_secs_f64()
    }

    fn merge(&mut self, other: LoadReport) {
        self.answered += other.answered;
        self.latencies_ms.extend(other.latencies_ms);
        self.with_retries_ms.extend(other.with_retries_ms);
        self.overloaded += other.overloaded;
        self.overloaded_without_retry_after += other.overloaded_without_retry_after;
        self.errors += other.errors;
        let room = 10usize.saturating_sub(self.first_errors.len());
        self.first_errors
            .extend(other.first_errors.into_iter().take(room));
    }
}

/// The `p` quantile (0..=1) of sorted `values`, nearest rank; NaN when empty.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// `clients` concurrent clients, each with its own connection and vehicle (`load00`,
/// ...), post `upload` to `url` in a loop for `duration`: a new frame once the previous
/// one is answered; on a 503 the client waits the `Retry-After` seconds and sends the
/// frame again. Requests still open at the end are waited for (`request_timeout` each).
pub async fn run_load(
    url: &str,
    clients: usize,
    duration: Duration,
    upload: &Upload,
    request_timeout: Duration,
) -> LoadReport {
    let started = Instant::now();
    let deadline = started + duration;
    let tasks: Vec<_> = (0..clients)
        .map(|i| {
            let (url, upload) = (url.to_owned(), upload.clone());
            tokio::spawn(async move {
                client_loop(
                    &url,
                    &format!("load{i:02}"),
                    &upload,
                    deadline,
                    request_timeout,
                )
                .await
            })
        })
        .collect();
    let mut report = LoadReport {
        clients,
        ..LoadReport::default()
    };
    for task in tasks {
        report.merge(task.await.expect("a load client"));
    }
    report.elapsed = started.elapsed();
    report.latencies_ms.sort_by(f64::total_cmp);
    report.with_retries_ms.sort_by(f64::total_cmp);
    report
}

async fn client_loop(
    url: &str,
    vehicle: &str,
    upload: &Upload,
    deadline: Instant,
    request_timeout: Duration,
) -> LoadReport {
    let http = reqwest::Client::builder()
        .timeout(request_timeout)
        .build()
        .expect("an HTTP client");
    let mut report = LoadReport::default();
    let error = |report: &mut LoadReport, what: String| {
        report.errors += 1;
        if report.first_errors.len() < 10 {
            report.first_errors.push(format!("{vehicle}: {what}"));
        }
    };
    let mut seq = 0;
    while Instant::now() < deadline {
        seq += 1;
        let first_attempt = Instant::now();
        loop {
            let sent = Instant::now();
            let response = match upload.post(&http, url, vehicle, seq).await {
                Ok(response) => response,
                Err(e) => {
                    error(&mut report, format!("#{seq}: transport: {e:?}"));
                    break;
                }
            };
            match response.status() {
                StatusCode::OK => {
                    match response.bytes().await {
                        Ok(body) => match check_answer(&body, vehicle, seq) {
                            Ok(_) => {
                                report.answered += 1;
                                report.latencies_ms.push(sent.elapsed().as_secs_f64() * 1e3);
                                report
                                    .with_retries_ms
                                    .push(first_attempt.elapsed().as_secs_f64() * 1e3);
                            }
                            Err(e) => error(&mut report, format!("#{seq}: {e}")),
                        },
                        Err(e) => error(&mut report, format!("#{seq}: body: {e:?}")),
                    }
                    break;
                }
                StatusCode::SERVICE_UNAVAILABLE => {
                    report.overloaded += 1;
                    let after = response
                        .headers()
                        .get(RETRY_AFTER)
                        .and_then(|v| v.to_str().ok())
                        .and_then(|v| v.trim().parse::<u64>().ok());
                    if after.is_none() {
                        report.overloaded_without_retry_after += 1;
                    }
                    let _ = response.bytes().await;
                    let wait = Duration::from_secs(after.unwrap_or(1));
                    if Instant::now() + wait >= deadline {
                        break;
                    }
                    tokio::time::sleep(wait).await;
                }
                status => {
                    let body = response.text().await.unwrap_or_default();
                    let body: String = body.chars().take(300).collect();
                    error(&mut report, format!("#{seq}: {status}: {body}"));
                    break;
                }
            }
        }
    }
    report
}

/// The value of the unlabelled series `name` (or of the first series whose text with
/// labels starts with `name`) in a Prometheus text; `None` if absent.
pub fn metric(text: &str, name: &str) -> Option<f64> {
    text.lines().filter(|l| !l.starts_with('#')).find_map(|l| {
        let (series, value) = l.rsplit_once(' ')?;
        (series == name).then(|| value.parse().ok())?
    })
}

/// `GET url/metrics`, as text.
pub async fn metrics(http: &reqwest::Client, url: &str) -> reqwest::Result<String> {
    http.get(format!("{url}/metrics"))
        .send()
        .await?
        .error_for_status()?
        .text()
        .await
}
