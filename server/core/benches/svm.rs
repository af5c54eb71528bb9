//! SVM timings on the libsvm fixture (`fixtures/svm/svm_fixture_768.csv`, 38 features):
//! training on all 768 rows and on the first 400, linear and RBF (C = 1, gamma = "scale"),
//! and decision values of 3072 rows (the fixture four times). Single thread; prints the
//! median and minimum of `FARSIGHT_BENCH_RUNS` (default 21) runs per case, one line each:
//! `svm <case> median_ms <m> min_ms <m> runs <n>` (tests/compare/svm_sklearn.py parses it).
//!
//! Run: `cargo bench -p farsight-core --bench svm`.

use std::time::Instant;

use farsight_core::pipeline::svm::{self, SvmKernel, SvmModel, SvmParams};

const CSV: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/svm/svm_fixture_768.csv"
);

fn load() -> (Vec<f32>, Vec<f64>, usize) {
    let text = std::fs::read_to_string(CSV).expect("fixture csv (see tests/fixtures/README.md)");
    let mut lines = text.lines();
    let dim = lines.next().expect("header").split(',').count() - 1;
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for line in lines.filter(|l| !l.is_empty()) {
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.parse().expect("number"))
            .collect();
        x.extend(v[..dim].iter().map(|&f| f as f32));
        y.push(v[dim]);
    }
    (x, y, dim)
}

/// Median and minimum in milliseconds of `runs` calls of `f`.
fn time(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    f(); // warm-up
    let mut ms: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[0])
}

fn report(case: &str, runs: usize, (median, min): (f64, f64)) {
    println!("svm {case} median_ms {median:.4} min_ms {min:.4} runs {runs}");
}

fn params(kernel: &str, x: &[f32], dim: usize) -> SvmParams {
    let kernel = match kernel {
        "linear" => SvmKernel::Linear,
        _ => SvmKernel::Rbf {
            gamma: svm::scale_gamma(x, dim),
        },
    };
    SvmParams {
        kernel,
        c: 1.0,
        tolerance: 1e-3,
    }
}

fn main() {
    let runs: usize = std::env::var("FARSIGHT_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(21)
        .max(11);
    let (x, y, dim) = load();
    let rows: Vec<f32> = x.iter().copied().cycle().take(4 * x.len()).collect();
    let mut out = vec![0.0f32; rows.len() / dim];
    for kernel in ["linear", "rbf"] {
        for n in [768, 400] {
            let (xs, ys) = (&x[..n * dim], &y[..n]);
            let p = params(kernel, xs, dim);
            let m: SvmModel = svm::train(xs, dim, ys, &p).expect("train");
            eprintln!(
                "# {kernel} n={n}: {} SVs ({} bounded), dual objective {:.6}, bias {:.6}, {} iterations",
                m.support_vector_count(),
                m.bounded_support_vectors(),
                m.dual_objective(),
                m.bias(),
                m.iterations()
            );
            report(
                &format!("train_{kernel}_n{n}"),
                runs,
                time(runs, || {
                    std::hint::black_box(svm::train(xs, dim, ys, &p).expect("train"));
                }),
            );
        }
        let m = svm::train(&x, dim, &y, &params(kernel, &x, dim)).expect("train");
        report(
            &format!("predict_{kernel}_3072"),
            runs,
            time(runs, || {
                m.decision_values(std::hint::black_box(&rows), &mut out);
            }),
        );
    }
}
