//! Soft-margin SVM (paper eq. 6): training and decision function.
//!
//! OWNED BY THE SVM HELPER: interface fixed, body to be written.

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
pub struct SvmModel {}

impl SvmModel {
    /// Number of support vectors.
    pub fn support_vector_count(&self) -> usize {
        todo!("svm helper")
    }

    /// Decision values of `rows` (each `dim` long) into `out`.
    pub fn decision_values(&self, rows: &[f32], out: &mut [f32]) {
        let _ = (rows, out);
        todo!("svm helper")
    }
}

/// Trains on `x` (rows of `dim` values) with labels `y` in {-1, +1}.
pub fn train(x: &[f32], dim: usize, y: &[f64], params: &SvmParams) -> Result<SvmModel, SvmError> {
    let _ = (x, dim, y, params);
    todo!("svm helper")
}

/// scikit-learn's `gamma = "scale"`: `1 / (dim * variance of all entries of x)`.
pub fn scale_gamma(x: &[f32], dim: usize) -> f64 {
    let _ = (x, dim);
    todo!("svm helper")
}
