//! Per-stage timings of the whole learning cycle on a 640x480 image + disparity frame
//! (the LAGR-format fixture `frame001.mat`: 3072 patches), one thread, from decoded
//! buffers (raw RGB and f32 disparity, so "decode" is a copy). Prints the median of
//! `FARSIGHT_BENCH_RUNS` (default 31) runs per stage, for the linear and the RBF kernel.
//! Then the cost of model memory: the RBF cycle with `memory = none` and with `ensemble`
//! over a bank of 10 past models (trained on the fixture's next 10 frames), in
//! alternating runs, and the bank's bytes. Then the default profile (`robust`) against
//! `profile=paper`, alternating, on the LAGR frame, on KITTI 2015 000000_10 as an image
//! with lidar disparity to 15 m (the real near-to-far frame; there the paper's cycle runs
//! with `near_range_m = 15` and `min_label_fraction = 0.2`, which make it train) and on
//! the KITTI stereo pair: `profile <case> paper median_ms P robust median_ms R ratio R/P`.
//!
//! Run: `cargo bench -p farsight-tests --bench pipeline`.
//!
//! Last, a stereo frame's latency with its match on one and on two cores (`-- --latency`
//! runs only that).
//!
//! `-- --compare DIR` runs only the cases `tests/compare/cycle_opencv_sklearn.py` puts
//! beside OpenCV + scikit-learn, and writes each case's mask to `DIR/<case>.mask` (one
//! label code a pixel, row-major): the two LAGR fixture frames (image + disparity, as
//! above) and KITTI 2015 000000_10 as a stereo pair (matched first), cropped to
//! 1240x360 (rows 15..375), so that its patches and pyramid levels divide exactly. Each
//! runs the paper's cycle with the cost grid off (the Python cycle has none) and on, then
//! the default parameters (`robust`, grid on); one line per case and setting:
//! `cycle <case> grid=<off|on|default> median_ms M min_ms m cpu_mean_ms C` (wall-clock
//! median and minimum, the thread's mean CPU time a cycle), then the stage medians.

use std::path::Path;

use farsight_client::datasets::Dataset;
use farsight_client::datasets::lagr::LagrDataset;
use std::time::Instant;

use farsight_core::model_bank::{ModelBank, run_remembering};
use farsight_core::pipeline::Pipeline;
use farsight_core::wire;
use farsight_proto::{
    Camera, Frame, FrameImages, ImageData, Kernel, Memory, Params, Profile, pixels,
};

const LAGR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
);

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let runs: usize = std::env::var("FARSIGHT_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(31);
    let camera = Camera::new(430.0, 0.12);
    let mut dataset = LagrDataset::open(Path::new(LAGR), camera).expect("LAGR fixture");
    let args: Vec<String> = std::env::args().collect();
    if let Some(dir) = args
        .iter()
        .position(|a| a == "--compare")
        .and_then(|i| args.get(i + 1))
    {
        compare(Path::new(dir), &mut dataset, runs);
        return;
    }
    if args.iter().any(|a| a == "--latency") {
        latency(runs);
        return;
    }
    let frame = dataset.frame(0).expect("frame001.mat").frame;
    let mut pipeline = Pipeline::new();
    for kernel in [Kernel::Linear, Kernel::Rbf] {
        let params = Params {
            kernel,
            ..Params::default()
        };
        let warm = wire::run_frame(&mut pipeline, &frame, &params).expect("frame runs");
        let c = warm.label_counts;
        println!(
            "pipeline kernel={kernel} {}x{} patches={} training_patches={} (ground {} / obstacle {}) support_vectors={}",
            warm.width,
            warm.height,
            warm.decision_values.len(),
            c.training_ground + c.training_obstacle,
            c.training_ground,
            c.training_obstacle,
            warm.support_vectors
        );
        let timings: Vec<_> = (0..runs)
            .map(|_| {
                wire::run_frame(&mut pipeline, &frame, &params)
                    .expect("frame runs")
                    .timings_ms
            })
            .collect();
        for (i, (stage, _)) in warm.timings_ms.stages().iter().enumerate() {
            let ms = median(timings.iter().map(|t| t.stages()[i].1).collect());
            println!("  {stage:<10} median_ms {ms:8.3}");
        }
    }
    costmap_cost(&frame, runs);
    memory_cost(&mut dataset, &frame, runs);
    profile_cost(&frame, runs);
    latency(runs);
}

/// KITTI 2015 000000_10 as a stereo pair, cropped to [`KITTI_CROP`].
fn kitti_stereo_frame() -> Frame {
    Frame {
        vehicle: "kitti".into(),
        seq: 0,
        timestamp_ns: 0,
        camera: Camera::new(721.5377, 0.5327),
        images: FrameImages::Stereo {
            left: kitti_crop("image_2/000000_10.png"),
            right: kitti_crop("image_3/000000_10.png"),
        },
        overrides: Default::default(),
    }
}

/// KITTI 2015 000000_10 as a real near-to-far frame: the left image and the lidar
/// disparity kept to 15 m (`tests/realscenes/make_frames.py`'s `near15`).
fn kitti_near_frame() -> Frame {
    let read = |path: &str| std::fs::read(format!("{KITTI}/{path}")).expect("KITTI fixture");
    let lidar = pixels::decode_disparity(
        &ImageData::Png {
            data: read("disp_occ_0/000000_10.png"),
        },
        pixels::DEFAULT_MAX_PIXELS,
    )
    .expect("KITTI disparity");
    let camera = Camera::new(721.5377, 0.5327);
    let near = camera.disparity_at(15.0) as f32;
    let disparity: Vec<f32> = lidar
        .data
        .iter()
        .map(|&d| if d >= near { d } else { f32::NAN })
        .collect();
    Frame {
        vehicle: "kitti".into(),
        seq: 0,
        timestamp_ns: 0,
        camera,
        images: FrameImages::Disparity {
            image: ImageData::Png {
                data: read("image_2/000000_10.png"),
            },
            disparity: pixels::disparity_f32_le(lidar.width, lidar.height, &disparity),
        },
        overrides: Default::default(),
    }
}

/// A stereo frame's latency with its match on 1 and on 2 row bands (a 2-thread pool: the
/// second core idle), alternating, wall-clock medians, under both profiles: `latency
/// <case> <profile> bands1_ms A bands2_ms B speedup A/B`.
fn latency(runs: usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    let stereo = kitti_stereo_frame();
    for (profile, params) in [
        (
            "paper",
            Params {
                profile: Profile::Paper,
                ..Params::default()
            },
        ),
        ("robust", Params::default()),
    ] {
        let mut pipelines = [1, 2].map(|bands| {
            let mut p = Pipeline::new();
            p.set_stereo_bands(bands);
            p
        });
        let mut times = [Vec::new(), Vec::new()];
        pool.install(|| {
            for _ in 0..=runs {
                for (pipeline, times) in pipelines.iter_mut().zip(&mut times) {
                    let t = Instant::now();
                    wire::run_frame(pipeline, &stereo, &params).expect("frame runs");
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
        });
        let [one, two] = times.map(|mut t| {
            t.remove(0); // the warm-up run, which sizes the buffers
            median(t)
        });
        println!(
            "latency kitti_000000_stereo {profile} bands1_ms {one:8.3} bands2_ms {two:8.3} speedup {:.2}",
            one / two
        );
    }
}

/// The default profile against `profile=paper`, alternating, wall-clock medians.
fn profile_cost(lagr: &Frame, runs: usize) {
    let paper = Params {
        profile: Profile::Paper,
        ..Params::default()
    };
    let robust = Params::default();
    let stereo = kitti_stereo_frame();
    // On the 15 m near field the paper's defaults train nothing (its 7 m near field holds
    // one class): beside the default it runs with the settings that make it train there.
    let paper_15 = Params {
        near_range_m: 15.0,
        min_label_fraction: 0.2,
        ..paper.clone()
    };
    let cases = [
        ("lagr_frame001", lagr.clone(), &paper),
        ("kitti_000000_near15", kitti_near_frame(), &paper_15),
        ("kitti_000000_stereo", stereo, &paper),
    ];
    let mut pipeline = Pipeline::new();
    for (name, frame, paper) in &cases {
        let (mut p_ms, mut r_ms) = (Vec::new(), Vec::new());
        for _ in 0..runs {
            for (params, times) in [(*paper, &mut p_ms), (&robust, &mut r_ms)] {
                let t = Instant::now();
                wire::run_frame(&mut pipeline, frame, params).expect("frame runs");
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let (p, r) = (median(p_ms), median(r_ms));
        println!(
            "profile {name} paper median_ms {p:8.3} robust median_ms {r:8.3} ratio {:.2}",
            r / p
        );
    }
}

/// The whole cycle with the cost grid on (its stage and the frame-wide ground refit it
/// needs) and off, alternating, wall-clock medians.
fn costmap_cost(frame: &farsight_proto::Frame, runs: usize) {
    let on = Params::default();
    let off = Params {
        costmap_enabled: false,
        ..Params::default()
    };
    let mut pipeline = Pipeline::new();
    let (mut with, mut without) = (Vec::new(), Vec::new());
    for _ in 0..runs {
        for (params, times) in [(&on, &mut with), (&off, &mut without)] {
            let t = Instant::now();
            wire::run_frame(&mut pipeline, frame, params).expect("frame runs");
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let (with, without) = (median(with), median(without));
    println!(
        "cost grid: off median_ms {without:8.3}, on median_ms {with:8.3}   (+{:.3} ms)",
        with - without
    );
}

/// `none` against `ensemble` with K = 10 on `frame`, alternating, wall-clock medians.
fn memory_cost(dataset: &mut LagrDataset, frame: &farsight_proto::Frame, runs: usize) {
    let ensemble = Params {
        memory: Memory::Ensemble,
        memory_k: 10,
        ..Params::default()
    };
    let memory = ModelBank::default();
    let mut pipeline = Pipeline::new();
    // Ten past models: the fixture's frames in turn, each with its own RANSAC seed.
    for k in 0..10 {
        let mut past = dataset
            .frame(k % dataset.len())
            .expect("a fixture frame")
            .frame;
        past.vehicle = frame.vehicle.clone();
        let seeded = Params {
            ransac_seed: k as u64 + 2,
            ..ensemble.clone()
        };
        run_remembering(&mut pipeline, &memory, &past, &seeded, &|| false).expect("frame runs");
    }
    let bank = memory.recall(&frame.vehicle, Instant::now());
    let usage = memory.usage();
    let none = Params::default();
    let (mut plain, mut voted) = (Vec::new(), Vec::new());
    let mut voters = 0;
    for _ in 0..runs {
        let t = Instant::now();
        wire::run_frame(&mut pipeline, frame, &none).expect("frame runs");
        plain.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let (r, _) =
            wire::run(&mut pipeline, frame, &ensemble, &bank, &|| false).expect("frame runs");
        voted.push(t.elapsed().as_secs_f64() * 1e3);
        voters = r.memory_models.len();
    }
    let (plain, voted) = (median(plain), median(voted));
    println!(
        "model memory: bank of {} models, {} bytes ({:.0} KiB a model); {voters} past models voted",
        usage.models,
        usage.bytes,
        usage.bytes as f64 / usage.models.max(1) as f64 / 1024.0
    );
    println!(
        "  memory=none     median_ms {plain:8.3}\n  memory=ensemble median_ms {voted:8.3}   (+{:.3} ms)",
        voted - plain
    );
}

const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/stereo/kitti2015");

/// The KITTI crop of `--compare`: columns `0..1240`, rows `15..375` (both sizes multiples
/// of 40, so that 10x10 patches and the pyramid's three halvings divide exactly).
const KITTI_CROP: (usize, usize, usize, usize) = (0, 15, 1240, 360);

/// One KITTI image, cropped to [`KITTI_CROP`], as a raw RGB buffer.
fn kitti_crop(path: &str) -> ImageData {
    let png = std::fs::read(format!("{KITTI}/{path}")).expect("KITTI fixture");
    let full = pixels::decode_rgb(&ImageData::Png { data: png }, pixels::DEFAULT_MAX_PIXELS)
        .expect("KITTI png");
    let (x0, y0, w, h) = KITTI_CROP;
    let mut data = Vec::with_capacity(w * h * 3);
    for y in y0..y0 + h {
        let row = (y * full.width + x0) * 3;
        data.extend_from_slice(&full.data[row..row + w * 3]);
    }
    ImageData::Rgb8 {
        width: w as u32,
        height: h as u32,
        data,
    }
}

/// CPU time of the calling thread in nanoseconds, from Linux's `/proc/thread-self/schedstat`
/// (as the `disparity` CLI reads it; 0 elsewhere).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// `--compare DIR`: the whole cycle on the comparison frames (module doc), wall-clock
/// median and minimum and mean thread CPU time of `runs` runs, grid off and on.
fn compare(dir: &Path, dataset: &mut LagrDataset, runs: usize) {
    let mut cases = vec![];
    for (i, name) in ["lagr_frame001", "lagr_frame002"].into_iter().enumerate() {
        cases.push((name, dataset.frame(i).expect("a LAGR fixture frame").frame));
    }
    cases.push(("kitti_000000_stereo", kitti_stereo_frame()));
    let mut pipeline = Pipeline::new();
    for (name, frame) in &cases {
        // The paper's cycle, the one the Python side writes, with the grid off and on;
        // then the default parameters (`robust`, grid on), which serve a user who sets
        // none (on a stereo pair: the half-size match).
        for (setting, paper, grid) in [
            ("off", true, false),
            ("on", true, true),
            ("default", false, true),
        ] {
            let params = Params {
                costmap_enabled: grid,
                profile: if paper {
                    Profile::Paper
                } else {
                    Profile::Robust
                },
                ..Params::default()
            };
            let warm = wire::run_frame(&mut pipeline, frame, &params).expect("frame runs");
            let (mut wall, mut stages) = (Vec::new(), Vec::new());
            let cpu = thread_cpu_ns();
            for _ in 0..runs {
                let t = Instant::now();
                let r = wire::run_frame(&mut pipeline, frame, &params).expect("frame runs");
                wall.push(t.elapsed().as_secs_f64() * 1e3);
                stages.push(r.timings_ms);
            }
            // The kernel updates a running thread's CPU time at scheduler ticks (4 ms
            // here), too coarse for one cycle: the mean over all runs is exact enough.
            let cpu_mean = (thread_cpu_ns() - cpu) as f64 / 1e6 / runs as f64;
            let min = wall.iter().copied().fold(f64::INFINITY, f64::min);
            println!(
                "cycle {name} grid={setting} median_ms {:.3} min_ms {min:.3} cpu_mean_ms {cpu_mean:.3}",
                median(wall),
            );
            for (i, (stage, _)) in warm.timings_ms.stages().iter().enumerate() {
                let ms = median(stages.iter().map(|t| t.stages()[i].1).collect());
                println!("  stage {stage:<10} median_ms {ms:8.3}");
            }
            if setting == "off" {
                let path = dir.join(format!("{name}.mask"));
                std::fs::write(&path, &warm.mask).expect("writing the mask");
                let c = warm.label_counts;
                println!(
                    "  result status={:?} width={} height={} support_vectors={} training_patches={} (ground {} / obstacle {}) mask={}",
                    warm.status,
                    warm.width,
                    warm.height,
                    warm.support_vectors,
                    c.training_ground + c.training_obstacle,
                    c.training_ground,
                    c.training_obstacle,
                    path.display()
                );
            }
        }
    }
}
