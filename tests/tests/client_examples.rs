//! The client's front page, run: every example of `client/examples/` (the files
//! `client/README.md` shows) and the Python example's pytest suite (`client/python/`),
//! each against one real server on loopback — HTTP on a free port, a Zenoh peer on
//! 127.0.0.1 with scouting off, and its ROS 2 node on.
//!
//! The example binaries are the ones `cargo test --workspace` builds beside this test
//! (`<target>/debug/examples/`); run alone, build them first with
//! `cargo build -p farsight-client --examples`. The Python suite needs `python3` with
//! `requests`, `cbor2`, `eclipse-zenoh` and `pytest` (`client/python/requirements.txt`,
//! which `.ci/run` installs): without them it is skipped with the reason printed, unless
//! `CI` is set, where it fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use farsight_core::pipeline::FrameLimits;
use farsight_server::service::config::Ros2Config;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;

/// The longest one example or the Python suite may run (a busy machine included).
const RUN_LIMIT: Duration = Duration::from_secs(300);

/// The repository's root.
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the repository")
        .to_path_buf()
}

/// A server with HTTP, a Zenoh peer and its ROS 2 node (domain 0, root namespace) on
/// loopback.
async fn server() -> TestServer {
    let (mut config, endpoint) = with_zenoh_listener(test_config(2));
    config.ros2 = Some(Ros2Config {
        names: farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap(),
        stamp_tolerance: Duration::ZERO,
        tf_topic: "/tf".into(),
        trinary_costmap: false,
    });
    start_with(
        config,
        pipeline_factory(FrameLimits::default()),
        Some(endpoint),
    )
    .await
}

/// Runs `command` to its end (killed past [`RUN_LIMIT`]), off the runtime's threads.
async fn run(what: &str, mut command: Command) -> Output {
    command.stdout(Stdio::piped()).stderr(Stdio::piped());
    let what = what.to_owned();
    tokio::task::spawn_blocking(move || {
        let mut child = command
            .spawn()
            .unwrap_or_else(|e| panic!("{what} does not start: {e}"));
        let started = Instant::now();
        while child.try_wait().expect("the child's status").is_none() {
            if started.elapsed() > RUN_LIMIT {
                let _ = child.kill();
                let output = child.wait_with_output().expect("the killed child's output");
                panic!(
                    "{what} ran over {RUN_LIMIT:?}; it wrote:\n{}{}",
                    String::from_utf8_lossy(&output.stdout),
                    String::from_utf8_lossy(&output.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        child.wait_with_output().expect("the child's output")
    })
    .await
    .expect("the runner does not panic")
}

/// The built example `name`, next to this test binary (`<target>/debug/deps/`).
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("the test binary sits in <target>/<profile>/deps")
        .join("examples");
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.is_file(),
        "{} is not built: `cargo test --workspace` builds the examples; alone, run \
         `cargo build -p farsight-client --examples` first",
        path.display()
    );
    path
}

/// Runs example `name` with `args`; its stdout when it exits 0, else a panic with what
/// it wrote.
async fn run_example(name: &str, args: &[&str]) -> String {
    let mut command = Command::new(example(name));
    command.args(args);
    let output = run(name, command).await;
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    );
    assert!(
        output.status.success(),
        "{name} {args:?} failed ({}):\n{stdout}{stderr}",
        output.status
    );
    println!("{name}:\n{stdout}");
    stdout
}

#[tokio::test(flavor = "multi_thread")]
async fn every_example_runs_against_a_real_server() {
    let server = server().await;
    let url = server.url();
    let endpoint = server.zenoh_endpoint.clone().unwrap();

    let out = run_example("http_frame", &[&url]).await;
    assert!(out.starts_with("example seq 1: "), "{out}");
    assert!(
        out.contains("384x288") && out.contains("support vectors"),
        "{out}"
    );

    let kitti = repo().join("tests/fixtures/stereo/kitti2015");
    let image = kitti.join("image_2/000000_10.png").display().to_string();
    let disparity = kitti.join("disp_occ_0/000000_10.png").display().to_string();
    let picture = Path::new(env!("CARGO_TARGET_TMPDIR")).join("example-cost-grid.png");
    let _ = std::fs::remove_file(&picture);
    let picture_arg = picture.display().to_string();
    let out = run_example(
        "cost_grid",
        &[&url, &image, &disparity, "721.5377", "0.5327", &picture_arg],
    )
    .await;
    assert!(out.starts_with("cost grid: "), "{out}");
    assert!(out.contains("in example/ground"), "{out}");
    assert!(
        out.contains("5 m ahead: ") && out.contains("20 m ahead: "),
        "{out}"
    );
    let png = std::fs::read(&picture).expect("cost_grid wrote its picture");
    assert!(png.starts_with(b"\x89PNG"));

    let out = run_example("zenoh_planner", &[&endpoint, "planner-1"]).await;
    assert!(out.contains("query: planner-1 seq 1 "), "{out}");
    assert!(out.contains("published: planner-1 seq 2 "), "{out}");
    assert!(
        out.contains("cost grid on farsight/planner-1/costmap: ")
            && out.contains("in planner-1/ground"),
        "{out}"
    );

    let out = run_example("ros2_follow", &[&endpoint, "ugv-ros"]).await;
    assert!(out.contains("robot: ugv-ros answered "), "{out}");
    assert!(out.contains("stats on 0/ugv-ros/farsight/stats/"), "{out}");
    assert!(
        out.contains("costmap on 0/ugv-ros/farsight/costmap/"),
        "{out}"
    );

    // An error is an exit status and a message, not a hang or a panic.
    let mut command = Command::new(example("http_frame"));
    command.arg(format!("http://127.0.0.1:{}", free_port()));
    let output = run("http_frame without a server", command).await;
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("HTTP transport"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    server.shutdown().await;
}

/// Why the Python suite cannot run here, if it cannot.
fn python_missing() -> Option<String> {
    let probe = Command::new("python3")
        .args(["-c", "import requests, cbor2, zenoh, pytest"])
        .output();
    match probe {
        Err(e) => Some(format!("python3 does not run: {e}")),
        Ok(output) if !output.status.success() => Some(format!(
            "python3 lacks a package of client/python/requirements.txt: {}",
            // The traceback's last line: `ModuleNotFoundError: No module named ...`.
            String::from_utf8_lossy(&output.stderr)
                .trim()
                .lines()
                .last()
                .unwrap_or_default()
        )),
        Ok(_) => None,
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_python_example_passes_its_tests_against_a_real_server() {
    if let Some(reason) = python_missing() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the Python example: {reason}"
        );
        println!("skipped: {reason} (pip install -r client/python/requirements.txt)");
        return;
    }
    let server = server().await;
    let mut command = Command::new("python3");
    command
        .args([
            "-m",
            "pytest",
            "client/python",
            "-q",
            "-p",
            "no:cacheprovider",
        ])
        .current_dir(repo())
        .env("FARSIGHT_URL", server.url())
        .env("FARSIGHT_ZENOH", server.zenoh_endpoint.clone().unwrap())
        .env("PYTHONDONTWRITEBYTECODE", "1");
    let started = Instant::now();
    let output = run("pytest client/python", command).await;
    let stdout = String::from_utf8_lossy(&output.stdout);
    println!(
        "pytest in {:.1} s:\n{stdout}{}",
        started.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(output.status.success(), "pytest failed ({})", output.status);
    assert!(
        stdout.contains("5 passed"),
        "every Python test ran: {stdout}"
    );
    assert!(!stdout.contains("skipped"), "{stdout}");
    server.shutdown().await;
}
