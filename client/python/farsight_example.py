"""farsight from Python: send frames over HTTP (multipart and CBOR) and follow a
vehicle's results and cost grids over Zenoh.

Needs only ``requests``, ``cbor2`` and ``eclipse-zenoh`` (requirements.txt). Copy the
functions you need; run the file to try them on a server:

    python3 farsight_example.py --url http://127.0.0.1:8080 --zenoh tcp/127.0.0.1:7447

The defaults send the repository's fixtures (tests/fixtures): the Middlebury Tsukuba
stereo pair as multipart, and a KITTI 2015 image with its disparity as CBOR and over
Zenoh. The wire formats are in proto/README.md; the HTTP API in README.md and at the
server's GET /v1/openapi.json.
"""

import argparse
import json
import queue
import sys
from pathlib import Path

import cbor2
import requests
import zenoh

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "fixtures"
TSUKUBA = FIXTURES / "stereo" / "middlebury" / "tsukuba"
KITTI = FIXTURES / "stereo" / "kitti2015"
# KITTI 2015's colour cameras: focal length (px) and baseline (m).
KITTI_CAMERA = {"focal_px": 721.5377, "baseline_m": 0.5327}


def send_multipart(url, vehicle, seq, camera, files, timeout=60.0):
    """POST one frame as multipart/form-data: a JSON ``meta`` part and the image files,
    ``{"left": path, "right": path}`` (a stereo pair) or ``{"image": path, "disparity":
    path}`` (16-bit PNG, disparity x 256). Returns the JSON answer (a dict; its mask is
    ``mask_png_base64``, a grey PNG of label codes). Raises on an error answer."""
    meta = {"vehicle": vehicle, "seq": seq, "camera": camera}
    parts = {"meta": (None, json.dumps(meta), "application/json")}
    for name, path in files.items():
        parts[name] = (Path(path).name, Path(path).read_bytes(), "image/png")
    response = requests.post(f"{url}/v1/frames", files=parts, timeout=timeout)
    raise_for_error(response)
    return response.json()


def png_frame(vehicle, seq, camera, image, disparity):
    """A Frame (proto/README.md) of an image and its disparity, both PNG files, as a dict
    ready for ``cbor2.dumps``."""
    return {
        "vehicle": vehicle,
        "seq": seq,
        "camera": camera,
        "images": {
            "kind": "disparity",
            "image": {"format": "png", "data": Path(image).read_bytes()},
            "disparity": {"format": "png", "data": Path(disparity).read_bytes()},
        },
    }


def send_cbor(url, frame, timeout=60.0):
    """POST one frame as CBOR and ask for a CBOR answer: the FrameResult as a dict, its
    ``mask`` raw bytes (one label code per pixel: 0 ground, 1 obstacle, 2 unknown) and its
    ``costmap["data"]`` raw int8 cells. Raises on an error answer."""
    response = requests.post(
        f"{url}/v1/frames",
        data=cbor2.dumps(frame),
        headers={"Content-Type": "application/cbor", "Accept": "application/cbor"},
        timeout=timeout,
    )
    raise_for_error(response)
    return cbor2.loads(response.content)


def raise_for_error(response):
    """Raises with the server's error code and message (its JSON error body)."""
    if response.status_code != 200:
        try:
            error = response.json()["error"]
            detail = f"{error['code']}: {error['message']}"
        except (ValueError, KeyError):
            detail = response.text
        raise RuntimeError(f"HTTP {response.status_code}: {detail}")


def zenoh_session(endpoint):
    """A client-mode Zenoh session connected to ``endpoint`` (a server's listener or a
    router), scouting off as everywhere in farsight."""
    config = zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": [endpoint]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            }
        )
    )
    return zenoh.open(config)


class Follower:
    """A vehicle's results (``farsight/<vehicle>/traversability``) and cost grids
    (``farsight/<vehicle>/costmap``), decoded from CBOR into queues as they arrive."""

    def __init__(self, session, vehicle):
        self.results = queue.Queue()
        self.grids = queue.Queue()
        decode = lambda q: lambda sample: q.put(cbor2.loads(sample.payload.to_bytes()))
        self._subscribers = [
            session.declare_subscriber(f"farsight/{vehicle}/traversability", decode(self.results)),
            session.declare_subscriber(f"farsight/{vehicle}/costmap", decode(self.grids)),
        ]

    def close(self):
        """Undeclares the subscriptions."""
        for subscriber in self._subscribers:
            subscriber.undeclare()


def publish(session, frame):
    """Publishes a frame on ``farsight/<vehicle>/frame`` (latest wins per vehicle); its
    result and cost grid come out on the Follower's queues."""
    session.put(
        f"farsight/{frame['vehicle']}/frame",
        cbor2.dumps(frame),
        encoding=zenoh.Encoding.APPLICATION_CBOR,
    )


def cell(grid, x_m, y_m):
    """The cost of the cell of a decoded cost grid holding ground-frame point (x forward,
    y left, metres): -1 unknown, 0..100 cost (>= 50 obstacle), None off the grid."""
    col = int((x_m - grid["origin_x_m"]) // grid["resolution_m"])
    row = int((y_m - grid["origin_y_m"]) // grid["resolution_m"])
    if not (0 <= col < grid["width"] and 0 <= row < grid["height"]):
        return None
    byte = grid["data"][row * grid["width"] + col]
    return byte - 256 if byte > 127 else byte


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:8080")
    parser.add_argument("--zenoh", default="tcp/127.0.0.1:7447")
    parser.add_argument("--vehicle", default="py-planner")
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args()

    answer = send_multipart(
        args.url,
        args.vehicle,
        1,
        {"focal_px": 615.0, "baseline_m": 0.1},
        {"left": TSUKUBA / "im3.png", "right": TSUKUBA / "im4.png"},
    )
    print(f"multipart: {answer['status']}, {answer['width']}x{answer['height']}, "
          f"{answer['support_vectors']} support vectors")

    frame = png_frame(args.vehicle, 2, KITTI_CAMERA,
                      KITTI / "image_2" / "000000_10.png", KITTI / "disp_occ_0" / "000000_10.png")
    result = send_cbor(args.url, frame)
    obstacle = result["mask"].count(1) / len(result["mask"])
    print(f"cbor: {result['status']}, {100 * obstacle:.1f}% obstacle pixels")

    with zenoh_session(args.zenoh) as session:
        follower = Follower(session, args.vehicle)
        frame["seq"] = 3
        publish(session, frame)
        result = follower.results.get(timeout=args.timeout)
        grid = follower.grids.get(timeout=args.timeout)
        print(f"zenoh: seq {result['seq']} {result['status']}; grid {grid['width']}x{grid['height']} "
              f"of {grid['resolution_m']} m, 10 m ahead: {cell(grid, 10.0, 0.0)}")
        follower.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
