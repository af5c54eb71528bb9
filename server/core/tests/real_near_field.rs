//! The two profiles on real near-to-far frames: the KITTI 2015 fixtures' left images with
//! their lidar disparity kept to 15 m (what a vehicle whose stereo reaches 15 m sends),
//! scored against the hand labels of `tests/fixtures/realscenes/kitti2015_hand` over the
//! far field (every pixel without disparity), as `farsight-replay` scores the frames
//! `tests/realscenes/make_frames.py` writes.

use farsight_core::pipeline::{DisparityView, Images, Input, Pipeline, Rgb8};
use farsight_proto::pixels::{self, DEFAULT_MAX_PIXELS};
use farsight_proto::score::Confusion;
use farsight_proto::{Camera, DegenerateReason, ImageData, Params, Profile, Status};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015"
);
const HAND: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/realscenes/kitti2015_hand"
);

fn png(path: String) -> ImageData {
    ImageData::Png {
        data: std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}")),
    }
}

/// Frame `stem`'s image, its lidar disparity to `range_m` (every `row_step`-th row and
/// `col_step`-th column kept), and its hand labels.
fn frame(stem: &str, range_m: f64, steps: (usize, usize)) -> (pixels::Pixels, Vec<f32>, Vec<u8>) {
    let image = pixels::decode_rgb(
        &png(format!("{KITTI}/image_2/{stem}_10.png")),
        DEFAULT_MAX_PIXELS,
    )
    .unwrap();
    let lidar = pixels::decode_disparity(
        &png(format!("{KITTI}/disp_occ_0/{stem}_10.png")),
        DEFAULT_MAX_PIXELS,
    )
    .unwrap();
    let near = camera().disparity_at(range_m) as f32;
    let disparity = lidar
        .data
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let (u, v) = (i % lidar.width, i / lidar.width);
            let kept = v % steps.0 == 0 && u % steps.1 == 0;
            if kept && d >= near { d } else { f32::NAN }
        })
        .collect();
    let labels = std::fs::read(format!("{HAND}/{stem}.labels.png")).unwrap();
    let labels = pixels::decode_labels(&labels, DEFAULT_MAX_PIXELS)
        .unwrap()
        .data;
    (image, disparity, labels)
}

fn camera() -> Camera {
    Camera {
        cx_px: Some(609.5593),
        cy_px: Some(172.854),
        ..Camera::new(721.5377, 0.5327)
    }
}

/// The far-field G-means of one run, or the degenerate reason.
fn far_g_means(
    stem: &str,
    steps: (usize, usize),
    params: &Params,
) -> Result<f64, DegenerateReason> {
    let (image, disparity, labels) = frame(stem, 15.0, steps);
    let input = Input {
        images: Images::Disparity {
            image: Rgb8::from_pixels(&image),
            disparity: DisparityView {
                width: image.width,
                height: image.height,
                data: &disparity,
            },
        },
        camera: camera(),
    };
    let result = Pipeline::new().run(&input, params).unwrap();
    if result.status != Status::Ok {
        return Err(result.degenerate.unwrap().reason);
    }
    let mut far = Confusion::default();
    far.add(&result.mask, &labels, |i| disparity[i].is_nan());
    Ok(far.gmeans().unwrap())
}

#[test]
fn the_paper_profile_cannot_train_on_a_15_m_near_field_and_the_default_transfers() {
    let paper = Params {
        profile: Profile::Paper,
        ..Params::default()
    };
    for stem in ["000000", "000001"] {
        // The paper's 7 m near field holds none of the lidar points (they start at 5 m
        // but few are that near): no plane, no mask.
        assert!(far_g_means(stem, (1, 1), &paper).is_err(), "{stem}");
        let dense = far_g_means(stem, (1, 1), &Params::default()).unwrap();
        assert!(dense > 0.75, "{stem}: far-field G-means {dense}");
        // A scanning sensor's pattern: every 4th row, one column in three.
        let sparse = far_g_means(stem, (4, 3), &Params::default()).unwrap();
        assert!(sparse > 0.55, "{stem}: sparse far-field G-means {sparse}");
    }
}

#[test]
fn the_paper_profile_with_a_15_m_near_field_starves_where_the_default_does_not() {
    // Told the near range, the paper's patch rule still needs half of a patch's pixels
    // to keep a label: a sparse sensor's patches never do.
    let paper_15 = Params {
        profile: Profile::Paper,
        near_range_m: 15.0,
        ..Params::default()
    };
    assert_eq!(
        far_g_means("000000", (4, 3), &paper_15),
        Err(DegenerateReason::TooFewTrainingPatches)
    );
}
