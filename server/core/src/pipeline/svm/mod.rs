//! Soft-margin SVM (paper eq. 6): training and decision function.
//!
//! Primal: `min 1/2 |w|^2 + C sum_p zeta_p` subject to `y_p (w . phi(x_p) + b) >= 1 - zeta_p`,
//! `zeta_p >= 0`; it is solved in the dual `min 1/2 a^T Q a - e^T a`, `y^T a = 0`,
//! `0 <= a <= C`, `Q_ij = y_i y_j K(x_i, x_j)`, and the decision function is
//! `f(x) = sum_i y_i a_i K(x_i, x) + b` (positive = class +1), libsvm's convention.
//!
//! Written by hand rather than taken from a crate: `linfa-svm` stores an `n^2` kernel matrix
//! and is 10-100x slower than libsvm, `smartcore` does not expose the support vectors, and
//! the pipeline needs libsvm's results (the fixture's support vectors, dual objective and
//! decision values) at interactive speed. The solvers:
//!
//! * `smo`: libsvm's SMO with WSS3 second-order working-set selection, tolerance `eps` on
//!   the maximal KKT violation, libsvm's bias rule (no shrinking), and a work limit
//!   (`smo::MAX_WORK` gradient updates, about 3 s) in place of libsvm's iteration cap, so
//!   that no C or tolerance can make a frame train for long. Used for the RBF kernel,
//!   and for the linear kernel when the exact solver below does not converge.
//! * `linear`: for the linear kernel an exact solver (Huber-smoothed primal Newton, then
//!   primal active-set steps on the dual); its result must pass the same KKT test as SMO.
//!   On the linear dual SMO is slow (libsvm: 329 000 iterations on the 768-row fixture) and
//!   stops, at `eps = 1e-3`, up to 9e-3 away from the exact optimum in decision value; this
//!   solver returns the optimum itself (same support vectors, lower objective).
//! * `kernel`: kernel rows over flat feature-major slices (an AVX2 build chosen at run
//!   time), a row cache bounded by `kernel::CACHE_BYTES` (128 MiB: the whole f32 `n x n`
//!   matrix up to about 5 800 samples, least-recently-used rows above), and a vectorisable
//!   `exp`.
//!
//! Prediction collapses the linear model to `w . x + b`; the RBF model (`rbf`) evaluates
//! `exp(-gamma (|x|^2 + |s|^2 - 2 x . s))` with precomputed norms in register blocks.

mod kernel;
mod linear;
mod rbf;
mod smo;

pub(crate) use kernel::CACHE_BYTES;

/// Kernel and its parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SvmKernel {
    /// `x . z`
    Linear,
    /// `exp(-gamma |x - z|^2)`
    Rbf {
        /// Width.
        gamma: f64,
    },
}

/// Training parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvmParams {
    /// Kernel.
    pub kernel: SvmKernel,
    /// Soft-margin cost C.
    pub c: f64,
    /// KKT stopping tolerance (libsvm's eps).
    pub tolerance: f64,
}

impl SvmParams {
    /// The frame's SVM settings from `params`, with the RBF width of `svm_gamma` or, when
    /// it is 0, the scale rule over `train_rows` ([`scale_gamma`]).
    pub fn of(params: &farsight_proto::Params, train_rows: &[f32], dim: usize) -> Self {
        let kernel = match params.kernel {
            farsight_proto::Kernel::Linear => SvmKernel::Linear,
            farsight_proto::Kernel::Rbf => SvmKernel::Rbf {
                gamma: if params.svm_gamma > 0.0 {
                    params.svm_gamma
                } else {
                    scale_gamma(train_rows, dim)
                },
            },
        };
        SvmParams {
            kernel,
            c: params.svm_c,
            tolerance: params.svm_tolerance,
        }
    }
}

/// Why training failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SvmError {
    /// Inputs inconsistent (lengths, labels not +-1, empty).
    #[error("invalid SVM training input: {0}")]
    InvalidInput(String),
    /// Both classes are needed.
    #[error("training set holds only one class")]
    OneClass,
}

/// A trained model: `f(x) = sum_i coef_i K(sv_i, x) + bias`, positive = class +1.
#[derive(Debug, Clone)]
pub struct SvmModel {
    kernel: SvmKernel,
    dim: usize,
    /// Training-row indices of the support vectors (increasing).
    support: Vec<usize>,
    /// Support vectors, row-major.
    vectors: Vec<f32>,
    /// `y_i a_i` per support vector.
    coef: Vec<f64>,
    bias: f64,
    bounded: usize,
    objective: f64,
    iterations: usize,
    eval: Evaluator,
}

/// The decision function prepared for many rows.
#[derive(Debug, Clone)]
enum Evaluator {
    /// `w = sum_i coef_i sv_i`.
    Linear { w: Vec<f64> },
    /// Support vectors in evaluation panels.
    Rbf(rbf::RbfEvaluator),
}

impl SvmModel {
    /// Number of support vectors (`a_i > 0`).
    pub fn support_vector_count(&self) -> usize {
        self.support.len()
    }

    /// Number of bounded support vectors (`a_i = C`).
    pub fn bounded_support_vectors(&self) -> usize {
        self.bounded
    }

    /// Training-row indices of the support vectors, increasing.
    pub fn support_indices(&self) -> &[usize] {
        &self.support
    }

    /// `y_i a_i` of each support vector, in the order of [`Self::support_indices`].
    pub fn dual_coefficients(&self) -> &[f64] {
        &self.coef
    }

    /// Support vectors, row-major (`support_vector_count() x dim`).
    pub fn support_vectors(&self) -> &[f32] {
        &self.vectors
    }

    /// The bias `b` of `f(x)` (libsvm's `-rho`, scikit-learn's `intercept_`).
    pub fn bias(&self) -> f64 {
        self.bias
    }

    /// Dual objective `1/2 a^T Q a - e^T a` at the solution (libsvm's `obj`).
    pub fn dual_objective(&self) -> f64 {
        self.objective
    }

    /// Solver iterations (SMO pair updates, or Newton plus active-set steps of the exact
    /// linear solver).
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Feature count of a row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The kernel.
    pub fn kernel(&self) -> SvmKernel {
        self.kernel
    }

    /// Bytes held by the model's buffers (what keeping it in a model memory costs).
    pub fn bytes(&self) -> usize {
        let eval = match &self.eval {
            Evaluator::Linear { w } => w.capacity() * std::mem::size_of::<f64>(),
            Evaluator::Rbf(e) => e.bytes(),
        };
        std::mem::size_of::<Self>()
            + self.support.capacity() * std::mem::size_of::<usize>()
            + self.vectors.capacity() * std::mem::size_of::<f32>()
            + self.coef.capacity() * std::mem::size_of::<f64>()
            + eval
    }

    /// `f(row)` evaluated plainly in f64, support vector by support vector: the reference
    /// for [`Self::decision_values`]. A row of the wrong length gives NaN.
    pub fn decision_value(&self, row: &[f32]) -> f64 {
        if row.len() != self.dim {
            return f64::NAN;
        }
        let sum: f64 = self
            .vectors
            .chunks_exact(self.dim.max(1))
            .zip(&self.coef)
            .map(|(sv, &c)| c * kernel_f64(self.kernel, sv, row))
            .sum();
        sum + self.bias
    }

    /// Decision values of `rows` (each `dim` long) into `out`, one per row: the first
    /// `min(out.len(), rows.len() / dim)` rows are evaluated, further `out` entries are left
    /// as they are. f32 arithmetic; agrees with [`Self::decision_value`] to about 1e-5.
    pub fn decision_values(&self, rows: &[f32], out: &mut [f32]) {
        let dim = self.dim.max(1);
        let count = out.len().min(rows.len() / dim);
        let (rows, out) = (&rows[..count * dim], &mut out[..count]);
        match &self.eval {
            Evaluator::Linear { w } => {
                for (o, row) in out.iter_mut().zip(rows.chunks_exact(dim)) {
                    *o = (linear::dot_mixed(row, w) + self.bias) as f32;
                }
            }
            Evaluator::Rbf(e) => e.eval(self.bias as f32, rows, out),
        }
    }
}

/// `K(a, b)` in f64, plainly: the reference kernel.
pub fn kernel_f64(kernel: SvmKernel, a: &[f32], b: &[f32]) -> f64 {
    match kernel {
        SvmKernel::Linear => a
            .iter()
            .zip(b)
            .map(|(&p, &q)| f64::from(p) * f64::from(q))
            .sum(),
        SvmKernel::Rbf { gamma } => {
            let d2: f64 = a
                .iter()
                .zip(b)
                .map(|(&p, &q)| (f64::from(p) - f64::from(q)).powi(2))
                .sum();
            (-gamma * d2).exp()
        }
    }
}

/// scikit-learn's `gamma = "scale"`: `1 / (dim * var(x))` with the variance over all entries
/// of `x`; 1 when that variance is 0 or not finite, or `x` is empty.
pub fn scale_gamma(x: &[f32], dim: usize) -> f64 {
    if x.is_empty() || dim == 0 {
        return 1.0;
    }
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    if var > 0.0 && var.is_finite() {
        1.0 / (dim as f64 * var)
    } else {
        1.0
    }
}

/// Trains on `x` (rows of `dim` values) with labels `y` in {-1, +1}.
///
/// Stops, as libsvm, when the maximal KKT violation `m(a) - M(a)` is below
/// `params.tolerance`. Errors: `InvalidInput` for `dim = 0`, an empty set, `x.len() !=
/// y.len() * dim`, labels other than +-1, non-finite features, `C` or tolerance not positive
/// and finite, an RBF `gamma` not positive and finite; `OneClass` when only one label occurs.
pub fn train(x: &[f32], dim: usize, y: &[f64], params: &SvmParams) -> Result<SvmModel, SvmError> {
    validate(x, dim, y, params)?;
    let c = params.c;
    let (alpha, grad, iterations) = match params.kernel {
        SvmKernel::Linear => match linear::solve(x, dim, y, c) {
            Some((alpha, iterations)) => {
                let grad = linear_gradient(x, dim, y, &alpha);
                if smo::max_violation(&alpha, &grad, y, c) < params.tolerance {
                    (alpha, grad, iterations)
                } else {
                    smo_solve(x, dim, y, params)
                }
            }
            None => smo_solve(x, dim, y, params),
        },
        SvmKernel::Rbf { .. } => smo_solve(x, dim, y, params),
    };
    Ok(build_model(x, dim, y, params, &alpha, &grad, iterations))
}

fn smo_solve(x: &[f32], dim: usize, y: &[f64], params: &SvmParams) -> (Vec<f64>, Vec<f64>, usize) {
    let gram = kernel::Gram::new(x, dim, y, params.kernel);
    let s = smo::solve(&gram, y, params.c, params.tolerance);
    (s.alpha, s.grad, s.iterations)
}

/// `G_i = y_i w . x_i - 1` with `w = sum_j y_j a_j x_j`, in f64.
fn linear_gradient(x: &[f32], dim: usize, y: &[f64], alpha: &[f64]) -> Vec<f64> {
    let w = linear::weight_vector(x, dim, y, alpha);
    x.chunks_exact(dim)
        .zip(y)
        .map(|(row, &yi)| yi * linear::dot_mixed(row, &w) - 1.0)
        .collect()
}

fn build_model(
    x: &[f32],
    dim: usize,
    y: &[f64],
    params: &SvmParams,
    alpha: &[f64],
    grad: &[f64],
    iterations: usize,
) -> SvmModel {
    let c = params.c;
    let support: Vec<usize> = (0..y.len()).filter(|&i| alpha[i] > 0.0).collect();
    let mut vectors = Vec::with_capacity(support.len() * dim);
    for &i in &support {
        vectors.extend_from_slice(&x[i * dim..(i + 1) * dim]);
    }
    let coef: Vec<f64> = support.iter().map(|&i| y[i] * alpha[i]).collect();
    let eval = match params.kernel {
        SvmKernel::Linear => Evaluator::Linear {
            w: linear::weight_vector(x, dim, y, alpha),
        },
        SvmKernel::Rbf { gamma } => {
            Evaluator::Rbf(rbf::RbfEvaluator::new(gamma, &vectors, &coef, dim))
        }
    };
    SvmModel {
        kernel: params.kernel,
        dim,
        bounded: support.iter().filter(|&&i| alpha[i] >= c).count(),
        support,
        vectors,
        coef,
        bias: -smo::rho(alpha, grad, y, c),
        objective: smo::objective(alpha, grad),
        iterations,
        eval,
    }
}

fn validate(x: &[f32], dim: usize, y: &[f64], params: &SvmParams) -> Result<(), SvmError> {
    let bad = |m: String| Err(SvmError::InvalidInput(m));
    if dim == 0 {
        return bad("dim is 0".into());
    }
    if y.is_empty() {
        return bad("no training samples".into());
    }
    if y.len().checked_mul(dim) != Some(x.len()) {
        return bad(format!(
            "{} feature values for {} labels of dim {dim}",
            x.len(),
            y.len()
        ));
    }
    if let Some(i) = y.iter().position(|&v| v != 1.0 && v != -1.0) {
        return bad(format!("label {} at row {i} is not +1 or -1", y[i]));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return bad(format!(
            "feature {} of row {} is not finite",
            i % dim,
            i / dim
        ));
    }
    if !(params.c > 0.0 && params.c.is_finite()) {
        return bad(format!("C = {} is not positive and finite", params.c));
    }
    if !(params.tolerance > 0.0 && params.tolerance.is_finite()) {
        return bad(format!(
            "tolerance = {} is not positive and finite",
            params.tolerance
        ));
    }
    if let SvmKernel::Rbf { gamma } = params.kernel
        && !(gamma > 0.0 && gamma.is_finite())
    {
        return bad(format!("gamma = {gamma} is not positive and finite"));
    }
    if y.iter().all(|&v| v == y[0]) {
        return Err(SvmError::OneClass);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two overlapping Gaussian-ish clouds (sum of uniforms), deterministic.
    fn clouds(n: usize, dim: usize, seed: u64) -> (Vec<f32>, Vec<f64>) {
        let mut state = seed;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        let mut x = Vec::with_capacity(n * dim);
        let mut y = Vec::with_capacity(n);
        for i in 0..n {
            let label = if i % 3 == 0 { 1.0 } else { -1.0 };
            for k in 0..dim {
                let noise: f32 = (0..4).map(|_| uniform()).sum::<f32>() * 1.7;
                let centre = if k < 3 { 0.6 * label as f32 } else { 0.0 };
                x.push(centre + noise);
            }
            y.push(label);
        }
        (x, y)
    }

    fn params(kernel: SvmKernel) -> SvmParams {
        SvmParams {
            kernel,
            c: 1.0,
            tolerance: 1e-3,
        }
    }

    const KERNELS: [SvmKernel; 2] = [SvmKernel::Linear, SvmKernel::Rbf { gamma: 0.15 }];

    /// Plain O(n^2) evaluation of the model against the training set: dual objective, the
    /// gradient `G_i = y_i f(x_i) - y_i b - 1`, from the kernel in f64.
    fn dense_reference(m: &SvmModel, x: &[f32], dim: usize, y: &[f64]) -> (f64, Vec<f64>) {
        let sv = m.support_vectors();
        let coef = m.dual_coefficients();
        let mut quad = 0.0;
        for (a, ca) in sv.chunks_exact(dim).zip(coef) {
            for (b, cb) in sv.chunks_exact(dim).zip(coef) {
                quad += ca * cb * kernel_f64(m.kernel(), a, b);
            }
        }
        let objective = 0.5 * quad - coef.iter().map(|c| c.abs()).sum::<f64>();
        let margins = x
            .chunks_exact(dim)
            .zip(y)
            .map(|(row, &yi)| {
                let f: f64 = sv
                    .chunks_exact(dim)
                    .zip(coef)
                    .map(|(s, c)| c * kernel_f64(m.kernel(), s, row))
                    .sum();
                yi * (f + m.bias())
            })
            .collect();
        (objective, margins)
    }

    #[test]
    fn objective_and_decision_values_match_dense_reference() {
        let (dim, n) = (6, 150);
        let (x, y) = clouds(n, dim, 7);
        for kernel in KERNELS {
            let m = train(&x, dim, &y, &params(kernel)).expect("train");
            let (objective, margins) = dense_reference(&m, &x, dim, &y);
            let rel = ((objective - m.dual_objective()) / objective).abs();
            assert!(
                rel < 1e-5,
                "{kernel:?}: objective {} vs dense {objective}",
                m.dual_objective()
            );
            let mut fast = vec![0.0f32; n];
            m.decision_values(&x, &mut fast);
            for (i, row) in x.chunks_exact(dim).enumerate() {
                let reference = m.decision_value(row);
                assert!(
                    (reference - y[i] * margins[i]).abs() < 1e-9,
                    "{kernel:?} row {i}"
                );
                assert!(
                    (f64::from(fast[i]) - reference).abs() < 1e-4,
                    "{kernel:?} row {i}: {} vs {reference}",
                    fast[i]
                );
            }
        }
    }

    #[test]
    fn kkt_conditions_hold_at_the_solution() {
        let (dim, n) = (5, 200);
        let (x, y) = clouds(n, dim, 11);
        for kernel in KERNELS {
            let p = params(kernel);
            let m = train(&x, dim, &y, &p).expect("train");
            let (_, margins) = dense_reference(&m, &x, dim, &y);
            let mut alpha = vec![0.0; n];
            for (&i, &c) in m.support_indices().iter().zip(m.dual_coefficients()) {
                alpha[i] = c * y[i];
            }
            let sum: f64 = m.dual_coefficients().iter().sum();
            assert!(sum.abs() < 1e-9, "{kernel:?}: sum y a = {sum}");
            // libsvm's rule bounds each violation by eps around the bias; f32 kernel rows add
            // a little.
            let tol = 2.0 * p.tolerance;
            for i in 0..n {
                let (a, r) = (alpha[i], margins[i] - 1.0);
                assert!((0.0..=p.c).contains(&a), "{kernel:?} row {i}: alpha {a}");
                if a == 0.0 {
                    assert!(r >= -tol, "{kernel:?} row {i}: alpha 0, y f - 1 = {r}");
                } else if a == p.c {
                    assert!(r <= tol, "{kernel:?} row {i}: alpha C, y f - 1 = {r}");
                } else {
                    assert!(r.abs() <= tol, "{kernel:?} row {i}: free, y f - 1 = {r}");
                }
            }
            assert_eq!(
                m.bounded_support_vectors(),
                alpha.iter().filter(|&&a| a == p.c).count()
            );
        }
    }

    #[test]
    fn exact_linear_solver_agrees_with_smo() {
        let (dim, n) = (8, 300);
        let (x, y) = clouds(n, dim, 3);
        let p = params(SvmKernel::Linear);
        let (alpha, _) = linear::solve(&x, dim, &y, p.c).expect("exact solver converges");
        let grad = linear_gradient(&x, dim, &y, &alpha);
        assert!(smo::max_violation(&alpha, &grad, &y, p.c) < 1e-6);
        let (smo_alpha, smo_grad, _) = smo_solve(&x, dim, &y, &p);
        let (exact, by_smo) = (
            smo::objective(&alpha, &grad),
            smo::objective(&smo_alpha, &smo_grad),
        );
        assert!(
            exact <= by_smo + 1e-6 * by_smo.abs(),
            "exact {exact} above SMO {by_smo}"
        );
        assert!(
            ((exact - by_smo) / exact).abs() < 1e-4,
            "exact {exact} vs SMO {by_smo}"
        );
        let sv = |a: &[f64]| a.iter().filter(|&&v| v > 0.0).count() as f64;
        assert!((sv(&alpha) - sv(&smo_alpha)).abs() <= 0.02 * sv(&alpha) + 1.0);
    }

    #[test]
    fn separable_points_give_the_obvious_classifier() {
        // Class +1 at x0 >= 1, class -1 at x0 <= -1, x1 irrelevant: the maximum-margin
        // classifier is f = x0 (margin points at x0 = +-1).
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..10 {
            let x1 = (i as f32 - 4.5) * 0.4;
            x.extend([1.0 + (i % 3) as f32, x1, -1.0 - (i % 4) as f32, -x1]);
            y.extend([1.0, -1.0]);
        }
        let hard = SvmParams {
            kernel: SvmKernel::Linear,
            c: 100.0,
            tolerance: 1e-3,
        };
        let m = train(&x, 2, &y, &hard).expect("train");
        for (probe, want) in [
            ([1.0f32, 0.0], 1.0),
            ([-1.0, 3.0], -1.0),
            ([4.0, -2.0], 4.0),
            ([0.0, 5.0], 0.0),
        ] {
            assert!(
                (m.decision_value(&probe) - want).abs() < 1e-3,
                "f({probe:?}) = {}",
                m.decision_value(&probe)
            );
        }
        assert!(m.support_indices().iter().all(|&i| x[2 * i].abs() == 1.0));
        let rbf = train(
            &x,
            2,
            &y,
            &SvmParams {
                kernel: SvmKernel::Rbf { gamma: 0.5 },
                ..hard
            },
        )
        .expect("train");
        let mut out = vec![0.0f32; 20];
        rbf.decision_values(&x, &mut out);
        for (f, label) in out.iter().zip(&y) {
            assert!(
                f64::from(*f) * label > 0.0,
                "training point misclassified: {f} for {label}"
            );
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let x = [0.0f32, 1.0, 2.0, 3.0];
        let y = [1.0, -1.0];
        let ok = params(SvmKernel::Linear);
        let invalid = |x: &[f32], dim: usize, y: &[f64], p: SvmParams| {
            matches!(train(x, dim, y, &p), Err(SvmError::InvalidInput(_)))
        };
        assert!(invalid(&x, 0, &y, ok), "dim 0");
        assert!(invalid(&[], 2, &[], ok), "empty");
        assert!(invalid(&x[..3], 2, &y, ok), "length mismatch");
        assert!(invalid(&x, 2, &[1.0, 0.0], ok), "label 0");
        assert!(invalid(&x, 2, &[1.0, f64::NAN], ok), "NaN label");
        assert!(
            invalid(&[0.0, f32::NAN, 2.0, 3.0], 2, &y, ok),
            "NaN feature"
        );
        assert!(
            invalid(&[0.0, f32::INFINITY, 2.0, 3.0], 2, &y, ok),
            "infinite feature"
        );
        assert!(invalid(&x, 2, &y, SvmParams { c: 0.0, ..ok }), "C = 0");
        assert!(invalid(&x, 2, &y, SvmParams { c: f64::NAN, ..ok }), "C NaN");
        assert!(
            invalid(
                &x,
                2,
                &y,
                SvmParams {
                    tolerance: -1.0,
                    ..ok
                }
            ),
            "tolerance"
        );
        assert!(
            invalid(
                &x,
                2,
                &y,
                SvmParams {
                    kernel: SvmKernel::Rbf { gamma: 0.0 },
                    ..ok
                }
            ),
            "gamma"
        );
        assert_eq!(
            train(&x, 2, &[1.0, 1.0], &ok).unwrap_err(),
            SvmError::OneClass
        );
        assert!(train(&x, 2, &y, &ok).is_ok());
    }

    #[test]
    fn decision_values_tolerate_mismatched_buffers() {
        let (x, y) = clouds(30, 3, 5);
        for kernel in KERNELS {
            let m = train(&x, 3, &y, &params(kernel)).expect("train");
            let mut out = vec![7.0f32; 4];
            m.decision_values(&x[..3 * 2 + 1], &mut out);
            assert_eq!(out[2..], [7.0, 7.0]);
            assert!((f64::from(out[1]) - m.decision_value(&x[3..6])).abs() < 1e-4);
            m.decision_values(&x, &mut out[..0]);
            assert!(m.decision_value(&x[..2]).is_nan());
            // Non-finite rows give non-finite values, not a panic.
            let mut one = [0.0f32];
            m.decision_values(&[f32::NAN, 0.0, 1.0], &mut one);
            assert!(!one[0].is_finite());
        }
    }

    #[test]
    fn scale_gamma_is_one_over_dim_times_variance() {
        // Entries 0, 2, 4, 6: mean 3, variance 5.
        assert!((scale_gamma(&[0.0, 2.0, 4.0, 6.0], 2) - 1.0 / 10.0).abs() < 1e-12);
        assert_eq!(scale_gamma(&[3.0; 8], 4), 1.0);
        assert_eq!(scale_gamma(&[], 4), 1.0);
    }

    #[test]
    fn exact_linear_solver_handles_rank_deficient_data() {
        // Duplicated rows (one pair with contradicting labels) and a constant feature: the
        // free set's kernel block is singular, which the null-direction steps must handle.
        let (mut x, mut y) = clouds(120, 6, 9);
        for v in x.iter_mut().skip(5).step_by(6) {
            *v = 1.0;
        }
        let (x2, mut y2) = (x.clone(), y.clone());
        y2[0] = -y2[0];
        x.extend(x2);
        y.append(&mut y2);
        for c in [0.5, 10.0] {
            let (alpha, _) = linear::solve(&x, 6, &y, c).expect("exact solver converges");
            let grad = linear_gradient(&x, 6, &y, &alpha);
            assert!(smo::max_violation(&alpha, &grad, &y, c) < 1e-6, "C = {c}");
            assert!(alpha.iter().all(|a| (0.0..=c).contains(a)));
            assert!(alpha.iter().zip(&y).map(|(a, y)| a * y).sum::<f64>().abs() < 1e-9);
        }
    }
}
