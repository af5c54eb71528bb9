#!/usr/bin/env python3
"""Makes real near-to-far frames in farsight's `dir` format from KITTI 2015 stereo data.

Each frame is what a vehicle would send when its stereo (or lidar) reaches only the near
field: the rectified left colour image and a disparity map that covers **only the near
field**, with traversability truth for the **whole image** to score the far field on.

Source: `tests/fixtures/stereo/kitti2015/` (left `image_2`, lidar ground-truth disparity
`disp_occ_0`) and the hand labels of `tests/fixtures/realscenes/kitti2015_hand/`. The
truth is the hand labels; with `--labels lidar` it is made from the lidar points instead
(ground where a point lies within 0.25 m of a plane fitted to the lidar points, obstacle
where it is higher, unknown where there is no point), the way frames without hand labels
are made.

Variants (one `dir` dataset each, written under OUT/):

| name      | near field | disparity                              | what it stresses            |
|-----------|------------|----------------------------------------|-----------------------------|
| near10    | 10 m       | lidar, dense                           | a short near field          |
| near15    | 15 m       | lidar, dense                           | KITTI as the issue measured |
| near20    | 20 m       | lidar, dense                           | a long near field           |
| sparse15  | 15 m       | lidar, every 4th row, 1 column in 3    | a sparse (scanning) sensor  |
| half15    | 15 m       | lidar, image and disparity at half size| another focal length        |

Usage: python3 tests/realscenes/make_frames.py OUT [--labels hand|lidar]
then:  farsight-replay OUT/near10 OUT/near15 OUT/near20 OUT/sparse15 OUT/half15 --out REPORT

Needs numpy and Pillow.
"""

import argparse
import pathlib

import numpy as np
from PIL import Image

ROOT = pathlib.Path(__file__).resolve().parents[2]
STEREO = ROOT / "tests/fixtures/stereo/kitti2015"
HAND = ROOT / "tests/fixtures/realscenes/kitti2015_hand"
FOCAL_PX = 721.5377
BASELINE_M = 0.5327
CX_PX, CY_PX = 609.5593, 172.854
FRAMES = ["000000", "000001"]
GROUND, OBSTACLE, UNKNOWN = 0, 1, 2


def read_disparity(path):
    raw = np.asarray(Image.open(path), dtype=np.float64)
    return np.where(raw > 0, raw / 256.0, np.nan)


def write_disparity(path, disparity):
    raw = np.where(np.isfinite(disparity), np.round(disparity * 256.0), 0)
    Image.fromarray(np.clip(raw, 0, 65535).astype(np.uint16)).save(path)


def near_only(disparity, near_range_m, focal_px):
    """Keeps disparity only where the range is at most `near_range_m`."""
    near = focal_px * BASELINE_M / near_range_m
    return np.where(disparity >= near, disparity, np.nan)


def sparse(disparity):
    """Every 4th row and one column in three: a scanning sensor's pattern."""
    out = np.full_like(disparity, np.nan)
    out[::4, ::3] = disparity[::4, ::3]
    return out


def lidar_labels(disparity):
    """Ground/obstacle from the lidar points and a plane `d = a u + b v + c` fitted to
    the points below the horizon (least squares, refitted three times to the points
    within 1 px of it). A point's height above the plane is `h = r H / d`, with `r` its
    disparity above the plane's and `H = B / |(a, b)|` the camera height: within 0.25 m
    is ground, higher is obstacle, lower (or no point) unknown."""
    h, w = disparity.shape
    v, u = np.mgrid[0:h, 0:w]
    valid = np.isfinite(disparity)
    below = valid & (v > CY_PX)
    keep = below.copy()
    for _ in range(3):
        a = np.c_[u[keep], v[keep], np.ones(keep.sum())]
        coef, *_ = np.linalg.lstsq(a, disparity[keep], rcond=None)
        residual = disparity - (coef[0] * u + coef[1] * v + coef[2])
        keep = below & (np.abs(residual) < 1.0)
    camera_height = BASELINE_M / np.hypot(coef[0], coef[1])
    height = np.where(valid, residual * camera_height / np.where(valid, disparity, 1.0), np.nan)
    labels = np.full((h, w), UNKNOWN, np.uint8)
    labels[valid & (np.abs(height) <= 0.25)] = GROUND
    labels[valid & (height > 0.25)] = OBSTACLE
    return labels


def half(image, disparity, labels):
    """Half size: colour by 2x2 averaging, disparity and labels by taking the top-left
    pixel of each 2x2 block (disparity halves with the focal length)."""
    h, w = disparity.shape[0] // 2 * 2, disparity.shape[1] // 2 * 2
    img = image[:h, :w].astype(np.float64)
    img = (img[0::2, 0::2] + img[1::2, 0::2] + img[0::2, 1::2] + img[1::2, 1::2]) / 4.0
    return (
        np.round(img).astype(np.uint8),
        disparity[:h:2, :w:2] / 2.0,
        labels[:h:2, :w:2],
    )


def write_dataset(out, name, frames, focal_px, cx_px, cy_px):
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    (d / "dataset.toml").write_text(
        f'name = "kitti2015_{name}"\n\n[camera]\nfocal_px = {focal_px}\n'
        f"baseline_m = {BASELINE_M}\ncx_px = {cx_px}\ncy_px = {cy_px}\n"
    )
    for stem, image, disparity, labels in frames:
        Image.fromarray(image).save(d / f"{stem}.left.png")
        write_disparity(d / f"{stem}.disp.png", disparity)
        Image.fromarray(labels).save(d / f"{stem}.labels.png")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out", type=pathlib.Path)
    parser.add_argument("--labels", choices=["hand", "lidar"], default="hand")
    args = parser.parse_args()
    variants = {name: [] for name in ["near10", "near15", "near20", "sparse15", "half15"]}
    for stem in FRAMES:
        image = np.asarray(Image.open(STEREO / f"image_2/{stem}_10.png").convert("RGB"))
        lidar = read_disparity(STEREO / f"disp_occ_0/{stem}_10.png")
        if args.labels == "hand":
            labels = np.asarray(Image.open(HAND / f"{stem}.labels.png"), dtype=np.uint8)
        else:
            labels = lidar_labels(lidar)
        for metres in (10, 15, 20):
            variants[f"near{metres}"].append(
                (stem, image, near_only(lidar, metres, FOCAL_PX), labels)
            )
        variants["sparse15"].append((stem, image, sparse(near_only(lidar, 15, FOCAL_PX)), labels))
        small, small_disp, small_labels = half(image, lidar, labels)
        variants["half15"].append(
            (stem, small, near_only(small_disp, 15, FOCAL_PX / 2), small_labels)
        )
    for name, frames in variants.items():
        if name == "half15":
            write_dataset(args.out, name, frames, FOCAL_PX / 2, CX_PX / 2, CY_PX / 2)
        else:
            write_dataset(args.out, name, frames, FOCAL_PX, CX_PX, CY_PX)
        print(f"{args.out / name}: {len(frames)} frames")


if __name__ == "__main__":
    main()
