//! Per-stage timings of the whole learning cycle on a 640x480 image + disparity frame
//! (the LAGR-format fixture `frame001.mat`: 3072 patches), one thread, from decoded
//! buffers (raw RGB and f32 disparity, so "decode" is a copy). Prints the median of
//! `FARSIGHT_BENCH_RUNS` (default 31) runs per stage, for the linear and the RBF kernel.
//! Then the cost of model memory: the RBF cycle with `memory = none` and with `ensemble`
//! over a bank of 10 past models (trained on the fixture's next 10 frames), in
//! alternating runs, and the bank's bytes.
//!
//! Run: `cargo bench -p farsight-tests --bench pipeline`.

use std::path::Path;

use farsight_client::datasets::Dataset;
use farsight_client::datasets::lagr::LagrDataset;
use std::time::Instant;

use farsight_proto::{Camera, Kernel, Memory, Params};
use farsight_server::memory::{ModelMemory, run_remembering};
use farsight_server::pipeline::Pipeline;

const LAGR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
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
    let frame = dataset.frame(0).expect("frame001.mat").frame;
    let mut pipeline = Pipeline::new();
    for kernel in [Kernel::Linear, Kernel::Rbf] {
        let params = Params {
            kernel,
            ..Params::default()
        };
        let warm = pipeline.run(&frame, &params).expect("frame runs");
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
                pipeline
                    .run(&frame, &params)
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
            pipeline.run(frame, params).expect("frame runs");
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
    let memory = ModelMemory::default();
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
        pipeline.run(frame, &none).expect("frame runs");
        plain.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let (r, _) = pipeline
            .run_with_memory(frame, &ensemble, &bank, &|| false)
            .expect("frame runs");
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
