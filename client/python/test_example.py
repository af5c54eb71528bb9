"""Runs farsight_example.py's functions against a real server: FARSIGHT_URL (its HTTP
base URL) and FARSIGHT_ZENOH (its Zenoh listener, e.g. tcp/127.0.0.1:7447) name it.
tests/tests/python_example.rs starts one and runs ``python3 -m pytest client/python``.
Without the variables the tests are skipped."""

import base64
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

import farsight_example as fx

URL = os.environ.get("FARSIGHT_URL")
ZENOH = os.environ.get("FARSIGHT_ZENOH")
# Every answer within this many seconds (a busy machine included).
TIMEOUT = 60.0

needs_server = pytest.mark.skipif(not URL or not ZENOH, reason="FARSIGHT_URL and FARSIGHT_ZENOH name no server")


def vehicle():
    """A vehicle name of its own for each test."""
    return f"py-{uuid.uuid4().hex[:8]}"


def kitti_frame(name, seq):
    return fx.png_frame(
        name,
        seq,
        fx.KITTI_CAMERA,
        fx.KITTI / "image_2" / "000000_10.png",
        fx.KITTI / "disp_occ_0" / "000000_10.png",
    )


@needs_server
def test_a_stereo_pair_over_multipart_gets_a_json_answer():
    name = vehicle()
    answer = fx.send_multipart(
        URL,
        name,
        7,
        {"focal_px": 615.0, "baseline_m": 0.1},
        {"left": fx.TSUKUBA / "im3.png", "right": fx.TSUKUBA / "im4.png"},
        timeout=TIMEOUT,
    )
    assert (answer["vehicle"], answer["seq"]) == (name, 7)
    assert (answer["width"], answer["height"]) == (384, 288)
    assert answer["status"] in ("ok", "degenerate")
    assert base64.b64decode(answer["mask_png_base64"]).startswith(b"\x89PNG")


@needs_server
def test_an_image_and_disparity_over_cbor_gets_its_mask_and_cost_grid():
    name = vehicle()
    result = fx.send_cbor(URL, kitti_frame(name, 3), timeout=TIMEOUT)
    assert (result["vehicle"], result["seq"], result["status"]) == (name, 3, "ok")
    assert len(result["mask"]) == result["width"] * result["height"] == 1242 * 375
    assert set(result["mask"]) <= {0, 1, 2} and 1 in result["mask"] and 0 in result["mask"]
    grid = result["costmap"]
    assert grid["frame_id"] == f"{name}/ground"
    assert len(grid["data"]) == grid["width"] * grid["height"]
    # Ground is seen a few metres ahead of the car.
    assert fx.cell(grid, 8.0, 0.0) is not None
    assert fx.cell(grid, -1.0, 0.0) is None


@needs_server
def test_an_error_answer_names_its_code():
    frame = kitti_frame(vehicle(), 1)
    frame["overrides"] = {"no_such_param": 1}
    with pytest.raises(RuntimeError, match="HTTP 422: unprocessable: unknown parameter `no_such_param`"):
        fx.send_cbor(URL, frame, timeout=TIMEOUT)


@needs_server
def test_a_published_frame_brings_its_result_and_grid_to_the_follower():
    name = vehicle()
    with fx.zenoh_session(ZENOH) as session:
        follower = fx.Follower(session, name)
        fx.publish(session, kitti_frame(name, 11))
        result = follower.results.get(timeout=TIMEOUT)
        grid = follower.grids.get(timeout=TIMEOUT)
        follower.close()
    assert (result["vehicle"], result["seq"], result["status"]) == (name, 11, "ok")
    assert grid == result["costmap"]


@needs_server
def test_the_script_runs_end_to_end():
    script = Path(fx.__file__)
    run = subprocess.run(
        [sys.executable, str(script), "--url", URL, "--zenoh", ZENOH, "--vehicle", vehicle()],
        capture_output=True,
        text=True,
        timeout=3 * TIMEOUT,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == ["multipart", "cbor", "zenoh"], run.stdout
