//! RBF decision function for many rows: `f(x) = sum_j c_j exp(-gamma |x - s_j|^2) + b` with
//! `|x - s|^2 = |x|^2 + |s|^2 - 2 x . s` and precomputed support-vector norms.
//!
//! The support vectors are stored in panels of [`LANES`] vectors, feature-major inside a
//! panel, so that a block of [`ROWS`] rows against one panel is a register-blocked
//! multiply-add over contiguous memory (the loops are written over fixed-size arrays and
//! vectorise). On x86-64 CPUs with AVX2 and FMA a hand-written kernel of the same
//! arithmetic ([`RbfEvaluator::eval_avx2`]) is chosen at run time; the portable body
//! ([`RbfEvaluator::eval_portable`]) is the fallback and its scalar reference, and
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
        if has_avx2_fma() {
            // Safety: `eval_avx2` only requires AVX2 and FMA, detected just above.
            unsafe { self.eval_avx2(bias, rows, out) };
            return;
        }
        self.eval_portable(bias, rows, out);
    }

    /// [`Self::eval_portable`] by hand for AVX2 + FMA, [`AVX2_ROWS`] rows a block.
    ///
    /// Hand-written because the compiler's build of the portable body for these features
    /// ran at about a third of the core's rate (profiled: ~0.45 ms for 3072 rows and 41
    /// support vectors): it may not fuse `a * b + c` (that changes rounding), so every
    /// multiply-add was a multiply and a dependent add, and its four accumulators each
    /// waited on their previous add. Here eight independent accumulators take one fused
    /// multiply-add per feature, and `exp` ([`exp_neg_avx2`]) works on whole registers.
    /// Each row's arithmetic is the portable body's, with fused multiply-adds.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn eval_avx2(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        use std::arch::x86_64::*;
        const R: usize = AVX2_ROWS;
        let dim = self.dim;
        let neg_gamma = _mm256_set1_ps(-self.gamma);
        let (two, zero) = (_mm256_set1_ps(2.0), _mm256_setzero_ps());
        // Feature-major copy of one block of rows: block[k][r] (rows past the end are 0).
        let mut block = vec![[0.0f32; R]; dim];
        for (chunk, outs) in rows.chunks(R * dim).zip(out.chunks_mut(R)) {
            let mut xn = [0.0f32; R];
            for (r, row) in chunk.chunks_exact(dim).enumerate() {
                xn[r] = dot(row, row);
                for (b, &v) in block.iter_mut().zip(row) {
                    b[r] = v;
                }
            }
            for b in block.iter_mut() {
                b[outs.len()..].fill(0.0);
            }
            let mut sums = [zero; R];
            let panels = self.panels.chunks_exact(dim * LANES);
            for ((panel, sn), cf) in panels
                .zip(self.norms.chunks_exact(LANES))
                .zip(self.coef.chunks_exact(LANES))
            {
                let mut acc = [zero; R];
                for (s, xk) in panel.chunks_exact(LANES).zip(&block) {
                    // Safety: `s` holds LANES = 8 floats.
                    let s = unsafe { _mm256_loadu_ps(s.as_ptr()) };
                    for r in 0..R {
                        acc[r] = _mm256_fmadd_ps(_mm256_set1_ps(xk[r]), s, acc[r]);
                    }
                }
                // Safety: `sn` and `cf` hold LANES = 8 floats.
                let (sn, cf) =
                    unsafe { (_mm256_loadu_ps(sn.as_ptr()), _mm256_loadu_ps(cf.as_ptr())) };
                for r in 0..R {
                    // max(|x|^2 + |s|^2 - 2 x.s, 0); max returns 0 for NaN, as f32::max.
                    let near = _mm256_add_ps(_mm256_set1_ps(xn[r]), sn);
                    let d2 = _mm256_max_ps(_mm256_fnmadd_ps(two, acc[r], near), zero);
                    let k = exp_neg_avx2(_mm256_mul_ps(neg_gamma, d2));
                    sums[r] = _mm256_fmadd_ps(cf, k, sums[r]);
                }
            }
            // A non-finite row would be clamped to distance 0 above: report it as NaN.
            for ((o, s), n) in outs.iter_mut().zip(&sums).zip(xn) {
                let mut lanes = [0.0f32; LANES];
                // Safety: `lanes` holds LANES = 8 floats.
                unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *s) };
                *o = if n.is_finite() {
                    lanes.iter().sum::<f32>() + bias
                } else {
                    f32::NAN
                };
            }
        }
    }

    /// The scalar reference: the evaluation for whatever target features it is compiled
    /// with (the portable fallback).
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

/// Rows a block in [`RbfEvaluator::eval_avx2`]: eight 256-bit accumulators, enough
/// independent multiply-adds to cover the FMA latency.
#[cfg(target_arch = "x86_64")]
const AVX2_ROWS: usize = 8;

/// Whether this CPU has AVX2 and FMA (the standard library caches the detection).
#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// [`fast_exp_neg`] on eight lanes, with fused multiply-adds (its scalar reference).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn exp_neg_avx2(x: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256 {
    use super::kernel::exp_neg::*;
    use std::arch::x86_64::*;
    let c = _mm256_set1_ps;
    let x = _mm256_min_ps(_mm256_max_ps(x, c(MIN_ARG)), _mm256_setzero_ps());
    let t = _mm256_fmadd_ps(x, c(LOG2E), c(ROUND));
    let k = _mm256_sub_ps(t, c(ROUND));
    let r = _mm256_fnmadd_ps(k, c(LN2_LO), _mm256_fnmadd_ps(k, c(LN2_HI), x));
    let mut p = c(POLY[0]);
    for &q in &POLY[1..] {
        p = _mm256_fmadd_ps(p, r, c(q));
    }
    let e = _mm256_add_ps(_mm256_fmadd_ps(_mm256_mul_ps(p, r), r, r), c(1.0));
    let ki = _mm256_sub_epi32(
        _mm256_castps_si256(t),
        _mm256_set1_epi32(ROUND.to_bits() as i32),
    );
    let scale = _mm256_slli_epi32::<23>(_mm256_add_epi32(ki, _mm256_set1_epi32(127)));
    _mm256_mul_ps(e, _mm256_castsi256_ps(scale))
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::pipeline::svm::SvmKernel;

    /// Which kernel [`RbfEvaluator::eval`] runs on this machine.
    fn dispatched_isa() -> &'static str {
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            return "avx2+fma";
        }
        "portable"
    }

    /// The dispatched kernel (on this machine) and the portable body against the f64
    /// reference, with partial row blocks and a partial last panel.
    #[test]
    fn dispatched_evaluation_matches_portable_build() {
        println!("rbf kernel dispatched on this CPU: {}", dispatched_isa());
        for (dim, nsv, rows) in [(7, 21, 11), (38, 41, 29), (3, 8, 8), (38, 5, 3)] {
            check_against_reference(dim, nsv, rows);
        }
    }

    /// [`RbfEvaluator::eval`] and [`RbfEvaluator::eval_portable`] on `rows` rows of `dim`
    /// features against `nsv` support vectors, checked against the f64 sum.
    fn check_against_reference(dim: usize, nsv: usize, rows: usize) {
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
            assert!(
                (f64::from(*a) - want).abs() < 1e-5,
                "row {r}: dispatched {a} vs {want}"
            );
        }
    }

    /// The eight-lane `exp` against [`fast_exp_neg`] (its scalar reference) and f64.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn eight_lane_exp_matches_the_scalar_one() {
        use std::arch::x86_64::*;
        if !has_avx2_fma() {
            println!("no AVX2 + FMA on this CPU: eight-lane exp not run");
            return;
        }
        println!("eight-lane exp run with AVX2 + FMA");
        for i in (0..=200_000).step_by(LANES) {
            let x: [f32; LANES] = std::array::from_fn(|l| {
                -87.5 * (i + l) as f32 / 200_000.0 - if i == 0 && l == 1 { 1e3 } else { 0.0 }
            });
            let mut got = [0.0f32; LANES];
            // Safety: AVX2 and FMA were detected; both arrays hold LANES = 8 floats.
            unsafe {
                let v = exp_neg_avx2(_mm256_loadu_ps(x.as_ptr()));
                _mm256_storeu_ps(got.as_mut_ptr(), v);
            }
            for (&x, &g) in x.iter().zip(&got) {
                let scalar = fast_exp_neg(x);
                assert!((g - scalar).abs() <= 4e-7 * scalar, "{x}: {g} vs {scalar}");
                let want = f64::from(x.max(-87.0)).exp();
                let allowed = 4.0 * f64::from(f32::EPSILON) * (1.0 + f64::from(x).abs().min(87.0));
                assert!(
                    (f64::from(g) - want).abs() <= allowed * want,
                    "{x}: {g} vs {want}"
                );
            }
        }
    }
}
