//! The ground plane on real street frames (KITTI 2015, lidar ground-truth disparity):
//! the road must win over hedges, walls and car sides, which hold more near-field pixels.

use farsight_proto::ImageData;
use farsight_proto::pixels::{DEFAULT_MAX_PIXELS, decode_disparity};
use farsight_server::pipeline::ground::{GroundScratch, RansacConfig, fit_ground_plane};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/fixtures/stereo/kitti2015"
);
const FOCAL: f64 = 721.5377;
const BASELINE: f64 = 0.5327;

fn config(max_tilt_deg: f64) -> RansacConfig {
    RansacConfig {
        iterations: 300,
        inlier_px: 1.0,
        seed: 1,
        max_tilt_deg,
        min_height_m: 0.3,
        max_height_m: 4.0,
        focal_px: FOCAL,
        baseline_m: BASELINE,
    }
}

#[test]
fn the_road_is_the_ground_on_both_kitti_frames() {
    for frame in ["000000_10", "000001_10"] {
        let png = std::fs::read(format!("{KITTI}/disp_occ_0/{frame}.png")).unwrap();
        let disparity =
            decode_disparity(&ImageData::Png { data: png }, DEFAULT_MAX_PIXELS).unwrap();
        let near = (FOCAL * BASELINE / 7.0) as f32;
        let mut scratch = GroundScratch::default();
        scratch
            .points
            .collect(&disparity.data, disparity.width, near);
        let fit = fit_ground_plane(
            &mut scratch,
            disparity.width,
            disparity.height,
            &config(20.0),
        )
        .unwrap_or_else(|| panic!("{frame}: no plane"));
        // KITTI's camera is about 1.65 m above a level road. The principal point is
        // assumed at the image centre (KITTI's is 14 rows higher), which biases the height.
        assert!(
            (1.5..2.0).contains(&fit.camera_height_m),
            "{frame}: {fit:?}"
        );
        assert!(fit.tilt_deg < 5.0, "{frame}: {fit:?}");
        assert!(fit.plane.b > 0.25 && fit.plane.b < 0.35, "{frame}: {fit:?}");
    }
}

#[test]
fn a_loose_tilt_bound_lets_the_hedge_win_on_frame_1() {
    // Why the default bound is 20 degrees: with 25, the slanted
    // face of the hedge on the right of frame 000001 holds more inliers than the road.
    let png = std::fs::read(format!("{KITTI}/disp_occ_0/000001_10.png")).unwrap();
    let disparity = decode_disparity(&ImageData::Png { data: png }, DEFAULT_MAX_PIXELS).unwrap();
    let mut scratch = GroundScratch::default();
    scratch.points.collect(
        &disparity.data,
        disparity.width,
        (FOCAL * BASELINE / 7.0) as f32,
    );
    let fit = fit_ground_plane(
        &mut scratch,
        disparity.width,
        disparity.height,
        &config(25.0),
    )
    .unwrap();
    assert!(fit.tilt_deg > 20.0, "{fit:?}");
}
