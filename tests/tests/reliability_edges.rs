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

    /// Issue 24, item 1: 300 namespaces that each send one `camera_info` used to take
    /// every one of the node's 256 vehicle slots for good, so that a real vehicle's good
    /// pair was refused `overloaded` until a restart. Now the storm evicts only its own
    /// kind (unproven namespaces, least recently heard first): the vehicle served before
    /// it stays served, and a new one is served at once.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_namespace_storm_locks_out_no_vehicle() {
        let (mut config, endpoint) = with_zenoh_listener(test_config(1));
        config.ros2 = Some(Ros2Config {
            names: farsight_proto::ros2::names::Ros2Names::new(0, "").unwrap(),
            stamp_tolerance: Duration::from_millis(5),
        });
        let server = start_with(
            config,
            pipeline_factory(FrameLimits::default()),
            Some(endpoint.clone()),
        )
        .await;
        let client = zenoh_client(&endpoint, Duration::from_secs(30)).await;
        let session = client.session().clone();
        assert!(
            served(&session, "ugv1", TIMEOUT).await,
            "ugv1 is served before the storm"
        );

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
}
