//! farsight's ROS 2 CDR against messages written by the Python `rosbags` package
//! (`tests/fixtures/ros2/` and `golden/ros2/`, see their READMEs): every file decodes
//! to the values it was written from, and those values encode to the same bytes.
#![cfg(feature = "ros2")]

use std::path::PathBuf;

use farsight_proto::ros2::msg::{
    CameraInfo, CompressedImage, DisparityImage, Header, Image, MapMetaData, Message,
    OccupancyGrid, Point, PointCloud2, PointField, Pose, Quaternion, RegionOfInterest, StringMsg,
    TFMessage, Time, Transform, TransformStamped, Vector3, from_cdr, to_cdr,
};
use farsight_proto::ros2::{cloud, convert, tf};
use farsight_proto::{Camera, Costmap, ImageData};

fn shared(name: &str) -> Vec<u8> {
    read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/ros2")
            .join(name),
    )
}

fn ours(name: &str) -> Vec<u8> {
    read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/golden/ros2")
            .join(name),
    )
}

fn read(path: PathBuf) -> Vec<u8> {
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Decodes `bytes` to `expected` and encodes `expected` to `bytes`.
fn both_ways<M: Message + PartialEq + std::fmt::Debug>(bytes: &[u8], expected: &M) {
    let decoded: M = from_cdr(bytes).expect("the golden message decodes");
    assert_eq!(&decoded, expected, "decoded {}", M::TYPE_NAME);
    assert_eq!(to_cdr(expected), bytes, "encoded {}", M::TYPE_NAME);
}

fn header(frame_id: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 123_456_789,
        },
        frame_id: frame_id.into(),
    }
}

fn kitti_info(tx: f64) -> CameraInfo {
    let (f, cx, cy) = (721.5377, 609.5593, 172.854);
    CameraInfo {
        header: header("ugv1/left_camera"),
        height: 375,
        width: 1242,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [f, 0.0, cx, tx, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

#[test]
fn images_match_rosbags() {
    let mono = Image {
        header: header("ugv1/left_camera"),
        height: 3,
        width: 4,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 4,
        data: vec![0, 0, 1, 2, 0, 1, 1, 2, 0, 0, 0, 2],
    };
    both_ways(&shared("image_mono8.cdr"), &mono);
    // The colour mask of those codes (issue 23: the mono8 codes render black).
    let colour = Image {
        encoding: "rgb8".into(),
        step: 12,
        data: [0u8, 0, 1, 2, 0, 1, 1, 2, 0, 0, 0, 2]
            .iter()
            .flat_map(|&c| [[0, 200, 0], [230, 0, 0], [128, 128, 128]][c as usize])
            .collect(),
        ..mono.clone()
    };
    both_ways(&shared("mask_colour.cdr"), &colour);
    assert_eq!(convert::mask_colour(&mono), colour);
    let rgb = Image {
        height: 2,
        width: 2,
        encoding: "rgb8".into(),
        step: 6,
        data: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30],
        ..mono.clone()
    };
    both_ways(&shared("image_rgb8.cdr"), &rgb);
    assert_eq!(
        convert::image_data(&rgb, 100).unwrap(),
        ImageData::Rgb8 {
            width: 2,
            height: 2,
            data: rgb.data.clone()
        }
    );
    let bgr = Image {
        encoding: "bgr8".into(),
        step: 8,
        data: vec![1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0],
        ..rgb
    };
    both_ways(&ours("image_bgr8_padded.cdr"), &bgr);
    assert_eq!(
        convert::image_data(&bgr, 100).unwrap(),
        ImageData::Rgb8 {
            width: 2,
            height: 2,
            data: vec![3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]
        }
    );
}

#[test]
fn camera_infos_match_rosbags_and_give_the_kitti_camera() {
    let left = kitti_info(0.0);
    let right = kitti_info(-721.5377 * 0.5327);
    both_ways(&shared("camera_info_left_kitti.cdr"), &left);
    both_ways(&shared("camera_info_right_kitti.cdr"), &right);
    let camera = convert::stereo_camera(&left, &right).unwrap();
    assert_eq!(camera.focal_px, 721.5377);
    assert!((camera.baseline_m - 0.5327).abs() < 1e-12);
    assert_eq!(camera.cx_px, Some(609.5593));
    assert_eq!(camera.cy_px, Some(172.854));
}

#[test]
fn grids_match_rosbags() {
    let grid = OccupancyGrid {
        header: header("ugv1/ground"),
        info: MapMetaData {
            map_load_time: header("").stamp,
            resolution: 0.2,
            width: 3,
            height: 2,
            origin: Pose {
                position: Point {
                    x: 0.0,
                    y: -0.2,
                    z: 0.0,
                },
                orientation: Quaternion::default(),
            },
        },
        data: vec![0, 50, 100, -1, 0, 77],
    };
    both_ways(&shared("occupancy_grid.cdr"), &grid);
    let costmap = Costmap {
        frame_id: "ugv1/ground".into(),
        resolution_m: f64::from(0.2f32),
        width: 3,
        height: 2,
        origin_x_m: 0.0,
        origin_y_m: -0.2,
        data: vec![0, 50, 100, -1, 0, 77],
    };
    assert_eq!(
        convert::occupancy_grid(&costmap, &header("ugv1/left_camera")),
        grid
    );
    assert_eq!(convert::costmap(&grid), costmap);
}

/// The `camera_info` farsight publishes beside the overlay and the colour mask.
#[test]
fn the_drawn_images_camera_info_matches_rosbags() {
    let (f, cx, cy) = (500.0, 319.5, 239.5);
    let info = CameraInfo {
        header: header("ugv1/left_camera"),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    };
    both_ways(&shared("camera_info_image.cdr"), &info);
    // The frame's camera, its principal point the image centre.
    let camera = Camera::new(f, 0.5);
    let ours = convert::image_camera_info(&camera, 640, 480, &header("ugv1/left_camera"));
    assert_eq!(to_cdr(&ours), shared("camera_info_image.cdr"));
}

#[test]
fn compressed_images_and_strings_match_rosbags() {
    let jpeg = CompressedImage {
        header: header("ugv1/left_camera"),
        format: "jpeg".into(),
        data: b"\xff\xd8\xff\xe0fakejpeg\xff\xd9".to_vec(),
    };
    both_ways(&shared("compressed_image.cdr"), &jpeg);
    let stats = StringMsg {
        data: r#"{"support_vectors":41}"#.into(),
    };
    both_ways(&shared("string.cdr"), &stats);
}

#[test]
fn disparity_images_match_rosbags() {
    let values = [12.5f32, f32::NAN, 0.0, 3.25];
    let expected = DisparityImage {
        header: header("ugv1/left_camera"),
        image: Image {
            header: header("ugv1/left_camera"),
            height: 2,
            width: 2,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 8,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        },
        f: 721.5377,
        t: 0.5327,
        valid_window: RegionOfInterest {
            height: 2,
            width: 2,
            ..RegionOfInterest::default()
        },
        min_disparity: 0.0,
        max_disparity: 128.0,
        delta_d: 0.0625,
    };
    // NaN bytes compare equal as bytes, not as floats: compare the encodings.
    let bytes = ours("disparity_image.cdr");
    let decoded: DisparityImage = from_cdr(&bytes).unwrap();
    assert_eq!(decoded.image, expected.image);
    assert_eq!((decoded.f, decoded.t), (expected.f, expected.t));
    assert_eq!(to_cdr(&expected), bytes);
    assert_eq!(
        convert::disparity_data(&decoded, 100).unwrap(),
        ImageData::DisparityF32Le {
            width: 2,
            height: 2,
            data: expected.image.data.clone()
        }
    );
    let camera: Camera = convert::disparity_camera(&decoded, None, None).unwrap();
    assert_eq!(camera.focal_px, f64::from(721.5377f32));
}

#[test]
fn type_hashes_are_those_rosbags_computes() {
    let hashes: serde_json::Value =
        serde_json::from_slice(&ours("type_hashes.json")).expect("type_hashes.json is JSON");
    let ours = [
        (Image::TYPE_NAME, Image::TYPE_HASH),
        (CameraInfo::TYPE_NAME, CameraInfo::TYPE_HASH),
        (CompressedImage::TYPE_NAME, CompressedImage::TYPE_HASH),
        (OccupancyGrid::TYPE_NAME, OccupancyGrid::TYPE_HASH),
        (StringMsg::TYPE_NAME, StringMsg::TYPE_HASH),
        (DisparityImage::TYPE_NAME, DisparityImage::TYPE_HASH),
        (PointCloud2::TYPE_NAME, PointCloud2::TYPE_HASH),
        (TFMessage::TYPE_NAME, TFMessage::TYPE_HASH),
    ];
    for (name, hash) in ours {
        assert_eq!(hashes[name].as_str(), Some(hash), "{name}");
    }
    assert_eq!(hashes.as_object().map(|o| o.len()), Some(ours.len()));
}

#[test]
fn bad_cdr_is_refused_with_a_reason() {
    let good = shared("string.cdr");
    assert!(from_cdr::<StringMsg>(&good[..3]).is_err());
    let mut xcdr2 = good.clone();
    xcdr2[1] = 7;
    assert!(
        from_cdr::<StringMsg>(&xcdr2)
            .unwrap_err()
            .to_string()
            .contains("encapsulation")
    );
    let mut long = good.clone();
    long.extend_from_slice(&[0; 8]);
    assert!(
        from_cdr::<StringMsg>(&long)
            .unwrap_err()
            .to_string()
            .contains("after the end")
    );
    // A sequence length of 4 GiB in a 76-byte message: refused, nothing allocated.
    let mut huge = shared("image_mono8.cdr");
    let at = huge.len() - 12 - 4;
    huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(from_cdr::<Image>(&huge).is_err());
    assert!(
        from_cdr::<Image>(&good).is_err(),
        "a String is not an Image"
    );
}

#[test]
fn point_clouds_match_rosbags() {
    let cloud = cloud::point_cloud(
        &[[1.5, -0.25, 8.0, 88.0], [-2.0, 1.25, 12.5, 50.0]],
        &header("ugv1/left_camera_optical_frame"),
    );
    assert_eq!(cloud.height, 1, "unorganised");
    let names: Vec<_> = cloud
        .fields
        .iter()
        .map(|f| (f.name.as_str(), f.offset))
        .collect();
    assert_eq!(names, [("x", 0), ("y", 4), ("z", 8), ("intensity", 12)]);
    assert!(
        cloud
            .fields
            .iter()
            .all(|f| f.datatype == PointField::FLOAT32 && f.count == 1)
    );
    both_ways(&shared("point_cloud2.cdr"), &cloud);
    assert_eq!(
        cloud::read_points(&from_cdr::<PointCloud2>(&shared("point_cloud2.cdr")).unwrap()),
        Some(vec![[1.5, -0.25, 8.0, 88.0], [-2.0, 1.25, 12.5, 50.0]])
    );
}

#[test]
fn transforms_match_rosbags() {
    let message = TFMessage {
        transforms: vec![TransformStamped {
            header: header("ugv1/left_camera_optical_frame"),
            child_frame_id: tf::ground_child_frame("ugv1"),
            transform: Transform {
                translation: Vector3 {
                    x: 0.0,
                    y: 1.65,
                    z: 0.0,
                },
                rotation: Quaternion {
                    x: 0.5,
                    y: -0.5,
                    z: 0.5,
                    w: 0.5,
                },
            },
        }],
    };
    both_ways(&shared("tf_message.cdr"), &message);
    // The rotation of a level camera, as farsight computes it.
    let level = tf::quaternion_of([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]);
    let want = message.transforms[0].transform.rotation;
    for (got, want) in [level.x, level.y, level.z, level.w]
        .into_iter()
        .zip([want.x, want.y, want.z, want.w])
    {
        assert!((got - want).abs() < 1e-12, "{level:?}");
    }
}
