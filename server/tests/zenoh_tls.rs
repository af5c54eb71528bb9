//! The Zenoh front end over TLS: the server listens on a
//! `tls/127.0.0.1` endpoint with the test certificate of `tests/tls/`, a client trusting
//! the test CA gets its frame processed, and a client trusting another CA cannot connect.
//!
//! `cargo test -p farsight-server --test zenoh_tls`

use std::path::PathBuf;
use std::time::Duration;

use farsight_core::pipeline::FrameLimits;
use farsight_proto::{Camera, Frame, FrameImages, FrameResult, ImageData};
use farsight_server::service::workers::pipeline_factory;
use farsight_server::service::{RunningService, ServiceConfig};
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};

/// Generous bound for each step on a loaded machine.
const STEP: Duration = Duration::from_secs(60);

fn cert(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/tls")
        .join(name)
        .display()
        .to_string()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port()
}

/// A 40 x 40 grey frame with no valid disparity: processed to a degenerate result.
fn frame() -> Frame {
    Frame {
        vehicle: "ugv1".into(),
        seq: 3,
        timestamp_ns: 0,
        camera: Camera::new(400.0, 0.3),
        images: FrameImages::Disparity {
            image: ImageData::Gray8 {
                width: 40,
                height: 40,
                data: vec![128; 1600],
            },
            disparity: ImageData::DisparityF32Le {
                width: 40,
                height: 40,
                data: vec![0; 4 * 1600],
            },
        },
        overrides: Default::default(),
    }
}

/// A client session of `endpoint` trusting the CA in `ca`.
async fn client(endpoint: &str, ca: &str) -> zenoh::Result<zenoh::Session> {
    let args = ZenohArgs {
        connect: vec![endpoint.to_owned()],
        overrides: vec![format!(
            "transport/link/tls/root_ca_certificate=\"{}\"",
            cert(ca)
        )],
        ..ZenohArgs::default()
    };
    let config = build_config(&args, ZenohMode::Client, &[]).expect("client config");
    tokio::time::timeout(STEP, zenoh::open(config))
        .await
        .expect("the open ends")
}

#[tokio::test(flavor = "multi_thread")]
async fn frames_travel_over_tls_to_trusting_clients_only() {
    let port = free_port();
    let mut config = ServiceConfig::loopback(1);
    config.zenoh = Some(ZenohArgs {
        listen: vec![format!("tls/127.0.0.1:{port}")],
        overrides: vec![
            format!(
                "transport/link/tls/listen_certificate=\"{}\"",
                cert("server.pem")
            ),
            format!(
                "transport/link/tls/listen_private_key=\"{}\"",
                cert("server.key")
            ),
        ],
        ..ZenohArgs::default()
    });
    let service = tokio::time::timeout(
        STEP,
        RunningService::start(config, pipeline_factory(FrameLimits::default())),
    )
    .await
    .expect("the service starts in time")
    .expect("the service starts");

    let endpoint = format!("tls/localhost:{port}");
    let session = client(&endpoint, "ca.pem")
        .await
        .expect("a trusting client connects");
    let mut payload = Vec::new();
    ciborium::into_writer(&frame(), &mut payload).unwrap();
    let replies = session
        .get("farsight/ugv1/process")
        .payload(payload)
        .timeout(STEP)
        .await
        .unwrap();
    let reply = tokio::time::timeout(STEP, replies.recv_async())
        .await
        .expect("a reply in time")
        .expect("a reply");
    let sample = reply.into_result().expect("a result, not an error reply");
    let result: FrameResult = ciborium::from_reader(sample.payload().reader()).unwrap();
    assert_eq!((result.vehicle.as_str(), result.seq), ("ugv1", 3));
    assert_eq!(result.mask.len(), 1600);
    session.close().await.unwrap();

    // A client that does not trust the server's certificate never gets a session.
    assert!(client(&endpoint, "other-ca.pem").await.is_err());
    service.shutdown().await.expect("shutdown");
}
