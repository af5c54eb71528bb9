//! Whole learning cycles through `Pipeline::run` on scenes built here: an ordinary
//! frame, each kind of degenerate frame, and each kind of bad input.

use farsight_core::model_bank::{ModelBank, run_remembering};
use farsight_core::pipeline::{FrameError, FrameLimits, Pipeline};
use farsight_core::wire;
use farsight_proto::pixels::{self, PixelError};
use farsight_proto::{
    Camera, DegenerateReason, Frame, FrameImages, GROUND, ImageData, Labeling, Memory, MemoryModel,
    ModelSource, OBSTACLE, ParamValue, Params, Status, UNKNOWN, Weighting,
};

const W: usize = 320;
const H: usize = 240;
const CAMERA: Camera = Camera::new(300.0, 0.2);
const CAMERA_HEIGHT: f64 = 1.2;

/// A box standing on the ground: `depth` metres ahead, columns `x0..x1`, `height_m` tall.
struct Block {
    depth: f64,
    x0: usize,
    x1: usize,
    height_m: f64,
}

struct Scene {
    rgb: Vec<u8>,
    disparity: Vec<f32>,
    /// Ground-truth codes per pixel.
    truth: Vec<u8>,
}

fn noise(state: &mut u32) -> i32 {
    *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
    (*state >> 24) as i32 - 128
}

/// Level camera over flat green textured ground, blue sky, and brown textured blocks.
fn scene(blocks: &[Block]) -> Scene {
    let cy = (H as f64 - 1.0) / 2.0;
    let (f, b) = (CAMERA.focal_px, CAMERA.baseline_m);
    let mut s = Scene {
        rgb: vec![0; W * H * 3],
        disparity: vec![f32::NAN; W * H],
        truth: vec![UNKNOWN; W * H],
    };
    let mut state = 12345u32;
    for v in 0..H {
        for u in 0..W {
            let i = v * W + u;
            let ground_d = b / CAMERA_HEIGHT * (v as f64 - cy);
            let mut colour = if ground_d > 0.0 {
                s.disparity[i] = ground_d as f32;
                s.truth[i] = GROUND;
                [70, 140, 60]
            } else {
                [120, 170, 235]
            };
            for block in blocks {
                let d = f * b / block.depth;
                let foot = cy + f * CAMERA_HEIGHT / block.depth;
                let top = foot - f * block.height_m / block.depth;
                let inside =
                    (block.x0..block.x1).contains(&u) && (top..=foot).contains(&(v as f64));
                if inside && d as f32 >= s.disparity[i].max(0.0) {
                    s.disparity[i] = d as f32;
                    s.truth[i] = OBSTACLE;
                    colour = [150, 90, 40];
                }
            }
            let amplitude = if s.truth[i] == UNKNOWN { 0 } else { 25 };
            for (c, value) in colour.iter().enumerate() {
                let n = noise(&mut state) * amplitude / 128;
                s.rgb[i * 3 + c] = (*value + n).clamp(0, 255) as u8;
            }
        }
    }
    s
}

fn frame(rgb: Vec<u8>, disparity: &[f32]) -> Frame {
    Frame {
        vehicle: "test".into(),
        seq: 1,
        timestamp_ns: 0,
        camera: CAMERA,
        images: FrameImages::Disparity {
            image: ImageData::Rgb8 {
                width: W as u32,
                height: H as u32,
                data: rgb,
            },
            disparity: pixels::disparity_f32_le(W, H, disparity),
        },
        overrides: Default::default(),
    }
}

fn two_blocks() -> Vec<Block> {
    vec![
        // Near: inside the 7 m near field (d = 12 px > 8.6 px).
        Block {
            depth: 5.0,
            x0: 40,
            x1: 120,
            height_m: 1.0,
        },
        // Far: beyond stereo's near field, to be found by the learned model.
        Block {
            depth: 14.0,
            x0: 200,
            x1: 260,
            height_m: 1.5,
        },
    ]
}

#[test]
fn an_ordinary_frame_is_classified_near_and_far() {
    let s = scene(&two_blocks());
    for (labeling, weighting) in [
        (Labeling::Basic, Weighting::None),
        (Labeling::Confidence, Weighting::None),
        (Labeling::Confidence, Weighting::Saliency),
    ] {
        let params = Params {
            labeling,
            weighting,
            ..Params::default()
        };
        let r = wire::run_frame(
            &mut Pipeline::new(),
            &frame(s.rgb.clone(), &s.disparity),
            &params,
        )
        .unwrap();
        assert_eq!(r.status, Status::Ok, "{:?}", r.degenerate);
        assert_eq!(
            (r.width, r.height, r.patches_x, r.patches_y),
            (320, 240, 32, 24)
        );
        assert_eq!(r.mask.len(), W * H);
        assert_eq!(r.decision_values.len(), 32 * 24);
        assert_eq!(r.feature_weights.len(), 38);
        assert!(r.support_vectors > 0);
        let plane = r.ground_plane.unwrap();
        assert!(
            (plane.camera_height_m - CAMERA_HEIGHT).abs() < 0.05,
            "{plane:?}"
        );
        let c = r.label_counts;
        assert!(c.training_ground > 0 && c.training_obstacle > 0, "{c:?}");
        if labeling == Labeling::Confidence {
            assert!(
                c.kept_ground < c.basic_ground && c.kept_obstacle <= c.basic_obstacle,
                "{c:?}"
            );
        } else {
            assert_eq!(
                (c.kept_ground, c.kept_obstacle),
                (c.basic_ground, c.basic_obstacle)
            );
        }
        let mean_weight = r.feature_weights.iter().sum::<f32>() / 38.0;
        assert!((mean_weight - 1.0).abs() < 1e-4, "{mean_weight}");
        // The far block (rows 113..145) is classified from appearance alone; scored on the
        // patches wholly inside it.
        let far_block = |x: usize, y: usize| (210..250).contains(&x) && (120..140).contains(&y);
        let far_ground = |x: usize, y: usize| (130..170).contains(&y) && !(190..=270).contains(&x);
        let mut hits = [0usize; 4];
        for y in 0..H {
            for x in 0..W {
                let m = r.mask[y * W + x];
                if far_block(x, y) {
                    hits[0] += (m == OBSTACLE) as usize;
                    hits[1] += 1;
                }
                if far_ground(x, y) && s.truth[y * W + x] == GROUND {
                    hits[2] += (m == GROUND) as usize;
                    hits[3] += 1;
                }
            }
        }
        // The sky, above the ground plane's horizon, is never called ground.
        let sky = &r.mask[..100 * W];
        assert!(
            sky.iter().all(|&m| m != GROUND),
            "sky ({labeling}, {weighting})"
        );
        assert!(
            hits[0] * 10 >= hits[1] * 9,
            "far obstacle {hits:?} ({labeling}, {weighting})"
        );
        assert!(
            hits[2] * 10 >= hits[3] * 9,
            "far ground {hits:?} ({labeling}, {weighting})"
        );
    }
}

#[test]
fn degenerate_frames_have_a_reason_and_an_unknown_mask() {
    let s = scene(&two_blocks());
    let nothing = vec![f32::NAN; W * H];
    let wall = vec![20.0f32; W * H];
    let flat = scene(&[]);
    let mut sliver = vec![f32::NAN; W * H];
    // Three rows of 25 ground pixels: enough for a plane, too few for patches.
    for row in H - 3..H {
        let i = row * W;
        sliver[i..i + 25].copy_from_slice(&s.disparity[i..i + 25]);
    }
    for (name, disparity, want) in [
        ("no disparity", &nothing, DegenerateReason::NoNearField),
        ("only a wall", &wall, DegenerateReason::NoGroundPlane),
        ("flat ground", &flat.disparity, DegenerateReason::OneClass),
        ("a sliver", &sliver, DegenerateReason::TooFewTrainingPatches),
    ] {
        // Flat ground is one class without the horizon prior (which trains it:
        // `open_ground_trains_on_the_horizon_prior_and_the_sky_is_not_ground`).
        let params = Params {
            horizon_prior: false,
            ..Params::default()
        };
        let r = wire::run_frame(
            &mut Pipeline::new(),
            &frame(s.rgb.clone(), disparity),
            &params,
        )
        .unwrap();
        assert_eq!(r.status, Status::Degenerate, "{name}");
        let reason = r.degenerate.as_ref().map(|d| d.reason);
        assert_eq!(reason, Some(want), "{name}: {:?}", r.degenerate);
        assert!(r.mask.iter().all(|&m| m == UNKNOWN), "{name}");
        assert_eq!(r.mask.len(), W * H);
        assert!(r.decision_values.is_empty());
        assert_eq!(r.support_vectors, 0);
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let s = scene(&two_blocks());
    let mut p = Pipeline::new();
    let params = Params::default();

    let mut f = frame(s.rgb.clone(), &s.disparity);
    f.images = FrameImages::Disparity {
        image: ImageData::Png {
            data: b"junk".to_vec(),
        },
        disparity: pixels::disparity_f32_le(W, H, &s.disparity),
    };
    assert!(matches!(
        wire::run_frame(&mut p, &f, &params),
        Err(FrameError::Image {
            part: "image",
            source: PixelError::Undecodable { .. }
        })
    ));

    let mut f = frame(s.rgb.clone(), &s.disparity);
    f.images = FrameImages::Disparity {
        image: ImageData::Rgb8 {
            width: W as u32,
            height: H as u32,
            data: s.rgb.clone(),
        },
        disparity: pixels::disparity_f32_le(W, H - 1, &s.disparity[..W * (H - 1)]),
    };
    assert!(matches!(
        wire::run_frame(&mut p, &f, &params),
        Err(FrameError::SizeMismatch {
            part: "disparity",
            ..
        })
    ));

    let mut f = frame(s.rgb.clone(), &s.disparity);
    f.camera.baseline_m = 0.0;
    assert!(matches!(
        wire::run_frame(&mut p, &f, &params),
        Err(FrameError::Camera(_))
    ));

    let mut f = frame(s.rgb.clone(), &s.disparity);
    f.overrides.insert("svm_c".into(), ParamValue::Float(-1.0));
    assert!(matches!(
        wire::run_frame(&mut p, &f, &params),
        Err(FrameError::Params(_))
    ));

    let mut small = Pipeline::with_max_pixels(1000);
    let f = frame(s.rgb.clone(), &s.disparity);
    assert!(matches!(
        wire::run_frame(&mut small, &f, &params),
        Err(FrameError::Image {
            source: PixelError::TooLarge { .. },
            ..
        })
    ));
}

#[test]
fn every_stage_boundary_asks_whether_the_frame_is_still_wanted() {
    let s = scene(&two_blocks());
    let f = frame(s.rgb.clone(), &s.disparity);
    let params = Params::default();
    let mut p = Pipeline::new();
    let asked = std::cell::Cell::new(0);
    let count = || {
        asked.set(asked.get() + 1);
        false
    };
    let (full, _) = wire::run(&mut p, &f, &params, &[], &count).unwrap();
    assert_eq!(full.status, Status::Ok);
    // A "no longer wanted" at the k-th question stops the run there.
    let mut stopped_before = Vec::new();
    for k in 0..asked.get() {
        let n = std::cell::Cell::new(0);
        let abandoned = || {
            n.set(n.get() + 1);
            n.get() > k
        };
        match wire::run(&mut p, &f, &params, &[], &abandoned) {
            Err(FrameError::Abandoned { stage }) => stopped_before.push(stage),
            other => panic!("question {k}: {other:?}"),
        }
        assert_eq!(n.get(), k + 1, "no question after the stop");
    }
    assert_eq!(
        stopped_before,
        [
            "ground", "labels", "features", "saliency", "svm", "classify", "costmap"
        ]
    );
    // The pipeline is whole again afterwards.
    assert_eq!(
        wire::run_frame(&mut p, &f, &params).unwrap().mask,
        full.mask
    );
}

#[test]
fn a_frame_over_the_memory_budget_is_refused_before_its_images_are_decoded() {
    let (w, h) = (2000, 1500);
    let mut png = pixels::encode_rgb_png(w, h, vec![90; w * h * 3]);
    // Cut inside the image data: only the header is readable.
    png.truncate(200);
    let s = scene(&two_blocks());
    let mut f = frame(s.rgb, &s.disparity);
    f.images = FrameImages::Disparity {
        image: ImageData::Png { data: png },
        disparity: pixels::disparity_f32_le(1, 1, &[1.0]),
    };
    let mut p = Pipeline::with_limits(FrameLimits {
        max_frame_bytes: 64 << 20,
        ..FrameLimits::default()
    });
    match wire::run_frame(&mut p, &f, &Params::default()) {
        Err(e @ FrameError::OverBudget { needed, limit }) => {
            assert_eq!(limit, 64 << 20);
            assert!(needed > limit);
            assert!(e.to_string().contains("MiB of working memory"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    // Within the default budget the same file gets as far as its decoder.
    assert!(matches!(
        wire::run_frame(&mut Pipeline::new(), &f, &Params::default()),
        Err(FrameError::Image {
            part: "image",
            source: PixelError::Undecodable { .. }
        })
    ));
}

#[test]
fn overrides_apply_per_frame_and_runs_are_deterministic() {
    let s = scene(&two_blocks());
    let mut f = frame(s.rgb.clone(), &s.disparity);
    let mut p = Pipeline::new();
    let a = wire::run_frame(&mut p, &f, &Params::default()).unwrap();
    let b = wire::run_frame(&mut p, &f, &Params::default()).unwrap();
    assert_eq!(a.mask, b.mask);
    assert_eq!(a.decision_values, b.decision_values);
    f.overrides
        .insert("weighting".into(), ParamValue::Text("none".into()));
    let c = wire::run_frame(&mut p, &f, &Params::default()).unwrap();
    assert!(c.feature_weights.iter().all(|&w| w == 1.0));
    assert!(a.feature_weights.iter().any(|&w| w != 1.0));
}

#[test]
fn the_cost_grid_puts_near_and_far_obstacles_at_their_distance() {
    // A LAGR-style frame: disparity inside the 7 m near field only, so the far block at
    // 14 m is placed by the flat-ground rule and the near one at 5 m by its disparity.
    let s = scene(&two_blocks());
    let near_d = CAMERA.disparity_at(7.0) as f32;
    let near_only: Vec<f32> = s
        .disparity
        .iter()
        .map(|&d| if d >= near_d { d } else { f32::NAN })
        .collect();
    let r = wire::run_frame(
        &mut Pipeline::new(),
        &frame(s.rgb.clone(), &near_only),
        &Params::default(),
    )
    .unwrap();
    assert_eq!(r.status, Status::Ok, "{:?}", r.degenerate);
    let grid = r.costmap.expect("a frame with a ground plane has a grid");
    assert_eq!(grid.frame_id, "test/ground");
    assert_eq!(
        (grid.width, grid.height, grid.resolution_m),
        (200, 200, 0.2)
    );
    assert_eq!((grid.origin_x_m, grid.origin_y_m), (0.0, -20.0));
    assert!(r.timings_ms.costmap > 0.0);
    // Block columns in the ground frame (y = -X, X = (u - cx) Z / f): the near block
    // (u 40..120 at 5 m) spans y 0.66..1.99, the far one (u 200..260 at 14 m) y -4.69..-1.89.
    let near_block = |x: f64, y: f64| (4.4..5.6).contains(&x) && (0.4..2.2).contains(&y);
    // The far block's foot is found to within a patch row: 10 rows at 14 m span 12..18 m.
    // Placed at distance x, its columns (u 200..260, give or take a patch) span
    // y = -(u - 159.5) x / 300, plus a cell.
    let far_block = |x: f64, y: f64| {
        let (lo, hi) = (-110.5 * x / 300.0 - 0.2, -30.5 * x / 300.0 + 0.2);
        (11.5..18.5).contains(&x) && (lo..hi).contains(&y)
    };
    let (mut near, mut far, mut elsewhere, mut free) = (0, 0, Vec::new(), 0);
    for row in 0..grid.height as usize {
        for col in 0..grid.width as usize {
            let (x, y) = (
                grid.origin_x_m + (col as f64 + 0.5) * grid.resolution_m,
                grid.origin_y_m + (row as f64 + 0.5) * grid.resolution_m,
            );
            match grid.get(col, row) {
                c if c >= 50 && near_block(x, y) => near += 1,
                c if c >= 50 && far_block(x, y) => far += 1,
                c if c >= 50 => elsewhere.push((x, y, c)),
                c if c >= 0 => free += 1,
                _ => {}
            }
        }
    }
    assert!(near >= 5, "near block cells: {near}");
    assert!(far >= 5, "far block cells: {far}");
    assert!(elsewhere.is_empty(), "obstacles elsewhere: {elsewhere:?}");
    // Ground seen between and beyond the blocks is free.
    for (x, y) in [(3.0, 0.0), (10.0, 0.0), (10.0, -3.0), (25.0, 3.0)] {
        let (col, row) = grid.cell_of(x, y).unwrap();
        assert!(
            (0..50).contains(&grid.get(col, row)),
            "({x}, {y}) = {}",
            grid.get(col, row)
        );
    }
    assert!(free > 1000, "{free} free cells");
}

#[test]
fn the_cost_grid_follows_its_parameters_and_can_be_off() {
    let s = scene(&two_blocks());
    let mut params = Params::default();
    params
        .apply_assignments([
            "costmap_resolution_m=0.5",
            "costmap_range_m=30",
            "costmap_half_width_m=10",
        ])
        .unwrap();
    let r = wire::run_frame(
        &mut Pipeline::new(),
        &frame(s.rgb.clone(), &s.disparity),
        &params,
    )
    .unwrap();
    let grid = r.costmap.unwrap();
    assert_eq!(
        (grid.width, grid.height, grid.resolution_m, grid.origin_y_m),
        (60, 40, 0.5, -10.0)
    );
    params.set("costmap_enabled", "false").unwrap();
    let r = wire::run_frame(
        &mut Pipeline::new(),
        &frame(s.rgb.clone(), &s.disparity),
        &params,
    )
    .unwrap();
    assert_eq!(r.costmap, None);
    // A frame without a ground plane has no grid.
    let r = wire::run_frame(
        &mut Pipeline::new(),
        &frame(s.rgb, &vec![f32::NAN; W * H]),
        &Params::default(),
    )
    .unwrap();
    assert_eq!((r.status, r.costmap), (Status::Degenerate, None));
}

/// One frame through `run_remembering` with `memory` mode `mode`.
fn remembering(
    pipeline: &mut Pipeline,
    memory: &ModelBank,
    mode: Memory,
    seq: u64,
    s: &Scene,
) -> farsight_proto::FrameResult {
    // Without the horizon prior, flat ground alone is one class: a degenerate frame for
    // the memory to answer.
    let params = Params {
        memory: mode,
        horizon_prior: false,
        ..Params::default()
    };
    let mut f = frame(s.rgb.clone(), &s.disparity);
    f.seq = seq;
    run_remembering(pipeline, memory, &f, &params, &|| false).unwrap()
}

#[test]
fn open_ground_trains_on_the_horizon_prior_and_the_sky_is_not_ground() {
    let flat = scene(&[]);
    let f = frame(flat.rgb.clone(), &flat.disparity);
    let mut pipeline = Pipeline::new();
    let without = Params {
        horizon_prior: false,
        ..Params::default()
    };
    let r = wire::run_frame(&mut pipeline, &f, &without).unwrap();
    assert_eq!(
        r.degenerate.map(|d| d.reason),
        Some(DegenerateReason::OneClass)
    );
    let r = wire::run_frame(&mut pipeline, &f, &Params::default()).unwrap();
    assert_eq!(r.status, Status::Ok, "{:?}", r.degenerate);
    let c = r.label_counts;
    assert_eq!(c.training_obstacle, Params::default().min_class_patches);
    assert!(ground_found(&flat, &r.mask) > 0.9);
    // Above the horizon nothing is ground.
    let sky = (0..W * H).filter(|&i| flat.truth[i] == UNKNOWN);
    assert!(sky.clone().count() > 0);
    assert!(sky.into_iter().all(|i| r.mask[i] != GROUND));
}

/// Share of the truly-ground pixels below the horizon that the mask calls ground.
fn ground_found(s: &Scene, mask: &[u8]) -> f64 {
    let ground: Vec<usize> = (0..W * H).filter(|&i| s.truth[i] == GROUND).collect();
    ground.iter().filter(|&&i| mask[i] == GROUND).count() as f64 / ground.len() as f64
}

#[test]
fn a_degenerate_frame_is_answered_from_the_last_model_with_its_source_and_age() {
    let (mut pipeline, memory) = (Pipeline::new(), ModelBank::default());
    let good = scene(&two_blocks());
    let flat = scene(&[]);
    let first = remembering(&mut pipeline, &memory, Memory::Last, 1, &good);
    assert_eq!(first.status, Status::Ok);
    assert_eq!(first.model_source, Some(ModelSource::Frame));
    assert!(first.memory_models.is_empty());
    assert_eq!(memory.usage().models, 1);
    // Flat ground alone is one class: degenerate on its own, answered from memory.
    for (seq, age) in [(2, 1), (3, 2)] {
        let r = remembering(&mut pipeline, &memory, Memory::Last, seq, &flat);
        assert_eq!(r.status, Status::Ok, "{:?}", r.degenerate);
        assert_eq!(r.model_source, Some(ModelSource::Memory));
        let why = r.degenerate.as_ref().map(|d| d.reason);
        assert_eq!(why, Some(DegenerateReason::OneClass), "why it had no model");
        assert_eq!(r.support_vectors, 0);
        assert_eq!(r.own_weight, Some(0.0));
        assert_eq!(
            r.memory_models,
            [MemoryModel {
                age_frames: age,
                support_vectors: first.support_vectors,
                weight: 1.0,
            }]
        );
        assert_eq!(r.decision_values.len(), 32 * 24);
        let found = ground_found(&flat, &r.mask);
        assert!(found > 0.9, "the last model finds {found} of the ground");
    }
    // Without memory the same frame stays degenerate, and nothing is kept.
    let none = ModelBank::default();
    let r = remembering(&mut pipeline, &none, Memory::None, 4, &flat);
    assert_eq!((r.status, r.model_source), (Status::Degenerate, None));
    let r = remembering(&mut pipeline, &none, Memory::None, 5, &good);
    assert_eq!(r.model_source, Some(ModelSource::Frame));
    assert_eq!(none.usage().models, 0, "memory none keeps nothing");
}

#[test]
fn an_ensemble_frame_votes_with_its_past_models() {
    let (mut pipeline, memory) = (Pipeline::new(), ModelBank::default());
    let good = scene(&two_blocks());
    for seq in 1..=3 {
        remembering(&mut pipeline, &memory, Memory::Ensemble, seq, &good);
    }
    let r = remembering(&mut pipeline, &memory, Memory::Ensemble, 4, &good);
    assert_eq!(r.status, Status::Ok);
    assert_eq!(r.model_source, Some(ModelSource::FrameAndMemory));
    let ages: Vec<u32> = r.memory_models.iter().map(|m| m.age_frames).collect();
    assert_eq!(ages, [1, 2, 3], "the bank's models, newest first");
    // The same scene: every model explains the near field alike and weighs alike.
    let total = r.own_weight.unwrap() + r.memory_models.iter().map(|m| m.weight).sum::<f32>();
    assert!((total - 1.0).abs() < 1e-5, "weights sum to 1: {total}");
    assert!(
        r.memory_models
            .iter()
            .all(|m| (m.weight - 0.25).abs() < 0.05)
    );
    // The vote of clamped decisions stays in [-1, 1] and finds the ground.
    assert!(r.decision_values.iter().all(|d| (-1.0..=1.0).contains(d)));
    assert!(ground_found(&good, &r.mask) > 0.9);
    // A degenerate frame is classified by the bank alone.
    let flat = scene(&[]);
    let r = remembering(&mut pipeline, &memory, Memory::Ensemble, 5, &flat);
    assert_eq!(
        (r.status, r.model_source),
        (Status::Ok, Some(ModelSource::Memory))
    );
    assert_eq!(r.memory_models.len(), 4);
    assert!(ground_found(&flat, &r.mask) > 0.9);
}
