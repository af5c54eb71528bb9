//! The matcher on real pairs with ground truth (`tests/fixtures/stereo`), scored as in
//! issue 3: bad-2 over ground-truth pixels (a missing estimate counts as bad) and density,
//! both on columns `x >= max_disparity`.
//!
//! Each pair's thresholds are OpenCV's StereoSGBM scores on it (MODE_SGBM_3WAY, blockSize 5,
//! P1 = 8*cn*25, P2 = 32*cn*25, as printed by `tests/compare/stereo_opencv.py`), or our own
//! measured score plus a margin where that is tighter: the matcher with the default
//! parameters must stay at least as good and as dense as OpenCV.

use farsight_core::stereo::{SgmMatcher, SgmParams, rgb_to_grey};
use farsight_proto::Params;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/stereo/");

/// Ground-truth encodings.
#[derive(Clone, Copy)]
enum Truth {
    /// 8-bit PGM, disparity = value / scale, 0 = unknown (`zero_invalid`).
    Pgm { scale: f32, zero_invalid: bool },
    /// 16-bit PNG, disparity = value / 256, 0 = unknown.
    Kitti,
}

struct Case {
    name: &'static str,
    left: &'static str,
    right: &'static str,
    truth: &'static str,
    encoding: Truth,
    max_disparity: u32,
    /// Largest accepted bad-2 rate.
    max_bad2: f64,
    /// Smallest accepted density.
    min_density: f64,
}

// Measured (default parameters, one band): tsukuba 5.61 % / 99.9 %, venus 1.75 % / 100 %,
// KITTI 000000 10.86 % / 99.9 %, KITTI 000001 8.38 % / 99.9 %. OpenCV: 5.74 % / 99.05 %,
// 2.45 % / 99.51 %, 14.25 % / 93.48 %, 9.56 % / 94.72 %.
const CASES: [Case; 4] = [
    Case {
        name: "tsukuba",
        left: "middlebury/tsukuba/im3.png",
        right: "middlebury/tsukuba/im4.png",
        truth: "middlebury/tsukuba/disp3.pgm",
        encoding: Truth::Pgm {
            scale: 16.0,
            zero_invalid: true,
        },
        max_disparity: 64,
        max_bad2: 0.0574,
        min_density: 0.9905,
    },
    Case {
        name: "venus",
        left: "middlebury/venus/im2.png",
        right: "middlebury/venus/im6.png",
        truth: "middlebury/venus/disp2.pgm",
        encoding: Truth::Pgm {
            scale: 8.0,
            zero_invalid: false,
        },
        max_disparity: 64,
        max_bad2: 0.0200,
        min_density: 0.9951,
    },
    Case {
        name: "kitti 000000_10",
        left: "kitti2015/image_2/000000_10.png",
        right: "kitti2015/image_3/000000_10.png",
        truth: "kitti2015/disp_occ_0/000000_10.png",
        encoding: Truth::Kitti,
        max_disparity: 128,
        max_bad2: 0.1150,
        min_density: 0.9348,
    },
    Case {
        name: "kitti 000001_10",
        left: "kitti2015/image_2/000001_10.png",
        right: "kitti2015/image_3/000001_10.png",
        truth: "kitti2015/disp_occ_0/000001_10.png",
        encoding: Truth::Kitti,
        max_disparity: 128,
        max_bad2: 0.0900,
        min_density: 0.9472,
    },
];

fn grey(path: &str) -> (usize, usize, Vec<u8>) {
    let rgb = image::open(format!("{FIXTURES}{path}"))
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .to_rgb8();
    let mut out = Vec::new();
    rgb_to_grey(rgb.as_raw(), &mut out);
    (rgb.width() as usize, rgb.height() as usize, out)
}

/// Ground truth as disparities, NaN where unknown.
fn truth(case: &Case) -> (usize, usize, Vec<f32>) {
    let path = format!("{FIXTURES}{}", case.truth);
    match case.encoding {
        Truth::Pgm {
            scale,
            zero_invalid,
        } => {
            let (w, h, values) =
                read_pgm(&std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}")));
            let d = values
                .iter()
                .map(|&v| {
                    if v == 0 && zero_invalid {
                        f32::NAN
                    } else {
                        f32::from(v) / scale
                    }
                })
                .collect();
            (w, h, d)
        }
        Truth::Kitti => {
            let img = image::open(&path)
                .unwrap_or_else(|e| panic!("{path}: {e}"))
                .to_luma16();
            let d = img
                .as_raw()
                .iter()
                .map(|&v| {
                    if v == 0 {
                        f32::NAN
                    } else {
                        f32::from(v) / 256.0
                    }
                })
                .collect();
            (img.width() as usize, img.height() as usize, d)
        }
    }
}

/// A binary 8-bit PGM (`P5`); the `image` build here has no PNM decoder.
fn read_pgm(bytes: &[u8]) -> (usize, usize, Vec<u8>) {
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if bytes[pos] == b'#' {
            while bytes[pos] != b'\n' {
                pos += 1;
            }
            continue;
        }
        let start = pos;
        while !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(std::str::from_utf8(&bytes[start..pos]).unwrap().to_owned());
    }
    assert_eq!(fields[0], "P5");
    assert_eq!(fields[3], "255");
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    (w, h, bytes[pos + 1..pos + 1 + w * h].to_vec())
}

/// (bad-2, density) over columns `x >= from_x`.
fn score(disp: &[f32], truth: &[f32], width: usize, from_x: usize) -> (f64, f64) {
    let (mut gt, mut bad, mut cols, mut dense) = (0usize, 0usize, 0usize, 0usize);
    for (i, (&d, &t)) in disp.iter().zip(truth).enumerate() {
        if i % width < from_x {
            continue;
        }
        cols += 1;
        dense += usize::from(d.is_finite());
        if t.is_finite() {
            gt += 1;
            // A NaN estimate (missing) is bad.
            bad += usize::from(d.is_nan() || (d - t).abs() > 2.0);
        }
    }
    (bad as f64 / gt as f64, dense as f64 / cols as f64)
}

fn run(case: &Case, bands: usize) -> (f64, f64) {
    let (w, h, left) = grey(case.left);
    let (rw, rh, right) = grey(case.right);
    let (tw, th, gt) = truth(case);
    assert_eq!((w, h), (rw, rh), "{}", case.name);
    assert_eq!((w, h), (tw, th), "{}", case.name);
    let mut params = Params::default();
    params
        .set("max_disparity", &case.max_disparity.to_string())
        .unwrap();
    let mut matcher = SgmMatcher::default();
    matcher.set_threads(bands);
    let mut out = Vec::new();
    matcher
        .compute(
            &SgmParams::from_params(&params),
            &left,
            &right,
            w,
            h,
            &mut out,
        )
        .unwrap();
    score(&out, &gt, w, case.max_disparity as usize)
}

#[test]
fn every_pair_is_as_good_and_as_dense_as_opencv() {
    for case in &CASES {
        let (bad2, density) = run(case, 1);
        println!(
            "{}: bad-2 {:.2} %, density {:.2} %",
            case.name,
            100.0 * bad2,
            100.0 * density
        );
        assert!(
            bad2 <= case.max_bad2,
            "{}: bad-2 {bad2:.4} > {}",
            case.name,
            case.max_bad2
        );
        assert!(
            density >= case.min_density,
            "{}: density {density:.4} < {}",
            case.name,
            case.min_density
        );
    }
}

#[test]
fn two_bands_keep_the_quality() {
    for case in &CASES[2..] {
        let (bad2, density) = run(case, 2);
        assert!(
            bad2 <= case.max_bad2,
            "{}: bad-2 {bad2:.4} > {}",
            case.name,
            case.max_bad2
        );
        assert!(
            density >= case.min_density,
            "{}: density {density:.4} < {}",
            case.name,
            case.min_density
        );
    }
}
