//! The per-frame memory bound (`wire::check_limits`) against the allocator's
//! own count: for every case the bytes allocated at the peak of a run stay within the
//! bound computed beforehand, and the bound is not loose by more than a small factor.
//! After a frame over `KEEP_SCRATCH_BYTES` the pipeline holds no more than it did before
//! it; a smaller frame's buffers stay for the next one.
//!
//! One test, so that no other test's allocations run beside the count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use farsight_core::model_bank::{ModelBank, run_remembering};
use farsight_core::pipeline::budget::KEEP_SCRATCH_BYTES;
use farsight_core::pipeline::{FrameLimits, Pipeline};
use farsight_core::stereo::{self, SgmMatcher, SgmParams};
use farsight_core::wire;
use farsight_proto::pixels;
use farsight_proto::{Camera, Frame, FrameImages, ImageData, Memory, ParamValue, Params};

/// The system allocator, counting the bytes live now and at the peak.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(bytes: usize) {
    let now = LIVE.fetch_add(bytes, Ordering::SeqCst) + bytes;
    PEAK.fetch_max(now, Ordering::SeqCst);
}

// SAFETY: every call is passed on to `System` unchanged; the counters only observe it.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            // The old block counts until the new one exists (a moving realloc holds both).
            grew(new_size);
            LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015"
);

fn png(path: &str) -> ImageData {
    ImageData::Png {
        data: std::fs::read(format!("{KITTI}/{path}")).unwrap(),
    }
}

fn matched_disparity() -> ImageData {
    let grey = |path| {
        let rgb = pixels::decode_rgb(&png(path), u64::MAX).unwrap();
        let mut grey = Vec::new();
        stereo::rgb_to_grey(&rgb.data, &mut grey);
        (grey, rgb.width, rgb.height)
    };
    let (left, width, height) = grey("image_2/000000_10.png");
    let (right, ..) = grey("image_3/000000_10.png");
    let mut disparity = Vec::new();
    SgmMatcher::default()
        .compute(
            &SgmParams::from_params(&Params::default()),
            &left,
            &right,
            width,
            height,
            &mut disparity,
        )
        .unwrap();
    pixels::disparity_f32_le(width, height, &disparity)
}

fn kitti(stereo: bool, overrides: &[(&str, ParamValue)]) -> Frame {
    Frame {
        vehicle: "kitti".into(),
        seq: 0,
        timestamp_ns: 0,
        camera: Camera::new(721.5377, 0.5327),
        images: if stereo {
            FrameImages::Stereo {
                left: png("image_2/000000_10.png"),
                right: png("image_3/000000_10.png"),
            }
        } else {
            // The matcher's own disparity, raw f32: the fixture's ground truth is too
            // sparse for a near field.
            FrameImages::Disparity {
                image: png("image_2/000000_10.png"),
                disparity: matched_disparity(),
            }
        },
        overrides: overrides
            .iter()
            .map(|(k, v)| ((*k).to_owned(), v.clone()))
            .collect(),
    }
}

#[test]
fn every_frame_stays_within_its_memory_bound_and_large_scratch_is_freed() {
    use ParamValue::{Integer, Text};
    let cases: Vec<(&str, Frame)> = vec![
        ("stereo, defaults", kitti(true, &[])),
        (
            "stereo, 256 disparities, 8 paths",
            kitti(
                true,
                &[
                    ("max_disparity", Integer(256)),
                    ("sgm_directions", Integer(8)),
                ],
            ),
        ),
        (
            "stereo, 4 px patches, 5000 training patches, ensemble memory",
            kitti(
                true,
                &[
                    ("patch_size", Integer(4)),
                    ("max_training_patches", Integer(5000)),
                    ("memory", Text("ensemble".into())),
                ],
            ),
        ),
        ("disparity, defaults", kitti(false, &[])),
        (
            "disparity, 4 px patches, 5 cm cost grid, ensemble memory",
            kitti(
                false,
                &[
                    ("patch_size", Integer(4)),
                    ("costmap_resolution_m", ParamValue::Float(0.05)),
                    ("memory", Text("ensemble".into())),
                ],
            ),
        ),
    ];
    let memory = ModelBank::default();
    for (name, frame) in &cases {
        let mut params = Params::default();
        params.apply_overrides(&frame.overrides).unwrap();
        let unlimited = FrameLimits {
            max_pixels: u64::MAX,
            max_frame_bytes: u64::MAX,
        };
        let bound = wire::check_limits(frame, &params, unlimited).unwrap();
        // Three runs: with model memory on, the later ones recall the earlier models.
        let runs = if params.memory == Memory::None { 1 } else { 3 };
        let mut pipeline = Pipeline::new();
        let before = LIVE.load(Ordering::SeqCst);
        let mut peak = 0;
        for seq in 0..runs {
            let mut frame = frame.clone();
            frame.seq = seq;
            let base = LIVE.load(Ordering::SeqCst);
            PEAK.store(base, Ordering::SeqCst);
            let result =
                run_remembering(&mut pipeline, &memory, &frame, &Params::default(), &|| {
                    false
                })
                .unwrap();
            assert_eq!(result.status, farsight_proto::Status::Ok, "{name}");
            peak = peak.max(PEAK.load(Ordering::SeqCst) - base);
        }
        let held = LIVE.load(Ordering::SeqCst).saturating_sub(before);
        let mib = |b: u64| b as f64 / f64::from(1 << 20);
        println!(
            "{name}: peak {:.1} MiB, bound {:.1} MiB ({:.2}x), held after {:.1} MiB",
            mib(peak as u64),
            mib(bound),
            bound as f64 / peak as f64,
            mib(held as u64)
        );
        assert!(
            peak as u64 <= bound,
            "{name}: peak {peak} over the bound {bound}"
        );
        assert!(
            bound <= 3 * peak as u64,
            "{name}: the bound {bound} is over three times the peak {peak}"
        );
        if bound > KEEP_SCRATCH_BYTES {
            // Only the model memory's models (a few MiB at most) may stay.
            assert!(held < 8 << 20, "{name}: {held} bytes held after the frame");
        } else {
            assert!(
                held > 1 << 20,
                "{name}: the buffers stay warm ({held} bytes)"
            );
        }
        drop(pipeline);
    }
}
