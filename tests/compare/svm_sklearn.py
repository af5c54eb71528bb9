#!/usr/bin/env python3
"""Times scikit-learn's SVC (libsvm) against farsight's SVM on the same data, in one run.

Data: fixtures/svm/svm_fixture_768.csv (768 rows, 38 features, labels +-1), the same cases
as the farsight bench binary (server/core/benches/svm.rs): fit on all 768 rows and on the first
400, linear and RBF (C=1, gamma="scale", tol=1e-3), and decision_function on 3072 rows
(the fixture four times). Single thread on both sides; median and minimum of N runs.

Setup:   pip install scikit-learn numpy
Run:     python3 tests/compare/svm_sklearn.py                 # runs `cargo bench` itself
         python3 tests/compare/svm_sklearn.py path/to/svm-bench-binary
         python3 tests/compare/svm_sklearn.py --sklearn-only
Env:     FARSIGHT_BENCH_RUNS (default 21, at least 11) for both sides.

Prints one table: case, sklearn median/min ms, farsight median/min ms, and the ratio
sklearn/farsight of the medians (> 1: farsight faster). The machine's load affects both.
"""

import os
import pathlib
import re
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from sklearn.svm import SVC  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
CSV = ROOT / "tests" / "fixtures" / "svm" / "svm_fixture_768.csv"
RUNS = max(11, int(os.environ.get("FARSIGHT_BENCH_RUNS", "21")))


def timed(fn):
    fn()  # warm-up
    ms = []
    for _ in range(RUNS):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1e3)
    ms.sort()
    return ms[len(ms) // 2], ms[0]


def sklearn_side():
    data = np.loadtxt(CSV, delimiter=",", skiprows=1)
    x, y = data[:, :-1], data[:, -1]
    rows = np.tile(x, (4, 1))
    out = {}
    for kernel in ["linear", "rbf"]:
        for n in [768, 400]:
            xs, ys = x[:n], y[:n]
            make = lambda: SVC(kernel=kernel, C=1.0, gamma="scale", tol=1e-3)  # noqa: E731
            out[f"train_{kernel}_n{n}"] = timed(lambda: make().fit(xs, ys))
        model = SVC(kernel=kernel, C=1.0, gamma="scale", tol=1e-3).fit(x, y)
        print(f"# sklearn {kernel} n=768: {model.n_support_.sum()} SVs, "
              f"intercept {model.intercept_[0]:.6f}", file=sys.stderr)
        out[f"predict_{kernel}_3072"] = timed(lambda: model.decision_function(rows))
    return out


def farsight_side(binary):
    env = dict(os.environ, FARSIGHT_BENCH_RUNS=str(RUNS))
    if binary:
        cmd = [binary]
    else:
        cmd = ["cargo", "bench", "-q", "-p", "farsight-server", "--bench", "svm"]
    text = subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True, text=True).stdout
    out = {}
    for m in re.finditer(r"^svm (\S+) median_ms (\S+) min_ms (\S+)", text, re.M):
        out[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    if not out:
        sys.exit(f"no timings in the output of {' '.join(cmd)}:\n{text}")
    return out


def main():
    args = sys.argv[1:]
    only = "--sklearn-only" in args
    binary = next((a for a in args if not a.startswith("--")), None)
    sk = sklearn_side()
    fs = {} if only else farsight_side(binary)
    print(f"{'case':<22} {'sklearn med':>12} {'min':>9} {'farsight med':>13} {'min':>9} {'ratio':>8}")
    for case, (skm, skmin) in sk.items():
        if case in fs:
            fm, fmin = fs[case]
            print(f"{case:<22} {skm:>12.3f} {skmin:>9.3f} {fm:>13.3f} {fmin:>9.3f} {skm / fm:>7.1f}x")
        else:
            print(f"{case:<22} {skm:>12.3f} {skmin:>9.3f}")
    print(f"(ms; medians and minima of {RUNS} runs; ratio = sklearn median / farsight median)")


if __name__ == "__main__":
    main()
