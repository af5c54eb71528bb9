//! RBF decision function for many rows: `f(x) = sum_j c_j exp(-gamma |x - s_j|^2) + b` with
//! `|x - s|^2 = |x|^2 + |s|^2 - 2 x . s` and precomputed support-vector norms.
//!
//! The support vectors are stored in panels of [`LANES`] vectors, feature-major inside a
//! panel, so that a block of [`ROWS`] rows against one panel is a register-blocked
//! multiply-add over contiguous memory (the loops are written over fixed-size arrays and
//! vectorise). On x86-64 CPUs with AVX2 and FMA the same code is compiled a second time
//! for those features and chosen at run time; the portable build is the fallback, and
//! [`super::SvmModel::decision_value`] the f64 reference both are tested against.

use super::kernel::{dot, fast_exp_neg};

/// Support vectors per panel (one 256-bit register of f32).
const LANES: usize = 8;
/// Rows evaluated together.
const ROWS: usize = 4;

/// Support vectors prepared for evaluation.
#[derive(Debug, Clone)]
pub(super) struct RbfEvaluator {
    gamma: f32,
    dim: usize,
    /// `panels[(p * dim + k) * LANES + l]` = feature `k` of support vector `p * LANES + l`
    /// (zero padding beyond the last).
    panels: Vec<f32>,
    /// Squared norms, padded with 0.
    norms: Vec<f32>,
    /// `y_j a_j`, padded with 0 (padding contributes nothing).
    coef: Vec<f32>,
}

impl RbfEvaluator {
    /// Bytes held by its buffers.
    pub(super) fn bytes(&self) -> usize {
        (self.panels.capacity() + self.norms.capacity() + self.coef.capacity())
            * std::mem::size_of::<f32>()
    }

    /// From row-major support `vectors` (`coef.len()` rows of `dim`).
    pub(super) fn new(gamma: f64, vectors: &[f32], coef: &[f64], dim: usize) -> Self {
        let padded = coef.len().div_ceil(LANES) * LANES;
        let mut panels = vec![0.0f32; padded * dim];
        let mut norms = vec![0.0f32; padded];
        let mut coefs = vec![0.0f32; padded];
        for (j, (sv, &c)) in vectors.chunks_exact(dim).zip(coef).enumerate() {
            let (p, l) = (j / LANES, j % LANES);
            for (k, &v) in sv.iter().enumerate() {
                panels[(p * dim + k) * LANES + l] = v;
            }
            norms[j] = dot(sv, sv);
            coefs[j] = c as f32;
        }
        Self {
            gamma: gamma as f32,
            dim,
            panels,
            norms,
            coef: coefs,
        }
    }

    /// `f` of each `dim`-long row of `rows` (exactly `out.len()` rows) into `out`.
    pub(super) fn eval(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // Safety: `eval_avx2` only requires AVX2 and FMA, detected just above.
            unsafe { self.eval_avx2(bias, rows, out) };
            return;
        }
        self.eval_portable(bias, rows, out);
    }

    /// [`Self::eval`] compiled for AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn eval_avx2(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        self.eval_portable(bias, rows, out);
    }

    /// The evaluation, for whatever target features it is compiled with.
    #[inline(always)]
    pub(super) fn eval_portable(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        let dim = self.dim;
        let (panels, _) = self.panels.as_chunks::<LANES>();
        let (norms, _) = self.norms.as_chunks::<LANES>();
        let (coefs, _) = self.coef.as_chunks::<LANES>();
        // Feature-major copy of one block of rows: block[k][r].
        let mut block = vec![[0.0f32; ROWS]; dim];
        for (chunk, outs) in rows.chunks(ROWS * dim).zip(out.chunks_mut(ROWS)) {
            let mut xn = [0.0f32; ROWS];
            for (r, row) in chunk.chunks_exact(dim).enumerate() {
                xn[r] = dot(row, row);
                for (b, &v) in block.iter_mut().zip(row) {
                    b[r] = v;
                }
            }
            for b in block.iter_mut() {
                b[outs.len()..].fill(0.0);
            }
            let mut sums = [[0.0f32; LANES]; ROWS];
            for ((panel, sn), cf) in panels.chunks_exact(dim).zip(norms).zip(coefs) {
                let mut acc = [[0.0f32; LANES]; ROWS];
                for (s, xk) in panel.iter().zip(&block) {
                    for r in 0..ROWS {
                        for l in 0..LANES {
                            acc[r][l] += xk[r] * s[l];
                        }
                    }
                }
                for r in 0..ROWS {
                    for l in 0..LANES {
                        let d2 = (xn[r] + sn[l] - 2.0 * acc[r][l]).max(0.0);
                        sums[r][l] += cf[l] * fast_exp_neg(-self.gamma * d2);
                    }
                }
            }
            // A non-finite row would be clamped to distance 0 above: report it as NaN.
            for ((o, s), n) in outs.iter_mut().zip(&sums).zip(xn) {
                *o = if n.is_finite() {
                    s.iter().sum::<f32>() + bias
                } else {
                    f32::NAN
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::pipeline::svm::SvmKernel;

    #[test]
    fn dispatched_evaluation_matches_portable_build() {
        let (dim, nsv, rows) = (7, 21, 11);
        let sv: Vec<f32> = (0..nsv * dim)
            .map(|i| ((i * 13 % 17) as f32 - 8.0) * 0.25)
            .collect();
        let coef: Vec<f64> = (0..nsv)
            .map(|j| if j % 2 == 0 { 0.5 } else { -0.3 })
            .collect();
        let x: Vec<f32> = (0..rows * dim)
            .map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.3)
            .collect();
        let e = RbfEvaluator::new(0.2, &sv, &coef, dim);
        let (mut fast, mut portable) = (vec![0.0f32; rows], vec![0.0f32; rows]);
        e.eval(0.1, &x, &mut fast);
        e.eval_portable(0.1, &x, &mut portable);
        for (r, (a, b)) in fast.iter().zip(&portable).enumerate() {
            let want: f64 = sv
                .chunks_exact(dim)
                .zip(&coef)
                .map(|(s, c)| {
                    c * super::super::kernel_f64(
                        SvmKernel::Rbf { gamma: 0.2 },
                        s,
                        &x[r * dim..(r + 1) * dim],
                    )
                })
                .sum::<f64>()
                + 0.1;
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                "row {r}: {a} vs {b}"
            );
            assert!(
                (f64::from(*b) - want).abs() < 1e-5,
                "row {r}: {b} vs {want}"
            );
        }
    }
}
