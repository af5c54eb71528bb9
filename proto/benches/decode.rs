//! Decoding a frame's images: farsight's decoders ([`pixels::decode_rgb`],
//! [`pixels::decode_disparity`], on the `image` crate, whose JPEG decoder wraps
//! `zune-jpeg` and whose PNG decoder is the `png` crate's) beside the `image` crate's own decode and the `zune-png` / `zune-jpeg`
//! decoders called directly, on the same bytes in alternating rounds, one thread. Prints
//! each decoder's median milliseconds and the ratio of farsight's to the fastest other
//! (at or below 1: farsight decodes at the best crate's speed).
//!
//! Inputs: KITTI 2015 000000_10's left image (1242x375 RGB PNG) and its lidar disparity
//! (16-bit grey PNG) from the fixtures, a 640x480 resize of the left image as PNG, and
//! both as JPEG (quality 90, written here with the `image` crate's encoder).
//!
//! Run: `cargo bench -p farsight-proto --bench decode` (`FARSIGHT_BENCH_RUNS`, default 31
//! runs a round, 5 rounds).

use std::io::Cursor;
use std::time::Instant;

use farsight_proto::{ImageData, pixels};
use image::ImageFormat;

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tests/fixtures/stereo/kitti2015/"
);
const ROUNDS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median milliseconds of `runs` calls of `f`.
fn time(runs: usize, mut f: impl FnMut()) -> f64 {
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

fn encode(image: &image::DynamicImage, format: ImageFormat) -> Vec<u8> {
    let mut bytes = Vec::new();
    match format {
        ImageFormat::Jpeg => image
            .write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(
                &mut bytes, 90,
            ))
            .expect("JPEG encodes"),
        _ => image
            .write_to(&mut Cursor::new(&mut bytes), format)
            .expect("PNG encodes"),
    }
    bytes
}

fn zune_png(bytes: &[u8]) -> usize {
    let mut decoder = zune_png::PngDecoder::new(zune_core::bytestream::ZCursor::new(bytes));
    match decoder.decode().expect("zune-png decodes") {
        zune_core::result::DecodingResult::U8(v) => v.len(),
        zune_core::result::DecodingResult::U16(v) => v.len(),
        _ => 0,
    }
}

fn zune_jpeg(bytes: &[u8]) -> usize {
    let mut decoder = zune_jpeg::JpegDecoder::new(zune_core::bytestream::ZCursor::new(bytes));
    decoder.decode().expect("zune-jpeg decodes").len()
}

fn main() {
    let runs: usize = std::env::var("FARSIGHT_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(31);
    let read = |path: &str| std::fs::read(format!("{KITTI}{path}")).expect("KITTI fixture");
    let left_png = read("image_2/000000_10.png");
    let disparity_png = read("disp_occ_0/000000_10.png");
    let left = image::load_from_memory(&left_png).expect("left image");
    let small = left.resize_exact(640, 480, image::imageops::FilterType::Triangle);
    let cases: Vec<(&str, Vec<u8>, bool)> = vec![
        ("1242x375 RGB PNG", left_png.clone(), false),
        ("1242x375 16-bit disparity PNG", disparity_png, false),
        ("640x480 RGB PNG", encode(&small, ImageFormat::Png), false),
        (
            "1242x375 RGB JPEG q90",
            encode(&left, ImageFormat::Jpeg),
            true,
        ),
        (
            "640x480 RGB JPEG q90",
            encode(&small, ImageFormat::Jpeg),
            true,
        ),
    ];
    println!("decode, one thread, median of {ROUNDS} rounds x {runs} runs, ms");
    println!("| input | bytes | farsight | image crate | zune direct | farsight / fastest other |");
    println!("|---|---|---|---|---|---|");
    for (name, bytes, jpeg) in cases {
        let disparity = name.contains("disparity");
        let data = if jpeg {
            ImageData::Jpeg {
                data: bytes.clone(),
            }
        } else {
            ImageData::Png {
                data: bytes.clone(),
            }
        };
        let (mut ours, mut crate_image, mut zune) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..ROUNDS {
            crate_image.push(time(runs, || {
                let decoded = image::load_from_memory(&bytes).expect("decodes");
                std::hint::black_box(if disparity {
                    decoded.into_luma16().into_raw().len()
                } else {
                    decoded.into_rgb8().into_raw().len()
                });
            }));
            ours.push(time(runs, || {
                if disparity {
                    pixels::decode_disparity(&data, pixels::DEFAULT_MAX_PIXELS).expect("decodes");
                } else {
                    pixels::decode_rgb(&data, pixels::DEFAULT_MAX_PIXELS).expect("decodes");
                }
            }));
            zune.push(time(runs, || {
                std::hint::black_box(if jpeg {
                    zune_jpeg(&bytes)
                } else {
                    zune_png(&bytes)
                });
            }));
        }
        let (ours, crate_image, zune) = (median(ours), median(crate_image), median(zune));
        println!(
            "| {name} | {} | {ours:.2} | {crate_image:.2} | {zune:.2} | {:.2}x |",
            bytes.len(),
            ours / crate_image.min(zune)
        );
    }
}
