#!/usr/bin/env python3
"""The whole learning cycle written with OpenCV, numpy and scikit-learn, timed beside farsight's.

One cycle per frame, as farsight's `Pipeline::run` runs it with `profile = paper`
(*Computationally Efficient Navigation System for Unmanned Ground Vehicles*): disparity (OpenCV StereoSGBM for a stereo pair, set up as
stereo_opencv.py's speed runs set it up: grey images, MODE_SGBM_3WAY, blockSize 5, P1 = 8*25,
P2 = 32*25, 128 disparities), the near field (range <= 7 m), a RANSAC ground plane in
disparity space in numpy (300 plausible hypotheses scored on at most 4096 near-field pixels,
camera height 0.3-4 m, tilt <= 20 deg, 1 px inlier band, two least-squares refits), eq. 1
basic labels (eps 0.5 px) and the eq. 2-3 confidence filter, the training patches (10x10, at
least half the pixels labelled, majority label, at most 2000 evenly spaced), the 38 features
exactly as features_opencv.py computes them (cvtColor Lab, its pyramid Gabor bank), the
features scaled to [1, 2] per column and weighted by eq. 4-5 saliency weights, scikit-learn
SVC (RBF, C = 1, gamma = "scale", tol = 1e-3) trained on the frame's training patches, every
patch decided, ground above the plane's horizon made unknown, and the mask painted.

Frames: the two LAGR-format fixture frames farsight's whole-cycle bench times
(tests/benches/pipeline.rs: fixtures/lagr/.../frame001.mat, frame002.mat, 640x480, image +
disparity, so neither side runs a matcher; camera 430 px, 0.12 m), and KITTI 2015 000000_10
as a stereo pair (both sides match it first), cropped to 1240x360 (rows 15..375) so that its
patches and pyramid levels divide exactly (camera 721.5377 px, 0.5327 m, principal point at
the crop's centre). farsight's side is the same bench with `-- --compare DIR`: the same
frames, from decoded buffers, with the cost grid off (the Python cycle has none) and on.

Single thread on both sides (OMP/OpenBLAS one thread, cv2.setNumThreads(1); farsight's
pipeline is single-threaded). Each side: median and minimum wall time of N whole cycles after
one warm-up, and the mean thread CPU time a cycle (farsight reads its thread's CPU time from
/proc/thread-self/schedstat, which moves at scheduler ticks, so both sides give the mean). Then, so that the Python cycle is shown to be a
real one: its support vectors, training patches and camera height beside farsight's, the
share of pixels on which the two masks agree, and on the LAGR frames both masks' G-means
(eq. 7-8, obstacle positive) over the hand-labelled pixels both classify, with the coverage.

Setup:   pip install opencv-python-headless scikit-learn numpy      (scipy comes with sklearn)
Run:     python3 tests/compare/cycle_opencv_sklearn.py                # runs `cargo bench` itself
         python3 tests/compare/cycle_opencv_sklearn.py path/to/pipeline-bench-binary
         python3 tests/compare/cycle_opencv_sklearn.py --python-only
Env:     FARSIGHT_BENCH_RUNS (default 21, at least 11) for both sides.

Prints one table of whole-cycle times (ms) with the ratio Python / farsight of the medians
(> 1: farsight faster) and of the CPU times, the stage medians side by side, and the sanity
checks. The machine's load affects both sides.
"""

import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import scipy.io  # noqa: E402
from sklearn.svm import SVC  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.dont_write_bytecode = True  # no __pycache__ beside the sibling scripts imported here
import features_opencv  # noqa: E402
import stereo_opencv  # noqa: E402

ROOT = HERE.parents[1]
FIX = ROOT / "tests" / "fixtures"
LAGR = FIX / "lagr" / "labeled_lagr_data_640x480_DS1A"
KITTI = FIX / "stereo" / "kitti2015"
KITTI_CROP = (0, 15, 1240, 360)  # x0, y0, width, height: as tests/benches/pipeline.rs
RUNS = max(11, int(os.environ.get("FARSIGHT_BENCH_RUNS", "21")))

# farsight's Params defaults (proto/src/params.rs).
NEAR_RANGE_M, EPS_PX, PATCH, MIN_LABEL_FRACTION = 7.0, 0.5, 10, 0.5
MIN_TRAINING, MAX_TRAINING = 10, 2000
RANSAC_ITERATIONS, DRAWS_PER_ITERATION, SCORING_SAMPLE, MIN_PLANE_POINTS = 300, 50, 4096, 50
INLIER_PX, MAX_TILT_DEG, MIN_HEIGHT_M, MAX_HEIGHT_M = 1.0, 20.0, 0.3, 4.0
MAX_DISPARITY = 128
GROUND, OBSTACLE, UNKNOWN = 0, 1, 2
KERNELS = features_opencv.bank(features_opencv.WAVELENGTH, features_opencv.SIGMA, features_opencv.RADIUS)
STAGES = ["stereo", "ground", "labels", "features", "saliency", "svm_train", "classify"]


class Camera:
    def __init__(self, focal_px, baseline_m, width, height):
        self.f, self.b = focal_px, baseline_m
        self.cx, self.cy = (width - 1) / 2.0, (height - 1) / 2.0


# ---- frames -----------------------------------------------------------------------------

def lagr_frame(name):
    """RGB (H, W, 3) uint8, disparity (H, W) float32 with NaN invalid, hand labels (H, W)."""
    m = scipy.io.loadmat(LAGR / f"{name}.mat")
    rgb = np.ascontiguousarray(np.transpose(m["im_rgb"], (1, 0, 2))).astype(np.uint8)
    d = np.asarray(m["im_disparity"], dtype=np.float64).T
    valid = np.isfinite(d) & (d > 0)
    if "stereo_disparity_valid" in m:
        valid &= np.asarray(m["stereo_disparity_valid"]).T != 0
    disparity = np.where(valid, d, np.nan).astype(np.float32)
    labels = np.asarray(m["manual_human_labeling_mask"], dtype=np.float64).T
    truth = np.where(labels == 0, GROUND, np.where(labels == 1, OBSTACLE, UNKNOWN)).astype(np.uint8)
    return rgb, disparity, truth


def kitti_pair():
    x0, y0, w, h = KITTI_CROP
    read = lambda p: cv2.cvtColor(cv2.imread(str(KITTI / p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)  # noqa: E731
    left, right = (np.ascontiguousarray(read(p)[y0:y0 + h, x0:x0 + w]) for p in
                   ["image_2/000000_10.png", "image_3/000000_10.png"])
    return left, right


# ---- the cycle ----------------------------------------------------------------------------

def plausible(p, cam):
    """Camera height in range and tilt small, per plane row (a, b, c) of `p`."""
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    nz = (c + a * cam.cx + b * cam.cy) / cam.f
    norm = np.sqrt(a * a + b * b + nz * nz)
    with np.errstate(divide="ignore", invalid="ignore"):
        height = cam.b / norm
        tilt = np.degrees(np.arccos(np.clip(b / norm, -1.0, 1.0)))
        return (np.isfinite(norm) & (norm > 0) & (b > 0) & (height >= MIN_HEIGHT_M)
                & (height <= MAX_HEIGHT_M) & (tilt <= MAX_TILT_DEG))


def planes_through(u, v, d):
    """Planes d = a u + b v + c through triples (rows of the (k, 3) arrays); NaN if collinear."""
    e1 = np.stack([u[:, 1] - u[:, 0], v[:, 1] - v[:, 0], d[:, 1] - d[:, 0]], axis=1)
    e2 = np.stack([u[:, 2] - u[:, 0], v[:, 2] - v[:, 0], d[:, 2] - d[:, 0]], axis=1)
    n = np.cross(e1, e2)
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = -n[:, 0] / n[:, 2], -n[:, 1] / n[:, 2]
        c = d[:, 0] - a * u[:, 0] - b * v[:, 0]
    p = np.stack([a, b, c], axis=1)
    p[np.abs(n[:, 2]) < 1e-12] = np.nan
    return p


def refit(u, v, d, p):
    inl = np.abs(p[0] * u + p[1] * v + p[2] - d) <= INLIER_PX
    k = int(inl.sum())
    if k < 3:
        return None, k
    a = np.stack([u[inl], v[inl], np.ones(k)], axis=1)
    return np.linalg.solve(a.T @ a, a.T @ d[inl]), k


def ground_plane(disparity, cam, seed=1):
    """farsight's ground.rs in numpy: None, or ((a, b, c), inliers, camera height)."""
    near = cam.f * cam.b / NEAR_RANGE_M
    vs, us = np.nonzero(disparity >= near)  # NaN compares false
    u, v, d = us.astype(np.float64), vs.astype(np.float64), disparity[vs, us].astype(np.float64)
    n = len(d)
    if n < MIN_PLANE_POINTS:
        return None
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, n, SCORING_SAMPLE) if n > SCORING_SAMPLE else np.arange(n)
    su, sv, sd = u[pick], v[pick], d[pick]
    found, draws = [], 0
    max_draws = RANSAC_ITERATIONS * DRAWS_PER_ITERATION
    while sum(len(f) for f in found) < RANSAC_ITERATIONS and draws < max_draws:
        k = min(4 * RANSAC_ITERATIONS, max_draws - draws)
        t = rng.integers(0, len(sd), (k, 3))
        draws += k
        p = planes_through(su[t], sv[t], sd[t])
        found.append(p[plausible(p, cam)])
    planes = np.concatenate(found)[:RANSAC_ITERATIONS]
    if len(planes) == 0:
        return None
    su32, sv32, sd32, pl32 = (x.astype(np.float32) for x in (su, sv, sd, planes))
    scores = (np.abs(pl32[:, :1] * su32 + pl32[:, 1:2] * sv32 + pl32[:, 2:] - sd32) <= INLIER_PX).sum(axis=1)
    plane = planes[int(np.argmax(scores))]  # the first best, as farsight keeps it
    inliers = int((np.abs(plane[0] * u + plane[1] * v + plane[2] - d) <= INLIER_PX).sum())
    for _ in range(2):
        p, k = refit(u, v, d, plane)
        if p is None or not plausible(p[None, :], cam)[0] or k < inliers:
            break
        plane, inliers = p, k
    a, b, c = plane
    nz = (c + a * cam.cx + b * cam.cy) / cam.f
    return (a, b, c), inliers, cam.b / np.sqrt(a * a + b * b + nz * nz)


def training_patches(disparity, plane, cam):
    """Eq. 1 labels, the eq. 2-3 filter and the patch rule: patch indices and +-1 labels."""
    h, w = disparity.shape
    a, b, c = plane
    threshold = ((a * np.arange(w))[None, :] + (b * np.arange(h) + c)[:, None]).astype(np.float32) + np.float32(EPS_PX)
    near = disparity >= np.float32(cam.f * cam.b / NEAR_RANGE_M)
    obstacle = near & (disparity >= threshold)
    ground = near & ~obstacle
    score = np.abs(disparity - threshold)
    t_obs = score[obstacle].mean() if obstacle.any() else 0.0
    t_gnd = score[ground].mean() if ground.any() else 0.0
    obstacle &= score >= t_obs
    ground &= score >= t_gnd
    per_patch = lambda m: m.reshape(h // PATCH, PATCH, w // PATCH, PATCH).sum(axis=(1, 3)).ravel()  # noqa: E731
    pos, neg = per_patch(obstacle), per_patch(ground)
    labelled = pos + neg
    keep = (labelled > 0) & (labelled >= MIN_LABEL_FRACTION * PATCH * PATCH) & (pos != neg)
    index = np.nonzero(keep)[0]
    if len(index) > MAX_TRAINING:
        index = index[np.arange(MAX_TRAINING) * len(index) // MAX_TRAINING]
    return index, np.where(pos[index] > neg[index], 1.0, -1.0)


def scale_and_weigh(features, index, labels):
    """Columns to [1, 2] over all patches, then eq. 4-5 weights from the training rows."""
    lo, hi = features.min(axis=0), features.max(axis=0)
    span = hi - lo
    ok = span > 0
    inv = np.where(ok, 1.0 / np.where(ok, span, 1.0), 0.0)
    x = 1.0 + np.clip((features - np.where(ok, lo, 0.0)) * inv, 0.0, 1.0)
    mu_pos, mu_neg = x[index[labels > 0]].mean(axis=0), x[index[labels < 0]].mean(axis=0)
    ratio = np.maximum(mu_pos, mu_neg) / np.minimum(mu_pos, mu_neg)
    ratio = np.where((np.minimum(mu_pos, mu_neg) > 0) & np.isfinite(ratio), ratio, 1.0)
    weights = ratio / ratio.mean()
    return x * weights, weights


def paint(decisions, plane, h, w):
    py, px = h // PATCH, w // PATCH
    codes = np.where(decisions > 0, OBSTACLE, GROUND).reshape(py, px).astype(np.uint8)
    if plane is not None:
        a, b, c = plane
        bottom_v = np.arange(py) * PATCH + PATCH - 1
        centre_u = np.arange(px) * PATCH + PATCH // 2
        above = (a * centre_u[None, :] + b * bottom_v[:, None] + c) <= 0.0
        codes[above & (codes == GROUND)] = UNKNOWN
    return np.repeat(np.repeat(codes, PATCH, axis=0), PATCH, axis=1)


def cycle(rgb, cam, disparity=None, right=None):
    """One whole cycle; returns the mask, facts for the sanity check, and stage times (ms)."""
    h, w = rgb.shape[:2]
    times = dict.fromkeys(STAGES, 0.0)
    t = time.perf_counter()

    def lap(stage):
        nonlocal t
        now = time.perf_counter()
        times[stage] = (now - t) * 1e3
        t = now

    if right is not None:
        grey = lambda im: cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)  # noqa: E731
        disparity = stereo_opencv.opencv_sgbm(grey(rgb), grey(right), MAX_DISPARITY)
        lap("stereo")
    fit = ground_plane(disparity, cam)
    lap("ground")
    facts = {"support_vectors": 0, "training": (0, 0), "height": None}
    unknown = np.full((h, w), UNKNOWN, np.uint8)
    if fit is None:
        return unknown, facts, times
    plane, _, facts["height"] = fit
    index, labels = training_patches(disparity, plane, cam)
    facts["training"] = (int((labels < 0).sum()), int((labels > 0).sum()))
    lap("labels")
    if len(index) < MIN_TRAINING or min(facts["training"]) == 0:
        return unknown, facts, times
    features_opencv.H, features_opencv.W = h, w  # its patch statistics read these
    features = features_opencv.features_pyramid(rgb, KERNELS)
    lap("features")
    x, _ = scale_and_weigh(features, index, labels)
    lap("saliency")
    model = SVC(kernel="rbf", C=1.0, gamma="scale", tol=1e-3).fit(x[index], labels)
    facts["support_vectors"] = int(model.n_support_.sum())
    lap("svm_train")
    mask = paint(model.decision_function(x), plane, h, w)
    lap("classify")
    return mask, facts, times


# ---- the two sides ------------------------------------------------------------------------

def cases():
    out = []
    for name in ["frame001", "frame002"]:
        rgb, disparity, truth = lagr_frame(name)
        cam = Camera(430.0, 0.12, rgb.shape[1], rgb.shape[0])
        out.append((f"lagr_{name}", rgb, cam, {"disparity": disparity}, truth))
    left, right = kitti_pair()
    cam = Camera(721.5377, 0.5327, left.shape[1], left.shape[0])
    out.append(("kitti_000000_stereo", left, cam, {"right": right}, None))
    return out


def python_side(frames):
    out = {}
    for name, rgb, cam, inputs, _ in frames:
        mask, facts, _ = cycle(rgb, cam, **inputs)  # warm-up
        wall, stages = [], []
        cpu = time.thread_time()
        for _ in range(RUNS):
            t = time.perf_counter()
            _, _, times = cycle(rgb, cam, **inputs)
            wall.append((time.perf_counter() - t) * 1e3)
            stages.append(times)
        cpu = (time.thread_time() - cpu) * 1e3 / RUNS
        out[name] = {
            "median": float(np.median(wall)), "min": min(wall), "cpu": cpu,
            "stages": {s: float(np.median([t[s] for t in stages])) for s in STAGES},
            "mask": mask, "facts": facts,
        }
    return out


def farsight_side(binary, dump):
    env = dict(os.environ, FARSIGHT_BENCH_RUNS=str(RUNS))
    if binary:
        cmd = [binary, "--compare", dump]
    else:
        cmd = ["cargo", "bench", "-q", "-p", "farsight-tests", "--bench", "pipeline", "--", "--compare", dump]
    print("running:", " ".join(cmd), file=sys.stderr)
    text = subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True, text=True).stdout
    print(text, file=sys.stderr)
    out, current = {}, None
    for line in text.splitlines():
        m = re.match(r"^cycle (\S+) grid=(on|off|default) median_ms (\S+) min_ms (\S+) cpu_mean_ms (\S+)", line)
        if m:
            current = out.setdefault(m.group(1), {}).setdefault(m.group(2), {"stages": {}})
            current.update(median=float(m.group(3)), min=float(m.group(4)), cpu=float(m.group(5)))
            continue
        m = re.match(r"^\s+stage (\S+)\s+median_ms\s+(\S+)", line)
        if m and current is not None:
            current["stages"][m.group(1)] = float(m.group(2))
            continue
        m = re.match(r"^\s+result status=(\S+) width=(\d+) height=(\d+) support_vectors=(\d+) "
                     r"training_patches=\d+ \(ground (\d+) / obstacle (\d+)\) mask=(.+)$", line)
        if m and current is not None:
            w, h = int(m.group(2)), int(m.group(3))
            current["facts"] = {"status": m.group(1), "support_vectors": int(m.group(4)),
                                "training": (int(m.group(5)), int(m.group(6)))}
            current["mask"] = np.fromfile(m.group(7), dtype=np.uint8).reshape(h, w)
    if not out:
        sys.exit(f"no timings in the output of {' '.join(cmd)}:\n{text}")
    return out


def g_means(mask, truth):
    """Eq. 7-8 over pixels hand-labelled and classified (obstacle positive), and coverage."""
    labelled = truth != UNKNOWN
    scored = labelled & (mask != UNKNOWN)
    t, p = truth[scored], mask[scored]
    tp, fn = np.sum((t == OBSTACLE) & (p == OBSTACLE)), np.sum((t == OBSTACLE) & (p == GROUND))
    tn, fp = np.sum((t == GROUND) & (p == GROUND)), np.sum((t == GROUND) & (p == OBSTACLE))
    sens = tp / (tp + fn) if tp + fn else float("nan")
    spec = tn / (tn + fp) if tn + fp else float("nan")
    return float(np.sqrt(sens * spec)), scored.sum() / max(1, labelled.sum())


def main():
    args = sys.argv[1:]
    only = "--python-only" in args
    binary = next((a for a in args if not a.startswith("--")), None)
    cv2.setNumThreads(1)
    frames = cases()
    py = python_side(frames)
    with tempfile.TemporaryDirectory() as dump:
        fs = {} if only else farsight_side(binary, dump)

    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, scikit-learn {__import__('sklearn').__version__}; "
          f"whole cycle, one thread, {RUNS} runs a side (ms)\n")
    print(f"{'case':<21} {'side':<24} {'median':>8} {'min':>8} {'cpu':>8} {'Python / farsight':>18} {'cpu ratio':>10}")
    for name, p in py.items():
        print(f"{name:<21} {'OpenCV + scikit-learn':<24} {p['median']:8.1f} {p['min']:8.1f} {p['cpu']:8.1f}")
        for grid in ["off", "on", "default"]:
            f = fs.get(name, {}).get(grid)
            side = "farsight, default params" if grid == "default" else "farsight, grid " + grid
            if f:
                print(f"{'':<21} {side:<24} {f['median']:8.1f} {f['min']:8.1f} {f['cpu']:8.1f} "
                      f"{p['median'] / f['median']:17.1f}x {p['cpu'] / f['cpu']:9.1f}x")
    print("(median and min: wall time; cpu: mean thread CPU time; Python / farsight: ratio of the wall-time\n"
          " medians; cpu ratio: of the CPU times, steadier on a loaded machine; grid off / on: the paper's\n"
          " cycle, as the Python side; default params: the robust profile with the grid, a stereo pair\n"
          " matched at half size)\n")

    print("stage medians, Python / farsight grid off (ms):")
    print(f"{'case':<21} " + " ".join(f"{s:>15}" for s in STAGES))
    for name, p in py.items():
        f = fs.get(name, {}).get("off", {}).get("stages", {})
        cells = [f"{p['stages'][s]:6.1f} / {f[s]:5.1f}" if s in f else f"{p['stages'][s]:6.1f}" for s in STAGES]
        print(f"{name:<21} " + " ".join(f"{c:>15}" for c in cells))

    print("\nsanity (Python / farsight): support vectors, training patches ground+obstacle, "
          "camera height; mask agreement; G-means (coverage) against the hand labels")
    for (name, _, _, _, truth), (_, p) in zip(frames, py.items()):
        pf = p["facts"]
        h = f"{pf['height']:.3f} m" if pf["height"] is not None else "-"
        line = f"{name:<21} python: {pf['support_vectors']} SVs, {pf['training'][0]}+{pf['training'][1]} patches, {h}"
        if truth is not None:
            g, cov = g_means(p["mask"], truth)
            line += f", G-means {g:.2%} ({cov:.0%})"
        f = fs.get(name, {}).get("off")
        if f and "mask" in f:
            ff = f["facts"]
            agree = float(np.mean(f["mask"] == p["mask"]))
            line += (f"\n{'':<21} farsight: {ff['support_vectors']} SVs, {ff['training'][0]}+{ff['training'][1]} "
                     f"patches, status {ff['status']}")
            if truth is not None:
                g, cov = g_means(f["mask"], truth)
                line += f", G-means {g:.2%} ({cov:.0%})"
            line += f"\n{'':<21} masks agree on {agree:.2%} of the pixels"
        print(line)


if __name__ == "__main__":
    main()
