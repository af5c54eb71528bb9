#!/usr/bin/env python3
"""Writes the ROS 2 golden files here with the Python `rosbags` package, not farsight.

Run once, by hand (`pip install rosbags==0.11.9 && python3
proto/tests/golden/ros2/generate.py`); the files are committed and
`proto/tests/ros2_golden.rs` checks farsight's CDR against them byte for byte, next to
the shared golden messages in `tests/fixtures/ros2/` (written the same way).

- `type_hashes.json`: the Jazzy type hash (REP 2011, RIHS01) of every type farsight
  reads or writes, by `Typestore.hash_rihs01`.
- `disparity_image.cdr`: a `stereo_msgs/msg/DisparityImage`, 2x2 `32FC1` disparities
  `12.5 nan / 0 3.25`, f 721.5377, t 0.5327, valid window 0 0 2 2, min 0 max 128
  delta_d 0.0625.
- `image_bgr8_padded.cdr`: a `sensor_msgs/msg/Image`, 2x2 `bgr8` with step 8 (two
  padding bytes a row): pixels (B, G, R) `1 2 3, 4 5 6 / 7 8 9, 10 11 12`.

Every header: stamp 1700000000.123456789, frame_id `ugv1/left_camera`.
"""

import json
import pathlib
import struct

import numpy as np
from rosbags.typesys import Stores, get_typestore

HERE = pathlib.Path(__file__).parent
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types

TYPES = [
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/CompressedImage",
    "nav_msgs/msg/OccupancyGrid",
    "std_msgs/msg/String",
    "stereo_msgs/msg/DisparityImage",
    "sensor_msgs/msg/PointCloud2",
    "tf2_msgs/msg/TFMessage",
]


def header():
    stamp = T["builtin_interfaces/msg/Time"](sec=1700000000, nanosec=123456789)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="ugv1/left_camera")


def disparity_image():
    data = np.frombuffer(struct.pack("<4f", 12.5, float("nan"), 0.0, 3.25), dtype=np.uint8)
    image = T["sensor_msgs/msg/Image"](
        header=header(), height=2, width=2, encoding="32FC1", is_bigendian=0, step=8, data=data
    )
    roi = T["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=2, width=2, do_rectify=False
    )
    return T["stereo_msgs/msg/DisparityImage"](
        header=header(),
        image=image,
        f=721.5377,
        t=0.5327,
        valid_window=roi,
        min_disparity=0.0,
        max_disparity=128.0,
        delta_d=0.0625,
    )


def image_bgr8_padded():
    data = np.array([1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0], dtype=np.uint8)
    return T["sensor_msgs/msg/Image"](
        header=header(), height=2, width=2, encoding="bgr8", is_bigendian=0, step=8, data=data
    )


def main():
    hashes = {name: TS.hash_rihs01(name) for name in TYPES}
    (HERE / "type_hashes.json").write_text(json.dumps(hashes, indent=1) + "\n")
    for name, message in [
        ("disparity_image.cdr", disparity_image()),
        ("image_bgr8_padded.cdr", image_bgr8_padded()),
    ]:
        (HERE / name).write_bytes(bytes(TS.serialize_cdr(message, message.__msgtype__)))


if __name__ == "__main__":
    main()
