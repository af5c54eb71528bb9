#!/usr/bin/env python3
"""farsight's semi-global matcher beside OpenCV's StereoSGBM, quality and speed in one run.

Run by hand from the workspace root, after building the CLI:

    pip install opencv-python-headless numpy
    cargo build --release -p farsight-server
    python3 tests/compare/stereo_opencv.py [--bin target/release/farsight-server] [--runs 7] [--rounds 3]

Quality: every pair in tests/fixtures/stereo; bad-2 = share of ground-truth pixels whose
estimate is off by more than 2 px, a missing estimate counting as bad; density = share of
pixels with an estimate. Both are taken over columns x >= max disparity (OpenCV leaves the
left band empty). OpenCV: MODE_SGBM_3WAY, blockSize 5, P1 = 8*cn*25, P2 = 32*cn*25, on the
colour images (cn = 3) as OpenCV users would call it and on grey ones (cn = 1), the better
of the two counting; farsight converts colour to grey, and is also scored at half size (the
cycle's match under the robust profile, `--scale 2`).

Speed: single thread, --rounds alternating rounds (OpenCV, then farsight's variants) of
--runs runs each, the median of the rounds' medians, of the matcher alone (farsight times itself with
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


def farsight(binary, left_path, right_path, max_disp, repeat=1, threads=1, kernels="best", scale=1):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "disp.png")
        cmd = [binary, "disparity", left_path, right_path, "--max-disp", str(max_disp), "-o", out,
               "--json", "--repeat", str(repeat), "--threads", str(threads), "--kernels", kernels,
               "--scale", str(scale)]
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
    print("OpenCV's best is the better of its colour and grey runs; farsight half size is the")
    print("cycle's match under the robust profile (`sgm_scale` 2, `disparity --scale 2`).\n")
    print("| pair | max disp | OpenCV colour bad-2 | OpenCV grey bad-2 | OpenCV best | OpenCV density "
          "| farsight bad-2 | farsight density | farsight - OpenCV best | farsight half size bad-2 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, l, r, g, div, invalid, max_disp in PAIRS:
        gt_raw = cv2.imread(os.path.join(FIX, g), cv2.IMREAD_UNCHANGED).astype(np.float32)
        gt = gt_raw / div
        valid = np.ones(gt.shape, bool) if invalid is None else gt_raw != invalid
        cv = {}
        for mode, flag in (("colour", cv2.IMREAD_COLOR), ("grey", cv2.IMREAD_GRAYSCALE)):
            left = cv2.imread(os.path.join(FIX, l), flag)
            right = cv2.imread(os.path.join(FIX, r), flag)
            cv[mode] = scores(opencv_sgbm(left, right, max_disp), gt, valid, max_disp)
        best_mode = min(cv, key=lambda m: cv[m][0])
        cv_best, cv_density = cv[best_mode]
        fs, _ = farsight(binary, os.path.join(FIX, l), os.path.join(FIX, r), max_disp)
        fs_b, fs_d = scores(fs, gt, valid, max_disp)
        half, _ = farsight(binary, os.path.join(FIX, l), os.path.join(FIX, r), max_disp, scale=2)
        half_b, _ = scores(half, gt, valid, max_disp)
        print(f"| {name} | {max_disp} | {cv['colour'][0]:.2%} | {cv['grey'][0]:.2%} | {cv_best:.2%} ({best_mode}) "
              f"| {cv_density:.2%} | {fs_b:.2%} | {fs_d:.2%} | {100 * (fs_b - cv_best):+.2f} pt | {half_b:.2%} |")
    print()


def opencv_ms(l, r, max_disp, runs):
    times, cpu = [], []
    for _ in range(runs):
        t, c = time.perf_counter(), time.thread_time()
        opencv_sgbm(l, r, max_disp)
        times.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.thread_time() - c) * 1e3)
    return float(np.median(times)), float(np.median(cpu))


def speed(binary, runs, rounds):
    print(f"## Speed (one thread unless said; {rounds} alternating rounds of {runs} runs a side; "
          "each figure the median of the rounds' medians, ms)\n")
    print("Ratios are farsight / OpenCV: below 1, farsight is faster. CPU = the matching thread's CPU time.\n")
    print("| size | max disp | OpenCV 3WAY grey, wall / CPU | farsight, wall / CPU | CPU ratio | wall ratio "
          "| farsight AVX2 CPU, ratio | farsight half size CPU, ratio | farsight 2 threads wall, speed-up |")
    print("|---|---|---|---|---|---|---|---|---|")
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
            rows = {k: [] for k in ("cv", "cv_cpu", "fs", "fs_cpu", "avx2_cpu", "half_cpu", "two")}
            for _ in range(rounds):
                cv_ms, cv_cpu = opencv_ms(l, r, max_disp, runs)
                _, t1 = farsight(binary, lp, rp, max_disp, repeat=runs, threads=1)
                _, ta = farsight(binary, lp, rp, max_disp, repeat=runs, threads=1, kernels="avx2")
                _, th = farsight(binary, lp, rp, max_disp, repeat=runs, threads=1, scale=2)
                _, t2 = farsight(binary, lp, rp, max_disp, repeat=runs, threads=2)
                for key, value in (("cv", cv_ms), ("cv_cpu", cv_cpu), ("fs", t1["median_ms"]),
                                   ("fs_cpu", t1["median_cpu_ms"]), ("avx2_cpu", ta["median_cpu_ms"]),
                                   ("half_cpu", th["median_cpu_ms"]), ("two", t2["median_ms"])):
                    rows[key].append(value)
            m = {k: float(np.median(v)) for k, v in rows.items()}
            isa = t1["isa"]
            print(f"| {w}x{h} | {max_disp} | {m['cv']:.1f} / {m['cv_cpu']:.1f} | {m['fs']:.1f} / {m['fs_cpu']:.1f} ({isa}) "
                  f"| **{m['fs_cpu'] / m['cv_cpu']:.2f}x** | {m['fs'] / m['cv']:.2f}x "
                  f"| {m['avx2_cpu']:.1f}, {m['avx2_cpu'] / m['cv_cpu']:.2f}x "
                  f"| {m['half_cpu']:.1f}, {m['half_cpu'] / m['cv_cpu']:.2f}x "
                  f"| {m['two']:.1f}, {m['fs'] / m['two']:.2f}x |")
    print()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bin", default="target/release/farsight-server")
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    if not os.path.exists(args.bin):
        sys.exit(f"{args.bin} not found: build it with `cargo build --release -p farsight-server` or pass --bin")
    print(f"OpenCV {cv2.__version__}\n")
    quality(args.bin)
    speed(args.bin, args.runs, args.rounds)


if __name__ == "__main__":
    main()
