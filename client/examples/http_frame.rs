//! Sends one rectified stereo pair to a farsight server over HTTP (`POST /v1/frames`,
//! CBOR both ways, with [`HttpClient`]) and prints what came back.
//!
//! `cargo run -p farsight-client --example http_frame -- [URL [LEFT.png RIGHT.png FOCAL_PX BASELINE_M]]`
//!
//! Defaults: `http://127.0.0.1:8080` and the Middlebury Tsukuba pair of
//! `tests/fixtures/stereo/middlebury/tsukuba`. Exits non-zero on any error.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, bail};
use farsight_client::http::HttpClient;
use farsight_proto::{Camera, Frame, FrameImages, ImageData, Status};

const TSUKUBA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tests/fixtures/stereo/middlebury/tsukuba"
);

/// A PNG or JPEG file as the frame carries it (the server decodes it).
fn image(path: &str) -> anyhow::Result<ImageData> {
    let data = std::fs::read(path).with_context(|| format!("cannot read {path}"))?;
    Ok(if data.starts_with(&[0xFF, 0xD8]) {
        ImageData::Jpeg { data }
    } else {
        ImageData::Png { data }
    })
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let url = args.first().map_or("http://127.0.0.1:8080", String::as_str);
    let tsukuba = |name: &str| Path::new(TSUKUBA).join(name).display().to_string();
    let (left, right, camera) = match &args[..] {
        [] | [_] => (
            tsukuba("im3.png"),
            tsukuba("im4.png"),
            Camera::new(615.0, 0.1),
        ),
        [_, left, right, focal, baseline] => (
            left.clone(),
            right.clone(),
            Camera::new(focal.parse()?, baseline.parse()?),
        ),
        _ => bail!("usage: http_frame [URL [LEFT RIGHT FOCAL_PX BASELINE_M]]"),
    };
    let frame = Frame {
        vehicle: "example".into(),
        seq: 1,
        timestamp_ns: 0,
        camera,
        images: FrameImages::Stereo {
            left: image(&left)?,
            right: image(&right)?,
        },
        overrides: Default::default(),
    };
    let client = HttpClient::new(url)?.with_timeout(Duration::from_secs(60));
    let result = client.process(&frame).await?;
    let obstacle = result.mask.iter().filter(|&&code| code == 1).count();
    let status = match result.status {
        Status::Ok => "ok",
        Status::Degenerate => "degenerate",
    };
    println!(
        "{} seq {}: {status}, {}x{}, {} support vectors, {:.1}% of pixels obstacle, {:.0} ms",
        result.vehicle,
        result.seq,
        result.width,
        result.height,
        result.support_vectors,
        100.0 * obstacle as f64 / result.mask.len().max(1) as f64,
        result.timings_ms.total,
    );
    if let Some(plane) = &result.ground_plane {
        println!(
            "ground plane: camera {:.2} m above it, tilted {:.1} deg",
            plane.camera_height_m, plane.tilt_deg
        );
    }
    Ok(())
}
