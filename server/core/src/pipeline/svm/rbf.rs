//! RBF decision function for many rows: `f(x) = sum_j c_j exp(-gamma |x - s_j|^2) + b` with
//! `|x - s|^2 = |x|^2 + |s|^2 - 2 x . s` and precomputed support-vector norms.
//!
//! The support vectors are stored in panels of `lanes` vectors (one SIMD register's
//! worth), feature-major inside a panel, so that a block of rows against one panel is a
//! register-blocked multiply-add over contiguous memory. The kernel is chosen at run
//! time ([`Kernel`]): on x86-64 a hand-written AVX-512 one ([`RbfEvaluator::eval_avx512`],
//! panels of [`WIDE`]) or AVX2 + FMA one ([`RbfEvaluator::eval_avx2`], panels of
//! [`NARROW`]), elsewhere the portable body ([`RbfEvaluator::eval_portable`], written over
//! fixed-size arrays so that it vectorises), which is also the scalar reference of both
//! hand-written kernels; [`super::SvmModel::decision_value`] is the f64 reference all are
//! tested against. The panel width is fixed when the model is built, for the kernel this
//! CPU runs.

use super::kernel::{dot, fast_exp_neg};

/// Support vectors per panel for the AVX2 and portable kernels (one 256-bit register).
const NARROW: usize = 8;
/// Support vectors per panel for the AVX-512 kernel (one 512-bit register).
const WIDE: usize = 16;
/// Rows evaluated together by the portable body.
const ROWS: usize = 4;
/// Rows a block in the hand-written kernels: eight accumulators, enough independent
/// multiply-adds to cover the FMA latency.
#[cfg(target_arch = "x86_64")]
const SIMD_ROWS: usize = 8;

/// Support vectors prepared for evaluation.
#[derive(Debug, Clone)]
pub(super) struct RbfEvaluator {
    gamma: f32,
    dim: usize,
    /// Support vectors per panel: [`WIDE`] or [`NARROW`].
    lanes: usize,
    /// `panels[(p * dim + k) * lanes + l]` = feature `k` of support vector `p * lanes + l`
    /// (zero padding beyond the last).
    panels: Vec<f32>,
    /// Squared norms, padded with 0.
    norms: Vec<f32>,
    /// `y_j a_j`, padded with 0 (padding contributes nothing).
    coef: Vec<f32>,
}

/// The kernels [`RbfEvaluator::eval`] chooses between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    /// [`RbfEvaluator::eval_avx512`] (AVX-512F, AVX2 and FMA; wide panels).
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// [`RbfEvaluator::eval_avx2`] (AVX2 and FMA; narrow panels).
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// [`RbfEvaluator::eval_portable`] on narrow panels.
    Portable,
    /// [`RbfEvaluator::eval_portable`] on wide panels.
    PortableWide,
}

/// The panel width for the best kernel this CPU has.
fn detected_lanes() -> usize {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        return WIDE;
    }
    NARROW
}

impl RbfEvaluator {
    /// Bytes held by its buffers.
    pub(super) fn bytes(&self) -> usize {
        (self.panels.capacity() + self.norms.capacity() + self.coef.capacity())
            * std::mem::size_of::<f32>()
    }

    /// From row-major support `vectors` (`coef.len()` rows of `dim`), in panels for the
    /// best kernel this CPU has.
    pub(super) fn new(gamma: f64, vectors: &[f32], coef: &[f64], dim: usize) -> Self {
        Self::with_lanes(gamma, vectors, coef, dim, detected_lanes())
    }

    /// [`Self::new`] with panels of `lanes` ([`WIDE`] or [`NARROW`]).
    fn with_lanes(gamma: f64, vectors: &[f32], coef: &[f64], dim: usize, lanes: usize) -> Self {
        let padded = coef.len().div_ceil(lanes) * lanes;
        let mut panels = vec![0.0f32; padded * dim];
        let mut norms = vec![0.0f32; padded];
        let mut coefs = vec![0.0f32; padded];
        for (j, (sv, &c)) in vectors.chunks_exact(dim).zip(coef).enumerate() {
            let (p, l) = (j / lanes, j % lanes);
            for (k, &v) in sv.iter().enumerate() {
                panels[(p * dim + k) * lanes + l] = v;
            }
            norms[j] = dot(sv, sv);
            coefs[j] = c as f32;
        }
        Self {
            gamma: gamma as f32,
            dim,
            lanes,
            panels,
            norms,
            coef: coefs,
        }
    }

    /// The kernel [`Self::eval`] runs: the hand-written one for its panels when the CPU
    /// has its features, else the portable body.
    fn kernel(&self) -> Kernel {
        #[cfg(target_arch = "x86_64")]
        match self.lanes {
            WIDE if has_avx512() => return Kernel::Avx512,
            NARROW if has_avx2_fma() => return Kernel::Avx2,
            _ => {}
        }
        if self.lanes == WIDE {
            Kernel::PortableWide
        } else {
            Kernel::Portable
        }
    }

    /// `f` of each `dim`-long row of `rows` (exactly `out.len()` rows) into `out`.
    pub(super) fn eval(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        match self.kernel() {
            // Safety: `kernel` chose it because the CPU has AVX-512F, AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { self.eval_avx512(bias, rows, out) },
            // Safety: `kernel` chose it because the CPU has AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { self.eval_avx2(bias, rows, out) },
            Kernel::Portable => self.eval_portable::<NARROW>(bias, rows, out),
            Kernel::PortableWide => self.eval_portable::<WIDE>(bias, rows, out),
        }
    }

    /// [`Self::eval_portable`] by hand for AVX2 + FMA on [`NARROW`] panels, [`SIMD_ROWS`]
    /// rows a block.
    ///
    /// Hand-written because the compiler's build of the portable body for these features
    /// ran at about a third of the core's rate (profiled: ~0.36 ms for 3072 rows and 41
    /// support vectors): it may not fuse `a * b + c` (that changes rounding), so every
    /// multiply-add was a multiply and a dependent add, and its four accumulators each
    /// waited on their previous add. Here eight independent accumulators take one fused
    /// multiply-add per feature, and `exp` ([`exp_neg_avx2`]) works on whole registers.
    /// Each row's arithmetic is the portable body's, with fused multiply-adds.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn eval_avx2(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        use std::arch::x86_64::*;
        const R: usize = SIMD_ROWS;
        const LANES: usize = NARROW;
        let dim = self.dim;
        let neg_gamma = _mm256_set1_ps(-self.gamma);
        let (two, zero) = (_mm256_set1_ps(2.0), _mm256_setzero_ps());
        // The last block's rows, padded with zero rows.
        let mut tail = vec![0.0f32; R * dim];
        for (chunk, outs) in rows.chunks(R * dim).zip(out.chunks_mut(R)) {
            // Row-major, read in place: a feature-major copy (a transposition) cost
            // more than the broadcasts it saves.
            let block = if chunk.len() == R * dim {
                chunk
            } else {
                tail[..chunk.len()].copy_from_slice(chunk);
                tail[chunk.len()..].fill(0.0);
                &tail
            };
            let x: [&[f32]; R] = std::array::from_fn(|r| &block[r * dim..][..dim]);
            let xn: [f32; R] = std::array::from_fn(|r| dot(x[r], x[r]));
            let mut sums = [zero; R];
            let panels = self.panels.chunks_exact(dim * LANES);
            for ((panel, sn), cf) in panels
                .zip(self.norms.chunks_exact(LANES))
                .zip(self.coef.chunks_exact(LANES))
            {
                let mut acc = [zero; R];
                for k in 0..dim {
                    let s = &panel[k * LANES..][..LANES];
                    // Safety: `s` holds LANES = 8 floats.
                    let s = unsafe { _mm256_loadu_ps(s.as_ptr()) };
                    for r in 0..R {
                        // Safety: every `x[r]` is `dim` long and `k < dim` (unchecked:
                        // the eight checks a feature cost a third of the loop).
                        let v = unsafe { *x[r].get_unchecked(k) };
                        acc[r] = _mm256_fmadd_ps(_mm256_set1_ps(v), s, acc[r]);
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

    /// [`Self::eval_avx2`] for AVX-512 on [`WIDE`] panels: the same kernel on registers
    /// twice as wide, so half the instructions for the distances and `exp`
    /// ([`exp_neg_avx512`]), and two panels a pass over the rows' features
    /// ([`panel_dots_avx512`]), so that each broadcast feeds two multiply-adds. Each
    /// row's arithmetic is the portable body's (on wide panels), with fused multiply-adds.
    /// Hand-written too: the portable body compiled for AVX-512 came out six times
    /// slower than the AVX2 build (it vectorised across rows, with gathers).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn eval_avx512(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        use std::arch::x86_64::*;
        const R: usize = SIMD_ROWS;
        const LANES: usize = WIDE;
        let dim = self.dim;
        let panel = |p: usize| &self.panels[p * dim * LANES..][..dim * LANES];
        let count = self.norms.len() / LANES;
        // The last block's rows, padded with zero rows.
        let mut tail = vec![0.0f32; R * dim];
        for (chunk, outs) in rows.chunks(R * dim).zip(out.chunks_mut(R)) {
            // Row-major, read in place: a feature-major copy (a transposition) cost
            // more than the broadcasts it saves.
            let block = if chunk.len() == R * dim {
                chunk
            } else {
                tail[..chunk.len()].copy_from_slice(chunk);
                tail[chunk.len()..].fill(0.0);
                &tail
            };
            let x: [&[f32]; R] = std::array::from_fn(|r| &block[r * dim..][..dim]);
            let xn: [f32; R] = std::array::from_fn(|r| dot(x[r], x[r]));
            let mut sums = [_mm512_setzero_ps(); R];
            let mut p = 0;
            while p + 1 < count {
                let [a, b] = panel_dots_avx512(&x, [panel(p), panel(p + 1)]);
                self.add_kernels_avx512(p, &a, &xn, &mut sums);
                self.add_kernels_avx512(p + 1, &b, &xn, &mut sums);
                p += 2;
            }
            if p < count {
                let [a] = panel_dots_avx512(&x, [panel(p)]);
                self.add_kernels_avx512(p, &a, &xn, &mut sums);
            }
            // A non-finite row would be clamped to distance 0 above: report it as NaN.
            for ((o, s), n) in outs.iter_mut().zip(&sums).zip(xn) {
                let mut lanes = [0.0f32; LANES];
                // Safety: `lanes` holds LANES = 16 floats.
                unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), *s) };
                *o = if n.is_finite() {
                    lanes.iter().sum::<f32>() + bias
                } else {
                    f32::NAN
                };
            }
        }
    }

    /// `sums[r] += c_j exp(-gamma max(|x_r|^2 + |s_j|^2 - 2 x_r.s_j, 0))` over the
    /// support vectors `j` of wide panel `p`, from their dot products `dots` with the
    /// block's rows and the rows' squared norms `xn`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline]
    fn add_kernels_avx512(
        &self,
        p: usize,
        dots: &[std::arch::x86_64::__m512; SIMD_ROWS],
        xn: &[f32; SIMD_ROWS],
        sums: &mut [std::arch::x86_64::__m512; SIMD_ROWS],
    ) {
        use std::arch::x86_64::*;
        let (sn, cf) = (
            &self.norms[p * WIDE..][..WIDE],
            &self.coef[p * WIDE..][..WIDE],
        );
        // Safety: `sn` and `cf` hold WIDE = 16 floats.
        let (sn, cf) = unsafe { (_mm512_loadu_ps(sn.as_ptr()), _mm512_loadu_ps(cf.as_ptr())) };
        let neg_gamma = _mm512_set1_ps(-self.gamma);
        let (two, zero) = (_mm512_set1_ps(2.0), _mm512_setzero_ps());
        for r in 0..SIMD_ROWS {
            // max(|x|^2 + |s|^2 - 2 x.s, 0); max returns 0 for NaN, as f32::max.
            let near = _mm512_add_ps(_mm512_set1_ps(xn[r]), sn);
            let d2 = _mm512_max_ps(_mm512_fnmadd_ps(two, dots[r], near), zero);
            let k = exp_neg_avx512(_mm512_mul_ps(neg_gamma, d2));
            sums[r] = _mm512_fmadd_ps(cf, k, sums[r]);
        }
    }

    /// The scalar reference: the evaluation for whatever target features it is compiled
    /// with (the portable fallback).
    fn eval_portable<const LANES: usize>(&self, bias: f32, rows: &[f32], out: &mut [f32]) {
        debug_assert_eq!(self.lanes, LANES, "panels of LANES");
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

/// Dot products of the block's rows `x` (each `dim` long) with the support vectors of
/// `P` wide panels (each `dim * WIDE` long, feature-major): `[panel][row]`, one lane a
/// support vector. All `P * SIMD_ROWS` accumulators are independent.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
fn panel_dots_avx512<const P: usize>(
    x: &[&[f32]; SIMD_ROWS],
    panels: [&[f32]; P],
) -> [[std::arch::x86_64::__m512; SIMD_ROWS]; P] {
    use std::arch::x86_64::*;
    let dim = x[0].len();
    let mut acc = [[_mm512_setzero_ps(); SIMD_ROWS]; P];
    for k in 0..dim {
        let s: [__m512; P] = std::array::from_fn(|i| {
            let s = &panels[i][k * WIDE..][..WIDE];
            // Safety: `s` holds WIDE = 16 floats.
            unsafe { _mm512_loadu_ps(s.as_ptr()) }
        });
        for r in 0..SIMD_ROWS {
            // Safety: every `x[r]` is `dim` long and `k < dim` (unchecked: the eight
            // checks a feature cost a third of the loop).
            let v = _mm512_set1_ps(unsafe { *x[r].get_unchecked(k) });
            for i in 0..P {
                acc[i][r] = _mm512_fmadd_ps(v, s[i], acc[i][r]);
            }
        }
    }
    acc
}

/// Whether this CPU has AVX2 and FMA (the standard library caches the detection).
#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// Whether this CPU has AVX-512F, AVX2 and FMA (the standard library caches the
/// detection).
#[cfg(target_arch = "x86_64")]
fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f") && has_avx2_fma()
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

/// [`fast_exp_neg`] on sixteen lanes, with fused multiply-adds (its scalar reference).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
fn exp_neg_avx512(x: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use super::kernel::exp_neg::*;
    use std::arch::x86_64::*;
    let c = _mm512_set1_ps;
    let x = _mm512_min_ps(_mm512_max_ps(x, c(MIN_ARG)), _mm512_setzero_ps());
    let t = _mm512_fmadd_ps(x, c(LOG2E), c(ROUND));
    let k = _mm512_sub_ps(t, c(ROUND));
    let r = _mm512_fnmadd_ps(k, c(LN2_LO), _mm512_fnmadd_ps(k, c(LN2_HI), x));
    let mut p = c(POLY[0]);
    for &q in &POLY[1..] {
        p = _mm512_fmadd_ps(p, r, c(q));
    }
    let e = _mm512_add_ps(_mm512_fmadd_ps(_mm512_mul_ps(p, r), r, r), c(1.0));
    let ki = _mm512_sub_epi32(
        _mm512_castps_si512(t),
        _mm512_set1_epi32(ROUND.to_bits() as i32),
    );
    let scale = _mm512_slli_epi32::<23>(_mm512_add_epi32(ki, _mm512_set1_epi32(127)));
    _mm512_mul_ps(e, _mm512_castsi512_ps(scale))
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::pipeline::svm::SvmKernel;

    /// Every kernel this CPU can run (the dispatched one for each panel width) and the
    /// portable body, against the f64 reference, with partial row blocks and a partial
    /// last panel. Prints which kernels really ran.
    #[test]
    fn dispatched_evaluation_matches_portable_build() {
        let detected = RbfEvaluator::with_lanes(0.2, &[0.0; 3], &[1.0], 3, detected_lanes());
        println!(
            "rbf kernel for new models on this CPU: {:?}",
            detected.kernel()
        );
        for lanes in [NARROW, WIDE] {
            for (dim, nsv, rows) in [(7, 21, 11), (38, 41, 29), (3, 8, 8), (38, 5, 3)] {
                check_against_reference(lanes, dim, nsv, rows);
            }
        }
    }

    /// [`RbfEvaluator::eval`] and [`RbfEvaluator::eval_portable`] on panels of `lanes`,
    /// `rows` rows of `dim` features against `nsv` support vectors, checked against the
    /// f64 sum.
    fn check_against_reference(lanes: usize, dim: usize, nsv: usize, rows: usize) {
        let sv: Vec<f32> = (0..nsv * dim)
            .map(|i| ((i * 13 % 17) as f32 - 8.0) * 0.25)
            .collect();
        let coef: Vec<f64> = (0..nsv)
            .map(|j| if j % 2 == 0 { 0.5 } else { -0.3 })
            .collect();
        let x: Vec<f32> = (0..rows * dim)
            .map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.3)
            .collect();
        let e = RbfEvaluator::with_lanes(0.2, &sv, &coef, dim, lanes);
        if (dim, nsv, rows) == (7, 21, 11) {
            println!("panels of {lanes}: ran {:?}", e.kernel());
        }
        let (mut fast, mut portable) = (vec![0.0f32; rows], vec![0.0f32; rows]);
        e.eval(0.1, &x, &mut fast);
        if lanes == WIDE {
            e.eval_portable::<WIDE>(0.1, &x, &mut portable);
        } else {
            e.eval_portable::<NARROW>(0.1, &x, &mut portable);
        }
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
                "lanes {lanes} row {r}: {a} vs {b}"
            );
            for (what, got) in [("portable", b), ("dispatched", a)] {
                assert!(
                    (f64::from(*got) - want).abs() < 1e-5,
                    "lanes {lanes} row {r}: {what} {got} vs {want}"
                );
            }
        }
        // A non-finite row gives NaN, its neighbours stay right.
        let mut bad = x.clone();
        bad[dim] = f32::NAN;
        let mut out = vec![0.0f32; rows];
        e.eval(0.1, &bad, &mut out);
        assert!(rows < 2 || out[1].is_nan(), "lanes {lanes}: {out:?}");
        assert_eq!(out[0], fast[0]);
    }

    /// The SIMD `exp`s against [`fast_exp_neg`] (their scalar reference) and f64, on
    /// `[-87.5, 0]` and below.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn simd_exps_match_the_scalar_one() {
        use std::arch::x86_64::*;
        let xs: Vec<f32> = (0..=200_000)
            .map(|i| -87.5 * i as f32 / 200_000.0)
            .chain([-1e3, -1e30, f32::NEG_INFINITY, 0.0])
            .collect();
        let mut got = vec![0.0f32; xs.len()];
        let mut ran = Vec::new();
        if has_avx2_fma() {
            ran.push("avx2+fma");
            for (x, g) in xs.chunks_exact(8).zip(got.chunks_exact_mut(8)) {
                // Safety: AVX2 and FMA were detected; both chunks hold 8 floats.
                unsafe {
                    let v = exp_neg_avx2(_mm256_loadu_ps(x.as_ptr()));
                    _mm256_storeu_ps(g.as_mut_ptr(), v);
                }
            }
            check_exp(&xs[..xs.len() / 8 * 8], &got);
        }
        if has_avx512() {
            ran.push("avx512f");
            for (x, g) in xs.chunks_exact(16).zip(got.chunks_exact_mut(16)) {
                // Safety: AVX-512F was detected; both chunks hold 16 floats.
                unsafe {
                    let v = exp_neg_avx512(_mm512_loadu_ps(x.as_ptr()));
                    _mm512_storeu_ps(g.as_mut_ptr(), v);
                }
            }
            check_exp(&xs[..xs.len() / 16 * 16], &got);
        }
        println!("SIMD exp run with: {ran:?}");
    }

    /// `got[i]` is `exp(xs[i])` as [`fast_exp_neg`] and f64 have it.
    #[cfg(target_arch = "x86_64")]
    fn check_exp(xs: &[f32], got: &[f32]) {
        for (&x, &g) in xs.iter().zip(got) {
            let scalar = fast_exp_neg(x);
            assert!((g - scalar).abs() <= 4e-7 * scalar, "{x}: {g} vs {scalar}");
            let x = x.max(-87.0);
            let want = f64::from(x).exp();
            let allowed = 4.0 * f64::from(f32::EPSILON) * (1.0 + f64::from(x).abs());
            assert!(
                (f64::from(g) - want).abs() <= allowed * want,
                "{x}: {g} vs {want}"
            );
        }
    }
}
