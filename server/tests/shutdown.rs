//! `farsight-server serve` stopped by SIGTERM: for `shutdown_drain_ms` it still accepts
//! connections and `/readyz` answers 503 (a load balancer's cue) while `/healthz` answers
//! 200; then it shuts down and exits 0.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The status code of `GET path` on a fresh connection.
fn get(addr: &str, path: &str) -> u16 {
    let mut stream = TcpStream::connect(addr).expect("the server accepts connections");
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut answer = String::new();
    let _ = stream.read_to_string(&mut answer);
    answer
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0)
}

#[test]
fn sigterm_drains_with_readyz_503_then_exits_0() {
    let drain = Duration::from_millis(1500);
    let mut child = Command::new(env!("CARGO_BIN_EXE_farsight-server"))
        .args([
            "serve",
            "--http-addr",
            "127.0.0.1:0",
            "--zenoh-enabled",
            "false",
        ])
        .args(["--workers", "1", "--shutdown-drain-ms"])
        .arg(drain.as_millis().to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the server starts");
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let addr = loop {
        let mut line = String::new();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "no listening line"
        );
        if let Some((_, addr)) = line.trim().split_once("listening on http://") {
            break addr.to_owned();
        }
    };
    std::thread::spawn(move || std::io::copy(&mut stdout, &mut std::io::sink()));
    assert_eq!(get(&addr, "/readyz"), 200, "ready before the signal");
    // SAFETY: `kill` with a child's pid and a signal number has no memory effects.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let signalled = Instant::now();
    // The signal is handled asynchronously: ready turns to draining within a moment.
    let mut readyz = get(&addr, "/readyz");
    while readyz == 200 && signalled.elapsed() < drain / 2 {
        std::thread::sleep(Duration::from_millis(20));
        readyz = get(&addr, "/readyz");
    }
    assert_eq!(readyz, 503, "draining: not ready");
    assert_eq!(get(&addr, "/healthz"), 200, "draining: alive and serving");
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            signalled.elapsed() < Duration::from_secs(60),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
    assert!(
        signalled.elapsed() >= drain,
        "exited before the drain was over"
    );
}
