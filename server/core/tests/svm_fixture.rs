//! The SVM against libsvm's answers on `fixtures/svm/svm_fixture_768.*` (scikit-learn 1.9.1
//! `SVC`, C = 1, tol = 1e-3).

use farsight_core::pipeline::svm::{self, SvmKernel, SvmParams};
use serde_json::Value;

const CSV: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/svm/svm_fixture_768.csv"
);
const JSON: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/svm/svm_fixture_768.json"
);

/// Features (row-major), labels, dim.
fn load() -> (Vec<f32>, Vec<f64>, usize) {
    let text = std::fs::read_to_string(CSV).expect("fixture csv");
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

fn reference(model: &str) -> Value {
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(JSON).expect("fixture json")).expect("json");
    v["models"][model].clone()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|f| f.as_f64().expect("float"))
        .collect()
}

struct Case {
    model: &'static str,
    /// Allowed |obj - obj_libsvm| / |obj_libsvm| of the dual objective (BENCHMARKS.md: 1e-7).
    objective_tol: f64,
    /// Allowed |f - f_libsvm| on the first 20 rows, the fixture's decision values (BENCHMARKS.md:
    /// 6.5e-4 RBF, 9e-3 linear).
    decision_tol: f64,
}

fn check(case: &Case) {
    let (x, y, dim) = load();
    let r = reference(case.model);
    let kernel = match r["params"]["gamma"].as_f64() {
        Some(gamma) => SvmKernel::Rbf { gamma },
        None => SvmKernel::Linear,
    };
    let params = SvmParams {
        kernel,
        c: r["params"]["C"].as_f64().unwrap(),
        tolerance: r["params"]["tol"].as_f64().unwrap(),
    };
    let m = svm::train(&x, dim, &y, &params).expect("train");

    let mut ours: Vec<usize> = m.support_indices().to_vec();
    let mut libsvm: Vec<usize> = r["support_indices"]
        .as_array()
        .expect("support_indices")
        .iter()
        .map(|v| v.as_u64().expect("index") as usize)
        .collect();
    ours.sort_unstable();
    libsvm.sort_unstable();
    let bounded = r["n_bounded_SV(alpha==C)"].as_u64().unwrap() as usize;
    let obj = r["dual_objective_computed"].as_f64().unwrap();
    let rel = ((m.dual_objective() - obj) / obj).abs();
    let want = floats(&r["decision_first20"]);
    let pred = floats(&r["predict_first20"]);
    let mut got = vec![0.0f32; 20];
    m.decision_values(&x[..20 * dim], &mut got);
    let worst = got
        .iter()
        .zip(&want)
        .map(|(&g, &w)| (f64::from(g) - w).abs())
        .fold(0.0, f64::max);
    // The measured deviations, for BENCHMARKS.md's figures (`-- --nocapture` shows them).
    println!(
        "{}: {} SVs (libsvm {}), {} bounded (libsvm {bounded}), dual objective {} vs {obj} \
         (rel {rel:.3e}), max |f - f_libsvm| over the first 20 rows {worst:.3e}",
        case.model,
        ours.len(),
        libsvm.len(),
        m.bounded_support_vectors(),
        m.dual_objective(),
    );

    assert_eq!(
        ours, libsvm,
        "{}: support vectors differ from libsvm's",
        case.model
    );
    assert_eq!(
        m.bounded_support_vectors(),
        bounded,
        "{}: bounded support vectors",
        case.model
    );
    assert!(
        rel <= case.objective_tol,
        "{}: objective {} vs {obj} (rel {rel:e})",
        case.model,
        m.dual_objective()
    );
    for i in 0..20 {
        let d = (f64::from(got[i]) - want[i]).abs();
        assert!(
            d <= case.decision_tol,
            "{} row {i}: f = {} vs libsvm {}",
            case.model,
            got[i],
            want[i]
        );
        let p = if got[i] > 0.0 { 1.0 } else { -1.0 };
        assert_eq!(p, pred[i], "{} row {i}: prediction", case.model);
    }
}

#[test]
fn rbf_matches_libsvm() {
    check(&Case {
        model: "SVC_rbf",
        objective_tol: 1e-7,
        decision_tol: 6.5e-4,
    });
}

/// The linear dual is ill-conditioned (libsvm needs 329 000 SMO steps): libsvm stops at
/// tol 1e-3 with `w` still 0.003 from the optimum, so its decision values are up to 9e-3 off
/// the exact optimum, which the exact linear solver returns (its objective is lower than
/// libsvm's). Decision values are therefore held to 9e-3 (8.97e-3 measured), and the primal
/// objective `1/2 |w|^2 + C sum hinge` must be below libsvm's, recomputed from the fixture's
/// `coef_w` and intercept (4.4e-3 lower measured).
#[test]
fn linear_matches_libsvm() {
    check(&Case {
        model: "SVC_linear",
        objective_tol: 1e-7,
        decision_tol: 9e-3,
    });
    let (x, y, dim) = load();
    let r = reference("SVC_linear");
    let params = SvmParams {
        kernel: SvmKernel::Linear,
        c: 1.0,
        tolerance: 1e-3,
    };
    let m = svm::train(&x, dim, &y, &params).expect("train");
    let mut w = vec![0.0f64; dim];
    for (sv, &c) in m
        .support_vectors()
        .chunks_exact(dim)
        .zip(m.dual_coefficients())
    {
        for (wk, &v) in w.iter_mut().zip(sv) {
            *wk += c * f64::from(v);
        }
    }
    let primal = |w: &[f64], b: f64| {
        let hinge: f64 = x
            .chunks_exact(dim)
            .zip(&y)
            .map(|(row, &yi)| {
                let f: f64 = row
                    .iter()
                    .zip(w)
                    .map(|(&a, &b)| f64::from(a) * b)
                    .sum::<f64>()
                    + b;
                (1.0 - yi * f).max(0.0)
            })
            .sum();
        0.5 * w.iter().map(|v| v * v).sum::<f64>() + hinge
    };
    let ours = primal(&w, m.bias());
    let libsvm = primal(&floats(&r["coef_w"]), r["intercept"].as_f64().unwrap());
    println!(
        "SVC_linear: primal objective {ours} (libsvm {libsvm}, {:.2e} lower), duality gap {:.2e}",
        libsvm - ours,
        ours + m.dual_objective()
    );
    assert!(ours < libsvm, "primal {ours} not below libsvm's {libsvm}");
    // Strong duality at our solution: primal = -dual (1e-12 measured).
    assert!(
        (ours + m.dual_objective()).abs() <= 1e-9,
        "gap {}",
        ours + m.dual_objective()
    );
}

/// scikit-learn's `gamma = "scale"` as recorded in the fixture (features are f32 here).
#[test]
fn scale_gamma_matches_scikit_learn() {
    let (x, _, dim) = load();
    let want = reference("SVC_rbf")["params"]["gamma"].as_f64().unwrap();
    let got = svm::scale_gamma(&x, dim);
    assert!(((got - want) / want).abs() < 1e-6, "gamma {got} vs {want}");
}
