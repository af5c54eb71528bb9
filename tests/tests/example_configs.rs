//! Every example configuration of the repository, loaded with the code the server runs:
//! `docs/farsight.toml` through [`ConfigLayer::from_file`] and [`ConfigLayer::resolve`]
//! (what `serve --config` does), each zenoh config of `docker/zenoh/` through
//! [`build_config`] (what `--zenoh-config` does), the compose file's server command
//! through the server's own flags, and the access-control example as a running router
//! whose every rule is exercised.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::Parser;
use farsight_proto::Params;
use farsight_server::service::ConfigLayer;
use farsight_server::service::settings::{SETTINGS, SettingArgs};
use farsight_tests::{free_port, within};
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};

/// A file of the repository.
fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// A scratch file holding `text`, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str, text: &str) -> Self {
        let path = std::env::temp_dir().join(format!(
            "farsight-example-configs-{}-{name}",
            std::process::id()
        ));
        std::fs::write(&path, text).unwrap();
        Scratch(path)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The key a line of a TOML file sets (`key = ...`) or shows commented out
/// (`# key = ...`), with whether it is commented out.
fn key_of(line: &str) -> Option<(&str, bool)> {
    let (commented, rest) = match line.strip_prefix("# ") {
        Some(rest) => (true, rest),
        None => (false, line),
    };
    let (key, _) = rest.split_once(" = ")?;
    let plain = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    plain.then_some((key, commented))
}

/// `docs/farsight.toml`'s lines, split at its `[params]` table.
fn example_toml() -> (String, Vec<String>, Vec<String>) {
    let text = std::fs::read_to_string(repo("docs/farsight.toml")).unwrap();
    let lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let at = lines
        .iter()
        .position(|l| l == "[params]")
        .expect("docs/farsight.toml has a [params] table");
    (text, lines[..at].to_vec(), lines[at + 1..].to_vec())
}

/// The keys a part of the example sets or shows, each checked to follow a comment line.
fn documented_keys(part: &[String]) -> BTreeSet<String> {
    let mut keys = BTreeSet::new();
    for (i, line) in part.iter().enumerate() {
        if let Some((key, _)) = key_of(line) {
            let comment = i
                .checked_sub(1)
                .map(|j| &part[j])
                .is_some_and(|above| above.starts_with('#') && key_of(above).is_none());
            assert!(
                comment,
                "docs/farsight.toml: `{key}` has no comment line above it"
            );
            keys.insert(key.to_owned());
        }
    }
    keys
}

#[test]
fn the_example_toml_resolves_to_the_defaults() {
    let example = ConfigLayer::from_file(&repo("docs/farsight.toml"))
        .expect("docs/farsight.toml parses as the server's config file");
    // `--print-config` of a server without ROS 2 leaves the ROS 2 settings out: compare
    // with the node off (as the example has it) and on.
    for ros2 in [None, Some(true)] {
        let resolve = |mut layer: ConfigLayer| {
            if ros2.is_some() {
                layer.ros2_enabled = ros2;
            }
            layer
                .resolve()
                .expect("the configuration resolves")
                .to_toml()
                .unwrap()
        };
        assert_eq!(
            resolve(example.clone()),
            resolve(ConfigLayer::default()),
            "docs/farsight.toml sets a value other than its default (ROS 2 {ros2:?})"
        );
    }
}

/// Each value the example sets is the one the settings table documents as the default
/// (the table's first word; an empty list is its "none").
#[test]
fn the_example_toml_values_are_the_documented_defaults() {
    let (_, settings, _) = example_toml();
    for line in &settings {
        let Some((key, false)) = key_of(line) else {
            continue;
        };
        let setting = SETTINGS.iter().find(|s| s.name == key).expect(key);
        let value = line.split_once(" = ").unwrap().1;
        let value = value.trim_matches(['[', ']']).trim_matches('"');
        let value = if value.is_empty() { "none" } else { value };
        let documented = setting.default.split_whitespace().next().unwrap();
        assert_eq!(value, documented, "docs/farsight.toml: `{key}`");
    }
}

#[test]
fn the_example_toml_lists_every_setting_and_parameter() {
    let (_, settings, params) = example_toml();
    let listed = documented_keys(&settings);
    let expected: BTreeSet<String> = SETTINGS.iter().map(|s| s.name.to_owned()).collect();
    assert_eq!(
        listed,
        expected,
        "docs/farsight.toml's settings are not the server's (missing: {:?}, unknown: {:?})",
        expected.difference(&listed).collect::<Vec<_>>(),
        listed.difference(&expected).collect::<Vec<_>>()
    );
    let listed = documented_keys(&params);
    let expected: BTreeSet<String> = Params::NAMES.iter().map(|n| (*n).to_owned()).collect();
    assert_eq!(
        listed,
        expected,
        "docs/farsight.toml's [params] are not the parameters (missing: {:?}, unknown: {:?})",
        expected.difference(&listed).collect::<Vec<_>>(),
        listed.difference(&expected).collect::<Vec<_>>()
    );
}

/// A commented-out line shows a value a user may set: each one, uncommented alone, is a
/// file the server reads.
#[test]
fn each_commented_out_example_line_parses() {
    let (_, settings, params) = example_toml();
    let mut tried = 0;
    for (table, part) in [("", &settings), ("[params]\n", &params)] {
        for line in part.iter() {
            let Some((key, true)) = key_of(line) else {
                continue;
            };
            let text = format!("{table}{}\n", &line[2..]);
            let file = Scratch::new(&format!("{key}.toml"), &text);
            if let Err(e) = ConfigLayer::from_file(&file.0) {
                panic!("docs/farsight.toml's `{}` does not parse: {e}", &line[2..]);
            }
            tried += 1;
        }
    }
    assert!(tried > 0, "no commented-out setting in docs/farsight.toml");
}

/// The flags of `farsight-server serve`, as the server parses them.
#[derive(Parser)]
struct Serve {
    #[command(flatten)]
    settings: SettingArgs,
}

#[test]
fn the_compose_servers_wait_for_the_router_and_retry() {
    let compose = std::fs::read_to_string(repo("docker/compose.yaml")).unwrap();
    let line = compose
        .lines()
        .filter_map(|l| l.trim().strip_prefix("command: "))
        .find(|l| l.starts_with("[\"serve\""))
        .expect("the server command in docker/compose.yaml");
    let mut argv: Vec<String> = serde_json::from_str(line).unwrap();
    assert_eq!(argv[0], "serve");
    // The compose secrets, where the server would read them.
    let tokens = Scratch::new("api_tokens", "token\n");
    let client = Scratch::new(
        "zenoh_client.json5",
        r#"{ transport: { auth: { usrpwd: { user: "farsight", password: "0a1b" } } } }"#,
    );
    for (flag, file) in [("--api-token-file", &tokens), ("--zenoh-config", &client)] {
        let at = argv.iter().position(|a| a == flag).expect(flag) + 1;
        argv[at] = file.0.display().to_string();
    }
    argv[0] = "farsight-server".into();
    let layer = Serve::try_parse_from(&argv)
        .expect("the server's flags accept the compose command")
        .settings
        .0;
    let config = layer.resolve().expect("the compose command resolves");
    let zenoh = build_config(config.zenoh.as_ref().unwrap(), ZenohMode::Peer, &[]).unwrap();
    let json = |key: &str| zenoh.get_json(key).unwrap();
    assert_eq!(json("mode"), "\"client\"");
    assert_eq!(json("connect/endpoints"), "[\"tcp/zenohd:7447\"]");
    // Client mode gives up at once by default (timeout 0, exit on failure).
    assert_eq!(json("connect/timeout_ms"), "-1");
    assert_eq!(json("connect/exit_on_failure"), "false");
    let retry: serde_json::Value = serde_json::from_str(&json("connect/retry")).unwrap();
    assert_eq!(retry["period_init_ms"], 1000);
    assert_eq!(retry["period_max_ms"], 4000);
    assert_eq!(json("scouting/multicast/enabled"), "false");
    assert_eq!(json("scouting/gossip/enabled"), "false");
    assert_eq!(json("transport/auth/usrpwd/user"), "\"farsight\"");
}

#[test]
fn every_docker_zenoh_config_loads_with_scouting_off() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo("docker/zenoh"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json5"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    for path in files {
        // The file alone, as zenohd reads it: it turns both scouting mechanisms off itself.
        let raw =
            zenoh::Config::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        for key in ["scouting/multicast/enabled", "scouting/gossip/enabled"] {
            assert_eq!(
                raw.get_json(key).unwrap(),
                "false",
                "{key} of {}",
                path.display()
            );
        }
        // As the server reads it (`--zenoh-config`).
        let args = ZenohArgs {
            config_file: Some(path.clone()),
            ..ZenohArgs::default()
        };
        build_config(&args, ZenohMode::Peer, &[])
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}

/// A session of `user` (password `secret`) in client mode, through `router`.
async fn login(router: &str, user: &str) -> zenoh::Session {
    let args = ZenohArgs {
        mode: Some(ZenohMode::Client),
        connect: vec![router.to_owned()],
        overrides: vec![
            format!("transport/auth/usrpwd/user=\"{user}\""),
            "transport/auth/usrpwd/password=\"secret\"".to_owned(),
        ],
        ..ZenohArgs::default()
    };
    let config = build_config(&args, ZenohMode::Client, &[]).unwrap();
    within("login", zenoh::open(config))
        .await
        .unwrap_or_else(|e| panic!("{user} logs in: {e}"))
}

/// The access-control example as a router (its listener moved to loopback, its
/// dictionary to a scratch file): vehicles send frames and queries and read results,
/// planners read results, servers serve and see each other's liveliness tokens, and a
/// vehicle cannot publish a result.
#[tokio::test(flavor = "multi_thread")]
async fn the_access_control_example_admits_each_role_and_nothing_more() {
    let users = Scratch::new(
        "credentials.txt",
        "farsight-server:secret\nugv1:secret\nplanner:secret\n",
    );
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router_args = ZenohArgs {
        config_file: Some(repo("docker/zenoh/access-control.json5")),
        listen: vec![endpoint.clone()],
        overrides: vec![format!(
            "transport/auth/usrpwd/dictionary_file={}",
            serde_json::to_string(&users.0).unwrap()
        )],
        ..ZenohArgs::default()
    };
    let router_config = build_config(&router_args, ZenohMode::Peer, &[]).unwrap();
    assert_eq!(router_config.get_json("mode").unwrap(), "\"router\"");
    let _router = within("router open", zenoh::open(router_config))
        .await
        .expect("the access-control router starts");

    let server = login(&endpoint, "farsight-server").await;
    let other_server = login(&endpoint, "farsight-server").await;
    let vehicle = login(&endpoint, "ugv1").await;
    let planner = login(&endpoint, "planner").await;
    let short = Duration::from_secs(1);

    // Each step below repeats its send until its effect is seen (a declaration takes a
    // moment to reach the router), within the test deadline.

    // Frames in; a result published by a vehicle is refused at the router. Both go over
    // the vehicle's one link in order, so the refused one, were it let through, would
    // arrive before the frame.
    let frames = server.declare_subscriber("farsight/*/frame").await.unwrap();
    let results = server
        .declare_subscriber("farsight/*/traversability")
        .await
        .unwrap();
    within("a vehicle's frame reaches the server", async {
        loop {
            vehicle
                .put("farsight/ugv1/traversability", "forged")
                .await
                .unwrap();
            vehicle.put("farsight/ugv1/frame", "frame").await.unwrap();
            if tokio::time::timeout(short, frames.recv_async())
                .await
                .is_ok()
            {
                break;
            }
        }
    })
    .await;
    assert!(
        results.try_recv().unwrap().is_none(),
        "a vehicle's forged result got through"
    );

    // Queries and their replies.
    let queryable = server
        .declare_queryable("farsight/*/process")
        .await
        .unwrap();
    let replier = tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let key = query.key_expr().clone();
            query.reply(key, "result").await.unwrap();
        }
    });
    within("a vehicle's query is answered", async {
        loop {
            let replies = vehicle.get("farsight/ugv1/process").await.unwrap();
            if let Ok(Ok(reply)) = tokio::time::timeout(short, replies.recv_async()).await
                && reply.result().is_ok()
            {
                break;
            }
            // No queryable seen yet: the query ended at once.
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    replier.abort();

    // Cost grids and results out, to a planner and to the vehicle.
    let grids = planner
        .declare_subscriber("farsight/ugv1/costmap")
        .await
        .unwrap();
    let own_results = vehicle
        .declare_subscriber("farsight/ugv1/traversability")
        .await
        .unwrap();
    within("the server's cost grid reaches the planner", async {
        loop {
            server.put("farsight/ugv1/costmap", "grid").await.unwrap();
            if tokio::time::timeout(short, grids.recv_async())
                .await
                .is_ok()
            {
                break;
            }
        }
    })
    .await;
    within("the server's result reaches the vehicle", async {
        loop {
            server
                .put("farsight/ugv1/traversability", "result")
                .await
                .unwrap();
            if tokio::time::timeout(short, own_results.recv_async())
                .await
                .is_ok()
            {
                break;
            }
        }
    })
    .await;

    // The fleet's liveliness tokens: declared by one server, watched and queried by
    // another (`farsight/**` would not cover them: `@servers` is a verbatim chunk).
    let token_key = farsight_proto::keys::server_token_key("a1", 2, None);
    let _token = server.liveliness().declare_token(&token_key).await.unwrap();
    let watched = other_server
        .liveliness()
        .declare_subscriber(farsight_proto::keys::SERVERS_KEYS)
        .history(true)
        .await
        .unwrap();
    let seen = within("the token is watched", watched.recv_async())
        .await
        .unwrap();
    assert_eq!(seen.key_expr().as_str(), token_key);
    within("the token is found by a liveliness query", async {
        loop {
            let replies = other_server
                .liveliness()
                .get(farsight_proto::keys::SERVERS_KEYS)
                .await
                .unwrap();
            if let Ok(Ok(reply)) = tokio::time::timeout(short, replies.recv_async()).await
                && reply
                    .result()
                    .is_ok_and(|s| s.key_expr().as_str() == token_key)
            {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
}
