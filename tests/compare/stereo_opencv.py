#!/usr/bin/env python3
"""farsight's semi-global matcher beside OpenCV's StereoSGBM, quality and speed in one run.

Run by hand from the workspace root, after building the CLI:

    pip install opencv-python-headless numpy
    cargo build --release -p farsight-server
    python3 tests/compare/stereo_opencv.py [--bin target/release/farsight-server] [--runs 7]

Quality: every pair in tests/fixtures/stereo; bad-2 = share of ground-truth pixels whose
estimate is off by more than 2 px, a missing estimate counting as bad; density = share of
pixels with an estimate. Both are taken over columns x >= max disparity (OpenCV leaves the
left band empty). OpenCV: MODE_SGBM_3WAY, blockSize 5, P1 = 8*cn*25, P2 = 32*cn*25, on the
colour images (cn = 3) as OpenCV users would call it; farsight converts colour to grey.

Speed: single thread, median of --runs runs of the matcher alone (farsight times itself with
`--repeat`, excluding PNG I/O), OpenCV on grey images (cn = 1) with cv2.setNumThreads(1), at
640x480 (KITTI 000000_10 resized) with 64 and 128 disparities and 1242x375 with 128.
The machine may be shared: read the ratios, not the absolute times. On a loaded machine wall
time mostly measures the scheduler, so CPU time is printed too: OpenCV's per call
(time.thread_time, median), farsight's the matcher thread's CPU time per run (median,
`median_cpu_ms` of the CLI's JSON, read from Linux's /proc/thread-self/schedstat), with the
best kernels this CPU has and with AVX2 ones (for CPUs without AVX-512).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

FIX = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "stereo")

# name, left, right, ground truth, divisor, invalid value (None = every pixel valid), max disparity
PAIRS = [
    ("tsukuba", "middlebury/tsukuba/im3.png", "middlebury/tsukuba/im4.png", "middlebury/tsukuba/disp3.pgm", 16.0, 0, 64),
    ("venus", "middlebury/venus/im2.png", "middlebury/venus/im6.png", "middlebury/venus/disp2.pgm", 8.0, None, 64),
    ("kitti 000000_10", "kitti2015/image_2/000000_10.png", "kitti2015/image_3/000000_10.png", "kitti2015/disp_occ_0/000000_10.png", 256.0, 0, 128),
    ("kitti 000001_10", "kitti2015/image_2/000001_10.png", "kitti2015/image_3/000001_10.png", "kitti2015/disp_occ_0/000001_10.png", 256.0, 0, 128),
]


def opencv_sgbm(left, right, max_disp):
    cn = 1 if left.ndim == 2 else left.shape[2]
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=max_disp,
        blockSize=5,
        P1=8 * cn * 25,
        P2=32 * cn * 25,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    raw = sgbm.compute(left, right).astype(np.float32) / 16.0
    raw[raw < 0] = np.nan
    return raw


def farsight(binary, left_path, right_path, max_disp, repeat=1, threads=1, kernels="best"):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "disp.png")
        cmd = [binary, "disparity", left_path, right_path, "--max-disp", str(max_disp), "-o", out,
               "--json", "--repeat", str(repeat), "--threads", str(threads), "--kernels", kernels]
        proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
        timing = json.loads(proc.stdout)
        png = cv2.imread(out, cv2.IMREAD_UNCHANGED).astype(np.float32)
    disp = png / 256.0
    disp[png == 0] = np.nan
    return disp, timing


def scores(disp, gt, valid, max_disp):
    cols = np.zeros_like(valid)
    cols[:, max_disp:] = True
    gt_mask = valid & cols
    est = disp[gt_mask]
    ok = np.isfinite(est) & (np.abs(est - gt[gt_mask]) <= 2.0)
    bad2 = 1.0 - ok.mean()
    density = np.isfinite(disp[:, max_disp:]).mean()
    return bad2, density


def quality(binary):
    print("## Quality (bad-2 over ground-truth pixels, missing = bad; x >= max disparity)\n")
    print("| pair | max disp | OpenCV bad-2 | OpenCV density | farsight bad-2 | farsight density |")
    print("|---|---|---|---|---|---|")
    for name, l, r, g, div, invalid, max_disp in PAIRS:
        left = cv2.imread(os.path.join(FIX, l), cv2.IMREAD_COLOR)
        right = cv2.imread(os.path.join(FIX, r), cv2.IMREAD_COLOR)
        gt_raw = cv2.imread(os.path.join(FIX, g), cv2.IMREAD_UNCHANGED).astype(np.float32)
        gt = gt_raw / div
        valid = np.ones(gt.shape, bool) if invalid is None else gt_raw != invalid
        cv_b, cv_d = scores(opencv_sgbm(left, right, max_disp), gt, valid, max_disp)
        fs, _ = farsight(binary, os.path.join(FIX, l), os.path.join(FIX, r), max_disp)
        fs_b, fs_d = scores(fs, gt, valid, max_disp)
        print(f"| {name} | {max_disp} | {cv_b:.2%} | {cv_d:.2%} | {fs_b:.2%} | {fs_d:.2%} |")
    print()


def speed(binary, runs):
    print(f"## Speed (single thread, median of {runs} runs, ms)\n")
    print("| size | max disp | OpenCV 3WAY grey | farsight | farsight 2 threads | ratio 1 thread | speed-up 2 threads "
          "| OpenCV CPU | farsight CPU | CPU ratio | farsight AVX2 CPU | AVX2 CPU ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    left = cv2.imread(os.path.join(FIX, "kitti2015/image_2/000000_10.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(os.path.join(FIX, "kitti2015/image_3/000000_10.png"), cv2.IMREAD_GRAYSCALE)
    cases = [((640, 480), 64), ((640, 480), 128), ((1242, 375), 128)]
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        for (w, h), max_disp in cases:
            l = cv2.resize(left, (w, h), interpolation=cv2.INTER_AREA) if (w, h) != left.shape[::-1] else left
            r = cv2.resize(right, (w, h), interpolation=cv2.INTER_AREA) if (w, h) != right.shape[::-1] else right
            lp, rp = os.path.join(tmp, "l.png"), os.path.join(tmp, "r.png")
            cv2.imwrite(lp, l)
            cv2.imwrite(rp, r)
            times, cpu = [], []
            for _ in range(runs):
                t, c = time.perf_counter(), time.thread_time()
                opencv_sgbm(l, r, max_disp)
                times.append((time.perf_counter() - t) * 1e3)
                cpu.append((time.thread_time() - c) * 1e3)
            cv_ms, cv_cpu = float(np.median(times)), float(np.median(cpu))
            _, t1 = farsight(binary, lp, rp, max_disp, repeat=runs, threads=1)
            _, t2 = farsight(binary, lp, rp, max_disp, repeat=runs, threads=2)
            fs_cpu = t1["median_cpu_ms"]
            _, ta = farsight(binary, lp, rp, max_disp, repeat=runs, threads=1, kernels="avx2")
            avx2_cpu = ta["median_cpu_ms"]
            fs1, fs2 = t1["median_ms"], t2["median_ms"]
            print(f"| {w}x{h} | {max_disp} | {cv_ms:.1f} | {fs1:.1f} | {fs2:.1f} | {fs1 / cv_ms:.2f}x | {fs1 / fs2:.2f}x "
                  f"| {cv_cpu:.1f} | {fs_cpu:.1f} | {fs_cpu / cv_cpu:.2f}x | {avx2_cpu:.1f} | {avx2_cpu / cv_cpu:.2f}x |")
    print()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bin", default="target/release/farsight-server")
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    if not os.path.exists(args.bin):
        sys.exit(f"{args.bin} not found: build it with `cargo build --release -p farsight-server` or pass --bin")
    print(f"OpenCV {cv2.__version__}\n")
    quality(args.bin)
    speed(args.bin, args.runs)


if __name__ == "__main__":
    main()
