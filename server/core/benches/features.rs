//! Feature extraction timings: CIE LAB, the Gabor bank and the whole of
//! `extract_features` (LAB + Gabor + patch statistics), single thread, on a real KITTI
//! image at 1242x375 and stretched to 640x480.
//!
//! `cargo bench -p farsight-core --bench features` prints the median of
//! [`RUNS`] runs per stage and size, wall clock and thread CPU time (after one warm-up run that sizes the scratch; later
//! runs do not allocate). The 640x480 image is a nearest-neighbour stretch,
//! `src(x * 1242 / 640, y * 375 / 480)`, which `tests/compare/features_opencv.py`
//! reproduces exactly.
//!
//! `-- --dump-features PATH` also writes the 640x480 features (3072 x 38, patch-major,
//! little-endian `f32`) to `PATH`, for that script's value comparison.

use std::hint::black_box;
use std::time::Instant;

use farsight_core::pipeline::features::gabor::GaborPyramid;
use farsight_core::pipeline::features::lab::{LabPlanes, srgb_to_lab};
use farsight_core::pipeline::features::{FeatureScratch, extract_features};
use farsight_core::pipeline::{PatchGrid, Rgb8};

/// Timed runs per figure.
const RUNS: usize = 21;
/// Patch side, as in the paper.
const PATCH: usize = 10;
const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015/image_2/000000_10.png"
);

/// Median wall-clock and thread-CPU milliseconds of [`RUNS`] calls of `f`, after one
/// warm-up call. The CPU figure leaves out time spent descheduled, which dominates the
/// wall figure on a shared, overloaded machine.
fn median_ms(mut f: impl FnMut()) -> (f64, f64) {
    f();
    let (mut wall, mut cpu): (Vec<f64>, Vec<f64>) = (0..RUNS)
        .map(|_| {
            let (start, start_cpu) = (Instant::now(), thread_cpu_s());
            f();
            let cpu = thread_cpu_s() - start_cpu;
            (start.elapsed().as_secs_f64() * 1e3, cpu * 1e3)
        })
        .unzip();
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    (wall[RUNS / 2], cpu[RUNS / 2])
}

/// CPU time of the calling thread, in seconds.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // Safety: `ts` is a valid, writable timespec, and CLOCK_THREAD_CPUTIME_ID is
    // supported by Linux; the return code is checked.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Nearest-neighbour stretch of an RGB image to `w x h`.
fn stretch(src: &image::RgbImage, w: u32, h: u32) -> Vec<u8> {
    let (sw, sh) = src.dimensions();
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let p = src.get_pixel(x * sw / w, y * sh / h);
            out.extend_from_slice(&p.0);
        }
    }
    out
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dump = args
        .iter()
        .position(|a| a == "--dump-features")
        .and_then(|i| args.get(i + 1));
    let kitti = image::open(KITTI)?.to_rgb8();
    let (kw, kh) = kitti.dimensions();
    let images = [
        ((640, 480), stretch(&kitti, 640, 480)),
        ((kw as usize, kh as usize), kitti.into_raw()),
    ];
    println!("farsight features, single thread, median of {RUNS} runs, ms (wall / thread CPU)");
    println!(
        "{:<10} {:>8} {:>15} {:>15} {:>15}",
        "size", "patches", "lab", "gabor", "total"
    );
    for ((w, h), data) in &images {
        let (w, h) = (*w, *h);
        let image = Rgb8 {
            width: w,
            height: h,
            data,
        };
        let grid = PatchGrid::new(w, h, PATCH);
        let mut lab = LabPlanes::default();
        let lab_ms = median_ms(|| srgb_to_lab(black_box(image), &mut lab));
        let mut bank = GaborPyramid::default();
        let gabor_ms = median_ms(|| bank.compute(black_box(lab.l()), w, h));
        let mut scratch = FeatureScratch::default();
        let mut out = Vec::new();
        let total_ms =
            median_ms(|| extract_features(black_box(image), grid, &mut scratch, &mut out));
        if let Some(path) = dump.filter(|_| (w, h) == (640, 480)) {
            let bytes: Vec<u8> = out.iter().flat_map(|v| v.to_le_bytes()).collect();
            std::fs::write(path, bytes)?;
        }
        let cell = |(wall, cpu): (f64, f64)| format!("{wall:.2} / {cpu:.2}");
        println!(
            "{:<10} {:>8} {:>15} {:>15} {:>15}",
            format!("{w}x{h}"),
            grid.len(),
            cell(lab_ms),
            cell(gabor_ms),
            cell(total_ms)
        );
    }
    Ok(())
}
