//! The reliability suite's second round (issue 24): a storm of ROS 2 namespaces, HTTP
//! requests hyper itself refuses, a recording on a disk that fills, and two fleet servers
//! with one id. Every case runs against the real server on 127.0.0.1 (Zenoh on loopback
//! ports, scouting off); the figures are in `RELIABILITY.md`.

use std::time::Duration;

use farsight_core::pipeline::FrameLimits;
use farsight_proto::ros2::msg::{
    CameraInfo, DisparityImage, Header, Image, Message, RegionOfInterest, StringMsg, Time,
    from_cdr, to_cdr,
};
use farsight_server::service::config::Ros2Config;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;
use zenoh::Session;

mod ros2_storm {
    use super::*;

    const IMAGE: &str = "sensor_msgs::msg::dds_::Image_";
    const INFO: &str = "sensor_msgs::msg::dds_::CameraInfo_";
    const DISPARITY: &str = "stereo_msgs::msg::dds_::DisparityImage_";
    const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");

    /// rmw_zenoh's data key of `topic` in domain 0.
    fn key(topic: &str, dds_type: &str, hash: &str) -> String {
        format!("0/{topic}/{dds_type}/{hash}")
    }

    fn header(stamp_ns: u64) -> Header {
        Header {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: "left_camera".into(),
        }
    }

    /// The 357-byte `camera_info` of the issue (`rosbags`' KITTI left calibration).
    fn camera_info() -> Vec<u8> {
        let path = format!("{FIXTURES}/ros2/camera_info_left_kitti.cdr");
        std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    async fn put(session: &Session, key: &str, bytes: Vec<u8>) {
        let attachment = farsight_proto::ros2::names::attachment(1, 0, [7; 16]);
        session
            .put(key, bytes)
            .attachment(attachment)
            .await
            .expect("put");
    }

    /// A vehicle that sends a colour image and its disparity (3 ms apart) at `stamp_ns`.
    async fn send_pair(session: &Session, vehicle: &str, stamp_ns: u64) {
        let (w, h) = (160, 120);
        let (rgb, disparity) = scene(w, h);
        let left = Image {
            header: header(stamp_ns),
            height: h as u32,
            width: w as u32,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: (w * 3) as u32,
            data: rgb,
        };
        let disparity = DisparityImage {
            header: header(stamp_ns + 3_000_000),
            image: Image {
                header: header(stamp_ns + 3_000_000),
                height: h as u32,
                width: w as u32,
                encoding: "32FC1".into(),
                is_bigendian: 0,
                step: (w * 4) as u32,
                data: disparity.iter().flat_map(|d| d.to_le_bytes()).collect(),
            },
            f: CAMERA.focal_px as f32,
            t: CAMERA.baseline_m as f32,
            valid_window: RegionOfInterest::default(),
            min_disparity: 0.0,
            max_disparity: 64.0,
            delta_d: 1.0 / 256.0,
        };
        let left_key = key(
            &format!("{vehicle}/left/image_rect_color"),
            IMAGE,
            Image::TYPE_HASH,
        );
        let disparity_key = key(
            &format!("{vehicle}/disparity"),
            DISPARITY,
            DisparityImage::TYPE_HASH,
        );
        put(session, &left_key, to_cdr(&left)).await;
        put(session, &disparity_key, to_cdr(&disparity)).await;
    }

    /// Sends pairs of `vehicle` (a new stamp each) until its stats come back: true, or
    /// false if none came back within `deadline`.
    async fn served(session: &Session, vehicle: &str, deadline: Duration) -> bool {
        let stats = session
            .declare_subscriber(key(
                &format!("{vehicle}/farsight/stats"),
                "std_msgs::msg::dds_::String_",
                StringMsg::TYPE_HASH,
            ))
            .await
            .unwrap();
        let attempts = async {
            for attempt in 1u64.. {
                let stamp = 1_700_000_000_000_000_000 + attempt * 100_000_000;
                send_pair(session, vehicle, stamp).await;
                if let Ok(Ok(sample)) =
                    tokio::time::timeout(Duration::from_secs(2), stats.recv_async()).await
                {
                    from_cdr::<StringMsg>(&sample.payload().to_bytes()).expect("stats");
                    return;
                }
            }
        };
        tokio::time::timeout(deadline, attempts).await.is_ok()
    }

    /// The namespaces the node has declared its endpoints for (from its liveliness
    /// tokens: one `left/camera_info` subscription per vehicle).
    async fn declared(session: &Session) -> Vec<String> {
        let replies = session.liveliness().get("@ros2_lv/0/**").await.unwrap();
        let mut vehicles = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            let token = sample.key_expr().as_str();
            if let Some(rest) = token.split("/MS/%/%/farsight/%").nth(1)
                && let Some((vehicle, _)) = rest.split_once("%left%camera_info/")
            {
                vehicles.push(vehicle.to_owned());
            }
        }
        vehicles.sort();
        vehicles
    }

    /// A server running the ROS 2 node (one worker, a Zenoh listener of its own), its
    /// endpoint, and a client session whose vehicle `ugv1` the node already serves.
    async fn node_serving_ugv1() -> (TestServer, String, farsight_client::zenoh::ZenohClient) {
        let (mut config, endpoint) = with_zenoh_listener(test_config(1));
        config.ros2 = Some(Ros2Config {
            names: farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap(),
            stamp_tolerance: Duration::from_millis(5),
            tf_topic: "/tf".into(),
            trinary_costmap: false,
        });
        let server = start_with(
            config,
            pipeline_factory(FrameLimits::default()),
            Some(endpoint.clone()),
        )
        .await;
        let client = zenoh_client(&endpoint, Duration::from_secs(30)).await;
        assert!(
            served(client.session(), "ugv1", TIMEOUT).await,
            "ugv1 is served before the storm"
        );
        (server, endpoint, client)
    }

    /// Issue 24, item 1: 300 namespaces that each send one `camera_info` used to take
    /// every one of the node's 256 vehicle slots for good, so that a real vehicle's good
    /// pair was refused `overloaded` until a restart. Now the storm evicts only its own
    /// kind (unproven namespaces, least recently heard first): the vehicle served before
    /// it stays served, and a new one is served at once.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_namespace_storm_locks_out_no_vehicle() {
        let (server, _, client) = node_serving_ugv1().await;
        let session = client.session().clone();

        // The storm, sent without gaps, until the node has declared 256 vehicles (the
        // subscriber ring drops some of a burst; those namespaces are sent again).
        let info = camera_info();
        let full = within("the storm fills the node", async {
            loop {
                for i in 0..300 {
                    let topic = format!("junk{i}/left/camera_info");
                    put(
                        &session,
                        &key(&topic, INFO, CameraInfo::TYPE_HASH),
                        info.clone(),
                    )
                    .await;
                }
                let vehicles = declared(&session).await;
                if vehicles.len() >= 256 {
                    return vehicles;
                }
            }
        })
        .await;
        assert_eq!(full.len(), 256, "at most 256 vehicles: {full:?}");
        assert!(full.iter().any(|v| v == "ugv1"), "ugv1 keeps its slot");

        let ugv2 = served(&session, "ugv2", Duration::from_secs(30)).await;
        assert!(ugv2, "a new vehicle is served after the storm");
        assert!(
            served(&session, "ugv1", Duration::from_secs(30)).await,
            "ugv1 is still served"
        );
        let after = declared(&session).await;
        assert!(after.iter().any(|v| v == "ugv1") && after.iter().any(|v| v == "ugv2"));
        assert!(after.len() <= 256);
        drop(client);
        server.shutdown().await;
    }

    /// Issue 24, item 1 (the rest): the same kind of storm sent without gaps, on the
    /// topics a real vehicle uses, filled the node's shared 8-sample input ring, so a
    /// real vehicle's images were pushed out and its pairs lost. Now every vehicle has a
    /// queue of its own, taken in turn, a proven vehicle's every other sample
    /// (`ros2_inbox`): each pair ugv1 sends while junk images on 300 namespaces come
    /// without gaps gets its answer.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_storm_without_gaps_loses_no_pair_of_a_real_vehicle() {
        let (server, endpoint, client) = node_serving_ugv1().await;
        let session = client.session().clone();
        let stats = session
            .declare_subscriber(key(
                "ugv1/farsight/stats",
                "std_msgs::msg::dds_::String_",
                StringMsg::TYPE_HASH,
            ))
            .await
            .unwrap();
        // A junk namespace's 2x2 left image: it pairs with nothing.
        let junk = |stamp_ns| {
            to_cdr(&Image {
                header: header(stamp_ns),
                height: 2,
                width: 2,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: 6,
                data: vec![0; 12],
            })
        };
        // The storm: junk images on 300 namespaces, without gaps, for as long as ugv1
        // drives; ugv1 sends a pair every 200 ms (a 5 Hz camera) meanwhile.
        let storming = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
        // A robot of its own (another session), each junk image waited for on the link
        // (so none is dropped before the node sees it, and ugv1's are not dropped behind
        // them in one transmit queue).
        let stormer = zenoh_client(&endpoint, Duration::from_secs(30)).await;
        let storm = tokio::spawn({
            let (session, storming) = (stormer.session().clone(), std::sync::Arc::clone(&storming));
            async move {
                let mut sent = 0u64;
                while storming.load(std::sync::atomic::Ordering::Relaxed) {
                    let topic = format!("junk{}/left/image_rect_color", sent % 300);
                    let stamp = 1_800_000_000_000_000_000 + sent * 1_000_000;
                    session
                        .put(key(&topic, IMAGE, Image::TYPE_HASH), junk(stamp))
                        .congestion_control(zenoh::qos::CongestionControl::Block)
                        .attachment(farsight_proto::ros2::names::attachment(1, 0, [7; 16]))
                        .await
                        .expect("put");
                    sent += 1;
                }
                sent
            }
        });
        let mut sent = Vec::new();
        for n in 0..6u64 {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let stamp = 1_900_000_000_000_000_000 + n * 100_000_000;
            send_pair(&session, "ugv1", stamp).await;
            sent.push(stamp);
        }
        let mut answered = std::collections::BTreeSet::new();
        // Waits for all six, at most 60 s: on a machine busy with other tests a 5 Hz
        // camera may lose a pair to its own queue (the latest 2 samples a topic), as a
        // robot's stream may; the storm must not take more. With the shared 8-sample
        // rings before the fair input, the storm took half: 3 of 6 answered.
        let _ = tokio::time::timeout(Duration::from_secs(60), async {
            while answered.len() < sent.len() {
                let sample = stats.recv_async().await.expect("stats");
                let message = from_cdr::<StringMsg>(&sample.payload().to_bytes()).unwrap();
                let stamp = farsight_proto::ros2::convert::read_stats(&message)
                    .unwrap()
                    .stamp
                    .as_nanos();
                if sent.contains(&stamp) {
                    answered.insert(stamp);
                }
            }
        })
        .await;
        storming.store(false, std::sync::atomic::Ordering::Relaxed);
        let junk_sent = storm.await.unwrap();
        drop(stormer);
        eprintln!(
            "storm: {junk_sent} junk images; ugv1: {} of 6 answered",
            answered.len()
        );
        assert!(junk_sent >= 600, "a storm: {junk_sent} junk images");
        assert!(
            answered.len() + 1 >= sent.len(),
            "ugv1's pairs answered during the storm: {} of {} ({answered:?} of {sent:?})",
            answered.len(),
            sent.len()
        );
        drop(client);
        server.shutdown().await;
    }
}

mod http_edges {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    /// What a raw request got: the status and the error body's code (or the body's
    /// content type when it is not an error).
    async fn raw(addr: std::net::SocketAddr, request: &[u8]) -> (u16, String) {
        let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
        // The server may answer (and close) before it has read everything: ignore a
        // failed write and read what came back.
        let _ = stream.write_all(request).await;
        let mut bytes = Vec::new();
        let _ = within("the answer", stream.read_to_end(&mut bytes)).await;
        let text = String::from_utf8_lossy(&bytes);
        let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
        let status = head
            .split(' ')
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no status in `{head}`"));
        let code = match serde_json::from_str::<serde_json::Value>(body) {
            Ok(json) => json["error"]["code"]
                .as_str()
                .map(str::to_owned)
                .unwrap_or_else(|| format!("not an error body: {body}")),
            Err(_) if body.is_empty() => "empty body".to_owned(),
            Err(_) => format!("not JSON: {}", &body[..body.len().min(40)]),
        };
        (status, code)
    }

    /// Issue 24, item 5: each edge over a real socket to a real server, as
    /// `status code` lines (the table in RELIABILITY.md).
    #[tokio::test(flavor = "multi_thread")]
    async fn hyper_refusals_and_edges_get_the_json_error_body() {
        let server = start_with(
            test_config(1),
            pipeline_factory(FrameLimits::default()),
            None,
        )
        .await;
        let addr = server.service.http_addr();
        let long_url = format!(
            "GET /v1/params?x={} HTTP/1.1\r\nHost: x\r\n\r\n",
            "a".repeat(200_000)
        );
        let many_headers = format!(
            "GET /healthz HTTP/1.1\r\nHost: x\r\n{}\r\n",
            (0..500)
                .map(|i| format!("X-H{i}: v\r\n"))
                .collect::<String>()
        );
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            (
                "GET /v1/viewer/stream?vehicle=%FF%FE",
                b"GET /v1/viewer/stream?vehicle=%FF%FE HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".to_vec(),
                "422 unprocessable",
            ),
            (
                "two different Content-Length headers",
                b"POST /v1/frames HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\
                  Content-Length: 6\r\n\r\nhello!"
                    .to_vec(),
                "400 undecodable",
            ),
            ("a 200 kB URL", long_url.into_bytes(), "414 uri_too_long"),
            (
                "500 headers",
                many_headers.into_bytes(),
                "431 headers_too_large",
            ),
            (
                "Content-Length: 18446744073709551615",
                b"POST /v1/frames HTTP/1.1\r\nHost: x\r\n\
                  Content-Length: 18446744073709551615\r\n\r\n"
                    .to_vec(),
                "413 payload_too_large",
            ),
        ];
        let mut table = Vec::new();
        for (what, request, expected) in cases {
            let (status, code) = raw(addr, &request).await;
            table.push((what, expected, format!("{status} {code}")));
        }

        // `q=0` refuses CBOR: the answer is JSON.
        let frame = png_frame("ugv1", 1, 64, 48);
        let answer = reqwest::Client::new()
            .post(format!("{}/v1/frames", server.url()))
            .header("content-type", "application/cbor")
            .header("accept", "application/cbor;q=0, application/json")
            .body(cbor(&frame))
            .send()
            .await
            .unwrap();
        let content_type = answer.headers()["content-type"]
            .to_str()
            .unwrap()
            .to_owned();
        table.push((
            "Accept: application/cbor;q=0, application/json",
            "200 application/json",
            format!("{} {content_type}", answer.status().as_u16()),
        ));
        let health = reqwest::get(format!("{}/healthz", server.url()))
            .await
            .unwrap();
        table.push((
            "GET /healthz afterwards",
            "200",
            health.status().as_u16().to_string(),
        ));
        let metrics = reqwest::get(format!("{}/metrics", server.url()))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        let counted = metrics
            .lines()
            .filter(|l| l.starts_with("farsight_errors_total{transport=\"http\""))
            .filter(|l| !l.ends_with(" 0"))
            .count();
        table.push((
            "refusals counted in /metrics",
            "4 codes",
            format!("{counted} codes"),
        ));

        println!("| case | expected | got |\n|---|---|---|");
        for (what, expected, got) in &table {
            println!("| {what} | {expected} | {got} |");
        }
        for (what, expected, got) in &table {
            assert_eq!(got, expected, "{what}");
        }
        server.shutdown().await;
    }
}

mod full_disk {
    use super::*;
    use farsight_server::service::ServiceError;

    /// A 2 MiB tmpfs, unmounted when dropped.
    struct Tmpfs(std::path::PathBuf);

    impl Tmpfs {
        /// Mounts it, or says why not (not root, no mount permission).
        fn mount() -> Result<Tmpfs, String> {
            let dir =
                std::env::temp_dir().join(format!("farsight-full-disk-{}", std::process::id()));
            std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
            let status = std::process::Command::new("mount")
                .args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"])
                .arg(&dir)
                .status()
                .map_err(|e| e.to_string())?;
            if !status.success() {
                let _ = std::fs::remove_dir(&dir);
                return Err(format!("mount -t tmpfs exited with {status}"));
            }
            Ok(Tmpfs(dir))
        }
    }

    impl Drop for Tmpfs {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
            let _ = std::fs::remove_dir(&self.0);
        }
    }

    /// Issue 24, item 2: recording onto a 2 MiB filesystem used to answer every frame
    /// 200 with `/readyz` 200 and nothing logged until shutdown, and to leave a file the
    /// `mcap` reader refused (`RecordLengthLimitExceeded`). Now the first failed write
    /// turns `/readyz` 503 and `farsight_recording_failed` 1 at once, and the file holds
    /// every message of the frames recorded before it, readable to its footer.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_full_disk_stops_the_recording_loudly_and_leaves_a_readable_file() {
        let disk = match Tmpfs::mount() {
            Ok(disk) => disk,
            Err(why) => {
                eprintln!("SKIPPED: needs a 2 MiB tmpfs (run as root): {why}");
                return;
            }
        };
        let file = disk.0.join("rec.mcap");
        let mut config = test_config(1);
        config.record = Some(file.clone());
        let server = start_with(config, pipeline_factory(FrameLimits::default()), None).await;
        let http = reqwest::Client::new();
        let ready = |http: reqwest::Client, url: String| async move {
            let answer = http.get(format!("{url}/readyz")).send().await.unwrap();
            (answer.status().as_u16(), answer.text().await.unwrap())
        };
        let (sent, readyz) = within("the recording fails", async {
            for seq in 1u64.. {
                let frame = png_frame("ugv1", seq, 320, 240);
                let answer = http
                    .post(format!("{}/v1/frames", server.url()))
                    .header("content-type", "application/cbor")
                    .body(cbor(&frame))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(
                    answer.status().as_u16(),
                    200,
                    "frame {seq} is still answered"
                );
                let (status, body) = ready(http.clone(), server.url()).await;
                if status == 503 {
                    return (seq, body);
                }
            }
            unreachable!()
        })
        .await;
        assert!(readyz.contains("recording stopped"), "{readyz}");
        let metrics = http
            .get(format!("{}/metrics", server.url()))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        assert!(
            metrics.contains("\nfarsight_recording_failed 1"),
            "the gauge"
        );
        let health = http
            .get(format!("{}/healthz", server.url()))
            .send()
            .await
            .unwrap();
        assert_eq!(health.status().as_u16(), 200, "the process still serves");

        let stopped = within("shutdown", server.service.shutdown()).await;
        let kept = match stopped {
            Err(ServiceError::Record(e @ farsight_record::RecordError::Stopped { .. })) => {
                println!("/readyz: {readyz}\nshutdown: {e}");
                match e {
                    farsight_record::RecordError::Stopped { frames, .. } => frames,
                    _ => unreachable!(),
                }
            }
            other => panic!("shutdown reports the stopped recording: {other:?}"),
        };
        let bytes = std::fs::read(&file).unwrap();
        let mut figures = 0;
        let mut messages = 0;
        for message in mcap::MessageStream::new(&bytes).expect("the reader opens the file") {
            let message = message.expect("every record reads, to the footer");
            messages += 1;
            figures += usize::from(message.channel.topic == "/ugv1/figures");
        }
        println!(
            "| frames sent until /readyz 503 | frames kept | messages read | file size |\n\
             |---|---|---|---|\n| {sent} | {kept} | {messages} | {} B |",
            bytes.len()
        );
        assert!(kept > 0, "some frames fit in 2 MiB");
        assert_eq!(figures as u64, kept, "every kept frame, whole");
    }
}

mod duplicate_id {
    use super::*;
    use farsight_server::service::{RunningService, ServiceError};
    use farsight_zenoh_config::ZenohArgs;

    /// Issue 24, item 6: a second server with the id of a live one used to exit with
    /// zenoh's "Unable to connect to any of [...]" (the cause only in a WARN line). Now
    /// it is refused with an error naming the id, and the first keeps serving.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_second_server_with_a_live_server_s_id_is_refused_naming_it() {
        let router_endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let router = zenoh_router(&router_endpoint).await;
        let id = "f00dfeed2024";
        let config = || {
            let mut config = test_config(1);
            config.zenoh = Some(ZenohArgs {
                connect: vec![router_endpoint.clone()],
                overrides: vec![format!("id=\"{id}\"")],
                ..ZenohArgs::default()
            });
            config
        };
        let first = start_with(config(), fake_processor(Duration::ZERO), None).await;
        let second = within(
            "the second server's start",
            RunningService::start(config(), fake_processor(Duration::ZERO)),
        )
        .await;
        let message = match second {
            Err(e @ ServiceError::DuplicateId { .. }) => e.to_string(),
            Err(e) => panic!("refused, but not for its id: {e}"),
            Ok(_) => panic!("a second server with id {id} started"),
        };
        println!("the second server: {message}");
        assert!(message.contains(id), "{message}");
        let health = reqwest::get(format!("{}/healthz", first.url()))
            .await
            .unwrap();
        assert_eq!(health.status().as_u16(), 200);
        first.shutdown().await;
        let _ = router.close().await;
    }
}
