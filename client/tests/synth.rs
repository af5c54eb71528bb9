//! The synthetic scene generator: determinism, sizes, label/disparity consistency, a real
//! stereo pair, and the faults of the measured disparity.

use farsight_client::datasets::synth::{
    BASELINE_M, MAX_FRAMES, Scenario, SynthDataset, SynthFrame, SynthFrameKind, SynthOptions,
};
use farsight_client::datasets::{Dataset, DatasetError};
use farsight_proto::pixels::{DEFAULT_MAX_PIXELS, decode_disparity, decode_rgb};
use farsight_proto::{FrameImages, GROUND, OBSTACLE, UNKNOWN};

fn options(frames: usize, seed: u64, width: usize, height: usize) -> SynthOptions {
    SynthOptions {
        frames,
        seed,
        kind: SynthFrameKind::Stereo,
        width,
        height,
    }
}

/// Bitwise equality of everything in two frames (NaN disparities compare equal).
fn same_frame(a: &SynthFrame, b: &SynthFrame) -> bool {
    let bits = |v: &[f32]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
    a.left == b.left
        && a.right == b.right
        && a.labels == b.labels
        && a.surface == b.surface
        && bits(&a.disparity) == bits(&b.disparity)
        && bits(&a.terrain_disparity) == bits(&b.terrain_disparity)
        && bits(&a.measured_disparity) == bits(&b.measured_disparity)
        && a.camera_centre() == b.camera_centre()
}

fn render(scenario: Scenario, opts: SynthOptions, index: usize) -> SynthFrame {
    SynthDataset::new(scenario, opts).render(index).unwrap()
}

#[test]
fn same_seed_gives_identical_frames_and_another_seed_different_ones() {
    for scenario in [Scenario::Ds1, Scenario::Ds3] {
        let a = render(scenario, options(8, 7, 96, 72), 5);
        let b = render(scenario, options(8, 7, 96, 72), 5);
        assert!(
            same_frame(&a, &b),
            "{scenario:?}: same seed, different frame"
        );
        // Frames do not depend on which frames were made before.
        let mut ds = SynthDataset::new(scenario, options(8, 7, 96, 72));
        let late = ds.frame(5).unwrap();
        ds.frame(1).unwrap();
        assert_eq!(ds.frame(5).unwrap().frame, late.frame);

        let c = render(scenario, options(8, 8, 96, 72), 5);
        let differing = a.left.iter().zip(&c.left).filter(|(x, y)| x != y).count();
        assert!(
            differing > a.left.len() / 2,
            "{scenario:?}: seeds 7 and 8 look alike"
        );
        assert_ne!(
            a.surface, c.surface,
            "{scenario:?}: seeds 7 and 8 have the same layout"
        );
    }
}

#[test]
fn frames_have_the_requested_count_size_and_kind() {
    let cases = [
        (Scenario::Ds1, SynthFrameKind::Stereo, 64, 48, 3),
        (Scenario::Ds2, SynthFrameKind::Disparity, 80, 40, 2),
        (Scenario::Ds3, SynthFrameKind::Disparity, 32, 24, 5),
        (Scenario::Ds4, SynthFrameKind::Stereo, 48, 64, 1),
        (Scenario::Ds4, SynthFrameKind::Disparity, 1, 1, 2),
    ];
    for (scenario, kind, w, h, frames) in cases {
        let mut ds = SynthDataset::new(
            scenario,
            SynthOptions {
                kind,
                ..options(frames, 1, w, h)
            },
        );
        assert_eq!(ds.name(), format!("synth:{}", scenario.name()));
        assert_eq!(ds.len(), frames);
        let camera = ds.camera();
        assert_eq!(camera.focal_px, 500.0 * w as f64 / 640.0);
        assert_eq!(camera.baseline_m, BASELINE_M);
        for i in 0..frames {
            let f = ds.frame(i).unwrap();
            assert_eq!(f.frame.seq, i as u64);
            assert_eq!(f.frame.vehicle, "synth");
            assert_eq!(f.frame.camera, camera);
            assert_eq!(f.labels.as_ref().unwrap().len(), w * h);
            let images = match (&f.frame.images, kind) {
                (FrameImages::Stereo { left, right }, SynthFrameKind::Stereo) => vec![left, right],
                (FrameImages::Disparity { image, disparity }, SynthFrameKind::Disparity) => {
                    let d = decode_disparity(disparity, DEFAULT_MAX_PIXELS).unwrap();
                    assert_eq!((d.width, d.height), (w, h));
                    vec![image]
                }
                (other, _) => panic!("{scenario:?} {kind:?}: wrong images {other:?}"),
            };
            for img in images {
                let px = decode_rgb(img, DEFAULT_MAX_PIXELS).unwrap();
                assert_eq!((px.width, px.height), (w, h));
            }
        }
        assert!(matches!(
            ds.frame(frames),
            Err(DatasetError::OutOfRange { index, len }) if index == frames && len == frames
        ));
    }
    let mut empty = SynthDataset::new(Scenario::Ds1, options(2, 1, 0, 10));
    assert!(matches!(empty.frame(0), Err(DatasetError::Format { .. })));
    assert_eq!(SynthOptions::default(), options(100, 1, 640, 480));
    let huge = SynthDataset::new(Scenario::Ds3, options(usize::MAX, 1, 8, 8));
    assert_eq!(huge.len(), MAX_FRAMES);
}

#[test]
fn labels_agree_with_geometry() {
    for scenario in Scenario::ALL {
        let opts = options(61, 3, 160, 120);
        let ds = SynthDataset::new(scenario, opts);
        let mut counts = [0usize; 3];
        for index in [0, 30, 60] {
            let f = ds.render(index).unwrap();
            let (w, h) = (f.width, f.height);
            for v in 0..h {
                for u in 0..w {
                    let i = v * w + u;
                    let (d, dt) = (f.disparity[i], f.terrain_disparity[i]);
                    match f.surface[i] {
                        OBSTACLE => {
                            // Obstacles stand in front of the ground behind them.
                            assert!(d > 0.0);
                            assert!(
                                dt.is_nan() || dt < d,
                                "{scenario:?} #{index} ({u},{v}): {d} vs ground {dt}"
                            );
                        }
                        GROUND => {
                            assert_eq!(d, dt);
                            let [x, y, z] = f.unproject(u, v, d);
                            let ground = ds.terrain_height(x, y);
                            assert!(
                                (z - ground).abs() < 0.02,
                                "{scenario:?} ({u},{v}): {z} vs {ground}"
                            );
                        }
                        code => {
                            // Sky: unknown, no valid disparity.
                            assert_eq!(code, UNKNOWN);
                            assert!(d.is_nan() && dt.is_nan());
                        }
                    }
                    // Labels: the surface, with unknown on silhouettes.
                    let label = f.labels[i];
                    assert!(label == f.surface[i] || label == UNKNOWN);
                    counts[label as usize] += 1;
                    if u + 1 < w && (f.surface[i] == OBSTACLE) != (f.surface[i + 1] == OBSTACLE) {
                        assert_eq!((label, f.labels[i + 1]), (UNKNOWN, UNKNOWN));
                    }
                }
            }
        }
        let total: usize = counts.iter().sum();
        assert!(
            counts[GROUND as usize] > total / 3,
            "{scenario:?}: {counts:?}"
        );
        assert!(
            counts[OBSTACLE as usize] > total / 200,
            "{scenario:?}: {counts:?}"
        );
        assert!(
            counts[UNKNOWN as usize] > total / 10,
            "{scenario:?}: {counts:?}"
        );
    }
}

/// Mean absolute RGB difference between left pixel `i` and the right image sampled
/// (linearly) at column `x`.
fn colour_error(f: &SynthFrame, i: usize, row: usize, x: f64) -> Option<f64> {
    let w = f.width;
    let x0 = x.floor();
    if x0 < 0.0 || x0 as usize + 1 >= w {
        return None;
    }
    let (c0, a) = (x0 as usize, x - x0);
    let mut err = 0.0;
    for c in 0..3 {
        let r0 = f.right[(row * w + c0) * 3 + c] as f64;
        let r1 = f.right[(row * w + c0 + 1) * 3 + c] as f64;
        err += (f.left[i * 3 + c] as f64 - (r0 * (1.0 - a) + r1 * a)).abs();
    }
    Some(err / 3.0)
}

fn percentile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p) as usize]
}

#[test]
fn left_pixels_match_the_right_image_at_their_exact_disparity() {
    for scenario in [Scenario::Ds1, Scenario::Ds4] {
        let f = render(scenario, options(21, 5, 320, 240), 20);
        let (w, h) = (f.width, f.height);
        let (mut right, mut wrong) = (Vec::new(), Vec::new());
        for v in 2..h - 2 {
            for u in 2..w - 2 {
                let i = v * w + u;
                let d = f.disparity[i] as f64;
                // Skip sky and pixels near a silhouette (possible occlusion in the right view).
                if d.is_nan()
                    || (0..=2 * d as usize + 4).any(|k| u >= k && f.surface[i - k] != f.surface[i])
                {
                    continue;
                }
                if let (Some(e), Some(bad)) = (
                    colour_error(&f, i, v, u as f64 - d),
                    colour_error(&f, i, v, u as f64 - d + 6.0),
                ) {
                    right.push(e);
                    wrong.push(bad);
                }
            }
        }
        assert!(
            right.len() > w * h / 3,
            "{scenario:?}: {} pixels",
            right.len()
        );
        let (median, p90) = (percentile(right.clone(), 0.5), percentile(right, 0.9));
        let wrong_median = percentile(wrong, 0.5);
        assert!(
            median < 3.0 && p90 < 8.0,
            "{scenario:?}: median {median}, p90 {p90}"
        );
        assert!(
            wrong_median > 1.5 * median,
            "{scenario:?}: off by 6 px {wrong_median} vs {median}"
        );
    }
}

#[test]
fn measured_disparity_is_smeared_at_obstacle_feet_noisy_and_sparse_far_away() {
    let ds = SynthDataset::new(Scenario::Ds3, options(80, 2, 320, 240));
    let near_d = ds.camera().disparity_at(7.0) as f32;
    // Over obstacle pixels 3..8 rows above where they stand on the ground: how far the
    // exact and the measured disparity stand out from the ground behind them.
    let (mut exact_rise, mut measured_rise, mut feet) = (0.0f64, 0.0f64, 0usize);
    let (mut near_err, mut far_err) = (Vec::new(), Vec::new());
    let (mut near_valid, mut near_n, mut far_valid, mut far_n) = (0, 0, 0, 0);
    for index in (0..80).step_by(8) {
        let f = ds.render(index).unwrap();
        let w = f.width;
        for v in 0..f.height - 8 {
            for u in 0..w {
                let i = v * w + u;
                let (d, m, dt) = (
                    f.disparity[i],
                    f.measured_disparity[i],
                    f.terrain_disparity[i],
                );
                if f.surface[i] == OBSTACLE && m > 0.0 && dt > 0.0 {
                    let above = (1..=8)
                        .find(|&k| f.surface[i + k * w] != OBSTACLE)
                        .unwrap_or(0);
                    if above >= 3 && f.surface[i + above * w] == GROUND {
                        let (edge, below) =
                            (f.disparity[i + (above - 1) * w], f.disparity[i + above * w]);
                        if (edge - below).abs() < 0.5 + 0.1 * below {
                            feet += 1;
                            exact_rise += (d - dt) as f64;
                            measured_rise += (m - dt) as f64;
                        }
                    }
                }
                if f.surface[i] == GROUND && f.surface[i + 3 * w] == GROUND {
                    let near = d >= near_d;
                    let (valid, n) = if near {
                        (&mut near_valid, &mut near_n)
                    } else {
                        (&mut far_valid, &mut far_n)
                    };
                    *n += 1;
                    if m > 0.0 {
                        *valid += 1;
                        let rel = ((m - d) / d).abs() as f64;
                        if near {
                            near_err.push(rel)
                        } else {
                            far_err.push(rel)
                        }
                    }
                }
            }
        }
    }
    assert!(feet > 100, "only {feet} foot pixels");
    assert!(
        measured_rise < 0.7 * exact_rise,
        "feet stand out by {measured_rise} measured, {exact_rise} exact, over {feet} pixels"
    );
    let (near_med, far_med) = (percentile(near_err.clone(), 0.5), percentile(far_err, 0.5));
    assert!(
        near_med > 0.001,
        "near-field disparity is not noisy: {near_med}"
    );
    assert!(
        far_med > 2.0 * near_med,
        "relative noise near {near_med}, far {far_med}"
    );
    let (near_density, far_density) = (
        near_valid as f64 / near_n as f64,
        far_valid as f64 / far_n as f64,
    );
    assert!(
        near_density > 0.6 && far_density < near_density,
        "density near {near_density}, far {far_density}"
    );
}

#[test]
fn disparity_frames_carry_the_measured_disparity() {
    let opts = SynthOptions {
        kind: SynthFrameKind::Disparity,
        ..options(4, 9, 64, 48)
    };
    let mut ds = SynthDataset::new(Scenario::Ds2, opts);
    let truth = ds.render(3).unwrap();
    let FrameImages::Disparity { image, disparity } = ds.frame(3).unwrap().frame.images else {
        panic!("not a disparity frame");
    };
    assert_eq!(
        decode_rgb(&image, DEFAULT_MAX_PIXELS).unwrap().data,
        truth.left
    );
    let d = decode_disparity(&disparity, DEFAULT_MAX_PIXELS)
        .unwrap()
        .data;
    for (got, want) in d.iter().zip(&truth.measured_disparity) {
        assert!(got == want || got.is_nan() && want.is_nan());
    }
    assert_eq!(ds.ground_truth_disparity(3).unwrap().len(), 64 * 48);
    assert!(
        ds.ground_truth_disparity(3)
            .unwrap()
            .iter()
            .zip(&truth.disparity)
            .all(|(a, b)| a == b || a.is_nan() && b.is_nan())
    );
}

/// Standard deviation of the grey level over ground pixels.
fn ground_contrast(f: &SynthFrame) -> f64 {
    let grey: Vec<f64> = (0..f.width * f.height)
        .filter(|&i| f.surface[i] == GROUND)
        .map(|i| (f.left[3 * i] as f64 + f.left[3 * i + 1] as f64 + f.left[3 * i + 2] as f64) / 3.0)
        .collect();
    let mean = grey.iter().sum::<f64>() / grey.len() as f64;
    (grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / grey.len() as f64).sqrt()
}

#[test]
fn overcast_is_flatter_and_scene_b_is_rougher_and_noisier() {
    let opts = options(31, 4, 160, 120);
    let frames: Vec<SynthFrame> = Scenario::ALL.iter().map(|&s| render(s, opts, 30)).collect();
    // Same place, two lightings.
    assert_eq!(frames[0].surface, frames[1].surface);
    assert_eq!(frames[2].surface, frames[3].surface);
    assert!(ground_contrast(&frames[1]) < ground_contrast(&frames[0]));
    assert!(ground_contrast(&frames[3]) < ground_contrast(&frames[2]));
    let dropouts = |f: &SynthFrame| {
        (0..f.width * f.height)
            .filter(|&i| f.surface[i] == GROUND && f.measured_disparity[i].is_nan())
            .count() as f64
            / f.surface.iter().filter(|&&s| s == GROUND).count() as f64
    };
    assert!(dropouts(&frames[2]) > dropouts(&frames[0]));
    // Scene B's ground is rougher: the terrain departs more from a plane along the path.
    let ds_a = SynthDataset::new(Scenario::Ds1, opts);
    let ds_b = SynthDataset::new(Scenario::Ds3, opts);
    let roughness = |ds: &SynthDataset| {
        (0..200)
            .map(|k| {
                let x = k as f64 * 0.25;
                let h = |x: f64| ds.terrain_height(x, 0.0);
                (h(x + 0.25) - 2.0 * h(x) + h(x - 0.25)).abs()
            })
            .sum::<f64>()
    };
    assert!(roughness(&ds_b) > 2.0 * roughness(&ds_a));
}
