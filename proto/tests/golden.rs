//! The wire types against documents written by encoders that are not farsight's: CBOR
//! by Python's `cbor2`, JSON by Python's `json` (`golden/generate.py`, run once; the files
//! are committed). Rust must read every field of them, and what Rust writes must hold the
//! same content: both documents are compared as generic CBOR / JSON value trees, read by
//! `ciborium::Value` and `serde_json::Value`, not by the types' own derives.

use std::collections::BTreeMap;

use ciborium::Value;
use farsight_proto::*;
use serde::Serialize;

fn golden(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/golden/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn from_cbor<T: serde::de::DeserializeOwned>(name: &str) -> T {
    ciborium::from_reader(golden(name).as_slice()).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A CBOR value tree with map keys sorted (key order is not part of the contract) and
/// every number as f64 where it has a fraction (ciborium writes a float in the shortest
/// width that holds it exactly, cbor2 always in 64 bits; both mean the same number).
fn normalised(value: Value) -> Value {
    match value {
        Value::Map(entries) => {
            let mut entries: Vec<(Value, Value)> = entries
                .into_iter()
                .map(|(k, v)| (normalised(k), normalised(v)))
                .collect();
            entries.sort_by(|a, b| format!("{:?}", a.0).cmp(&format!("{:?}", b.0)));
            Value::Map(entries)
        }
        Value::Array(items) => Value::Array(items.into_iter().map(normalised).collect()),
        Value::Float(x) => Value::Float(x),
        other => other,
    }
}

/// Checks that `value`, written by Rust, holds the same CBOR tree as the golden file.
fn assert_writes_same_cbor<T: Serialize>(value: &T, name: &str) {
    let mut ours = Vec::new();
    ciborium::into_writer(value, &mut ours).unwrap();
    let ours: Value = ciborium::from_reader(ours.as_slice()).unwrap();
    let theirs: Value = ciborium::from_reader(golden(name).as_slice()).unwrap();
    assert_eq!(normalised(ours), normalised(theirs), "{name}");
}

/// Checks that `value`, written by Rust, holds the same JSON tree as the golden file.
fn assert_writes_same_json<T: Serialize>(value: &T, name: &str) {
    let ours = serde_json::to_value(value).unwrap();
    let theirs: serde_json::Value = serde_json::from_slice(&golden(name)).unwrap();
    assert_eq!(ours, theirs, "{name}");
}

fn expected_costmap() -> Costmap {
    Costmap {
        frame_id: "ugv1/ground".into(),
        resolution_m: 0.2,
        width: 3,
        height: 2,
        origin_x_m: 0.0,
        origin_y_m: -0.2,
        data: vec![0, 50, 100, -1, 0, 77],
    }
}

fn check_frame(frame: &Frame) {
    assert_eq!(frame.vehicle, "ugv1");
    assert_eq!(frame.seq, 42);
    assert_eq!(frame.timestamp_ns, 1_700_000_000_123_456_789);
    assert_eq!(
        frame.camera,
        Camera::new(721.5377, 0.5327).with_principal_point(609.5593, 172.854)
    );
    let FrameImages::Disparity { image, disparity } = &frame.images else {
        panic!("a disparity frame: {:?}", frame.images);
    };
    assert_eq!(
        image,
        &ImageData::Rgb8 {
            width: 2,
            height: 2,
            data: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30],
        }
    );
    let map = pixels::decode_disparity(disparity, 100).unwrap();
    assert_eq!((map.width, map.height), (2, 2));
    assert_eq!(map.data[0], 12.5);
    assert!(
        map.data[1].is_nan() && map.data[2].is_nan(),
        "NaN and 0 are invalid"
    );
    assert_eq!(map.data[3], 3.25);
    let overrides: BTreeMap<&str, &ParamValue> = frame
        .overrides
        .iter()
        .map(|(k, v)| (k.as_str(), v))
        .collect();
    assert_eq!(overrides["labeling"], &ParamValue::Text("basic".into()));
    assert_eq!(overrides["svm_c"], &ParamValue::Float(2.5));
    assert_eq!(overrides["ransac_iterations"], &ParamValue::Integer(100));
    assert_eq!(overrides["costmap_enabled"], &ParamValue::Bool(true));
    let mut params = Params::default();
    params.apply_overrides(&frame.overrides).unwrap();
    assert_eq!(
        (params.labeling, params.svm_c, params.ransac_iterations),
        (Labeling::Basic, 2.5, 100)
    );
}

fn check_result(result: &FrameResult) {
    assert_eq!((result.vehicle.as_str(), result.seq), ("ugv1", 42));
    assert_eq!(result.status, Status::Ok);
    assert_eq!(result.degenerate, None);
    assert_eq!(
        (
            result.width,
            result.height,
            result.patch_size,
            result.patches_x,
            result.patches_y
        ),
        (4, 2, 2, 2, 1)
    );
    assert_eq!(result.mask, [0, 0, 1, 1, 0, 2, 1, 1]);
    assert_eq!(result.decision_values, [-1.5, 0.75]);
    assert_eq!(result.support_vectors, 17);
    assert_eq!(result.feature_names, ["l_mean", "l_std"]);
    assert_eq!(result.feature_weights, [1.0, 0.5]);
    assert_eq!(
        result.ground_plane,
        Some(GroundPlane {
            a: 0.001,
            b: 0.3,
            c: -50.0,
            inliers: 1234,
            camera_height_m: 1.65,
            tilt_deg: 0.8,
        })
    );
    assert_eq!(
        result.frame_plane,
        Some(GroundPlane {
            a: 0.0015,
            b: 0.315,
            c: -55.25,
            inliers: 44543,
            camera_height_m: 1.6875,
            tilt_deg: 0.25,
        })
    );
    assert_eq!(
        result.label_counts,
        LabelCounts {
            near_field_pixels: 5,
            basic_ground: 3,
            basic_obstacle: 2,
            kept_ground: 2,
            kept_obstacle: 1,
            training_ground: 1,
            training_obstacle: 1,
        }
    );
    assert_eq!(
        result.timings_ms,
        Timings {
            decode: 0.5,
            stereo: 0.0,
            ground: 1.0,
            labels: 1.5,
            features: 2.0,
            saliency: 0.25,
            svm_train: 3.0,
            classify: 0.125,
            costmap: 0.375,
            total: 8.75,
        }
    );
    assert_eq!(result.skipped_frames, 3);
    assert_eq!(result.costmap.as_ref(), Some(&expected_costmap()));
    assert_eq!(result.model_source, Some(ModelSource::FrameAndMemory));
    assert_eq!(
        result.memory_models,
        [
            MemoryModel {
                age_frames: 1,
                support_vectors: 12,
                weight: 0.25,
            },
            MemoryModel {
                age_frames: 4,
                support_vectors: 30,
                weight: 0.125,
            },
        ]
    );
    assert_eq!(result.own_weight, Some(0.625));
}

#[test]
fn a_frame_written_by_cbor2_reads_field_by_field_and_writes_back_the_same() {
    let frame: Frame = from_cbor("frame.cbor");
    check_frame(&frame);
    assert_writes_same_cbor(&frame, "frame.cbor");
}

#[test]
fn a_frame_written_by_python_json_reads_field_by_field_and_writes_back_the_same() {
    let frame: Frame = serde_json::from_slice(&golden("frame.json")).unwrap();
    check_frame(&frame);
    assert_writes_same_json(&frame, "frame.json");
}

#[test]
fn a_result_with_a_cost_grid_written_by_cbor2_reads_field_by_field() {
    let result: FrameResult = from_cbor("frame_result.cbor");
    check_result(&result);
    assert_writes_same_cbor(&result, "frame_result.cbor");
    // The cells are a CBOR byte string of int8, -1 as 0xff.
    let tree: Value = ciborium::from_reader(golden("frame_result.cbor").as_slice()).unwrap();
    let costmap = tree
        .as_map()
        .unwrap()
        .iter()
        .find(|(k, _)| k.as_text() == Some("costmap"));
    let cells = costmap
        .unwrap()
        .1
        .as_map()
        .unwrap()
        .iter()
        .find(|(k, _)| k.as_text() == Some("data"));
    assert_eq!(
        cells.unwrap().1.as_bytes().unwrap(),
        &[0, 50, 100, 0xff, 0, 77]
    );
}

#[test]
fn a_result_written_by_python_json_reads_field_by_field_and_writes_back_the_same() {
    let result: FrameResult = serde_json::from_slice(&golden("frame_result.json")).unwrap();
    check_result(&result);
    assert_writes_same_json(&result, "frame_result.json");
}

#[test]
fn a_degenerate_result_without_a_grid_reads_and_writes_back_the_same() {
    let result: FrameResult = from_cbor("frame_result_degenerate.cbor");
    assert_eq!(result.status, Status::Degenerate);
    assert_eq!(
        result.degenerate,
        Some(Degenerate {
            reason: DegenerateReason::OneClass,
            message: "training patches: 12 ground, 0 obstacle".into(),
        })
    );
    assert_eq!(result.costmap, None);
    assert_eq!(result.model_source, None);
    assert!(result.memory_models.is_empty() && result.own_weight.is_none());
    assert!(result.decision_values.is_empty());
    assert_writes_same_cbor(&result, "frame_result_degenerate.cbor");
}

#[test]
fn a_cost_grid_on_its_own_reads_and_writes_back_the_same() {
    let costmap: Costmap = from_cbor("costmap.cbor");
    assert_eq!(costmap, expected_costmap());
    assert_writes_same_cbor(&costmap, "costmap.cbor");
}

#[test]
fn the_error_body_reads_and_writes_back_the_same_in_both_encodings() {
    let expected = ErrorBody::new(
        "payload_too_large",
        "image part `left` has 20000000 pixels, over the limit of 16777216",
    );
    let body: ErrorBody = from_cbor("error_body.cbor");
    assert_eq!(body, expected);
    assert_writes_same_cbor(&body, "error_body.cbor");
    let body: ErrorBody = serde_json::from_slice(&golden("error_body.json")).unwrap();
    assert_eq!(body, expected);
    assert_writes_same_json(&body, "error_body.json");
}
