//! JSON and CBOR round trips of every wire type.

use farsight_proto::*;
use serde::{Serialize, de::DeserializeOwned};

fn check<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(value: &T) {
    let json = serde_json::to_string(value).unwrap();
    let back: T = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, value, "JSON: {json}");
    let mut cbor = Vec::new();
    ciborium::into_writer(value, &mut cbor).unwrap();
    let back: T = ciborium::from_reader(cbor.as_slice()).unwrap();
    assert_eq!(&back, value, "CBOR");
}

fn frame(images: FrameImages) -> Frame {
    Frame {
        vehicle: "ugv-7".into(),
        seq: 42,
        timestamp_ns: 1_700_000_000_000_000_000,
        camera: Camera::new(721.5, 0.54),
        images,
        overrides: [
            ("labeling".to_string(), ParamValue::Text("basic".into())),
            ("svm_c".to_string(), ParamValue::Float(2.5)),
            ("ransac_seed".to_string(), ParamValue::Integer(9)),
        ]
        .into_iter()
        .collect(),
    }
}

#[test]
fn frames_round_trip() {
    check(&frame(FrameImages::Stereo {
        left: ImageData::Png {
            data: vec![137, 80, 78, 71],
        },
        right: ImageData::Jpeg {
            data: vec![255, 216, 255],
        },
    }));
    check(&frame(FrameImages::Disparity {
        image: ImageData::Rgb8 {
            width: 1,
            height: 2,
            data: vec![1, 2, 3, 4, 5, 6],
        },
        disparity: pixels::disparity_f32_le(1, 2, &[3.5, 0.0]),
    }));
    check(&frame(FrameImages::Disparity {
        image: ImageData::Gray8 {
            width: 1,
            height: 1,
            data: vec![9],
        },
        disparity: ImageData::Png { data: vec![1] },
    }));
}

#[test]
fn results_and_params_round_trip() {
    let result = FrameResult {
        vehicle: "ugv-7".into(),
        seq: 42,
        status: Status::Degenerate,
        degenerate: Some(Degenerate {
            reason: DegenerateReason::OneClass,
            message: "only ground".into(),
        }),
        width: 20,
        height: 10,
        patch_size: 10,
        patches_x: 2,
        patches_y: 1,
        mask: vec![UNKNOWN; 200],
        decision_values: vec![0.5, -1.25],
        support_vectors: 3,
        feature_names: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
        feature_weights: vec![1.0; FEATURE_COUNT],
        ground_plane: Some(GroundPlane {
            a: 0.0,
            b: 0.2,
            c: -10.0,
            inliers: 100,
            camera_height_m: 1.6,
            tilt_deg: 2.0,
        }),
        frame_plane: None,
        label_counts: LabelCounts {
            near_field_pixels: 10,
            basic_ground: 6,
            basic_obstacle: 4,
            kept_ground: 3,
            kept_obstacle: 2,
            training_ground: 1,
            training_obstacle: 1,
        },
        timings_ms: Timings {
            total: 12.5,
            ..Default::default()
        },
        skipped_frames: 1,
        costmap: None,
        model_source: None,
        memory_models: Vec::new(),
        own_weight: None,
    };
    check(&result);
    check(&Params::default());
    let json = serde_json::to_value(&result).unwrap();
    assert_eq!(json["status"], "degenerate");
    assert_eq!(json["degenerate"]["reason"], "one_class");
}

#[test]
fn wire_tags_are_documented_names() {
    let f = frame(FrameImages::Stereo {
        left: ImageData::Png { data: vec![] },
        right: ImageData::Png { data: vec![] },
    });
    let json = serde_json::to_value(&f).unwrap();
    assert_eq!(json["images"]["kind"], "stereo");
    assert_eq!(json["images"]["left"]["format"], "png");
}

#[test]
fn whole_numbers_are_accepted_for_real_fields_in_cbor_as_in_json() {
    // {"focal_px": 430, "baseline_m": 1, "cx_px": 320}: integers, as a Python client
    // writes them, where the fields are real numbers.
    let text = |s: &str| ciborium::Value::Text(s.into());
    let camera = ciborium::Value::Map(vec![
        (text("focal_px"), ciborium::Value::Integer(430.into())),
        (text("baseline_m"), ciborium::Value::Integer(1.into())),
        (text("cx_px"), ciborium::Value::Integer(320.into())),
    ]);
    let mut bytes = Vec::new();
    ciborium::into_writer(&camera, &mut bytes).unwrap();
    let from_cbor: Camera = ciborium::from_reader(bytes.as_slice()).unwrap();
    let from_json: Camera =
        serde_json::from_str(r#"{"focal_px": 430, "baseline_m": 1, "cx_px": 320}"#).unwrap();
    let want = Camera {
        cx_px: Some(320.0),
        ..Camera::new(430.0, 1.0)
    };
    assert_eq!((from_cbor, from_json), (want, want));
}
