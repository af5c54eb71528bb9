//! The SVM against libsvm's answers on `fixtures/svm/svm_fixture_768.*` (scikit-learn 1.9.1
//! `SVC`, C = 1, tol = 1e-3).

use farsight_server::pipeline::svm::{self, SvmKernel, SvmParams};
use serde_json::Value;

const CSV: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/fixtures/svm/svm_fixture_768.csv"
);
const JSON: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/fixtures/svm/svm_fixture_768.json"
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
    /// Allowed |f - f_libsvm| on the first 20 rows.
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

    let n_sv = r["n_SV"].as_u64().unwrap() as f64;
    let got_sv = m.support_vector_count() as f64;
    assert!(
        (got_sv - n_sv).abs() <= 0.01 * n_sv,
        "{}: {got_sv} SVs, libsvm {n_sv}",
        case.model
    );

    let obj = r["dual_objective_computed"].as_f64().unwrap();
    let rel = ((m.dual_objective() - obj) / obj).abs();
    assert!(
        rel <= 1e-4,
        "{}: objective {} vs {obj} (rel {rel:e})",
        case.model,
        m.dual_objective()
    );

    let want = floats(&r["decision_first20"]);
    let pred = floats(&r["predict_first20"]);
    let mut got = vec![0.0f32; 20];
    m.decision_values(&x[..20 * dim], &mut got);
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
        decision_tol: 1e-3,
    });
}

/// The linear dual is ill-conditioned (libsvm needs 329 000 SMO steps): libsvm stops at
/// tol 1e-3 with `w` still 0.003 from the optimum, so its decision values are up to 9e-3 off
/// the exact optimum, which the exact linear solver returns (its objective is lower than
/// libsvm's). Decision values are therefore held to 1e-2, and the primal objective
/// `1/2 |w|^2 + C sum hinge` must not exceed libsvm's, recomputed from the fixture's `coef_w`
/// and intercept.
#[test]
fn linear_matches_libsvm() {
    check(&Case {
        model: "SVC_linear",
        decision_tol: 1e-2,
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
    assert!(
        ours <= libsvm + 1e-6,
        "primal {ours} above libsvm's {libsvm}"
    );
    // Strong duality at our solution: primal = -dual to within the KKT tolerance.
    assert!(
        (ours + m.dual_objective()).abs() <= 1e-3,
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
