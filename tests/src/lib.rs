//! Shared helpers for farsight's end-to-end tests and benchmarks: a synthetic frame, a
//! service started in-process on loopback with its own ports, Zenoh sessions built by the
//! one config builder, and a timeout wrapper so every await is bounded.
//!
//! Modelled on zenoh's test helper: loopback endpoints only, scouting off, free ports
//! picked by binding port 0, and connectors closed before listeners.

pub mod fuzz;
pub mod nav2;
pub mod reliability;

use std::future::IntoFuture;
use std::net::TcpListener;
use std::time::Duration;

use farsight_client::zenoh::{ZenohClient, ZenohError};
use farsight_core::pipeline::FrameLimits;
use farsight_core::wire;
use farsight_proto::{Camera, Frame, FrameImages, FrameResult, ImageData, Timings, pixels};
use farsight_server::service::workers::{ProcessorFactory, pipeline_factory};
use farsight_server::service::{RunningService, ServiceConfig};
use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};

/// Upper bound of any single await in the tests.
pub const TIMEOUT: Duration = Duration::from_secs(60);

/// Awaits `future` (anything awaitable, e.g. a zenoh builder) for at most [`TIMEOUT`],
/// panicking with `what` past it.
pub async fn within<T>(what: &str, future: impl IntoFuture<Output = T>) -> T {
    tokio::time::timeout(TIMEOUT, future.into_future())
        .await
        .unwrap_or_else(|_| panic!("timed out: {what}"))
}

/// A free TCP port on 127.0.0.1 for a listener a test starts later (Zenoh binds its own
/// endpoint, so it cannot take a bound socket). Ports come from below the kernel's
/// ephemeral range: a port found free *inside* it, by `bind(0)`, can be taken by another
/// test's outgoing connection or `bind(0)` before the listener binds it (it happened in
/// CI: "Address already in use"). Each test process walks its own sequence from an
/// offset of its process id, and each port is checked free by binding it.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    const LOWEST: u32 = 10_000;
    let ephemeral_start = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<u32>().ok())
        .unwrap_or(32_768);
    if ephemeral_start > LOWEST + 1_000 {
        let span = ephemeral_start - LOWEST;
        let offset = std::process::id().wrapping_mul(97) % span;
        for _ in 0..span {
            let port = LOWEST + (offset + NEXT.fetch_add(1, Ordering::Relaxed)) % span;
            if TcpListener::bind(("127.0.0.1", port as u16)).is_ok() {
                return port as u16;
            }
        }
    }
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port()
}

/// The camera of [`scene`]: focal 500 px, baseline 0.12 m.
pub const CAMERA: Camera = Camera::new(500.0, 0.12);

/// A synthetic road scene of `width` x `height`: sky (no disparity) above the middle
/// row, a textured ground plane below it seen from 1.2 m, and a box obstacle standing
/// on the ground. Returns RGB bytes and the disparity (NaN = invalid).
pub fn scene(width: usize, height: usize) -> (Vec<u8>, Vec<f32>) {
    let horizon = height as f32 / 2.0;
    // Ground disparity d = baseline / camera height * (row - horizon).
    let slope = CAMERA.baseline_m as f32 / 1.2;
    let (box_x0, box_x1) = (width * 2 / 5, width * 11 / 20);
    let (box_y0, box_y1) = (height * 5 / 8, height * 7 / 8);
    let box_disparity = slope * (box_y1 as f32 - horizon);
    let mut rgb = Vec::with_capacity(width * height * 3);
    let mut disparity = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let noise =
                ((x as u32).wrapping_mul(73_856_093) ^ (y as u32).wrapping_mul(19_349_663)) % 29;
            let noise = noise as u8;
            let in_box = (box_x0..box_x1).contains(&x) && (box_y0..box_y1).contains(&y);
            let (pixel, d) = if in_box {
                let stripe = if (x / 4) % 2 == 0 { 30 } else { 0 };
                ([40 + noise, 110 + stripe + noise, 40], box_disparity)
            } else if (y as f32) > horizon {
                (
                    [150 + noise, 120 + noise, 80 + noise / 2],
                    slope * (y as f32 - horizon),
                )
            } else {
                ([120, 170, 230 + noise / 4], f32::NAN)
            };
            rgb.extend_from_slice(&pixel);
            // On the 1/256 grid of the 16-bit PNG encoding, so that PNG and raw f32
            // frames carry the same disparities.
            disparity.push((d * 256.0).round() / 256.0);
        }
    }
    (rgb, disparity)
}

/// The [`scene`] as an image + disparity frame, both PNG (the `curl -F` convention).
pub fn png_frame(vehicle: &str, seq: u64, width: usize, height: usize) -> Frame {
    let (rgb, disparity) = scene(width, height);
    Frame {
        vehicle: vehicle.into(),
        seq,
        timestamp_ns: 0,
        camera: CAMERA,
        images: FrameImages::Disparity {
            image: ImageData::Png {
                data: pixels::encode_rgb_png(width, height, rgb),
            },
            disparity: ImageData::Png {
                data: pixels::encode_disparity_png(width, height, &disparity),
            },
        },
        overrides: Default::default(),
    }
}

/// The [`scene`] as an image + disparity frame with raw buffers (RGB8, f32 disparity).
pub fn raw_frame(vehicle: &str, seq: u64, width: usize, height: usize) -> Frame {
    let (rgb, disparity) = scene(width, height);
    Frame {
        vehicle: vehicle.into(),
        seq,
        timestamp_ns: 0,
        camera: CAMERA,
        images: FrameImages::Disparity {
            image: ImageData::Rgb8 {
                width: width as u32,
                height: height as u32,
                data: rgb,
            },
            disparity: pixels::disparity_f32_le(width, height, &disparity),
        },
        overrides: Default::default(),
    }
}

/// `result` without its timings, which differ from run to run.
pub fn untimed(mut result: FrameResult) -> FrameResult {
    result.timings_ms = Timings::default();
    result
}

/// The in-process pipeline's result for `frame` with default parameters.
pub fn in_process(frame: &Frame) -> FrameResult {
    let mut pipeline = farsight_core::pipeline::Pipeline::new();
    let result = wire::run_frame(&mut pipeline, frame, &farsight_proto::Params::default())
        .expect("the in-process pipeline accepts the test frame");
    untimed(result)
}

/// A service under test and the Zenoh endpoint it listens on.
pub struct TestServer {
    /// The running service.
    pub service: RunningService,
    /// `tcp/127.0.0.1:PORT` of its Zenoh peer, when Zenoh is on.
    pub zenoh_endpoint: Option<String>,
}

impl TestServer {
    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("http://{}", self.service.http_addr())
    }

    /// Graceful shutdown, bounded.
    pub async fn shutdown(self) {
        within("service shutdown", self.service.shutdown())
            .await
            .expect("clean shutdown");
    }
}

/// The loopback test configuration: HTTP on port 0, `workers` workers, Zenoh off.
pub fn test_config(workers: usize) -> ServiceConfig {
    ServiceConfig::loopback(workers)
}

/// Turns Zenoh on in `config`: a peer listening on a fresh loopback port.
pub fn with_zenoh_listener(mut config: ServiceConfig) -> (ServiceConfig, String) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    config.zenoh = Some(ZenohArgs {
        listen: vec![endpoint.clone()],
        ..ZenohArgs::default()
    });
    (config, endpoint)
}

/// Starts the service with processors from `factory` (bounded).
pub async fn start_with(
    config: ServiceConfig,
    factory: ProcessorFactory,
    zenoh_endpoint: Option<String>,
) -> TestServer {
    let service = within("service start", RunningService::start(config, factory))
        .await
        .expect("the service starts");
    TestServer {
        service,
        zenoh_endpoint,
    }
}

/// Starts the real pipeline with `workers` workers, HTTP and a Zenoh peer on loopback.
pub async fn start(workers: usize) -> TestServer {
    let (config, endpoint) = with_zenoh_listener(test_config(workers));
    start_with(
        config,
        pipeline_factory(FrameLimits::default()),
        Some(endpoint),
    )
    .await
}

/// A Zenoh client (client mode) connected to `endpoint`, with a `timeout`.
pub async fn zenoh_client(endpoint: &str, timeout: Duration) -> ZenohClient {
    let args = ZenohArgs {
        connect: vec![endpoint.to_owned()],
        ..ZenohArgs::default()
    };
    open_zenoh_client(&args)
        .await
        .expect("the zenoh client opens")
        .with_timeout(timeout)
}

/// Opens a Zenoh client from `args`, within the test timeout; the open may fail (e.g.
/// refused credentials).
pub async fn open_zenoh_client(args: &ZenohArgs) -> Result<ZenohClient, ZenohError> {
    within("zenoh client open", ZenohClient::open(args)).await
}

/// A zenoh setting for sessions of tests that count every frame: a full transmit queue
/// waits up to 200 ms (not zenoh's 1 ms) before it drops a publication, so that a
/// loaded test machine does not lose frames in bursts.
pub const PATIENT_TX: &str =
    "transport/link/tx/queue/congestion_control/drop/wait_before_drop=200000";

/// A Zenoh router listening on `endpoint` (scouting off), for topology tests.
pub async fn zenoh_router(endpoint: &str) -> zenoh::Session {
    let args = ZenohArgs {
        listen: vec![endpoint.to_owned()],
        ..ZenohArgs::default()
    };
    let config = build_config(&args, ZenohMode::Router, &[]).expect("router config");
    within("zenoh router open", zenoh::open(config))
        .await
        .expect("the zenoh router opens")
}

/// A 1x1 all-ground result of `frame`'s vehicle and seq, made at once: what the fake
/// processors answer when the pipeline is not what a test exercises.
pub fn all_ground_result(frame: &Frame) -> FrameResult {
    FrameResult {
        vehicle: frame.vehicle.clone(),
        seq: frame.seq,
        status: farsight_proto::Status::Ok,
        degenerate: None,
        width: 1,
        height: 1,
        patch_size: 10,
        patches_x: 1,
        patches_y: 1,
        mask: vec![farsight_proto::GROUND],
        decision_values: vec![-1.0],
        support_vectors: 0,
        feature_names: Vec::new(),
        feature_weights: Vec::new(),
        ground_plane: None,
        frame_plane: None,
        label_counts: Default::default(),
        timings_ms: Timings::default(),
        skipped_frames: 0,
        costmap: None,
        model_source: None,
        memory_models: Vec::new(),
        own_weight: None,
    }
}

/// A processor that sleeps `delay`, panics on `seq == 666` and otherwise answers an
/// all-ground result of the frame's vehicle and seq: for queue, backpressure and panic
/// tests that must not depend on pipeline speed.
pub fn fake_processor(delay: Duration) -> ProcessorFactory {
    std::sync::Arc::new(move || -> farsight_server::service::workers::Processor {
        Box::new(
            move |frame: &Frame,
                  _: &farsight_proto::Params,
                  _: &farsight_core::model_bank::ModelBank,
                  _: &dyn Fn() -> bool| {
                std::thread::sleep(delay);
                if frame.seq == 666 {
                    panic!("injected panic on frame 666");
                }
                Ok(all_ground_result(frame))
            },
        )
    })
}

/// `frame` as CBOR.
pub fn cbor<T: serde::Serialize>(value: &T) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(value, &mut out).expect("CBOR encoding to memory cannot fail");
    out
}
