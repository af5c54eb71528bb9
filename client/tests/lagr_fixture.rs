//! The LAGR reader against `tests/fixtures/lagr`: both files (MATLAB-written and
//! compressed; scipy-written and uncompressed), every probe of `expected.json`.

use std::path::{Path, PathBuf};

use farsight_client::datasets::Dataset;
use farsight_client::datasets::lagr::{LAGR_DEFAULT_CAMERA, LagrDataset, read_lagr_file};
use farsight_client::datasets::mat::{MatClass, read_arrays};
use farsight_proto::{FrameImages, ImageData, pixels};
use serde_json::Value;

fn fixture_dir() -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
    ))
    .to_owned()
}

fn expected() -> Value {
    let text = std::fs::read_to_string(fixture_dir().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn check_file(file: &str) {
    let expected = &expected()[file];
    let frame = read_lagr_file(&fixture_dir().join(file)).unwrap();
    assert_eq!(
        frame.width as u64,
        expected["width"].as_u64().unwrap(),
        "{file}"
    );
    assert_eq!(
        frame.height as u64,
        expected["height"].as_u64().unwrap(),
        "{file}"
    );
    for probe in expected["probes"].as_array().unwrap() {
        let (x, y) = (
            probe["x"].as_u64().unwrap() as usize,
            probe["y"].as_u64().unwrap() as usize,
        );
        let i = y * frame.width + x;
        let rgb: Vec<u8> = probe["rgb"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        assert_eq!(
            &frame.rgb[i * 3..i * 3 + 3],
            rgb.as_slice(),
            "{file} rgb at ({x}, {y})"
        );
        let d = frame.disparity[i];
        if probe["valid"].as_bool().unwrap() {
            let want = probe["disparity"].as_f64().unwrap();
            assert!(
                (d as f64 - want).abs() < 1e-4,
                "{file} disparity at ({x}, {y}): {d} vs {want}"
            );
        } else {
            assert!(
                d.is_nan(),
                "{file} disparity at ({x}, {y}) should be invalid, is {d}"
            );
        }
        let labels = frame.labels.as_ref().unwrap();
        assert_eq!(
            labels[i] as u64,
            probe["label"].as_u64().unwrap(),
            "{file} label at ({x}, {y})"
        );
    }
    let labels = frame.labels.as_ref().unwrap();
    for (code, count) in expected["label_counts"].as_object().unwrap() {
        let code: u8 = code.parse().unwrap();
        let got = labels.iter().filter(|&&l| l == code).count() as u64;
        assert_eq!(got, count.as_u64().unwrap(), "{file} label {code} count");
    }
}

#[test]
fn compressed_matlab_file_matches_probes() {
    check_file("frame001.mat");
}

#[test]
fn uncompressed_scipy_file_matches_probes() {
    check_file("frame002.mat");
}

#[test]
fn numeric_classes_are_read_as_stored() {
    // The fixture README: frame001 uint8 / logical / double, frame002 single disparity
    // and double labels.
    let classes = |file: &str| {
        let bytes = std::fs::read(fixture_dir().join(file)).unwrap();
        read_arrays(&bytes, &|_| true)
            .unwrap()
            .into_iter()
            .map(|a| (a.name, a.class, a.logical))
            .collect::<Vec<_>>()
    };
    let one = classes("frame001.mat");
    assert!(one.contains(&("stereo_disparity_valid".into(), MatClass::Uint8, true)));
    assert!(one.contains(&("im_disparity".into(), MatClass::Double, false)));
    assert!(one.contains(&("extract_author".into(), MatClass::Char, false)));
    let two = classes("frame002.mat");
    assert!(two.contains(&("im_disparity".into(), MatClass::Single, false)));
    assert!(two.contains(&("manual_human_labeling_mask".into(), MatClass::Double, false)));
}

#[test]
fn lagr_folder_is_a_dataset_of_image_and_disparity_frames() {
    let mut dataset = LagrDataset::open(&fixture_dir(), LAGR_DEFAULT_CAMERA).unwrap();
    assert_eq!(dataset.name(), "DS1A");
    assert_eq!(dataset.len(), 2);
    let frame = dataset.frame(1).unwrap();
    assert_eq!(frame.name, "frame002");
    assert_eq!(frame.frame.camera, LAGR_DEFAULT_CAMERA);
    let FrameImages::Disparity { image, disparity } = &frame.frame.images else {
        panic!("LAGR frames carry an image and its disparity");
    };
    assert!(matches!(
        image,
        ImageData::Rgb8 {
            width: 640,
            height: 480,
            ..
        }
    ));
    let map = pixels::decode_disparity(disparity, pixels::DEFAULT_MAX_PIXELS).unwrap();
    assert_eq!(map.data.len(), 640 * 480);
    assert!(map.data[5 * 640 + 5].is_nan());
    assert!((map.data[470 * 640 + 600] - 32.51096).abs() < 1e-4);
    assert!(dataset.frame(2).is_err());
}

#[test]
fn a_damaged_file_is_a_format_error_naming_the_file() {
    let bytes = std::fs::read(fixture_dir().join("frame001.mat")).unwrap();
    let dir = std::env::temp_dir().join(format!("farsight-lagr-damaged-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("frame001.mat");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_lagr_file(&path).unwrap_err();
    assert!(err.to_string().contains("frame001.mat"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
