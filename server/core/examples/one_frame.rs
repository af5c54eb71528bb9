//! One learning cycle on a rectified stereo pair of PNG or JPEG files, with the library
//! alone (no service):
//!
//! ```text
//! cargo run --release -p farsight-core --example one_frame -- LEFT RIGHT FOCAL_PX BASELINE_M
//! ```
//!
//! Prints the support vectors, the ground plane and the share of each label in the mask.

use std::error::Error;
use std::path::Path;

use farsight_core::pipeline::{Images, Input, Pipeline, Rgb8};
use farsight_proto::pixels::{self, DEFAULT_MAX_PIXELS, Pixels};
use farsight_proto::{Camera, GROUND, ImageData, OBSTACLE, Params};

fn decode(path: &Path) -> Result<Pixels, Box<dyn Error>> {
    let data = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let image = match path.extension().and_then(|e| e.to_str()) {
        Some("jpg" | "jpeg") => ImageData::Jpeg { data },
        _ => ImageData::Png { data },
    };
    Ok(pixels::decode_rgb(&image, DEFAULT_MAX_PIXELS)
        .map_err(|e| format!("{}: {e}", path.display()))?)
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [left, right, focal, baseline] = args.as_slice() else {
        return Err("usage: one_frame LEFT RIGHT FOCAL_PX BASELINE_M".into());
    };
    let (left, right) = (decode(Path::new(left))?, decode(Path::new(right))?);
    let camera = Camera::new(focal.parse()?, baseline.parse()?);
    let input = Input {
        images: Images::Stereo {
            left: Rgb8::from_pixels(&left),
            right: Rgb8::from_pixels(&right),
        },
        camera,
    };
    let result = Pipeline::new().run(&input, &Params::default())?;
    let share =
        |code| result.mask.iter().filter(|&&c| c == code).count() as f64 / result.mask.len() as f64;
    println!("status: {:?}", result.status);
    println!("support vectors: {}", result.support_vectors);
    if let Some(plane) = &result.ground_plane {
        println!("camera height: {:.2} m", plane.camera_height_m);
    }
    println!(
        "mask: {:.1}% ground, {:.1}% obstacle, {:.0} ms",
        100.0 * share(GROUND),
        100.0 * share(OBSTACLE),
        result.timings_ms.total
    );
    Ok(())
}
