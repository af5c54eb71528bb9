//! Top-down feature weights (paper eq. 4-5, DESIGN.md step 8).
//!
//! 1. [`scale_positive`] maps every feature column, over all patches of the frame, to
//!    `[1, 2]`, so that the class-mean ratios of eq. 4 are defined and bounded (at most 2).
//! 2. [`saliency_weights`] computes, per feature, the class means `mu+` (obstacle, label
//!    `+1`) and `mu-` (ground, label `-1`) over the training rows, the ratio
//!    `wbar = max(mu+, mu-) / min(mu+, mu-)` (eq. 4) and the weights
//!    `w = wbar / mean(wbar)` (eq. 5), which average 1.
//!
//! Every patch's scaled features are then multiplied by `w` (by the caller).
//!
//! ```
//! use farsight_core::pipeline::saliency::{saliency_weights, scale_positive};
//!
//! // Two features; the first separates the classes, the second does not.
//! let mut rows = vec![0.0, 5.0, 0.1, 9.0, 1.0, 5.0, 0.9, 9.0];
//! scale_positive(&mut rows, 2);
//! let w = saliency_weights(&rows, &[-1.0, -1.0, 1.0, 1.0], 2);
//! assert!(w[0] > w[1]);
//! assert!((w[0] + w[1] - 2.0).abs() < 1e-6);
//! ```

/// Rescales every feature column of `features` (rows of `dim` values) in place to
/// `[1, 2]`: `v -> 1 + (v - min) / (max - min)`, with the column's minimum and maximum
/// over all rows (in practice all patches of the frame, so training and classified
/// patches share one scale). A constant column becomes all 1. Non-finite values (NaN,
/// infinities) are left out of the minimum and maximum and become 1. Returns the
/// scaling, to apply to other rows later ([`Scaling::apply`]).
///
/// # Panics
///
/// If `dim == 0` or `features.len()` is not a multiple of `dim`.
pub fn scale_positive(features: &mut [f32], dim: usize) -> Scaling {
    let scaling = Scaling::fit(features, dim);
    scaling.apply_in_place(features);
    scaling
}

/// Rows [`Scaling::apply`] maps in one loop.
const TILE_ROWS: usize = 8;

/// A per-column affine map to `[1, 2]`, fitted on one frame's rows: how a model trained
/// on that frame saw its features, so that rows of another frame can be seen the same
/// way. Values outside the fitted range are clamped into it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scaling {
    /// Per column, the fitted minimum.
    lo: Vec<f32>,
    /// Per column `1 / (max - min)`, or 0 for a column that maps to 1 (empty range).
    inv_range: Vec<f32>,
}

impl Scaling {
    /// The scaling of [`scale_positive`] for `features` (rows of `dim` values).
    ///
    /// # Panics
    ///
    /// If `dim == 0` or `features.len()` is not a multiple of `dim`.
    pub fn fit(features: &[f32], dim: usize) -> Self {
        assert!(
            dim > 0 && features.len().is_multiple_of(dim),
            "features must be whole rows of dim values"
        );
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        for row in features.chunks_exact(dim) {
            for ((v, lo), hi) in row.iter().zip(&mut min).zip(&mut max) {
                if v.is_finite() {
                    *lo = lo.min(*v);
                    *hi = hi.max(*v);
                }
            }
        }
        let (lo, inv_range) = min
            .iter()
            .zip(&max)
            .map(|(&lo, &hi)| {
                let range = hi - lo;
                if range > 0.0 && range.is_finite() {
                    (lo, 1.0 / range)
                } else {
                    (0.0, 0.0)
                }
            })
            .unzip();
        Scaling { lo, inv_range }
    }

    /// Values per row.
    pub fn dim(&self) -> usize {
        self.lo.len()
    }

    /// Scales `rows` (whole rows of [`Scaling::dim`] values) in place.
    pub fn apply_in_place(&self, rows: &mut [f32]) {
        for row in rows.chunks_exact_mut(self.dim()) {
            for ((v, &lo), &inv) in row.iter_mut().zip(&self.lo).zip(&self.inv_range) {
                *v = map(*v, lo, inv);
            }
        }
    }

    /// Writes `rows` scaled and then multiplied by `weights` (one per column) to `out`,
    /// which is refilled.
    pub fn apply(&self, rows: &[f32], weights: &[f32], out: &mut Vec<f32>) {
        assert_eq!(weights.len(), self.dim(), "one weight per column");
        // Every value is written below: no need to clear first (the zero fill was a
        // third of this pass's time).
        out.resize(rows.len() - rows.len() % self.dim(), 0.0);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // Safety: `apply_avx2` only requires AVX2, detected just above.
            unsafe { self.apply_avx2(rows, weights, out) };
            return;
        }
        self.apply_rows(rows, weights, out);
    }

    /// [`Self::apply_rows`] compiled for AVX2: twice the lanes of the baseline build on
    /// this pass, which model memory runs once per past model on every patch.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn apply_avx2(&self, rows: &[f32], weights: &[f32], out: &mut [f32]) {
        self.apply_rows(rows, weights, out);
    }

    /// The body of [`Self::apply`] on whole rows (element-wise, so the same values for
    /// any target features). It runs over [`TILE_ROWS`] rows at a time against the
    /// column parameters repeated as often: one long loop that vectorises whole, where a
    /// loop over one row's 38 columns left a scalar tail (6 of 38) that took as long as
    /// its vector part.
    #[inline(always)]
    fn apply_rows(&self, rows: &[f32], weights: &[f32], out: &mut [f32]) {
        let tiled = |column: &[f32]| column.repeat(TILE_ROWS);
        let (lo, inv, w) = (tiled(&self.lo), tiled(&self.inv_range), tiled(weights));
        let block = TILE_ROWS * self.dim();
        // The last block is shorter (whole rows): the zip stops with it.
        for (row, scaled) in rows.chunks(block).zip(out.chunks_mut(block)) {
            for ((((s, &v), &lo), &inv), &w) in
                scaled.iter_mut().zip(row).zip(&lo).zip(&inv).zip(&w)
            {
                *s = map(v, lo, inv) * w;
            }
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        (self.lo.capacity() + self.inv_range.capacity()) * std::mem::size_of::<f32>()
    }
}

/// `1 + clamp((v - lo) inv, 0, 1)`, and 1 for a non-finite `v`: branch-free, so the loops
/// above vectorise.
#[inline(always)]
fn map(v: f32, lo: f32, inv: f32) -> f32 {
    let t = ((v - lo) * inv).clamp(0.0, 1.0);
    if v.is_finite() { 1.0 + t } else { 1.0 }
}

/// Multiplies every row of `rows` (rows of `weights.len()` values) by the weights.
pub fn weigh_in_place(rows: &mut [f32], weights: &[f32]) {
    for row in rows.chunks_exact_mut(weights.len()) {
        for (x, w) in row.iter_mut().zip(weights) {
            *x *= w;
        }
    }
}

/// Eq. 4-5 weights from the (already positive) training rows and their labels
/// (`+1` obstacle, `-1` ground); the weights average 1.
///
/// Rows are `dim` values each, one label per row; a label `> 0` counts as obstacle,
/// `< 0` as ground, anything else (0, NaN) is ignored. Class means are accumulated in
/// `f64`. Degenerate cases give weight 1 instead of NaN: every weight when either class
/// has no rows (no contrast to measure), and a single feature whose class means are not
/// both positive and finite (its ratio is undefined; it cannot happen after
/// [`scale_positive`]).
///
/// # Panics
///
/// If `dim == 0` or `train.len() != labels.len() * dim`.
pub fn saliency_weights(train: &[f32], labels: &[f64], dim: usize) -> Vec<f32> {
    assert!(
        dim > 0 && train.len() == labels.len() * dim,
        "need one label per row of dim values"
    );
    let mut sum_pos = vec![0.0f64; dim];
    let mut sum_neg = vec![0.0f64; dim];
    let (mut n_pos, mut n_neg) = (0usize, 0usize);
    for (row, &label) in train.chunks_exact(dim).zip(labels) {
        let (sum, n) = if label > 0.0 {
            (&mut sum_pos, &mut n_pos)
        } else if label < 0.0 {
            (&mut sum_neg, &mut n_neg)
        } else {
            continue;
        };
        *n += 1;
        for (s, &v) in sum.iter_mut().zip(row) {
            *s += f64::from(v);
        }
    }
    if n_pos == 0 || n_neg == 0 {
        return vec![1.0; dim];
    }
    let ratios: Vec<f64> = sum_pos
        .iter()
        .zip(&sum_neg)
        .map(|(&sp, &sn)| {
            let (mu_pos, mu_neg) = (sp / n_pos as f64, sn / n_neg as f64);
            let ratio = mu_pos.max(mu_neg) / mu_pos.min(mu_neg);
            if mu_pos.min(mu_neg) > 0.0 && ratio.is_finite() {
                ratio
            } else {
                1.0
            }
        })
        .collect();
    // Every ratio is >= 1, so the mean is >= 1.
    let mean = ratios.iter().sum::<f64>() / dim as f64;
    ratios.iter().map(|r| (r / mean) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(got: &[f32], want: &[f32]) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "got {got:?}, want {want:?}");
        }
    }

    #[test]
    fn scale_positive_maps_columns_to_one_two() {
        // Columns: a ramp, a constant, negative values, a NaN and an infinity.
        let mut f = vec![
            0.0,
            7.0,
            -4.0,
            f32::NAN, //
            5.0,
            7.0,
            -2.0,
            3.0, //
            10.0,
            7.0,
            -3.0,
            f32::INFINITY,
        ];
        scale_positive(&mut f, 4);
        assert_close(
            &f,
            &[1.0, 1.0, 1.0, 1.0, 1.5, 1.0, 2.0, 1.0, 2.0, 1.0, 1.5, 1.0],
        );
    }

    #[test]
    fn weights_follow_eq_4_and_5_by_hand() {
        // Feature 0: mu+ = 3, mu- = 1 -> 3. Feature 1: mu+ = 1, mu- = 1 -> 1.
        // Feature 2: mu+ = 1, mu- = 2 -> 2. Mean 2 -> w = (1.5, 0.5, 1.0).
        let train = [2.0, 1.0, 1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 2.0];
        let w = saliency_weights(&train, &[1.0, 1.0, -1.0, -1.0], 3);
        assert_close(&w, &[1.5, 0.5, 1.0]);
    }

    #[test]
    fn the_separating_feature_gets_the_largest_weight_and_weights_average_one() {
        // 40 rows of 5 features: feature 3 tracks the label, the others are label-free.
        let dim = 5;
        let mut train = Vec::new();
        let mut labels = Vec::new();
        for i in 0..40 {
            let label = if i % 2 == 0 { 1.0 } else { -1.0 };
            for f in 0..dim {
                let noise = ((i * 31 + f * 17) % 13) as f32 / 13.0;
                train.push(if f == 3 {
                    5.0 * (label as f32 + 1.0) + noise
                } else {
                    noise * 3.0
                });
            }
            labels.push(label);
        }
        scale_positive(&mut train, dim);
        let w = saliency_weights(&train, &labels, dim);
        let best = w
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i);
        assert_eq!(best, Some(3), "{w:?}");
        assert!(
            (w.iter().sum::<f32>() / dim as f32 - 1.0).abs() < 1e-6,
            "{w:?}"
        );
    }

    #[test]
    fn a_missing_class_gives_unit_weights() {
        let train = [1.0, 2.0, 1.5, 1.2];
        for labels in [[1.0, 1.0], [-1.0, -1.0], [0.0, f64::NAN]] {
            assert_eq!(
                saliency_weights(&train, &labels, 2),
                [1.0, 1.0],
                "{labels:?}"
            );
        }
        assert!(saliency_weights(&[], &[], 3).iter().all(|&w| w == 1.0));
    }

    #[test]
    fn a_non_positive_class_mean_gets_weight_one_not_nan() {
        let w = saliency_weights(&[0.0, 2.0, 1.0, 1.0], &[1.0, -1.0], 2);
        assert_close(&w, &[2.0 / 3.0, 4.0 / 3.0]);
    }

    #[test]
    fn a_stored_scaling_maps_other_rows_as_it_mapped_its_own() {
        let rows = vec![0.0, 5.0, 7.0, 10.0, 5.0, 7.0, f32::NAN, 0.0, 7.0];
        let mut scaled = rows.clone();
        let scaling = scale_positive(&mut scaled, 3);
        let mut out = Vec::new();
        scaling.apply(&rows, &[1.0; 3], &mut out);
        assert_eq!(out, scaled, "the same rows, weights 1: the same values");
        // Another frame: beyond the fitted range clamps to [1, 2]; weights multiply; the
        // constant column stays 1; non-finite values map to 1.
        let other = [-5.0, 2.5, 1.0, 20.0, 10.0, f32::INFINITY];
        scaling.apply(&other, &[2.0, 1.0, 3.0], &mut out);
        assert_eq!(out, [2.0, 1.5, 3.0, 4.0, 2.0, 3.0]);
    }

    /// Over more rows than one tile (and a partial last one), on the dispatched build,
    /// every value is the per-row map times its column's weight; a reused, longer output
    /// is refilled to the rows' length.
    #[test]
    fn applying_many_rows_maps_each_as_one() {
        let dim = 5;
        let fit: Vec<f32> = (0..20 * dim).map(|i| (i * 7 % 13) as f32).collect();
        let scaling = Scaling::fit(&fit, dim);
        let weights = [0.5, 1.0, 2.0, 1.5, 0.25];
        let rows: Vec<f32> = (0..(TILE_ROWS + 3) * dim)
            .map(|i| (i * 5 % 17) as f32 - 2.0)
            .collect();
        let mut out = vec![9.0; rows.len() + 2 * dim];
        scaling.apply(&rows, &weights, &mut out);
        assert_eq!(out.len(), rows.len());
        for (i, (&got, &v)) in out.iter().zip(&rows).enumerate() {
            let k = i % dim;
            let want = map(v, scaling.lo[k], scaling.inv_range[k]) * weights[k];
            assert_eq!(got, want, "value {i}");
        }
    }
}
