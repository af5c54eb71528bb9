//! The `dir` format: writer and reader round trips, manifest handling, bad input.

mod common;

use std::collections::BTreeMap;

use common::{TINY_CAMERA, TINY_H, TINY_W, scratch_dir, tiny_frame, tiny_scene};
use farsight_client::datasets::dir::{DirDataset, DirManifest, DirWriter, MANIFEST, write_dataset};
use farsight_client::datasets::lagr::{LAGR_DEFAULT_CAMERA, LagrDataset};
use farsight_client::datasets::{Dataset, DatasetError, LabeledFrame};
use farsight_proto::{FrameImages, ImageData, ParamValue, pixels};

fn manifest(pipeline: BTreeMap<String, ParamValue>) -> DirManifest {
    DirManifest {
        name: "tiny".into(),
        camera: TINY_CAMERA,
        pipeline,
    }
}

#[test]
fn image_and_disparity_frames_round_trip() {
    let dir = scratch_dir("dir-roundtrip");
    let overrides = BTreeMap::from([("eps_px".to_string(), ParamValue::Float(1.5))]);
    let mut writer = DirWriter::create(&dir, &manifest(overrides.clone())).unwrap();
    for seed in [3, 1] {
        writer
            .write_frame(seed as usize, &tiny_frame(seed), None)
            .unwrap();
    }
    let mut dataset = DirDataset::open(&dir).unwrap();
    assert_eq!((dataset.name(), dataset.len()), ("tiny", 2));
    assert_eq!(dataset.camera(), TINY_CAMERA);
    // Frames come in the order of their numbers, not of writing.
    let frame = dataset.frame(0).unwrap();
    assert_eq!(frame.name, "000001");
    assert_eq!(frame.frame.overrides, overrides);
    let (rgb, disparity, labels) = tiny_scene(1);
    assert_eq!(frame.labels.as_deref(), Some(labels.as_slice()));
    let FrameImages::Disparity {
        image,
        disparity: disp,
    } = &frame.frame.images
    else {
        panic!("a frame without a right image is an image + disparity frame");
    };
    assert_eq!(
        pixels::decode_rgb(image, pixels::DEFAULT_MAX_PIXELS)
            .unwrap()
            .data,
        rgb
    );
    let back = pixels::decode_disparity(disp, pixels::DEFAULT_MAX_PIXELS).unwrap();
    for (got, want) in back.data.iter().zip(&disparity) {
        if want.is_nan() {
            assert!(got.is_nan());
        } else {
            // 16-bit PNG keeps 1/256 px.
            assert!((got - want).abs() <= 0.5 / 256.0, "{got} vs {want}");
        }
    }
    assert!(dataset.reference_disparity(0).unwrap().is_none());
    // A copy keeps the overrides in its manifest.
    let copy_dir = scratch_dir("dir-roundtrip-copy");
    assert_eq!(
        write_dataset(&mut dataset, &copy_dir, None, &mut |_| {}).unwrap(),
        2
    );
    let copy = DirDataset::open(&copy_dir).unwrap();
    assert_eq!(copy.manifest().pipeline, overrides);
    std::fs::remove_dir_all(&copy_dir).unwrap();
    assert!(matches!(
        dataset.frame(2),
        Err(DatasetError::OutOfRange { index: 2, len: 2 })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn stereo_frames_keep_their_reference_disparity() {
    let dir = scratch_dir("dir-stereo");
    let (rgb, disparity, labels) = tiny_scene(7);
    let png = pixels::encode_rgb_png(TINY_W, TINY_H, rgb.clone());
    let stereo = LabeledFrame {
        name: "x".into(),
        frame: farsight_proto::Frame {
            images: FrameImages::Stereo {
                left: ImageData::Png { data: png.clone() },
                right: ImageData::Rgb8 {
                    width: TINY_W as u32,
                    height: TINY_H as u32,
                    data: rgb,
                },
            },
            ..tiny_frame(7).frame
        },
        labels: Some(labels),
    };
    let mut writer = DirWriter::create(&dir, &manifest(BTreeMap::new())).unwrap();
    writer.write_frame(0, &stereo, Some(&disparity)).unwrap();
    let mut dataset = DirDataset::open(&dir).unwrap();
    let frame = dataset.frame(0).unwrap();
    let FrameImages::Stereo { left, right } = &frame.frame.images else {
        panic!("a frame with a right image is a stereo frame");
    };
    // PNG input is stored as it is.
    assert_eq!(left, &ImageData::Png { data: png });
    assert!(matches!(right, ImageData::Png { .. }));
    let reference = dataset.reference_disparity(0).unwrap().unwrap();
    assert_eq!(reference.len(), TINY_W * TINY_H);
    assert!((reference[119 * TINY_W] - disparity[119 * TINY_W]).abs() < 0.01);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_lagr_folder_copies_into_a_dir_dataset() {
    let dir = scratch_dir("dir-from-lagr");
    let mut lagr = LagrDataset::open(&common::lagr_fixture(), LAGR_DEFAULT_CAMERA).unwrap();
    let mut seen = Vec::new();
    let written = write_dataset(&mut lagr, &dir, Some(1), &mut |n| seen.push(n)).unwrap();
    assert_eq!((written, seen), (1, vec![1]));
    let mut copy = DirDataset::open(&dir).unwrap();
    assert_eq!(
        (copy.name(), copy.len(), copy.camera()),
        ("DS1A", 1, LAGR_DEFAULT_CAMERA)
    );
    assert_eq!(copy.frame(0).unwrap().labels, lagr.frame(0).unwrap().labels);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_manifests_and_files_are_errors() {
    let dir = scratch_dir("dir-bad");
    let cases: [(&str, &str); 4] = [
        ("name = \"x\"\n", "camera"),
        (
            "name = \"x\"\n[camera]\nfocal_px = 0.0\nbaseline_m = 0.1\n",
            "must be > 0",
        ),
        (
            "name = \"x\"\n[camera]\nfocal_px = 1.0\nbaseline_m = 0.1\n[pipeline]\nbogus = 1\n",
            "bogus",
        ),
        (
            "name = \"x\"\nextra = 1\n[camera]\nfocal_px = 1.0\nbaseline_m = 0.1\n",
            "extra",
        ),
    ];
    for (text, needle) in cases {
        std::fs::write(dir.join(MANIFEST), text).unwrap();
        let err = DirDataset::open(&dir).unwrap_err();
        assert!(err.to_string().contains(needle), "{text:?}: {err}");
    }
    // A left image without a right image or disparity; then mismatched label size.
    std::fs::write(dir.join(MANIFEST), toml_manifest()).unwrap();
    std::fs::write(
        dir.join("000000.left.png"),
        pixels::encode_rgb_png(4, 2, vec![0; 24]),
    )
    .unwrap();
    let mut dataset = DirDataset::open(&dir).unwrap();
    assert!(matches!(dataset.frame(0), Err(DatasetError::Format { .. })));
    std::fs::write(
        dir.join("000000.disp.png"),
        pixels::encode_disparity_png(4, 2, &[1.0; 8]),
    )
    .unwrap();
    std::fs::write(
        dir.join("000000.labels.png"),
        pixels::encode_mask_png(2, 2, &[0; 4]),
    )
    .unwrap();
    let mut dataset = DirDataset::open(&dir).unwrap();
    let err = dataset.frame(0).unwrap_err();
    assert!(err.to_string().contains("labels.png"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn toml_manifest() -> String {
    "name = \"x\"\n[camera]\nfocal_px = 1.0\nbaseline_m = 0.1\n".into()
}
