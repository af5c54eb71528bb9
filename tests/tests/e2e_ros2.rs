//! The real server as a ROS 2 node, driven the way a robot running rmw_zenoh drives it:
//! CDR messages on rmw_zenoh's exact key expressions, with the liveliness tokens a ROS 2
//! publisher declares, over loopback Zenoh (scouting off). No ROS installation: the key
//! expressions and tokens are spelled out here literally, the calibration messages are
//! the ones the Python `rosbags` package wrote (`tests/fixtures/ros2/`), and the
//! answers are compared with the in-process pipeline's.

use std::time::Duration;

use farsight_core::pipeline::FrameLimits;
use farsight_proto::ros2::convert;
use farsight_proto::ros2::msg::{
    CameraInfo, CompressedImage, DisparityImage, Header, Image, MapMetaData, Message,
    OccupancyGrid, Point, Pose, Quaternion, RegionOfInterest, StringMsg, Time, from_cdr, to_cdr,
};
use farsight_proto::{Camera, Frame, FrameImages, ImageData, pixels};
use farsight_server::service::config::Ros2Config;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;
use zenoh::Session;
use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig};

const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");

/// rmw_zenoh's data key of `topic` (no leading slash) in domain 0.
fn key(topic: &str, dds_type: &str, hash: &str) -> String {
    format!("0/{topic}/{dds_type}/{hash}")
}

const IMAGE: &str = "sensor_msgs::msg::dds_::Image_";
const INFO: &str = "sensor_msgs::msg::dds_::CameraInfo_";

fn shared_cdr(name: &str) -> Vec<u8> {
    let path = format!("{KITTI}/ros2/{name}");
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn header(stamp_ns: u64) -> Header {
    Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: "ugv1/left_camera".into(),
    }
}

fn rgb_message(stamp_ns: u64, width: usize, height: usize, rgb: &[u8]) -> Image {
    Image {
        header: header(stamp_ns),
        height: height as u32,
        width: width as u32,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: (width * 3) as u32,
        data: rgb.to_vec(),
    }
}

fn kitti_rgb(dir: &str) -> (usize, usize, Vec<u8>) {
    let path = format!("{KITTI}/stereo/kitti2015/{dir}/000000_10.png");
    let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let rgb = pixels::decode_rgb(&ImageData::Png { data }, u64::MAX).unwrap();
    (rgb.width, rgb.height, rgb.data)
}

/// A server with Zenoh on loopback and its ROS 2 node in domain 0 at the root.
async fn ros2_server(tolerance: Duration) -> TestServer {
    let (mut config, endpoint) = with_zenoh_listener(test_config(1));
    config.ros2 = Some(Ros2Config {
        names: farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap(),
        stamp_tolerance: tolerance,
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

/// The "robot": a client-mode session with a ROS 2 node `camera` and publishers'
/// liveliness tokens on the camera topics, as rmw_zenoh declares them.
async fn robot(endpoint: &str) -> (Session, Vec<zenoh::liveliness::LivelinessToken>) {
    let client = zenoh_client(endpoint, Duration::from_secs(30)).await;
    let session = client.session().clone();
    let zid = session.zid();
    let mut tokens = vec![
        session
            .liveliness()
            .declare_token(format!("@ros2_lv/0/{zid}/0/0/NN/%/%/camera"))
            .await
            .unwrap(),
    ];
    let best_effort = "2::,1:,:,:,,";
    for (id, (topic, dds, hash)) in [
        ("%ugv1%left%image_rect_color", IMAGE, Image::TYPE_HASH),
        ("%ugv1%right%image_rect", IMAGE, Image::TYPE_HASH),
        ("%ugv1%left%camera_info", INFO, CameraInfo::TYPE_HASH),
        ("%ugv1%right%camera_info", INFO, CameraInfo::TYPE_HASH),
    ]
    .into_iter()
    .enumerate()
    {
        let token = format!(
            "@ros2_lv/0/{zid}/0/{}/MP/%/%/camera/{topic}/{dds}/{hash}/{best_effort}",
            id + 1
        );
        tokens.push(session.liveliness().declare_token(token).await.unwrap());
    }
    (session, tokens)
}

async fn put(session: &Session, key: &str, bytes: Vec<u8>, sequence: i64) {
    let attachment = farsight_proto::ros2::names::attachment(sequence, 0, [7; 16]);
    session
        .put(key, bytes)
        .attachment(attachment)
        .await
        .expect("put");
}

/// Publishes the KITTI pair (with `rosbags`' calibration) at `stamp_ns`.
async fn send_kitti(session: &Session, stamp_ns: u64, left: &Image, right: &Image) {
    let stamped = |image: &Image| Image {
        header: header(stamp_ns),
        ..image.clone()
    };
    put(
        session,
        &key("ugv1/left/camera_info", INFO, CameraInfo::TYPE_HASH),
        shared_cdr("camera_info_left_kitti.cdr"),
        1,
    )
    .await;
    put(
        session,
        &key("ugv1/right/camera_info", INFO, CameraInfo::TYPE_HASH),
        shared_cdr("camera_info_right_kitti.cdr"),
        1,
    )
    .await;
    put(
        session,
        &key("ugv1/left/image_rect_color", IMAGE, Image::TYPE_HASH),
        to_cdr(&stamped(left)),
        1,
    )
    .await;
    put(
        session,
        &key("ugv1/right/image_rect", IMAGE, Image::TYPE_HASH),
        to_cdr(&stamped(right)),
        1,
    )
    .await;
}

async fn next<M: Message>(
    subscriber: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
) -> M {
    let sample = subscriber.recv_async().await.expect("a sample");
    assert!(
        sample.attachment().is_some_and(|a| a.len() == 33),
        "rmw_zenoh's attachment"
    );
    from_cdr(&sample.payload().to_bytes()).expect("farsight's output decodes")
}

/// `got == expected`, naming the fields that differ (results are too large to print).
fn assert_same(got: &farsight_proto::FrameResult, expected: &farsight_proto::FrameResult) {
    let (a, b) = (
        serde_json::to_value(got).unwrap(),
        serde_json::to_value(expected).unwrap(),
    );
    let differ: Vec<&String> = b
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, v)| a.get(*k) != Some(*v))
        .map(|(k, _)| k)
        .collect();
    assert!(
        differ.is_empty(),
        "stats + mask differ from the in-process result in {differ:?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_stereo_robot_gets_the_in_process_grid_mask_and_stats() {
    let server = ros2_server(Duration::ZERO).await;
    let endpoint = server.zenoh_endpoint.clone().unwrap();
    let (session, _tokens) = robot(&endpoint).await;
    let stats_key = key(
        "ugv1/farsight/stats",
        "std_msgs::msg::dds_::String_",
        StringMsg::TYPE_HASH,
    );
    let mask_key = key("ugv1/farsight/mask", IMAGE, Image::TYPE_HASH);
    // image_transport's names: the overlay is the `compressed` topic of base
    // `farsight/overlay/image`, the colour mask the raw topic of base
    // `farsight/mask/image`; each base's `camera_info` is beside it.
    let overlay_key = key(
        "ugv1/farsight/overlay/image/compressed",
        "sensor_msgs::msg::dds_::CompressedImage_",
        CompressedImage::TYPE_HASH,
    );
    let overlay_info_key = key(
        "ugv1/farsight/overlay/camera_info",
        INFO,
        CameraInfo::TYPE_HASH,
    );
    let colour_key = key("ugv1/farsight/mask/image", IMAGE, Image::TYPE_HASH);
    let colour_info_key = key(
        "ugv1/farsight/mask/camera_info",
        INFO,
        CameraInfo::TYPE_HASH,
    );
    let grid_key = key(
        "ugv1/farsight/costmap",
        "nav_msgs::msg::dds_::OccupancyGrid_",
        OccupancyGrid::TYPE_HASH,
    );
    let stats = session.declare_subscriber(&stats_key).await.unwrap();
    let masks = session.declare_subscriber(&mask_key).await.unwrap();
    let overlays = session.declare_subscriber(&overlay_key).await.unwrap();
    let overlay_infos = session.declare_subscriber(&overlay_info_key).await.unwrap();
    let colours = session.declare_subscriber(&colour_key).await.unwrap();
    let colour_infos = session.declare_subscriber(&colour_info_key).await.unwrap();

    let (width, height, left_rgb) = kitti_rgb("image_2");
    let (_, _, right_rgb) = kitti_rgb("image_3");
    let left = rgb_message(0, width, height, &left_rgb);
    let right = rgb_message(0, width, height, &right_rgb);
    // Until the routes are up, publications may go nowhere: send pairs (a new stamp each)
    // until stats come back.
    let (stamp, summary, attachment) = within("the first ROS 2 result", async {
        for attempt in 1u64.. {
            let stamp = 1_700_000_000_000_000_000 + attempt * 100_000_000;
            send_kitti(&session, stamp, &left, &right).await;
            if let Ok(Ok(sample)) =
                tokio::time::timeout(Duration::from_secs(20), stats.recv_async()).await
            {
                return (
                    stamp,
                    from_cdr::<StringMsg>(&sample.payload().to_bytes()).unwrap(),
                    sample.attachment().map(|a| a.to_bytes().to_vec()),
                );
            }
        }
        unreachable!()
    })
    .await;
    let mask: Image = within("the mask", next(&masks)).await;
    let overlay: CompressedImage = within("the overlay", next(&overlays)).await;
    let overlay_info: CameraInfo = within("the overlay's camera", next(&overlay_infos)).await;
    let colour: Image = within("the colour mask", next(&colours)).await;
    let colour_info: CameraInfo = within("the colour mask's camera", next(&colour_infos)).await;

    // The frame the node made of the pair, through the in-process pipeline.
    let info = |name| from_cdr::<CameraInfo>(&shared_cdr(name)).unwrap();
    let camera: Camera = convert::stereo_camera(
        &info("camera_info_left_kitti.cdr"),
        &info("camera_info_right_kitti.cdr"),
    )
    .unwrap();
    let frame = Frame {
        vehicle: "ugv1".into(),
        seq: 1,
        timestamp_ns: stamp,
        camera,
        images: FrameImages::Stereo {
            left: ImageData::Rgb8 {
                width: width as u32,
                height: height as u32,
                data: left_rgb.clone(),
            },
            right: ImageData::Rgb8 {
                width: width as u32,
                height: height as u32,
                data: right_rgb.clone(),
            },
        },
        overrides: Default::default(),
    };
    let expected = in_process(&frame);
    assert!(
        expected.support_vectors > 0,
        "the KITTI frame trains a model"
    );

    assert_eq!(
        mask.header.stamp,
        Time::from_nanos(stamp),
        "the input's stamp"
    );
    assert_eq!(
        mask.header.frame_id, "ugv1/left_camera",
        "the input's frame"
    );
    assert_eq!(
        (mask.width, mask.height, mask.encoding.as_str()),
        (width as u32, height as u32, "mono8")
    );
    assert_eq!(mask.data, expected.mask, "the in-process mask");
    assert_eq!(overlay.format, "jpeg");
    assert_eq!(&overlay.data[..2], &[0xff, 0xd8], "a JPEG");
    // What an image panel shows: the codes in colour, of the mask's size and stamp.
    assert_eq!(colour.encoding, "rgb8");
    assert_eq!(colour, convert::mask_colour(&mask), "the mask in colour");
    assert_eq!(
        &colour.data[..3],
        &convert::MASK_COLOURS[mask.data[0] as usize]
    );
    // Each drawn image's camera: the frame's (KITTI's), at the image's size and stamp.
    let camera_info =
        convert::image_camera_info(&frame.camera, width as u32, height as u32, &mask.header);
    assert_eq!(overlay_info, camera_info, "the overlay's camera_info");
    assert_eq!(colour_info, camera_info, "the colour mask's camera_info");
    assert_eq!((camera_info.k[0], camera_info.k[2]), (721.5377, 609.5593));
    assert_eq!(overlay.header, mask.header);

    let grid: OccupancyGrid = within("the grid", async {
        // Transient local: a planner that subscribes only now still gets the latest grid.
        let late = session
            .declare_subscriber(&grid_key)
            .history(
                HistoryConfig::default()
                    .detect_late_publishers()
                    .max_samples(1),
            )
            .await
            .unwrap();
        let sample = late.recv_async().await.unwrap();
        from_cdr::<OccupancyGrid>(&sample.payload().to_bytes()).unwrap()
    })
    .await;
    // The grid message expected, written out here field by field from the in-process
    // cost grid (not through `convert`): a wrong origin, resolution, size, frame or cell
    // fails the test.
    let expected_grid = expected.costmap.clone().expect("the frame has a grid");
    assert_eq!(expected_grid.frame_id, "ugv1/ground");
    let want = OccupancyGrid {
        header: Header {
            stamp: Time::from_nanos(stamp),
            // Over ROS 2, the child frame of farsight's transform (issue 23).
            frame_id: "ugv1/farsight_ground".into(),
        },
        info: MapMetaData {
            map_load_time: Time::from_nanos(stamp),
            resolution: expected_grid.resolution_m as f32,
            width: expected_grid.width,
            height: expected_grid.height,
            origin: Pose {
                position: Point {
                    x: expected_grid.origin_x_m,
                    y: expected_grid.origin_y_m,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        },
        data: expected_grid.data.clone(),
    };
    assert_eq!(grid.header, want.header, "the grid's header");
    assert_eq!(grid.info, want.info, "the grid's metadata, origin included");
    assert_eq!(
        grid.data.len(),
        (expected_grid.width * expected_grid.height) as usize
    );
    assert!(grid.data == want.data, "the grid's cells differ");

    let stats = convert::read_stats(&summary).unwrap();
    assert_eq!(
        stats.stamp,
        Time::from_nanos(stamp),
        "the stats name their frame's stamp"
    );
    let mut got = untimed(convert::result(stats, &mask, Some(&grid)));
    assert!(got.seq >= 1);
    got.seq = 1;
    got.skipped_frames = 0;
    // The grid read back as a cost grid is the in-process one, but for the resolution,
    // which the message carries as an f32.
    let read_back = farsight_proto::Costmap {
        resolution_m: f64::from(expected_grid.resolution_m as f32),
        frame_id: "ugv1/farsight_ground".into(),
        ..expected_grid
    };
    assert!(
        got.costmap.as_ref() == Some(&read_back),
        "the grid read back differs from the in-process one"
    );
    got.costmap = expected.costmap.clone();
    got.decision_values = expected.decision_values.clone();
    assert_same(&got, &expected);

    // The graph a `ros2 topic list` reads: the node and its endpoints.
    let tokens: Vec<String> = within("the liveliness tokens", async {
        let replies = session.liveliness().get("@ros2_lv/0/**").await.unwrap();
        let mut keys = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                keys.push(sample.key_expr().as_str().to_owned());
            }
        }
        keys
    })
    .await;
    let has = |suffix: &str| tokens.iter().any(|t| t.ends_with(suffix));
    assert!(has("/0/0/NN/%/%/farsight"), "the node: {tokens:#?}");
    assert!(
        has(&format!(
            "/MS/%/%/farsight/%ugv1%left%image_rect_color/{IMAGE}/{}/2::,1:,:,:,,",
            Image::TYPE_HASH
        )),
        "the left subscription: {tokens:#?}"
    );
    assert!(
        has(&format!(
            "/MP/%/%/farsight/%ugv1%farsight%costmap/nav_msgs::msg::dds_::OccupancyGrid_/{}/:1:,1:,:,:,,",
            OccupancyGrid::TYPE_HASH
        )),
        "the grid publisher, reliable and transient local: {tokens:#?}"
    );
    // The stats' attachment carries its publisher's GID as rmw_zenoh derives it: the
    // XXH3-128 of the publisher's liveliness token (low half first, little-endian).
    let stats_token = tokens
        .iter()
        .find(|t| t.contains("/MP/%/%/farsight/%ugv1%farsight%stats/"))
        .expect("the stats publisher's token");
    let attachment = attachment.expect("rmw_zenoh's attachment");
    assert_eq!(
        attachment[17..],
        farsight_proto::ros2::names::gid_of(stats_token),
        "the GID of {stats_token}"
    );
    // The drawn images and their cameras, best effort (rmw_zenoh's keys above).
    for (topic, dds, hash) in [
        (
            "%ugv1%farsight%overlay%image%compressed",
            "sensor_msgs::msg::dds_::CompressedImage_",
            CompressedImage::TYPE_HASH,
        ),
        (
            "%ugv1%farsight%overlay%camera_info",
            INFO,
            CameraInfo::TYPE_HASH,
        ),
        ("%ugv1%farsight%mask", IMAGE, Image::TYPE_HASH),
        ("%ugv1%farsight%mask%image", IMAGE, Image::TYPE_HASH),
        (
            "%ugv1%farsight%mask%camera_info",
            INFO,
            CameraInfo::TYPE_HASH,
        ),
    ] {
        assert!(
            has(&format!(
                "/MP/%/%/farsight/{topic}/{dds}/{hash}/2::,1:,:,:,,"
            )),
            "the publisher of {topic}: {tokens:#?}"
        );
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_disparity_robot_is_served_and_bad_encodings_are_counted() {
    let server = ros2_server(Duration::from_millis(5)).await;
    let endpoint = server.zenoh_endpoint.clone().unwrap();
    let (session, _tokens) = robot(&endpoint).await;
    let stats = session
        .declare_subscriber(key(
            "ugv1/farsight/stats",
            "std_msgs::msg::dds_::String_",
            StringMsg::TYPE_HASH,
        ))
        .await
        .unwrap();
    let (w, h) = (320, 240);
    let (rgb, disparity) = scene(w, h);
    // A bgr8 left image and a disparity 3 ms later: within the 5 ms tolerance.
    let bgr: Vec<u8> = rgb
        .chunks_exact(3)
        .flat_map(|p| [p[2], p[1], p[0]])
        .collect();
    let left = Image {
        encoding: "bgr8".into(),
        ..rgb_message(0, w, h, &bgr)
    };
    let disparity_message = |stamp_ns| DisparityImage {
        header: header(stamp_ns),
        image: Image {
            header: header(stamp_ns),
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
    let left_key = key("ugv1/left/image_rect_color", IMAGE, Image::TYPE_HASH);
    let disparity_key = key(
        "ugv1/disparity",
        "stereo_msgs::msg::dds_::DisparityImage_",
        DisparityImage::TYPE_HASH,
    );
    let summary = within("the first ROS 2 result", async {
        for attempt in 1u64.. {
            let stamp = 1_700_000_000_000_000_000 + attempt * 100_000_000;
            let stamped = Image {
                header: header(stamp),
                ..left.clone()
            };
            put(&session, &left_key, to_cdr(&stamped), attempt as i64).await;
            put(
                &session,
                &disparity_key,
                to_cdr(&disparity_message(stamp + 3_000_000)),
                attempt as i64,
            )
            .await;
            if let Ok(Ok(sample)) =
                tokio::time::timeout(Duration::from_secs(10), stats.recv_async()).await
            {
                return from_cdr::<StringMsg>(&sample.payload().to_bytes()).unwrap();
            }
        }
        unreachable!()
    })
    .await;
    let result = convert::read_stats(&summary).unwrap().result;
    let expected = in_process(&raw_frame("ugv1", 1, w, h));
    assert_eq!(result.support_vectors, expected.support_vectors);
    assert_eq!(result.feature_weights, expected.feature_weights);
    assert!(
        result.mask.is_empty() && result.costmap.is_none(),
        "arrays have their own topics"
    );

    // An encoding farsight does not read: refused, logged and counted, nothing published.
    let yuv = Image {
        encoding: "yuv422".into(),
        step: (w * 2) as u32,
        data: vec![0; w * h * 2],
        ..left.clone()
    };
    put(&session, &left_key, to_cdr(&yuv), 99).await;
    put(&session, &disparity_key, to_cdr(&disparity_message(0)), 99).await;
    let counted = within("the refusal counted", async {
        loop {
            let text = reqwest::get(format!("{}/metrics", server.url()))
                .await
                .unwrap()
                .text()
                .await
                .unwrap();
            if let Some(line) = text.lines().find(|l| {
                l.starts_with("farsight_errors_total")
                    && l.contains("transport=\"ros2\"")
                    && l.contains("unprocessable")
            }) && !line.ends_with(" 0")
            {
                return line.to_owned();
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    assert!(counted.ends_with(" 1"), "{counted}");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_replay_over_ros2_topics_scores_as_embedded() {
    use clap::Parser;
    use farsight_client::replay::args::ReplayCli;
    use farsight_client::replay::cli::run_replay;
    use farsight_client::replay::{EmbeddedProcessor, FrameProcessor, RemoteProcessor};
    use farsight_zenoh_config::{ZenohArgs, ZenohMode};

    const LAGR: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
    );
    fn scores(processor: &mut dyn FrameProcessor) -> (Option<f64>, Option<f64>, Option<f64>) {
        let cli = ReplayCli::parse_from(["farsight-replay", LAGR, "--no-progress", "--json"]);
        let summary = run_replay(&cli.replay, processor).expect("replay runs");
        let row = &summary.datasets[0].rows[0];
        assert_eq!((row.ok, row.errors), (2, 0), "{row:?}");
        (row.g_mean_all, row.g_mean_far, row.mean_support_vectors)
    }
    // The command line a user types parses to the same transport.
    let cli = ReplayCli::parse_from([
        "farsight-replay",
        LAGR,
        "--zenoh",
        "tcp/127.0.0.1:7447",
        "--ros2",
        "--ros2-namespace",
        "/fleet",
    ]);
    assert!(cli.replay.ros2);
    assert_eq!(cli.replay.ros2_namespace, "/fleet");
    assert!(
        ReplayCli::try_parse_from([
            "farsight-replay",
            LAGR,
            "--zenoh",
            "x",
            "--ros2",
            "--ablation"
        ])
        .is_err(),
        "ROS 2 topics carry no overrides: no ablation"
    );

    let server = ros2_server(Duration::ZERO).await;
    let endpoint = server.zenoh_endpoint.clone().unwrap();
    // What the replay publishes, as a ROS 2 subscriber would see it.
    let watcher = zenoh_client(&endpoint, Duration::from_secs(30)).await;
    let watched = watcher
        .session()
        .declare_subscriber("0/*/left/**")
        .await
        .unwrap();
    let outcome = tokio::task::spawn_blocking(move || {
        let embedded = scores(&mut EmbeddedProcessor::new());
        let zenoh = ZenohArgs {
            mode: Some(ZenohMode::Client),
            connect: vec![endpoint],
            ..ZenohArgs::default()
        };
        let names = farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap();
        let mut remote = RemoteProcessor::ros2(&zenoh, names).unwrap();
        assert_eq!(scores(&mut remote), embedded, "ROS 2 topics");
        assert!(remote.describe().starts_with("ROS 2"));
    });
    tokio::time::timeout(Duration::from_secs(120), outcome)
        .await
        .expect("the replay finishes in time")
        .expect("the replay passes");
    // Issue 23, item 6: one sequence counter for every topic and stamp 0 in the
    // attachment. Now each publisher (data key) counts its own from 1, the attachment
    // carries the time sent, and each frame's messages a stamp of their own.
    let now_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64;
    let mut sequences: std::collections::BTreeMap<String, Vec<i64>> = Default::default();
    let mut stamps = Vec::new();
    while let Ok(Some(sample)) = watched.try_recv() {
        let attachment = sample
            .attachment()
            .expect("rmw_zenoh's attachment")
            .to_bytes();
        let sequence = i64::from_le_bytes(attachment[..8].try_into().unwrap());
        let sent_ns = i64::from_le_bytes(attachment[8..16].try_into().unwrap());
        assert!(
            (now_ns - sent_ns).abs() < 600_000_000_000,
            "the time sent: {sent_ns}"
        );
        let key = sample.key_expr().as_str().to_owned();
        if key.contains("/left/image_rect_color/") {
            let image: Image = from_cdr(&sample.payload().to_bytes()).unwrap();
            stamps.push(image.header.stamp.as_nanos());
        }
        sequences.entry(key).or_default().push(sequence);
    }
    assert!(
        sequences.len() >= 2,
        "the left image and its camera_info: {sequences:?}"
    );
    for (key, sequence) in &sequences {
        assert!(
            sequence.windows(2).all(|w| w[1] > w[0]),
            "{key}: {sequence:?}"
        );
        assert!(
            sequence[0] <= 2,
            "{key} counts from 1 on its own: {sequence:?}"
        );
    }
    assert!(
        !stamps.is_empty() && stamps[0] > 1_600_000_000_000_000_000,
        "{stamps:?}"
    );
    assert!(stamps.windows(2).all(|w| w[1] >= w[0]), "{stamps:?}");
    assert!(
        stamps.last() > stamps.first(),
        "a stamp per frame: {stamps:?}"
    );
    drop(watcher);
    server.shutdown().await;
}

/// The next message of `subscriber` whose stamp (read by `stamp_of`) is `stamp`; older
/// ones (of pairs sent while the routes came up) are skipped.
async fn next_at<M: Message>(
    subscriber: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
    stamp: Time,
    stamp_of: impl Fn(&M) -> Time,
) -> M {
    loop {
        let message: M = next(subscriber).await;
        if stamp_of(&message) == stamp {
            return message;
        }
    }
}

/// Issue 23: a disparity robot gets what Nav2 and RViz read — the ground plane's
/// transform on `/tf`, the grid in its child frame, the obstacle and ground clouds in
/// the optical frame — on rmw_zenoh's keys, written out here; the clouds agree with the
/// mask and, carried through the transform, with the grid; and a port of Nav2's
/// ObstacleLayer and StaticLayer run with the shipped `docs/ros2/nav2_params.yaml`
/// makes farsight's obstacles lethal and its ground free.
#[tokio::test(flavor = "multi_thread")]
async fn a_robot_gets_clouds_a_transform_and_a_grid_that_nav2_reads_as_meant() {
    use farsight_proto::ros2::msg::{PointCloud2, TFMessage};
    use farsight_proto::ros2::{cloud, tf};
    use farsight_proto::{GROUND, OBSTACLE};
    use farsight_tests::nav2;

    const CLOUD: &str = "sensor_msgs::msg::dds_::PointCloud2_";
    const CLOUD_HASH: &str =
        "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5";
    const TF_HASH: &str = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087";
    assert_eq!(
        (PointCloud2::TYPE_HASH, TFMessage::TYPE_HASH),
        (CLOUD_HASH, TF_HASH)
    );

    let server = ros2_server(Duration::from_millis(5)).await;
    let endpoint = server.zenoh_endpoint.clone().unwrap();
    let (session, _tokens) = robot(&endpoint).await;
    let subscribe = |key: String| {
        let session = session.clone();
        async move { session.declare_subscriber(key).await.unwrap() }
    };
    let stats = subscribe(key(
        "ugv1/farsight/stats",
        "std_msgs::msg::dds_::String_",
        StringMsg::TYPE_HASH,
    ))
    .await;
    let obstacles = subscribe(key("ugv1/farsight/obstacles", CLOUD, CLOUD_HASH)).await;
    let ground = subscribe(key("ugv1/farsight/ground", CLOUD, CLOUD_HASH)).await;
    let transforms = subscribe(key("tf", "tf2_msgs::msg::dds_::TFMessage_", TF_HASH)).await;
    let masks = subscribe(key("ugv1/farsight/mask", IMAGE, Image::TYPE_HASH)).await;

    let (w, h) = (320, 240);
    let (rgb, disparity) = scene(w, h);
    let left_key = key("ugv1/left/image_rect_color", IMAGE, Image::TYPE_HASH);
    let disparity_key = key(
        "ugv1/disparity",
        "stereo_msgs::msg::dds_::DisparityImage_",
        DisparityImage::TYPE_HASH,
    );
    let stamp = within("the first ROS 2 result", async {
        for attempt in 1u64.. {
            let stamp = 1_700_000_000_000_000_000 + attempt * 100_000_000;
            let left = rgb_message(stamp, w, h, &rgb);
            let message = DisparityImage {
                header: header(stamp),
                image: Image {
                    header: header(stamp),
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
            put(&session, &left_key, to_cdr(&left), attempt as i64).await;
            put(&session, &disparity_key, to_cdr(&message), attempt as i64).await;
            if let Ok(Ok(sample)) =
                tokio::time::timeout(Duration::from_secs(10), stats.recv_async()).await
            {
                let summary = from_cdr::<StringMsg>(&sample.payload().to_bytes()).unwrap();
                return convert::read_stats(&summary).unwrap().stamp;
            }
        }
        unreachable!()
    })
    .await;
    let left_header = Header {
        stamp,
        frame_id: "ugv1/left_camera".into(),
    };
    let transform: TFMessage = within(
        "the transform",
        next_at(&transforms, stamp, |m: &TFMessage| {
            m.transforms[0].header.stamp
        }),
    )
    .await;
    let cloud_stamp = |c: &PointCloud2| c.header.stamp;
    let obstacle_cloud = within("the obstacles", next_at(&obstacles, stamp, cloud_stamp)).await;
    let ground_cloud = within("the ground", next_at(&ground, stamp, cloud_stamp)).await;
    let mask: Image = within(
        "the mask",
        next_at(&masks, stamp, |m: &Image| m.header.stamp),
    )
    .await;
    let grid_key = key(
        "ugv1/farsight/costmap",
        "nav_msgs::msg::dds_::OccupancyGrid_",
        OccupancyGrid::TYPE_HASH,
    );
    let grid: OccupancyGrid = within("the grid", async {
        let late = session
            .declare_subscriber(&grid_key)
            .history(
                HistoryConfig::default()
                    .detect_late_publishers()
                    .max_samples(1),
            )
            .await
            .unwrap();
        let sample = late.recv_async().await.unwrap();
        from_cdr::<OccupancyGrid>(&sample.payload().to_bytes()).unwrap()
    })
    .await;

    // The transform: optical frame -> farsight's own frame, the image's stamp, a unit
    // quaternion; the grid in the child frame, identity orientation.
    assert_eq!(transform.transforms.len(), 1);
    let stamped = &transform.transforms[0];
    assert_eq!(
        stamped.header, left_header,
        "the left image's stamp and frame"
    );
    assert_eq!(stamped.child_frame_id, "ugv1/farsight_ground");
    let q = stamped.transform.rotation;
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    assert!((norm - 1.0).abs() < 1e-9, "a unit quaternion: {q:?}");
    let camera_in_ground = tf::to_child(&stamped.transform, [0.0, 0.0, 0.0]);
    assert!(
        (camera_in_ground[2] - 1.2).abs() < 0.05 && camera_in_ground[0].abs() < 1e-9,
        "the scene's camera is 1.2 m above the ground, right over the origin: {camera_in_ground:?}"
    );
    assert_eq!(grid.header.frame_id, "ugv1/farsight_ground");
    assert_eq!(grid.header.stamp, stamp);
    assert_eq!(grid.info.origin.orientation, Quaternion::default());
    let costmap = convert::costmap(&grid);

    // The clouds: the left image's header, unorganised, x y z intensity.
    for c in [&obstacle_cloud, &ground_cloud] {
        assert_eq!(c.header, left_header);
        assert_eq!((c.height, c.point_step, c.is_dense), (1, 16, true));
    }
    let obstacle_points = cloud::read_points(&obstacle_cloud).expect("x y z intensity");
    let ground_points = cloud::read_points(&ground_cloud).expect("x y z intensity");
    let patch = 10; // the default patch_size
    let patches = (w / patch) * (h / patch);
    assert!(
        obstacle_points.len() + ground_points.len() <= patches,
        "at most one point per patch"
    );
    assert!(!obstacle_points.is_empty(), "the box");
    assert!(
        ground_points.len() > 50,
        "{} ground points",
        ground_points.len()
    );

    // Each point, projected with the frame's camera (f 500, principal point at the centre:
    // no camera_info came), lands on a patch of its class. A foot point is on its
    // patch's lower edge: a twentieth of a pixel up is on the patch.
    let (f, cx, cy) = (
        CAMERA.focal_px,
        (w as f64 - 1.0) / 2.0,
        (h as f64 - 1.0) / 2.0,
    );
    let code_at = |p: &[f32; 4]| {
        let [x, y, z] = [p[0], p[1], p[2]].map(f64::from);
        let (u, v) = (cx + f * x / z, cy + f * y / z - 0.05);
        let (col, row) = ((u + 0.5).floor() as usize, (v + 0.5).floor() as usize);
        assert!(col < w && row < h, "({u}, {v}) is in the image");
        mask.data[row * w + col]
    };
    for p in &obstacle_points {
        assert_eq!(code_at(p), OBSTACLE, "obstacle point {p:?}");
    }
    for p in &ground_points {
        assert_eq!(code_at(p), GROUND, "ground point {p:?}");
    }

    // Carried through the published transform into the grid's frame, each point lands
    // in a cell of its cost: an obstacle in an obstacle cell at least as costly, a
    // ground point in a known cell at least as costly (a cell keeps its highest cost).
    let to_ground =
        |p: &[f32; 4]| tf::to_child(&stamped.transform, [p[0], p[1], p[2]].map(f64::from));
    let (mut obstacles_in_grid, mut ground_in_grid) = (0, 0);
    for p in &obstacle_points {
        let [x, y, _] = to_ground(p);
        if let Some((col, row)) = costmap.cell_of(x, y) {
            let cell = costmap.get(col, row);
            assert!(
                cell >= 50 && f32::from(cell) >= p[3],
                "obstacle {p:?} in cell {cell}"
            );
            obstacles_in_grid += 1;
        }
    }
    for p in &ground_points {
        let [x, y, _] = to_ground(p);
        if let Some((col, row)) = costmap.cell_of(x, y) {
            let cell = costmap.get(col, row);
            assert!(
                cell >= 0 && f32::from(cell) >= p[3],
                "ground {p:?} in cell {cell}"
            );
            ground_in_grid += 1;
        }
    }
    assert!(
        obstacles_in_grid > 0 && ground_in_grid > 50,
        "{obstacles_in_grid} {ground_in_grid}"
    );

    // Nav2, as configured by the shipped params file: the ObstacleLayer's filters keep
    // every point on the grid, its marking makes the obstacles lethal and its clearing
    // the ground free; the StaticLayer reads the grid's obstacles as lethal and its
    // ground as passable.
    let yaml = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/ros2/nav2_params.yaml"
    ))
    .unwrap();
    let nav = nav2::Costmap::from_yaml(&yaml, "local_costmap");
    let obstacle_source = nav.source("/ugv1/farsight/obstacles");
    let ground_source = nav.source("/ugv1/farsight/ground");
    assert!(obstacle_source.marking && !obstacle_source.clearing);
    assert!(ground_source.clearing && !ground_source.marking);
    let in_grid = |points: &[[f32; 4]]| -> Vec<[f64; 3]> {
        points
            .iter()
            .map(to_ground)
            .filter(|p| costmap.cell_of(p[0], p[1]).is_some())
            .collect()
    };
    let (marked, cleared) = (in_grid(&obstacle_points), in_grid(&ground_points));
    let mut layer = nav2::Layer::new(
        costmap.resolution_m,
        costmap.width as usize,
        costmap.height as usize,
        [costmap.origin_x_m, costmap.origin_y_m],
    );
    layer.update(
        &nav,
        camera_in_ground,
        &[(obstacle_source, &marked), (ground_source, &cleared)],
    );
    for p in &marked {
        assert_eq!(
            layer.at(p[0], p[1]),
            Some(nav2::LETHAL_OBSTACLE),
            "obstacle {p:?}"
        );
    }
    let obstacle_cells: Vec<_> = marked
        .iter()
        .filter_map(|p| layer.cell(p[0], p[1]))
        .collect();
    for p in &cleared {
        if !obstacle_cells.contains(&layer.cell(p[0], p[1]).unwrap()) {
            assert_eq!(layer.at(p[0], p[1]), Some(nav2::FREE_SPACE), "ground {p:?}");
        }
    }
    // Nav2's per-source defaults (heights 0..0, obstacle range 2.5 m) would keep none
    // of these far points.
    let defaults = nav2::Source {
        min_obstacle_height: 0.0,
        max_obstacle_height: 0.0,
        obstacle_max_range: 2.5,
        raytrace_max_range: 3.0,
        ..obstacle_source.clone()
    };
    let mut with_defaults = layer.clone();
    with_defaults.cells.fill(nav2::NO_INFORMATION);
    with_defaults.update(&nav, camera_in_ground, &[(&defaults, &marked)]);
    assert!(
        with_defaults
            .cells
            .iter()
            .all(|&c| c != nav2::LETHAL_OBSTACLE)
    );
    // The StaticLayer's reading of every cell.
    for &value in &grid.data {
        let cost = nav.interpret(value);
        match value {
            -1 => assert_eq!(cost, nav2::NO_INFORMATION),
            v if v >= 50 => assert_eq!(cost, nav2::LETHAL_OBSTACLE, "{v}"),
            v => assert!(cost < 253, "{v} reads {cost}, below Nav2's inscribed cost"),
        }
    }
    // The trinary grid (`ros2_trinary_costmap`) with Nav2's defaults.
    let defaults = nav2::Costmap {
        lethal_cost_threshold: 100,
        trinary_costmap: true,
        track_unknown_space: true,
        ..nav.clone()
    };
    let mut trinary = grid.clone();
    convert::trinary(&mut trinary);
    for (&value, &original) in trinary.data.iter().zip(&grid.data) {
        let want = match original {
            -1 => nav2::NO_INFORMATION,
            v if v >= 50 => nav2::LETHAL_OBSTACLE,
            _ => nav2::FREE_SPACE,
        };
        assert_eq!(defaults.interpret(value), want);
    }

    // The graph: the clouds' publishers best effort, the transform's tf2's broadcaster QoS
    // (reliable, volatile, keep last 100).
    let tokens: Vec<String> = within("the liveliness tokens", async {
        let replies = session.liveliness().get("@ros2_lv/0/**").await.unwrap();
        let mut keys = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                keys.push(sample.key_expr().as_str().to_owned());
            }
        }
        keys
    })
    .await;
    let has = |suffix: String| tokens.iter().any(|t| t.ends_with(&suffix));
    for topic in ["obstacles", "ground"] {
        assert!(
            has(format!(
                "/MP/%/%/farsight/%ugv1%farsight%{topic}/{CLOUD}/{CLOUD_HASH}/2::,1:,:,:,,"
            )),
            "the {topic} cloud's publisher: {tokens:#?}"
        );
    }
    assert!(
        has(format!(
            "/MP/%/%/farsight/%tf/tf2_msgs::msg::dds_::TFMessage_/{TF_HASH}/::,100:,:,:,,"
        )),
        "the transform's publisher: {tokens:#?}"
    );
    server.shutdown().await;
}
