//! Median matcher times at the sizes of issue 3: 640x480 with 64 and 128 disparities and
//! 1242x375 with 128 (KITTI 2015 000000_10; resized to 640x480 for that size), scalar vs AVX2
//! vs the best SIMD this CPU has, 1 vs 2 threads, and the matcher's buffer memory.
//!
//! `cargo bench -p farsight-core --bench stereo`. OpenCV's times come from
//! `tests/compare/stereo_opencv.py` (same images, run it right after for ratios).

use std::time::Instant;

use farsight_core::stereo::aggregate::{Isa, IsaLevel};
use farsight_core::stereo::{SgmMatcher, SgmParams, rgb_to_grey};
use farsight_proto::Params;

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015/"
);
const RUNS: usize = 7;

fn grey(path: &str, size: Option<(u32, u32)>) -> (usize, usize, Vec<u8>) {
    let mut rgb = image::open(format!("{KITTI}{path}"))
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .to_rgb8();
    if let Some((w, h)) = size {
        rgb = image::imageops::resize(&rgb, w, h, image::imageops::FilterType::Triangle);
    }
    let mut out = Vec::new();
    rgb_to_grey(rgb.as_raw(), &mut out);
    (rgb.width() as usize, rgb.height() as usize, out)
}

/// Median milliseconds of `runs` runs (after one warm-up run that sizes the buffers).
fn median_ms(
    matcher: &mut SgmMatcher,
    pool: &rayon::ThreadPool,
    runs: usize,
    frame: &Frame,
) -> f64 {
    let mut out = Vec::new();
    let mut run = || {
        let start = Instant::now();
        pool.install(|| {
            matcher.compute(
                &frame.params,
                &frame.left,
                &frame.right,
                frame.width,
                frame.height,
                &mut out,
            )
        })
        .expect("valid frame");
        start.elapsed().as_secs_f64() * 1e3
    };
    run();
    let mut times: Vec<f64> = (0..runs).map(|_| run()).collect();
    times.sort_by(f64::total_cmp);
    times[runs / 2]
}

struct Frame {
    params: SgmParams,
    left: Vec<u8>,
    right: Vec<u8>,
    width: usize,
    height: usize,
}

fn main() {
    let pools: Vec<rayon::ThreadPool> = [1, 2]
        .map(|n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .expect("thread pool")
        })
        .into();
    println!(
        "stereo matcher, median of {RUNS} runs (scalar: 3), ms; kernels: {:?}",
        Isa::detect().level()
    );
    println!(
        "| size | max disp | scalar 1 thread | AVX2 1 thread | SIMD 1 thread | SIMD 2 threads | SIMD speed-up | 2-thread speed-up | buffers MiB |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (size, max_disparity) in [(Some((640, 480)), 64), (Some((640, 480)), 128), (None, 128)] {
        let (width, height, left) = grey("image_2/000000_10.png", size);
        let (_, _, right) = grey("image_3/000000_10.png", size);
        let mut params = Params::default();
        params
            .set("max_disparity", &max_disparity.to_string())
            .expect("valid max_disparity");
        let frame = Frame {
            params: SgmParams::from_params(&params),
            left,
            right,
            width,
            height,
        };

        let mut scalar = SgmMatcher::with_isa(Isa::scalar());
        scalar.set_threads(1);
        let scalar_ms = median_ms(&mut scalar, &pools[0], 3, &frame);
        let mut avx2 = SgmMatcher::with_isa(Isa::at_most(IsaLevel::Avx2));
        avx2.set_threads(1);
        let avx2_ms = median_ms(&mut avx2, &pools[0], RUNS, &frame);
        let mut simd = SgmMatcher::default();
        simd.set_threads(1);
        let one_ms = median_ms(&mut simd, &pools[0], RUNS, &frame);
        let one_bytes = simd.buffer_bytes();
        let mut two = SgmMatcher::default();
        two.set_threads(2);
        let two_ms = median_ms(&mut two, &pools[1], RUNS, &frame);
        println!(
            "| {width}x{height} | {max_disparity} | {scalar_ms:.1} | {avx2_ms:.1} | {one_ms:.1} | {two_ms:.1} | {:.2}x | {:.2}x | {:.1} (2 threads {:.1}) |",
            scalar_ms / one_ms,
            one_ms / two_ms,
            one_bytes as f64 / (1 << 20) as f64,
            two.buffer_bytes() as f64 / (1 << 20) as f64,
        );
    }
}
