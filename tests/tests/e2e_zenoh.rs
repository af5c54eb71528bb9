//! The real server in-process, driven over Zenoh on loopback (scouting off).

use std::time::Duration;

use farsight_client::zenoh::ZenohError;
use farsight_core::pipeline::FrameLimits;
use farsight_proto::ErrorBody;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};

const W: usize = 320;
const H: usize = 240;

/// Waits until a subscriber declared by `client` is known to the server's side, by
/// publishing probe frames until one result arrives (pub/sub has no delivery guarantee
/// before the routes are set up).
async fn first_result(
    client: &farsight_client::zenoh::ZenohClient,
    results: &farsight_client::zenoh::ResultSubscriber,
    frame: &farsight_proto::Frame,
) -> farsight_proto::FrameResult {
    within("first published result", async {
        loop {
            client.publish(frame).await.unwrap();
            if let Ok(Ok(result)) =
                tokio::time::timeout(Duration::from_secs(3), results.recv()).await
            {
                return result;
            }
        }
    })
    .await
}

#[tokio::test(flavor = "multi_thread")]
async fn pubsub_and_query_give_the_in_process_result() {
    let server = start(2).await;
    let endpoint = server.zenoh_endpoint.clone().unwrap();
    let client = zenoh_client(&endpoint, Duration::from_secs(20)).await;
    let frame = png_frame("ugv1", 9, W, H);
    let expected = in_process(&frame);

    let replied = within("query", client.process(&frame)).await.unwrap();
    assert_eq!(untimed(replied), expected, "request/reply");

    let results = client.subscribe("ugv1").await.unwrap();
    let grids = within(
        "costmap subscriber",
        client.session().declare_subscriber("farsight/ugv1/costmap"),
    )
    .await
    .unwrap();
    let published = first_result(&client, &results, &frame).await;
    assert_eq!(untimed(published), expected, "pub/sub");
    // Each published result's grid goes out beside it, as CBOR `Costmap`.
    let sample = within("a published cost grid", grids.recv_async())
        .await
        .unwrap();
    let grid: farsight_proto::Costmap =
        ciborium::from_reader(sample.payload().to_bytes().as_ref()).unwrap();
    assert_eq!(Some(grid), expected.costmap, "cost grid");

    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn query_errors_come_back_as_error_replies() {
    let (mut config, endpoint) = with_zenoh_listener(test_config(1));
    config.max_pixels = 100;
    config.max_body_bytes = 8192;
    let server = start_with(
        config,
        pipeline_factory(FrameLimits::default()),
        Some(endpoint.clone()),
    )
    .await;
    let client = zenoh_client(&endpoint, Duration::from_secs(20)).await;

    let mut wrong_vehicle = raw_frame("ugv2", 1, 4, 4);
    wrong_vehicle.vehicle = "someone-else".into();
    let cases: [(&str, &str, Vec<u8>, &str); 5] = [
        (
            "wildcard vehicle",
            "farsight/*/process",
            cbor(&raw_frame("*", 1, 4, 4)),
            "unprocessable",
        ),
        (
            "payload over max_body_bytes",
            "farsight/ugv1/process",
            vec![0; 10_000],
            "payload_too_large",
        ),
        (
            "garbage",
            "farsight/ugv1/process",
            b"\xff\xfe".to_vec(),
            "undecodable",
        ),
        (
            "vehicle mismatch",
            "farsight/ugv2/process",
            cbor(&wrong_vehicle),
            "unprocessable",
        ),
        (
            "over the pixel limit",
            "farsight/ugv1/process",
            cbor(&raw_frame("ugv1", 1, 20, 20)),
            "payload_too_large",
        ),
    ];
    for (name, key, payload, code) in cases {
        let replies = within(
            name,
            client
                .session()
                .get(key)
                .payload(payload)
                .timeout(Duration::from_secs(20)),
        )
        .await
        .unwrap();
        let reply = within(name, replies.recv_async()).await.unwrap();
        let error = reply.into_result().expect_err(name);
        let body: ErrorBody = ciborium::from_reader(error.payload().to_bytes().as_ref()).unwrap();
        assert_eq!(body.error.code, code, "{name}: {}", body.error.message);
    }
    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn pubsub_latest_frame_wins_and_results_count_the_skipped() {
    let (config, endpoint) = with_zenoh_listener(test_config(1));
    let server = start_with(
        config,
        fake_processor(Duration::from_millis(400)),
        Some(endpoint.clone()),
    )
    .await;
    let client = zenoh_client(&endpoint, Duration::from_secs(10)).await;
    let results = client.subscribe("ugv1").await.unwrap();
    first_result(&client, &results, &raw_frame("ugv1", 0, 4, 4)).await;
    // Drain answers to the probes, then flood: frame 1 is taken at once, 2..=5 queue up
    // and all but the last are superseded.
    let state = std::sync::Arc::clone(server.service.state());
    within("idle", async {
        while state.pool.in_flight() + state.pool.queue_depth() > 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await;
    while tokio::time::timeout(Duration::from_millis(200), results.recv())
        .await
        .is_ok()
    {}
    for seq in 1..=5 {
        client.publish(&raw_frame("ugv1", seq, 4, 4)).await.unwrap();
    }
    let mut got = Vec::new();
    while got
        .last()
        .is_none_or(|r: &farsight_proto::FrameResult| r.seq != 5)
    {
        got.push(within("flooded results", results.recv()).await.unwrap());
    }
    let processed = got.len() as u32;
    let skipped: u32 = got.iter().map(|r| r.skipped_frames).sum();
    assert_eq!(processed + skipped, 5, "{got:?}");
    assert!(skipped >= 1, "frames must have been superseded: {got:?}");
    let metrics = state.metrics.render(0, 0, 1);
    assert!(
        metrics.contains(&format!(
            "farsight_dropped_frames_total{{reason=\"superseded\"}} {skipped}"
        )),
        "{metrics}"
    );
    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn queries_beyond_the_queue_are_refused_not_lost() {
    let (mut config, endpoint) = with_zenoh_listener(test_config(1));
    config.queue_capacity = 1;
    let server = start_with(
        config,
        fake_processor(Duration::from_millis(300)),
        Some(endpoint.clone()),
    )
    .await;
    let client = zenoh_client(&endpoint, Duration::from_secs(20))
        .await
        .with_retries(0);
    let handles: Vec<_> = (0..5)
        .map(|seq| {
            let client = client.clone();
            tokio::spawn(async move { client.process(&raw_frame("ugv1", seq, 4, 4)).await })
        })
        .collect();
    let mut ok = 0;
    let mut refused = 0;
    for handle in handles {
        match within("query", handle).await.unwrap() {
            Ok(_) => ok += 1,
            Err(ZenohError::Overloaded { .. }) => refused += 1,
            Err(e) => panic!("unexpected {e}"),
        }
    }
    assert!(
        ok >= 1 && refused >= 1 && ok + refused == 5,
        "{ok} ok, {refused} refused"
    );
    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn server_and_client_meet_through_a_router() {
    let router_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = zenoh_router(&router_endpoint).await;
    let mut config = test_config(1);
    config.zenoh = Some(ZenohArgs {
        mode: Some(ZenohMode::Client),
        connect: vec![router_endpoint.clone()],
        ..ZenohArgs::default()
    });
    let server = start_with(config, fake_processor(Duration::ZERO), None).await;
    let client = zenoh_client(&router_endpoint, Duration::from_secs(10)).await;
    let result = within("query through the router", async {
        loop {
            // The queryable's declaration reaches the router asynchronously.
            match client.process(&raw_frame("ugv1", 4, 4, 4)).await {
                Ok(result) => return result,
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        }
    })
    .await;
    assert_eq!(result.seq, 4);
    let results = client.subscribe("ugv1").await.unwrap();
    let published = first_result(&client, &results, &raw_frame("ugv1", 8, 4, 4)).await;
    assert_eq!(published.vehicle, "ugv1");
    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
    within("router close", router.close()).await.unwrap();
}

/// A Zenoh client of `endpoint` presenting `credentials` (user, password), if any.
async fn client_as(
    endpoint: &str,
    credentials: Option<(&str, &str)>,
) -> Result<farsight_client::zenoh::ZenohClient, ZenohError> {
    let overrides = credentials.map_or(Vec::new(), |(user, password)| {
        vec![
            format!("transport/auth/usrpwd/user=\"{user}\""),
            format!("transport/auth/usrpwd/password=\"{password}\""),
        ]
    });
    let args = ZenohArgs {
        connect: vec![endpoint.to_owned()],
        overrides,
        ..ZenohArgs::default()
    };
    let client = open_zenoh_client(&args).await?;
    Ok(client.with_timeout(Duration::from_secs(3)).with_retries(0))
}

#[tokio::test(flavor = "multi_thread")]
async fn a_user_dictionary_admits_known_users_only() {
    let dictionary = std::env::temp_dir().join(format!("farsight-users-{}", free_port()));
    std::fs::write(&dictionary, "ugv1:s3cret\n").unwrap();
    let (mut config, endpoint) = with_zenoh_listener(test_config(1));
    config.zenoh.as_mut().unwrap().overrides.push(format!(
        "transport/auth/usrpwd/dictionary_file=\"{}\"",
        dictionary.display()
    ));
    let server = start_with(
        config,
        fake_processor(Duration::ZERO),
        Some(endpoint.clone()),
    )
    .await;
    std::fs::remove_file(&dictionary).unwrap();

    let known = client_as(&endpoint, Some(("ugv1", "s3cret")))
        .await
        .unwrap();
    let result = within(
        "query as a known user",
        known.process(&raw_frame("ugv1", 5, 4, 4)),
    )
    .await
    .unwrap();
    assert_eq!(result.seq, 5);
    within("client close", known.close()).await.unwrap();

    for credentials in [Some(("ugv1", "wrong")), Some(("intruder", "s3cret")), None] {
        // Refused at connection (the open fails) or, at the latest, unanswered.
        if let Ok(stranger) = client_as(&endpoint, credentials).await {
            let answer = within(
                "query as a stranger",
                stranger.process(&raw_frame("ugv1", 6, 4, 4)),
            )
            .await;
            assert!(answer.is_err(), "{credentials:?} got an answer");
            within("client close", stranger.close()).await.unwrap();
        }
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_wildcard_vehicle_does_not_reach_other_vehicles_subscribers() {
    let server = start(1).await;
    let endpoint = server.zenoh_endpoint.clone().unwrap();
    let client = zenoh_client(&endpoint, Duration::from_secs(20)).await;
    let results = client.subscribe("victim").await.unwrap();
    // The subscription is known to the server once a frame of `victim` comes back.
    first_result(&client, &results, &raw_frame("victim", 1, 64, 48)).await;
    for key in [
        "farsight/*/frame",
        "farsight/**/frame",
        "farsight/ugv$*/frame",
    ] {
        let vehicle = key.split('/').nth(1).unwrap();
        within(
            key,
            client
                .session()
                .put(key, cbor(&raw_frame(vehicle, 2, 64, 48))),
        )
        .await
        .unwrap();
    }
    // Late answers to the probe (seq 1) may still come; anything else is a leak.
    let leaked = tokio::time::timeout(Duration::from_secs(3), async {
        loop {
            match results.recv().await {
                Ok(result) if result.seq == 1 && result.vehicle == "victim" => continue,
                other => return other,
            }
        }
    })
    .await;
    assert!(leaked.is_err(), "a result reached `victim`: {leaked:?}");
    let metrics = reqwest::get(format!("{}/metrics", server.url()))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let refused = metrics
        .lines()
        .find(|l| {
            l.starts_with(r#"farsight_errors_total{transport="zenoh_pubsub",code="unprocessable"}"#)
        })
        .and_then(|l| l.split(' ').nth(1))
        .and_then(|n| n.parse::<u64>().ok());
    assert!(refused >= Some(1), "{metrics}");
    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
}

/// Waits until the server sees `routers` Zenoh routers.
async fn routers_become(server: &TestServer, routers: u64, what: &str) {
    within(what, async {
        while server.service.state().metrics.zenoh_routers_seen() != routers {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
}

#[tokio::test(flavor = "multi_thread")]
async fn losing_and_regaining_the_router_shows_in_the_metrics() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = || {
        let args = ZenohArgs {
            listen: vec![endpoint.clone()],
            ..ZenohArgs::default()
        };
        let config = build_config(&args, ZenohMode::Router, &[]).unwrap();
        zenoh::open(config)
    };
    let first = within("router open", router()).await.unwrap();
    let mut config = test_config(1);
    config.zenoh = Some(ZenohArgs {
        connect: vec![endpoint.clone()],
        ..ZenohArgs::default()
    });
    let server = start_with(config, pipeline_factory(FrameLimits::default()), None).await;
    routers_become(&server, 1, "the router seen").await;
    within("router close", first.close()).await.unwrap();
    routers_become(&server, 0, "the router's loss seen").await;
    let text = server.service.state().metrics.render(0, 0, 1);
    assert!(text.contains("farsight_zenoh_routers 0"), "{text}");
    let second = within("router reopen", router()).await.unwrap();
    routers_become(&server, 1, "the router's return seen").await;
    server.shutdown().await;
    within("router close", second.close()).await.unwrap();
}

/// One runtime thread for the whole server: a pub/sub decode on it would stall HTTP.
#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn a_slow_pubsub_decode_does_not_delay_healthz() {
    let (config, endpoint) = with_zenoh_listener(test_config(1));
    let server = start_with(
        config,
        fake_processor(Duration::ZERO),
        Some(endpoint.clone()),
    )
    .await;
    let client = zenoh_client(&endpoint, Duration::from_secs(20)).await;
    let results = client.subscribe("ugv1").await.unwrap();
    first_result(&client, &results, &raw_frame("ugv1", 0, 4, 4)).await;
    // A frame whose decoding takes a while: two million (unknown) overrides.
    let mut frame = raw_frame("ugv1", 1, 8, 8);
    frame.overrides = (0..2_000_000)
        .map(|i| (format!("k{i}"), farsight_proto::ParamValue::Float(1.0)))
        .collect();
    let payload = cbor(&frame);
    assert!(payload.len() < 32 << 20, "within max_body_bytes");
    let state = std::sync::Arc::clone(server.service.state());
    let refused = "farsight_errors_total{transport=\"zenoh_pubsub\",code=\"unprocessable\"} 1";
    within("put", client.session().put("farsight/ugv1/frame", payload))
        .await
        .unwrap();
    let healthz = format!("{}/healthz", server.url());
    let http = reqwest::Client::new();
    let decode_started = std::time::Instant::now();
    let (mut probes, mut worst) = (0, Duration::ZERO);
    within("the frame's refusal", async {
        while !state.metrics.render(0, 0, 1).contains(refused) {
            let started = std::time::Instant::now();
            assert_eq!(http.get(&healthz).send().await.unwrap().status(), 200);
            worst = worst.max(started.elapsed());
            probes += 1;
        }
    })
    .await;
    assert!(
        probes >= 3,
        "the decode was long enough to probe ({probes} probes)"
    );
    // Had the decode run on the runtime's one thread, a probe would have waited for most
    // of it; a probe may still meet the machine's own scheduling delays (a busy 2-core
    // machine running other tests: one of 39 557 probes took 259 ms once).
    let decoding = decode_started.elapsed();
    assert!(
        worst < (decoding / 4).max(Duration::from_millis(200)),
        "/healthz waited {worst:?} behind a decode of {decoding:?} ({probes} probes)"
    );
    within("client close", client.close()).await.unwrap();
    server.shutdown().await;
}

/// The compose file's router (`docker/zenoh/router.json5`), started in-process with only
/// its listener moved to loopback and its dictionary to the file that the compose
/// header's setup lines write (run here as written): the zenoh client config those lines
/// write, the one the servers and the replay are given, gets in and sees the router; a
/// session without credentials, or with a wrong password, is refused.
#[tokio::test(flavor = "multi_thread")]
async fn the_compose_router_admits_only_the_compose_credentials() {
    let docker = concat!(env!("CARGO_MANIFEST_DIR"), "/../docker");
    let compose = std::fs::read_to_string(format!("{docker}/compose.yaml")).unwrap();
    // Where compose mounts the secrets: the router's dictionary is `zenoh_users`.
    for mount in [
        "file: ./zenoh-users.txt",
        "file: ./zenoh-client.json5",
        "\"--zenoh-config\", \"/run/secrets/zenoh_client\"",
    ] {
        assert!(compose.contains(mount), "compose.yaml lacks {mount}");
    }
    let router_file = format!("{docker}/zenoh/router.json5");
    let router_json5 = std::fs::read_to_string(&router_file).unwrap();
    assert!(router_json5.contains("dictionary_file: \"/run/secrets/zenoh_users\""));

    let scratch =
        std::env::temp_dir().join(format!("farsight-compose-zenoh-{}", std::process::id()));
    std::fs::create_dir_all(scratch.join("docker")).unwrap();
    let setup: Vec<&str> = compose
        .lines()
        .take_while(|l| l.starts_with('#'))
        .filter_map(|l| l.strip_prefix("#   "))
        .filter(|l| !l.starts_with("docker "))
        .collect();
    let status = std::process::Command::new("bash")
        .args(["-euc", &setup.join("\n")])
        .current_dir(&scratch)
        .status()
        .expect("bash runs");
    assert!(status.success(), "the setup lines fail: {setup:?}");
    let users = scratch.join("docker/zenoh-users.txt");
    let credentials = scratch.join("docker/zenoh-client.json5");

    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router_args = ZenohArgs {
        config_file: Some(router_file.into()),
        listen: vec![endpoint.clone()],
        overrides: vec![format!(
            "transport/auth/usrpwd/dictionary_file={}",
            serde_json::to_string(&users).unwrap()
        )],
        ..ZenohArgs::default()
    };
    let router_config = build_config(&router_args, ZenohMode::Peer, &[]).unwrap();
    assert_eq!(router_config.get_json("mode").unwrap(), "\"router\"");
    let router = within("router open", zenoh::open(router_config))
        .await
        .unwrap();
    let session = |config_file: Option<std::path::PathBuf>| {
        let args = ZenohArgs {
            config_file,
            mode: Some(ZenohMode::Client),
            connect: vec![endpoint.clone()],
            ..ZenohArgs::default()
        };
        zenoh::open(build_config(&args, ZenohMode::Client, &[]).unwrap())
    };
    let admitted = within("login", session(Some(credentials)))
        .await
        .expect("the compose credentials are admitted");
    let routers = within("the router seen", async {
        loop {
            let routers: Vec<_> = admitted.info().routers_zid().await.collect();
            if !routers.is_empty() {
                return routers;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    assert_eq!(routers, [router.zid()]);
    assert!(
        within("anonymous login", session(None)).await.is_err(),
        "a session without credentials is admitted"
    );
    let wrong = scratch.join("wrong.json5");
    std::fs::write(
        &wrong,
        r#"{ transport: { auth: { usrpwd: { user: "farsight", password: "guess" } } } }"#,
    )
    .unwrap();
    assert!(
        within("wrong password", session(Some(wrong)))
            .await
            .is_err(),
        "a wrong password is admitted"
    );
    within("client close", admitted.close()).await.unwrap();
    within("router close", router.close()).await.unwrap();
    std::fs::remove_dir_all(&scratch).unwrap();
}
