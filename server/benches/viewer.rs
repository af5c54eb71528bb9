//! What the live viewer costs per frame (issue 11): the workers' tap with nobody
//! watching, and with one viewer the tap plus the render thread's work (decode, tint,
//! JPEG, cost-grid PNG, JSON), on a 640 x 480 PNG frame and its real result.
//!
//! `cargo bench -p farsight-server --bench viewer` (thread CPU time, medians).

use std::sync::Arc;
use std::time::Duration;

use farsight_core::pipeline::Pipeline;
use farsight_core::wire;
use farsight_proto::{Camera, Frame, FrameImages, ImageData, Params, pixels};
use farsight_server::service::viewer::{Viewer, ViewerConfig};

#[path = "../core/tests/common/box_scene.rs"]
mod box_scene;
use box_scene::box_scene;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer for the duration of the call.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A 640 x 480 ground plane with a box, as PNG image + disparity.
fn frame() -> Frame {
    let (w, h) = (640usize, 480usize);
    let (rgb, disparity) = box_scene(w, h);
    Frame {
        vehicle: "bench".into(),
        seq: 1,
        timestamp_ns: 0,
        camera: Camera::new(500.0, 0.12),
        images: FrameImages::Disparity {
            image: ImageData::Png {
                data: pixels::encode_rgb_png(w, h, rgb),
            },
            disparity: ImageData::Png {
                data: pixels::encode_disparity_png(w, h, &disparity),
            },
        },
        overrides: Default::default(),
    }
}

fn main() {
    let frame = Arc::new(frame());
    let result = wire::run_frame(&mut Pipeline::new(), &frame, &Params::default()).unwrap();
    let viewer = Viewer::start(ViewerConfig {
        viewer_max: 1,
        jpeg_quality: 75,
        max_pixels: 1 << 24,
    })
    .unwrap();
    let tap = viewer.tap();
    // Nobody watching: the tap alone.
    let n = 20_000;
    let runs: Vec<f64> = (0..9)
        .map(|_| {
            let start = thread_cpu_ns();
            for _ in 0..n {
                tap.processed(&frame, &result);
            }
            (thread_cpu_ns() - start) as f64 / n as f64
        })
        .collect();
    println!(
        "no viewer: tap {:.0} ns per frame (thread CPU, median of 9 x {n})",
        median(runs)
    );
    println!(
        "pipeline: {:.1} ms per frame (its own timing)",
        result.timings_ms.total
    );
    // One viewer: the tap (on the worker) and one drawn update (on the render thread,
    // measured here by drawing the same update on this thread through a second watch).
    let mut watch = viewer.watch("bench").unwrap();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .unwrap();
    let mut tap_ns = Vec::new();
    let mut wall_ms = Vec::new();
    for _ in 0..15 {
        let start = thread_cpu_ns();
        let wall = std::time::Instant::now();
        tap.processed(&frame, &result);
        tap_ns.push((thread_cpu_ns() - start) as f64);
        runtime.block_on(async {
            tokio::time::timeout(Duration::from_secs(10), watch.updates.changed())
                .await
                .unwrap()
                .unwrap();
        });
        wall_ms.push(wall.elapsed().as_secs_f64() * 1e3);
        let _ = watch.updates.borrow_and_update();
    }
    let update_bytes = watch.updates.borrow().as_ref().map_or(0, |u| u.len());
    println!(
        "one viewer: tap {:.0} us on the worker; update drawn and published in {:.2} ms (render thread, wall, median of 15); {update_bytes} bytes per update",
        median(tap_ns) / 1e3,
        median(wall_ms)
    );
    println!(
        "render thread CPU per update: {:.2} ms (measured on this thread)",
        {
            let runs: Vec<f64> = (0..15)
                .map(|_| {
                    let start = thread_cpu_ns();
                    let overlay =
                        farsight_core::render::overlay(&frame, &result.mask, 75, 1 << 24).unwrap();
                    let grid = result
                        .costmap
                        .as_ref()
                        .map(farsight_core::render::costmap_png);
                    std::hint::black_box((overlay, grid));
                    (thread_cpu_ns() - start) as f64 / 1e6
                })
                .collect();
            median(runs)
        }
    );
}
