//! Per-stage timings of the whole learning cycle on a 640x480 image + disparity frame
//! (the LAGR-format fixture `frame001.mat`: 3072 patches), one thread, from decoded
//! buffers (raw RGB and f32 disparity, so "decode" is a copy). Prints the median of
//! `FARSIGHT_BENCH_RUNS` (default 31) runs per stage, for the linear and the RBF kernel.
//!
//! Run: `cargo bench -p farsight-tests --bench pipeline`.

use std::path::Path;

use farsight_client::datasets::Dataset;
use farsight_client::datasets::lagr::LagrDataset;
use farsight_proto::{Camera, Kernel, Params};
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
}
