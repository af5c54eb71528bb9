//! Helpers shared by the integration tests (included with `mod common;`).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use farsight_client::datasets::LabeledFrame;
use farsight_proto::{Camera, Frame, FrameImages, ImageData, pixels};

/// A fresh, empty scratch directory for one test.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("farsight-client-{test}-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The LAGR fixture folder.
pub fn lagr_fixture() -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
    ))
    .to_owned()
}

/// Camera of the tiny scene: near field (7 m) starts at disparity 200 * 0.1 / 7 = 2.86 px.
pub const TINY_CAMERA: Camera = Camera::new(200.0, 0.1);
/// Tiny scene width.
pub const TINY_W: usize = 160;
/// Tiny scene height.
pub const TINY_H: usize = 120;

/// A small outdoor-like scene: sky above row 40 (no disparity, unknown label), a textured
/// green ground plane `d = 0.1 * (v - 40)` below it (disparities carry up to 0.04 px of noise), and a red box (an obstacle at
/// disparity 8, 2 px or more above the ground's) in columns 60..90, rows 50..100. `seed` varies the
/// texture. Returns `(rgb, disparity, labels)`.
pub fn tiny_scene(seed: u32) -> (Vec<u8>, Vec<f32>, Vec<u8>) {
    let n = TINY_W * TINY_H;
    let (mut rgb, mut disparity, mut labels) = (vec![0u8; n * 3], vec![f32::NAN; n], vec![2u8; n]);
    let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    let mut noise = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        (state % 21) as i32 - 10
    };
    for v in 0..TINY_H {
        for u in 0..TINY_W {
            let i = v * TINY_W + u;
            let jitter = noise();
            // Stereo-like disparity noise in [-0.04, 0.04] px.
            let d_noise = noise() as f32 * 0.004;
            let shade = |c: i32| (c + jitter).clamp(0, 255) as u8;
            let in_box = (60..90).contains(&u) && (50..100).contains(&v);
            let (colour, d, label) = if in_box {
                ([shade(190), shade(40), shade(30)], 8.0 + d_noise, 1)
            } else if v > 40 {
                (
                    [shade(70), shade(130), shade(50)],
                    0.1 * (v as f32 - 40.0) + d_noise,
                    0,
                )
            } else {
                ([shade(120), shade(160), shade(230)], f32::NAN, 2)
            };
            rgb[i * 3..i * 3 + 3].copy_from_slice(&colour);
            disparity[i] = d;
            labels[i] = label;
        }
    }
    (rgb, disparity, labels)
}

/// The tiny scene as an image + disparity frame.
pub fn tiny_frame(seed: u32) -> LabeledFrame {
    let (rgb, disparity, labels) = tiny_scene(seed);
    LabeledFrame {
        name: format!("{seed:06}"),
        frame: Frame {
            vehicle: "tiny".into(),
            seq: seed as u64,
            timestamp_ns: 0,
            camera: TINY_CAMERA,
            images: FrameImages::Disparity {
                image: ImageData::Rgb8 {
                    width: TINY_W as u32,
                    height: TINY_H as u32,
                    data: rgb,
                },
                disparity: pixels::disparity_f32_le(TINY_W, TINY_H, &disparity),
            },
            overrides: Default::default(),
        },
        labels: Some(labels),
    }
}
