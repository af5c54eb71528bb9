//! `farsight-server serve --print-config` on bad settings, run as the binary: each is
//! refused at start-up with exit status 1 (never 0, never a panic's 101), naming the
//! setting and where its value came from (flag, environment variable, or file and key).
//! Nothing here binds a port: `--print-config` exits after resolving.

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt as _;
use std::process::{Command, Output};

fn serve(args: &[&OsStr], env: &[(&str, &OsStr)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_farsight-server"));
    command.arg("--print-config").args(args);
    // The caller's own FARSIGHT_* variables would change what is resolved.
    for (key, _) in std::env::vars_os() {
        if key.to_string_lossy().starts_with("FARSIGHT_") {
            command.env_remove(key);
        }
    }
    command.envs(env.iter().copied());
    command.output().expect("the binary runs")
}

fn os(s: &str) -> &OsStr {
    OsStr::new(s)
}

/// Checks that `output` is a refusal (status 1) whose message holds every one of `named`.
fn check_refused(output: &Output, named: &[&str]) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(output.stdout.is_empty(), "nothing printed: {stderr}");
    for name in named {
        assert!(stderr.contains(name), "`{name}` not in: {stderr}");
    }
}

#[test]
fn out_of_range_settings_are_refused_naming_their_origin() {
    let workers = ["--workers", "flag --workers", "1..=256"];
    check_refused(&serve(&[os("--workers"), os("20000")], &[]), &workers);
    check_refused(
        &serve(&[os("--workers"), os("18446744073709551615")], &[]),
        &workers,
    );
    let wraps = serve(&[os("--workers"), os("4611686018427387904")], &[]);
    check_refused(&wraps, &workers);
    assert!(!String::from_utf8_lossy(&wraps.stderr).contains("queue_capacity"));
    check_refused(
        &serve(&[], &[("FARSIGHT_MAX_BODY_BYTES", os("0"))]),
        &[
            "max_body_bytes",
            "environment variable FARSIGHT_MAX_BODY_BYTES",
        ],
    );
    check_refused(
        &serve(&[os("--request-timeout-ms"), os("0")], &[]),
        &[
            "request_timeout_ms",
            "flag --request-timeout-ms",
            "100..=600000",
        ],
    );
    let file = std::env::temp_dir().join(format!("farsight-cli-{}.toml", std::process::id()));
    std::fs::write(&file, "max_body_bytes = 1000000000000000000\n").unwrap();
    let output = serve(&[os("--config"), file.as_os_str()], &[]);
    std::fs::remove_file(&file).unwrap();
    check_refused(
        &output,
        &[
            "max_body_bytes",
            &format!("key `max_body_bytes` of {}", file.display()),
        ],
    );
}

#[test]
fn a_path_that_is_not_utf8_is_refused_by_print_config_without_a_panic() {
    let record = OsStr::from_bytes(b"rec-\xff.mcap");
    check_refused(&serve(&[os("--record"), record], &[]), &["record", "UTF-8"]);
    check_refused(&serve(&[], &[("FARSIGHT_RECORD", record)]), &["record"]);
}

#[test]
fn the_defaults_print_and_the_settings_table_is_readmes() {
    let output = serve(&[], &[]);
    assert!(output.status.success(), "{output:?}");
    let printed = String::from_utf8(output.stdout).unwrap();
    for line in [
        "http_addr = \"127.0.0.1:8080\"\n",
        "max_body_bytes = 33554432\n",
        "request_timeout_ms = 30000\n",
        "zenoh_listen = [\"tcp/127.0.0.1:7447\"]\n",
    ] {
        assert!(printed.contains(line), "{line} in\n{printed}");
    }
    let table = Command::new(env!("CARGO_BIN_EXE_farsight-server"))
        .arg("--print-settings-table")
        .output()
        .unwrap();
    assert!(table.status.success());
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/SETTINGS.md"))
        .unwrap();
    assert!(doc.contains(&*String::from_utf8_lossy(&table.stdout)));
}
