//! Reads the cost grid of one frame: sends an image and its disparity to a farsight
//! server over HTTP ([`HttpClient`]), then looks the grid up the way a planner does
//! (metres in the vehicle's ground frame to a cell, `-1` unknown, `0..=100` cost, `>= 50`
//! obstacle) and optionally writes it as a picture.
//!
//! `cargo run -p farsight-client --example cost_grid -- [URL [IMAGE DISP.png FOCAL_PX BASELINE_M [OUT.png]]]`
//!
//! Defaults: `http://127.0.0.1:8080` and KITTI 2015 frame `000000_10` of
//! `tests/fixtures/stereo/kitti2015` (its ground-truth disparity, a 16-bit PNG of
//! disparity x 256 as farsight reads it). Exits non-zero on any error.

use std::time::Duration;

use anyhow::{Context, bail};
use farsight_client::http::HttpClient;
use farsight_proto::costmap::{COST_OBSTACLE, COST_UNKNOWN};
use farsight_proto::{Camera, Frame, FrameImages, ImageData, pixels};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tests/fixtures/stereo/kitti2015"
);

fn png(path: &str) -> anyhow::Result<ImageData> {
    let data = std::fs::read(path).with_context(|| format!("cannot read {path}"))?;
    Ok(ImageData::Png { data })
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let url = args.first().map_or("http://127.0.0.1:8080", String::as_str);
    let (image, disparity, camera, out) = match &args[..] {
        [] | [_] => (
            format!("{KITTI}/image_2/000000_10.png"),
            format!("{KITTI}/disp_occ_0/000000_10.png"),
            Camera::new(721.5377, 0.5327),
            None,
        ),
        [_, image, disparity, focal, baseline, rest @ ..] if rest.len() <= 1 => (
            image.clone(),
            disparity.clone(),
            Camera::new(focal.parse()?, baseline.parse()?),
            rest.first().cloned(),
        ),
        _ => bail!("usage: cost_grid [URL [IMAGE DISP.png FOCAL_PX BASELINE_M [OUT.png]]]"),
    };
    let frame = Frame {
        vehicle: "example".into(),
        seq: 1,
        timestamp_ns: 0,
        camera,
        images: FrameImages::Disparity {
            image: png(&image)?,
            disparity: png(&disparity)?,
        },
        overrides: Default::default(),
    };
    let client = HttpClient::new(url)?.with_timeout(Duration::from_secs(60));
    let result = client.process(&frame).await?;
    let Some(grid) = &result.costmap else {
        bail!(
            "no cost grid: the frame has no ground plane, or the server's costmap_enabled is off"
        );
    };
    let count = |keep: fn(i8) -> bool| grid.data.iter().filter(|&&c| keep(c)).count();
    println!(
        "cost grid: {}x{} cells of {} m in {}, origin ({}, {}) m: {} free, {} obstacle, {} unknown",
        grid.width,
        grid.height,
        grid.resolution_m,
        grid.frame_id,
        grid.origin_x_m,
        grid.origin_y_m,
        count(|c| (0..COST_OBSTACLE).contains(&c)),
        count(|c| c >= COST_OBSTACLE),
        count(|c| c == COST_UNKNOWN),
    );
    // Straight ahead of the vehicle, every 5 m.
    for metres in [5.0, 10.0, 15.0, 20.0] {
        let cost = grid
            .cell_of(metres, 0.0)
            .map(|(col, row)| grid.get(col, row));
        let says = match cost {
            None => "off the grid".to_owned(),
            Some(COST_UNKNOWN) => "unknown".to_owned(),
            Some(c) if c >= COST_OBSTACLE => format!("obstacle (cost {c})"),
            Some(c) => format!("free (cost {c})"),
        };
        println!("  {metres:>4} m ahead: {says}");
    }
    if let Some(path) = out {
        let (width, height, rgb) = grid.picture();
        std::fs::write(&path, pixels::encode_rgb_png(width, height, rgb))
            .with_context(|| format!("cannot write {path}"))?;
        println!("wrote {path}");
    }
    Ok(())
}
