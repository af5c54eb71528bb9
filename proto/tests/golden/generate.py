#!/usr/bin/env python3
"""Writes the golden wire documents in this folder with encoders that are not farsight's.

CBOR by the Python `cbor2` package (5.6.5), JSON by Python's `json`. Run once, by hand
(`pip install cbor2==5.6.5 && python3 proto/tests/golden/generate.py`); the files are
committed, and `proto/tests/golden.rs` checks that the Rust types read them field by field
and write documents with the same content. The values are spelled out in README.md here.

Every float of a Rust `f64`/`f32` field is a Python float (CBOR major type 7), every
integer a Python int, every byte buffer `bytes` (CBOR major type 2) — the encodings
`proto/README.md` documents.
"""

import json
import pathlib
import struct

import cbor2

HERE = pathlib.Path(__file__).parent


def frame():
    # A 2x2 image + disparity frame, raw buffers; one override of each scalar kind.
    rgb = bytes([255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30])
    disparity = struct.pack("<4f", 12.5, float("nan"), 0.0, 3.25)
    return {
        "vehicle": "ugv1",
        "seq": 42,
        "timestamp_ns": 1700000000123456789,
        "camera": {
            "focal_px": 721.5377,
            "baseline_m": 0.5327,
            "cx_px": 609.5593,
            "cy_px": 172.854,
        },
        "images": {
            "kind": "disparity",
            "image": {"format": "rgb8", "width": 2, "height": 2, "data": rgb},
            "disparity": {
                "format": "disparity_f32_le",
                "width": 2,
                "height": 2,
                "data": disparity,
            },
        },
        "overrides": {
            "labeling": "basic",
            "svm_c": 2.5,
            "ransac_iterations": 100,
            "costmap_enabled": True,
        },
    }


def costmap():
    return {
        "frame_id": "ugv1/ground",
        "resolution_m": 0.2,
        "width": 3,
        "height": 2,
        "origin_x_m": 0.0,
        "origin_y_m": -0.2,
        # int8 cells, row-major: 0 50 100 / -1 0 77
        "data": [0, 50, 100, -1, 0, 77],
    }


def frame_result(cells_as_bytes):
    grid = costmap()
    if cells_as_bytes:
        grid["data"] = bytes(c & 0xFF for c in grid["data"])
    names = ["l_mean", "l_std"]
    return {
        "vehicle": "ugv1",
        "seq": 42,
        "status": "ok",
        "width": 4,
        "height": 2,
        "patch_size": 2,
        "patches_x": 2,
        "patches_y": 1,
        "mask": [0, 0, 1, 1, 0, 2, 1, 1],
        "decision_values": [-1.5, 0.75],
        "support_vectors": 17,
        "feature_names": names,
        "feature_weights": [1.0, 0.5],
        "ground_plane": {
            "a": 0.001,
            "b": 0.3,
            "c": -50.0,
            "inliers": 1234,
            "camera_height_m": 1.65,
            "tilt_deg": 0.8,
        },
        "frame_plane": {
            "a": 0.0015,
            "b": 0.315,
            "c": -55.25,
            "inliers": 44543,
            "camera_height_m": 1.6875,
            "tilt_deg": 0.25,
        },
        "label_counts": {
            "near_field_pixels": 5,
            "basic_ground": 3,
            "basic_obstacle": 2,
            "kept_ground": 2,
            "kept_obstacle": 1,
            "training_ground": 1,
            "training_obstacle": 1,
        },
        "timings_ms": {
            "decode": 0.5,
            "stereo": 0.0,
            "ground": 1.0,
            "labels": 1.5,
            "features": 2.0,
            "saliency": 0.25,
            "svm_train": 3.0,
            "classify": 0.125,
            "costmap": 0.375,
            "total": 8.75,
        },
        "skipped_frames": 3,
        "costmap": grid,
        "model_source": "frame+memory",
        "memory_models": [
            {"age_frames": 1, "support_vectors": 12, "weight": 0.25},
            {"age_frames": 4, "support_vectors": 30, "weight": 0.125},
        ],
        "own_weight": 0.625,
    }


def degenerate_result():
    result = frame_result(True)
    result.update(
        status="degenerate",
        degenerate={"reason": "one_class", "message": "training patches: 12 ground, 0 obstacle"},
        decision_values=[],
        support_vectors=0,
    )
    for key in ("costmap", "model_source", "memory_models", "own_weight"):
        del result[key]
    return result


def error_body():
    return {"error": {"code": "payload_too_large", "message": "image part `left` has 20000000 pixels, over the limit of 16777216"}}


def write_cbor(name, value):
    (HERE / name).write_bytes(cbor2.dumps(value))


def write_json(name, value):
    (HERE / name).write_text(json.dumps(value, indent=1, allow_nan=False) + "\n")


def main():
    write_cbor("frame.cbor", frame())
    # JSON has no byte strings: serde_json reads (and writes) bytes as integer arrays.
    write_json("frame.json", json.loads(json.dumps(frame(), default=list)))

    result = frame_result(True)
    result["mask"] = bytes(result["mask"])
    write_cbor("frame_result.cbor", result)
    write_json("frame_result.json", frame_result(False))

    degenerate = degenerate_result()
    degenerate["mask"] = bytes(degenerate["mask"])
    write_cbor("frame_result_degenerate.cbor", degenerate)

    grid = costmap()
    grid["data"] = bytes(c & 0xFF for c in grid["data"])
    write_cbor("costmap.cbor", grid)
    write_cbor("error_body.cbor", error_body())
    write_json("error_body.json", error_body())


if __name__ == "__main__":
    main()
