//! The ground plane on real street frames (KITTI 2015, lidar ground-truth disparity):
//! the road must win over hedges, walls and car sides, which hold more near-field pixels.

use farsight_core::pipeline::ground::{GroundScratch, RansacConfig, fit_ground_plane};
use farsight_core::pipeline::{FRAME_PLANE_STRIDE, frame_plane_iterations};
use farsight_proto::ImageData;
use farsight_proto::pixels::{DEFAULT_MAX_PIXELS, decode_disparity};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015"
);
const FOCAL: f64 = 721.5377;
const BASELINE: f64 = 0.5327;
/// KITTI's principal point (the 2011_09_26 colour-camera calibration, `P_rect_02`).
const PRINCIPAL_POINT: (f64, f64) = (609.5593, 172.854);
/// The image centre of a 1242x375 frame, which the older tests assumed.
const IMAGE_CENTRE: (f64, f64) = (620.5, 187.0);

fn config(max_tilt_deg: f64) -> RansacConfig {
    config_at(max_tilt_deg, IMAGE_CENTRE)
}

fn config_at(max_tilt_deg: f64, (cx_px, cy_px): (f64, f64)) -> RansacConfig {
    RansacConfig {
        iterations: 300,
        inlier_px: 1.0,
        seed: 1,
        max_tilt_deg,
        min_height_m: 0.3,
        max_height_m: 4.0,
        focal_px: FOCAL,
        baseline_m: BASELINE,
        cx_px,
        cy_px,
    }
}

fn fit_frame(frame: &str, config: &RansacConfig) -> farsight_core::pipeline::ground::GroundFit {
    let png = std::fs::read(format!("{KITTI}/disp_occ_0/{frame}.png")).unwrap();
    let disparity = decode_disparity(&ImageData::Png { data: png }, DEFAULT_MAX_PIXELS).unwrap();
    let mut scratch = GroundScratch::default();
    scratch.points.collect(
        &disparity.data,
        disparity.width,
        (FOCAL * BASELINE / 7.0) as f32,
    );
    fit_ground_plane(&mut scratch, config).unwrap_or_else(|| panic!("{frame}: no plane"))
}

/// The frame-wide fit (`FrameResult::frame_plane`): every valid pixel on every
/// `FRAME_PLANE_STRIDE`-th row and column, with the pipeline's share of the RANSAC
/// hypotheses, as the pipeline fits it.
fn fit_frame_wide(
    frame: &str,
    config: &RansacConfig,
) -> farsight_core::pipeline::ground::GroundFit {
    let png = std::fs::read(format!("{KITTI}/disp_occ_0/{frame}.png")).unwrap();
    let disparity = decode_disparity(&ImageData::Png { data: png }, DEFAULT_MAX_PIXELS).unwrap();
    let mut scratch = GroundScratch::default();
    scratch
        .points
        .collect_valid(&disparity.data, disparity.width, FRAME_PLANE_STRIDE);
    let config = RansacConfig {
        iterations: frame_plane_iterations(config.iterations),
        ..*config
    };
    fit_ground_plane(&mut scratch, &config).unwrap_or_else(|| panic!("{frame}: no plane"))
}

#[test]
fn the_frame_wide_fit_with_the_true_principal_point_gives_kittis_camera_height() {
    // KITTI's colour cameras are mounted 1.65 m above the road (Geiger et al., IJRR 2013).
    for frame in ["000000_10", "000001_10"] {
        let fit = fit_frame_wide(frame, &config_at(20.0, PRINCIPAL_POINT));
        println!(
            "{frame}: frame-wide fit, camera height {:.3} m",
            fit.camera_height_m
        );
        assert!(
            (fit.camera_height_m - 1.65).abs() < 0.05,
            "{frame}: {fit:?}"
        );
        assert!(fit.tilt_deg < 3.0, "{frame}: {fit:?}");
        // The near field alone (rows below ~340 at 7 m) leaves the slope loose: its fit
        // implies a camera 10-25 cm too high, with the true principal point or without.
        let near = fit_frame(frame, &config_at(20.0, PRINCIPAL_POINT));
        println!(
            "{frame}: near-field fit, camera height {:.3} m",
            near.camera_height_m
        );
        assert!(near.camera_height_m > 1.74, "{frame}: {near:?}");
    }
}

#[test]
fn the_road_is_the_ground_on_both_kitti_frames() {
    for frame in ["000000_10", "000001_10"] {
        let fit = fit_frame(frame, &config(20.0));
        // With the principal point assumed at the image centre (KITTI's is 14 rows
        // higher) the implied height is biased upwards, but the road still wins.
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
    let fit = fit_frame("000001_10", &config(25.0));
    assert!(fit.tilt_deg > 20.0, "{fit:?}");
}
