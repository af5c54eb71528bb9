//! A stereo pair goes through the matcher first, then the learning cycle: KITTI 2015
//! frame 000000 as the service receives it (two PNGs).

use farsight_core::pipeline::Pipeline;
use farsight_core::wire;
use farsight_proto::{Camera, Frame, FrameImages, ImageData, Params, Status};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015"
);

fn png(path: &str) -> ImageData {
    ImageData::Png {
        data: std::fs::read(format!("{KITTI}/{path}")).unwrap(),
    }
}

#[test]
fn a_kitti_stereo_pair_is_matched_then_classified() {
    let frame = Frame {
        vehicle: "kitti".into(),
        seq: 0,
        timestamp_ns: 0,
        camera: Camera::new(721.5377, 0.5327),
        images: FrameImages::Stereo {
            left: png("image_2/000000_10.png"),
            right: png("image_3/000000_10.png"),
        },
        overrides: Default::default(),
    };
    let r = wire::run_frame(&mut Pipeline::new(), &frame, &Params::default()).unwrap();
    assert_eq!(r.status, Status::Ok, "{:?}", r.degenerate);
    assert_eq!((r.width, r.height), (1242, 375));
    assert!(r.timings_ms.stereo > 0.0, "the matcher is its own stage");
    let plane = r.ground_plane.unwrap();
    // The road under a camera about 1.65 m high (principal point assumed central).
    assert!((1.4..2.1).contains(&plane.camera_height_m), "{plane:?}");
    assert!(plane.tilt_deg < 5.0, "{plane:?}");
    let c = r.label_counts;
    assert!(c.training_ground > 50 && c.training_obstacle > 10, "{c:?}");
    assert!(r.support_vectors > 0);
}
