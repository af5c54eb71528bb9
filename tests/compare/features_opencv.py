#!/usr/bin/env python3
"""farsight's 38 patch features against the same features computed with OpenCV.

Setup:  pip install opencv-python-headless numpy
Run:    python3 tests/compare/features_opencv.py            (runs the farsight bench via cargo)
        python3 tests/compare/features_opencv.py --farsight-ms 7.3   (use a known figure)

Both sides use the KITTI image fixtures/stereo/kitti2015/image_2/000000_10.png stretched
to 640x480 by nearest neighbour, src(x * 1242 // 640, y * 375 // 480), and 10x10 patches
(3072). OpenCV computes the same definition as farsight (server/core/src/pipeline/features/
gabor.rs): cvtColor to Lab on float RGB; a pyramid of 2x2 box averages (cv2.resize
INTER_AREA, exact for the even sizes of 640x480); per level a 15x15 Gabor pair from
getGaborKernel (wavelength 4, sigma 2.25, gamma 1, psi 0 and -pi/2) normalised so that
its envelope sums to 1, minus its DC times the envelope (zero DC); filter2D with
BORDER_REPLICATE; magnitude; nearest upsampling; population mean/std per patch.
It also times the classic full-resolution bank (kernels 15, 29, 57, 113 px wide, no
pyramid). OpenCV runs single-threaded (cv2.setNumThreads(1)), as farsight does.

Prints medians (wall and thread CPU, ms) side by side with farsight's, the ratios, and
how far farsight's feature values are from OpenCV's: once on cvtColor's Lab (whose float
path interpolates a 3D table, up to ~0.2 off in a and b), once with the bank run on an
exact float64 Lab, which isolates the Gabor part.
"""

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
KITTI = os.path.join(ROOT, "tests", "fixtures", "stereo", "kitti2015", "image_2", "000000_10.png")
W, H, PATCH = 640, 480, 10
WAVELENGTH, SIGMA, RADIUS = 4.0, 2.25, 7
ORIENTATIONS = [0.0, 45.0, 90.0, 135.0]
SCALES = 4


def stretched_image():
    bgr = cv2.imread(KITTI, cv2.IMREAD_COLOR)
    if bgr is None:
        sys.exit(f"cannot read {KITTI}")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    sh, sw = rgb.shape[:2]
    ys = np.arange(H) * sh // H
    xs = np.arange(W) * sw // W
    return np.ascontiguousarray(rgb[ys][:, xs])


def bank(wavelength, sigma, radius):
    """Per orientation (re, im) float32 kernels, envelope-normalised, zero DC."""
    size = 2 * radius + 1
    t = np.arange(-radius, radius + 1, dtype=np.float64)
    env1 = np.exp(-t * t / (2 * sigma * sigma))
    env = np.outer(env1, env1) / env1.sum() ** 2  # sums to 1
    scale = 1.0 / env1.sum() ** 2
    kernels = []
    for deg in ORIENTATIONS:
        theta = math.radians(deg)
        re = cv2.getGaborKernel((size, size), sigma, theta, wavelength, 1.0, 0.0, ktype=cv2.CV_64F) * scale
        im = cv2.getGaborKernel((size, size), sigma, theta, wavelength, 1.0, -math.pi / 2, ktype=cv2.CV_64F) * scale
        re -= re.sum() * env
        kernels.append((re.astype(np.float32), im.astype(np.float32)))
    return kernels


def patch_stats(full):
    """Population mean and std of each 10x10 patch of a 480x640 plane, patch-major."""
    blocks = full.reshape(H // PATCH, PATCH, W // PATCH, PATCH).astype(np.float64)
    return blocks.mean(axis=(1, 3)).ravel(), blocks.std(axis=(1, 3)).ravel()


def upsample(plane, s):
    f = 1 << s
    return np.repeat(np.repeat(plane, f, axis=0), f, axis=1)[:H, :W]


def opencv_lab(rgb):
    return cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def exact_lab(rgb):
    """Textbook sRGB -> Lab (D65) in float64, as farsight defines it. OpenCV's float
    path interpolates a 3D table and is off by up to ~0.2 in a and b."""
    m = np.array([[0.4124564, 0.3575761, 0.1804375],
                  [0.2126729, 0.7151522, 0.0721750],
                  [0.0193339, 0.1191920, 0.9503041]])
    m = m / m.sum(axis=1, keepdims=True)
    c = rgb.astype(np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    t = lin @ m.T
    d = 6.0 / 29.0
    f = np.where(t > d ** 3, np.cbrt(t), t / (3 * d * d) + 4.0 / 29.0)
    lab = np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)
    return lab.astype(np.float32)


def features_pyramid(rgb, kernels, lab_of=opencv_lab):
    lab = lab_of(rgb)
    out = np.empty((H // PATCH * W // PATCH, 38))
    for c in range(3):
        out[:, 2 * c], out[:, 2 * c + 1] = patch_stats(lab[:, :, c])
    level = np.ascontiguousarray(lab[:, :, 0])
    for s in range(SCALES):
        if s > 0:
            lh, lw = level.shape
            level = cv2.resize(level, ((lw + 1) // 2, (lh + 1) // 2), interpolation=cv2.INTER_AREA)
        for o, (re, im) in enumerate(kernels):
            mag = cv2.magnitude(
                cv2.filter2D(level, cv2.CV_32F, re, borderType=cv2.BORDER_REPLICATE),
                cv2.filter2D(level, cv2.CV_32F, im, borderType=cv2.BORDER_REPLICATE),
            )
            k = 6 + 2 * (4 * s + o)
            out[:, k], out[:, k + 1] = patch_stats(upsample(mag, s))
    return out


def features_full_resolution(rgb, banks):
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    out = np.empty((H // PATCH * W // PATCH, 38))
    for c in range(3):
        out[:, 2 * c], out[:, 2 * c + 1] = patch_stats(lab[:, :, c])
    l = np.ascontiguousarray(lab[:, :, 0])
    for s, kernels in enumerate(banks):
        for o, (re, im) in enumerate(kernels):
            mag = cv2.magnitude(
                cv2.filter2D(l, cv2.CV_32F, re, borderType=cv2.BORDER_REPLICATE),
                cv2.filter2D(l, cv2.CV_32F, im, borderType=cv2.BORDER_REPLICATE),
            )
            k = 6 + 2 * (4 * s + o)
            out[:, k], out[:, k + 1] = patch_stats(mag)
    return out


def median_ms(f, runs):
    f()
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.thread_time()
        f()
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def farsight_bench(dump):
    cmd = ["cargo", "bench", "-p", "farsight-server", "--bench", "features", "--", "--dump-features", dump]
    print("running:", " ".join(cmd), file=sys.stderr)
    text = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    print(text, file=sys.stderr)
    m = re.search(r"^640x480\s+\d+\s+\S+ / \S+\s+\S+ / \S+\s+(\S+) / (\S+)", text, re.M)
    if not m:
        sys.exit("could not parse the farsight bench output")
    return float(m.group(1)), float(m.group(2))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--farsight-ms", type=float, help="farsight total at 640x480 (skips cargo and the value check)")
    ap.add_argument("--runs", type=int, default=11)
    args = ap.parse_args()

    cv2.setNumThreads(1)
    rgb = stretched_image()
    kernels = bank(WAVELENGTH, SIGMA, RADIUS)
    banks = [bank(WAVELENGTH * (1 << s), SIGMA * (1 << s), RADIUS * (1 << s)) for s in range(SCALES)]

    pyr_wall, pyr_cpu = median_ms(lambda: features_pyramid(rgb, kernels), args.runs)
    full_wall, full_cpu = median_ms(lambda: features_full_resolution(rgb, banks), args.runs)

    farsight = None
    if args.farsight_ms is not None:
        fs_wall = fs_cpu = args.farsight_ms
    else:
        with tempfile.TemporaryDirectory() as tmp:
            dump = os.path.join(tmp, "features.f32")
            fs_wall, fs_cpu = farsight_bench(dump)
            farsight = np.fromfile(dump, dtype="<f4").reshape(-1, 38).astype(np.float64)

    print(f"38 features per 10x10 patch, 640x480 KITTI 000000_10 stretched, 3072 patches, "
          f"single thread, median of {args.runs} runs (ms)")
    print(f"{'implementation':<44} {'wall':>8} {'cpu':>8} {'cpu vs farsight':>16}")
    rows = [
        ("farsight extract_features (Rust)", fs_wall, fs_cpu),
        ("OpenCV, same pyramid bank (filter2D)", pyr_wall, pyr_cpu),
        ("OpenCV, full-resolution bank (15..113 px)", full_wall, full_cpu),
    ]
    for name, wall, cpu in rows:
        print(f"{name:<44} {wall:8.2f} {cpu:8.2f} {cpu / fs_cpu:15.1f}x")

    if farsight is not None:
        groups = [("L mean, std", [0, 1]), ("a mean, std", [2, 3]), ("b mean, std", [4, 5])]
        groups += [(f"gabor scale {s}", list(range(6 + 8 * s, 14 + 8 * s))) for s in range(SCALES)]
        for title, lab_of in [("cvtColor Lab", opencv_lab), ("exact numpy Lab", exact_lab)]:
            reference = features_pyramid(rgb, kernels, lab_of)
            print(f"\nfarsight - OpenCV pyramid bank on {title}, per feature group:")
            print(f"{'features':<16} {'max |diff|':>11} {'max rel (|ref|>1)':>18} {'ref range':>20}")
            for name, cols in groups:
                f, r = farsight[:, cols], reference[:, cols]
                diff = np.abs(f - r)
                big = np.abs(r) > 1.0
                rel = (diff[big] / np.abs(r[big])).max() if big.any() else float("nan")
                print(f"{name:<16} {diff.max():11.3g} {rel:18.3g} {r.min():9.3g}..{r.max():<9.3g}")


if __name__ == "__main__":
    main()
