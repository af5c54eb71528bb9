//! Kernel evaluation over flat slices: rows of the signed kernel matrix `Q_ij = y_i y_j K_ij`
//! for training, a bounded row cache, and a vectorisable `exp` for the RBF kernel.
//!
//! The samples are held feature-major (`xt[k * n + j]` is feature `k` of sample `j`), so a
//! kernel row is `dim` passes of `acc[j] += x_i[k] * xt[k][j]` over contiguous memory: no
//! floating-point reduction, which the compiler vectorises without reordering.

use super::SvmKernel;

/// Memory budget of the kernel row cache. Up to `n = sqrt(budget / 4)` (about 5 800 samples)
/// the whole `n x n` f32 matrix fits and every row is computed at most once; above that the
/// cache holds `budget / (4 n)` rows (at least 2) and evicts the least recently used.
pub(crate) const CACHE_BYTES: usize = 128 << 20;

/// Training samples prepared for kernel rows.
pub(super) struct Gram {
    n: usize,
    dim: usize,
    /// Feature-major copy of the samples.
    xt: Vec<f32>,
    /// `|x_j|^2`.
    norms: Vec<f32>,
    /// Labels as signs.
    sign: Vec<f32>,
    kernel: SvmKernel,
}

impl Gram {
    /// Prepares `x` (`n` rows of `dim`) with labels `y` (+-1).
    pub(super) fn new(x: &[f32], dim: usize, y: &[f64], kernel: SvmKernel) -> Self {
        let n = y.len();
        let xt = transpose(x, n, dim);
        let norms = x.chunks_exact(dim).map(|r| dot(r, r)).collect();
        let sign = y.iter().map(|&v| v as f32).collect();
        Self {
            n,
            dim,
            xt,
            norms,
            sign,
            kernel,
        }
    }

    /// Number of samples.
    pub(super) fn len(&self) -> usize {
        self.n
    }

    /// `Q_ii` (`K(x_i, x_i)`: `|x_i|^2` or 1).
    pub(super) fn diagonal(&self) -> Vec<f64> {
        match self.kernel {
            SvmKernel::Linear => self.norms.iter().map(|&v| f64::from(v)).collect(),
            SvmKernel::Rbf { .. } => vec![1.0; self.n],
        }
    }

    /// Writes row `i` of `Q` (`y_i y_j K(x_i, x_j)` for all `j`) into `out` (`n` long).
    /// Uses an AVX2 + FMA build of the same code when the CPU has them.
    pub(super) fn q_row(&self, i: usize, out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // Safety: `q_row_avx2` only requires AVX2 and FMA, detected just above.
            unsafe { self.q_row_avx2(i, out) };
            return;
        }
        self.q_row_portable(i, out);
    }

    /// [`Self::q_row`] compiled for AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn q_row_avx2(&self, i: usize, out: &mut [f32]) {
        self.q_row_portable(i, out);
    }

    /// [`Self::q_row`] for whatever target features it is compiled with.
    #[inline(always)]
    pub(super) fn q_row_portable(&self, i: usize, out: &mut [f32]) {
        let n = self.n;
        out.fill(0.0);
        for k in 0..self.dim {
            let col = &self.xt[k * n..(k + 1) * n];
            let xik = col[i];
            for (o, &v) in out.iter_mut().zip(col) {
                *o += xik * v;
            }
        }
        if let SvmKernel::Rbf { gamma } = self.kernel {
            let g = gamma as f32;
            let ni = self.norms[i];
            for (o, &nj) in out.iter_mut().zip(&self.norms) {
                *o = fast_exp_neg(-g * (ni + nj - 2.0 * *o).max(0.0));
            }
        }
        let si = self.sign[i];
        for (o, &sj) in out.iter_mut().zip(&self.sign) {
            *o *= si * sj;
        }
    }
}

/// Least-recently-used cache of `Q` rows within [`CACHE_BYTES`].
pub(super) struct RowCache {
    n: usize,
    data: Vec<f32>,
    slot_of_row: Vec<usize>,
    row_of_slot: Vec<usize>,
    last_use: Vec<u64>,
    clock: u64,
    /// Rows computed so far (misses), for diagnostics.
    pub(super) computed: usize,
}

const NO_SLOT: usize = usize::MAX;

impl RowCache {
    /// An empty cache for `n`-sample rows within [`CACHE_BYTES`].
    pub(super) fn new(n: usize) -> Self {
        Self::with_rows(n, CACHE_BYTES / (4 * n.max(1)))
    }

    /// An empty cache holding at most `rows` rows (at least 2, at most `n`).
    pub(super) fn with_rows(n: usize, rows: usize) -> Self {
        let capacity = rows.clamp(2, n.max(2));
        Self {
            n,
            data: vec![0.0; capacity * n],
            slot_of_row: vec![NO_SLOT; n],
            row_of_slot: vec![NO_SLOT; capacity],
            last_use: vec![0; capacity],
            clock: 0,
            computed: 0,
        }
    }

    /// Makes row `i` resident and returns its slot; the slot stays valid until two other
    /// rows have been fetched (the capacity is at least 2, and the LRU row is evicted).
    pub(super) fn fetch(&mut self, gram: &Gram, i: usize) -> usize {
        self.clock += 1;
        let slot = self.slot_of_row[i];
        if slot != NO_SLOT {
            self.last_use[slot] = self.clock;
            return slot;
        }
        let slot = (0..self.last_use.len())
            .min_by_key(|&s| self.last_use[s])
            .unwrap_or(0);
        let old = self.row_of_slot[slot];
        if old != NO_SLOT {
            self.slot_of_row[old] = NO_SLOT;
        }
        gram.q_row(i, &mut self.data[slot * self.n..(slot + 1) * self.n]);
        self.computed += 1;
        self.row_of_slot[slot] = i;
        self.slot_of_row[i] = slot;
        self.last_use[slot] = self.clock;
        slot
    }

    /// The row held in `slot`.
    pub(super) fn row(&self, slot: usize) -> &[f32] {
        &self.data[slot * self.n..(slot + 1) * self.n]
    }
}

/// Feature-major copy of `n` rows of `dim`.
pub(super) fn transpose(x: &[f32], n: usize, dim: usize) -> Vec<f32> {
    let mut xt = vec![0.0; n * dim];
    for (j, row) in x.chunks_exact(dim).enumerate() {
        for (k, &v) in row.iter().enumerate() {
            xt[k * n + j] = v;
        }
    }
    xt
}

/// Dot product with 8 independent partial sums (vectorisable).
#[inline]
pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (pa, pb) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += pa[l] * pb[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// `e^x` for `x <= 0` in f32, branch-free so that loops over it vectorise (Cephes `expf`
/// polynomial, about 2 ulp; arguments below -87 give 2^-126 instead of a subnormal).
/// Hand-written because `f32::exp` is a libm call per element; [`f64::exp`] is the
/// reference it is tested against.
#[inline(always)]
pub(super) fn fast_exp_neg(x: f32) -> f32 {
    use exp_neg::*;
    let x = x.clamp(MIN_ARG, 0.0);
    let t = x * LOG2E + ROUND;
    let k = t - ROUND;
    let r = x - k * LN2_HI - k * LN2_LO;
    let mut p = POLY[0];
    for c in &POLY[1..] {
        p = p * r + c;
    }
    let e = p * r * r + r + 1.0;
    let ki = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    e * f32::from_bits((ki.wrapping_add(127) << 23) as u32)
}

/// The constants of [`fast_exp_neg`], shared with its SIMD copies.
pub(super) mod exp_neg {
    /// Arguments are clamped to `[MIN_ARG, 0]`.
    pub const MIN_ARG: f32 = -87.0;
    /// `log2(e)`.
    pub const LOG2E: f32 = std::f32::consts::LOG2_E;
    /// `ln 2` split in two for an exact `x - k ln 2`: the high part.
    pub const LN2_HI: f32 = 0.693_359_4;
    /// The low part of `ln 2`.
    pub const LN2_LO: f32 = -2.121_944_4e-4;
    /// 1.5 * 2^23: adding it rounds to an integer (left in the low mantissa bits).
    pub const ROUND: f32 = 12_582_912.0;
    /// Cephes `expf` polynomial coefficients, highest degree first.
    pub const POLY: [f32; 6] = [
        1.987_569_1e-4,
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_matches_f64_exp() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0 * f64::from(i) / 200_000.0;
            let want = x.exp();
            let got = f64::from(fast_exp_neg(x as f32));
            // f32 argument rounding contributes |x| * 2^-24 relative error.
            let allowed = 4.0 * f64::from(f32::EPSILON) * (1.0 + x.abs());
            let rel = ((got - want) / want).abs();
            worst = worst.max(rel / allowed);
        }
        assert!(worst <= 1.0, "worst error {worst} of the allowed bound");
        assert_eq!(fast_exp_neg(0.0), 1.0);
        assert!(fast_exp_neg(-1000.0) > 0.0);
    }

    #[test]
    fn q_rows_match_direct_kernel() {
        let (n, dim) = (13, 5);
        let x: Vec<f32> = (0..n * dim)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.3)
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|i| if i % 3 == 0 { 1.0 } else { -1.0 })
            .collect();
        for kernel in [SvmKernel::Linear, SvmKernel::Rbf { gamma: 0.2 }] {
            let gram = Gram::new(&x, dim, &y, kernel);
            let mut cache = RowCache::new(n);
            for i in [3, 0, 12, 3] {
                let slot = cache.fetch(&gram, i);
                for j in 0..n {
                    let (a, b) = (&x[i * dim..(i + 1) * dim], &x[j * dim..(j + 1) * dim]);
                    let k = super::super::kernel_f64(kernel, a, b);
                    let want = y[i] * y[j] * k;
                    let got = f64::from(cache.row(slot)[j]);
                    assert!(
                        (got - want).abs() < 1e-5 * (1.0 + want.abs()),
                        "{kernel:?} {i} {j}"
                    );
                }
            }
            assert_eq!(cache.computed, 3);
            let (mut fast, mut portable) = (vec![0.0f32; n], vec![0.0f32; n]);
            gram.q_row(5, &mut fast);
            gram.q_row_portable(5, &mut portable);
            for (a, b) in fast.iter().zip(&portable) {
                assert!(
                    (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                    "{kernel:?}: {a} vs {b}"
                );
            }
        }
    }
}
