//! libsvm's SMO solver for the C-SVC dual (Fan, Chen, Lin 2005, "Working set selection
//! using second order information"), without shrinking:
//!
//! `min 1/2 a^T Q a - e^T a`  subject to  `y^T a = 0`, `0 <= a_i <= C`,
//!
//! with `Q_ij = y_i y_j K(x_i, x_j)`. The working set `(i, j)` is chosen by WSS3: `i` the
//! maximal violator, `j` the candidate of the largest second-order decrease. The two-variable
//! update, its clipping, the stopping rule `m(a) - M(a) < eps` and the bias rule follow
//! libsvm's `Solver` line by line (`Q` rows in f32 like libsvm's `Qfloat`, gradient in f64).

use super::kernel::{Gram, RowCache};

/// libsvm's `TAU`: curvature used when `Q_ii + Q_jj - 2 Q_ij` is not positive.
const TAU: f64 = 1e-12;

/// Result of a dual solve.
pub(super) struct DualSolution {
    /// Dual variables.
    pub alpha: Vec<f64>,
    /// Gradient `Q a - e` at `alpha`.
    pub grad: Vec<f64>,
    /// Iterations (SMO pair updates; the exact linear solver counts its solves).
    pub iterations: usize,
}

/// Work limit of one solve, in gradient entries updated (iterations x samples). An
/// iteration costs about 5.5 ns per sample here, so a solve stops after about 3 s of one
/// core whatever C and the tolerance ask: libsvm's cap, `max(10^7, 100 n)` iterations, let
/// `C = 1e12` with a tolerance of `1e-300` train for 43 s on a 640x480 frame. Ordinary
/// frames stop long before it (the 768-row fixture: a few thousand iterations for RBF; SMO
/// on its linear dual, the worst case measured, 329 000 of the 651 000 allowed).
pub(super) const MAX_WORK: usize = 500_000_000;

/// The iteration cap of a solve over `n` samples: [`MAX_WORK`] / `n`.
pub(super) fn max_iterations(n: usize) -> usize {
    MAX_WORK / n.max(1)
}

/// Runs SMO from `a = 0` until the maximal KKT violation is below `eps`, or the work limit
/// [`max_iterations`] is reached (then, as libsvm at its cap, the current point is kept).
pub(super) fn solve(gram: &Gram, y: &[f64], c: f64, eps: f64) -> DualSolution {
    let max_iter = max_iterations(gram.len());
    solve_cached(gram, &mut RowCache::new(gram.len()), y, c, eps, max_iter)
}

/// [`solve`] with a given row cache and iteration cap.
pub(super) fn solve_cached(
    gram: &Gram,
    cache: &mut RowCache,
    y: &[f64],
    c: f64,
    eps: f64,
    max_iter: usize,
) -> DualSolution {
    let n = gram.len();
    let qd = gram.diagonal();
    let mut alpha = vec![0.0f64; n];
    let mut grad = vec![-1.0f64; n];
    let mut iterations = 0;
    while iterations < max_iter {
        let Some((i, j)) = select_working_set(cache, gram, &qd, y, &alpha, &grad, c, eps) else {
            break;
        };
        iterations += 1;
        let si = cache.fetch(gram, i);
        let sj = cache.fetch(gram, j);
        let (qi, qj) = (cache.row(si), cache.row(sj));
        let (old_i, old_j) = (alpha[i], alpha[j]);
        let (ai, aj) = pair_update(
            y[i] != y[j],
            qd[i],
            qd[j],
            f64::from(qi[j]),
            grad[i],
            grad[j],
            old_i,
            old_j,
            c,
        );
        alpha[i] = ai;
        alpha[j] = aj;
        let (di, dj) = (ai - old_i, aj - old_j);
        for ((g, &a), &b) in grad.iter_mut().zip(qi).zip(qj) {
            *g += f64::from(a) * di + f64::from(b) * dj;
        }
    }
    DualSolution {
        alpha,
        grad,
        iterations,
    }
}

/// WSS3. Returns `None` when the violation `m(a) - M(a)` is below `eps`.
#[allow(clippy::too_many_arguments)]
fn select_working_set(
    cache: &mut RowCache,
    gram: &Gram,
    qd: &[f64],
    y: &[f64],
    alpha: &[f64],
    grad: &[f64],
    c: f64,
    eps: f64,
) -> Option<(usize, usize)> {
    let mut gmax = f64::NEG_INFINITY;
    let mut i = None;
    for t in 0..y.len() {
        if y[t] > 0.0 {
            if alpha[t] < c && -grad[t] >= gmax {
                gmax = -grad[t];
                i = Some(t);
            }
        } else if alpha[t] > 0.0 && grad[t] >= gmax {
            gmax = grad[t];
            i = Some(t);
        }
    }
    let i = i?;
    let slot = cache.fetch(gram, i);
    let qi = cache.row(slot);
    let mut gmax2 = f64::NEG_INFINITY;
    let mut best = f64::INFINITY;
    let mut j = None;
    for t in 0..y.len() {
        let (grad_diff, quad) = if y[t] > 0.0 {
            if alpha[t] <= 0.0 {
                continue;
            }
            gmax2 = gmax2.max(grad[t]);
            (
                gmax + grad[t],
                qd[i] + qd[t] - 2.0 * y[i] * f64::from(qi[t]),
            )
        } else {
            if alpha[t] >= c {
                continue;
            }
            gmax2 = gmax2.max(-grad[t]);
            (
                gmax - grad[t],
                qd[i] + qd[t] + 2.0 * y[i] * f64::from(qi[t]),
            )
        };
        if grad_diff > 0.0 {
            let obj = -(grad_diff * grad_diff) / if quad > 0.0 { quad } else { TAU };
            if obj <= best {
                best = obj;
                j = Some(t);
            }
        }
    }
    if gmax + gmax2 < eps {
        None
    } else {
        j.map(|j| (i, j))
    }
}

/// libsvm's analytic update of the pair `(i, j)` with equal bounds `[0, c]`.
#[allow(clippy::too_many_arguments)]
fn pair_update(
    opposite: bool,
    qd_i: f64,
    qd_j: f64,
    q_ij: f64,
    g_i: f64,
    g_j: f64,
    mut ai: f64,
    mut aj: f64,
    c: f64,
) -> (f64, f64) {
    if opposite {
        let quad = qd_i + qd_j + 2.0 * q_ij;
        let delta = (-g_i - g_j) / if quad > 0.0 { quad } else { TAU };
        let diff = ai - aj;
        ai += delta;
        aj += delta;
        if diff > 0.0 {
            if aj < 0.0 {
                aj = 0.0;
                ai = diff;
            }
        } else if ai < 0.0 {
            ai = 0.0;
            aj = -diff;
        }
        if diff > 0.0 {
            if ai > c {
                ai = c;
                aj = c - diff;
            }
        } else if aj > c {
            aj = c;
            ai = c + diff;
        }
    } else {
        let quad = qd_i + qd_j - 2.0 * q_ij;
        let delta = (g_i - g_j) / if quad > 0.0 { quad } else { TAU };
        let sum = ai + aj;
        ai -= delta;
        aj += delta;
        if sum > c {
            if ai > c {
                ai = c;
                aj = sum - c;
            }
        } else if aj < 0.0 {
            aj = 0.0;
            ai = sum;
        }
        if sum > c {
            if aj > c {
                aj = c;
                ai = sum - c;
            }
        } else if ai < 0.0 {
            ai = 0.0;
            aj = sum;
        }
    }
    (ai, aj)
}

/// `m(a) - M(a)`: libsvm's maximal KKT violation (0 or less at an exact optimum).
pub(super) fn max_violation(alpha: &[f64], grad: &[f64], y: &[f64], c: f64) -> f64 {
    let (mut up, mut low) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for ((&a, &g), &yi) in alpha.iter().zip(grad).zip(y) {
        let yg = -yi * g;
        // I_up: a can move so that y_i a_i grows; I_low: so that it shrinks.
        if (yi > 0.0 && a < c) || (yi < 0.0 && a > 0.0) {
            up = up.max(yg);
        }
        if (yi > 0.0 && a > 0.0) || (yi < 0.0 && a < c) {
            low = low.max(-yg);
        }
    }
    up + low
}

/// libsvm's `calculate_rho`: the mean of `y_i G_i` over free variables, or the midpoint of
/// the feasible interval when none is free. The decision function's bias is `-rho`.
pub(super) fn rho(alpha: &[f64], grad: &[f64], y: &[f64], c: f64) -> f64 {
    let (mut ub, mut lb) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut free, mut sum) = (0usize, 0.0f64);
    for ((&a, &g), &yi) in alpha.iter().zip(grad).zip(y) {
        let yg = yi * g;
        if a >= c {
            if yi < 0.0 {
                ub = ub.min(yg)
            } else {
                lb = lb.max(yg)
            }
        } else if a <= 0.0 {
            if yi > 0.0 {
                ub = ub.min(yg)
            } else {
                lb = lb.max(yg)
            }
        } else {
            free += 1;
            sum += yg;
        }
    }
    if free > 0 {
        sum / free as f64
    } else {
        (ub + lb) / 2.0
    }
}

/// Dual objective `1/2 a^T Q a - e^T a` from the gradient: `sum a_i (G_i - 1) / 2`.
pub(super) fn objective(alpha: &[f64], grad: &[f64]) -> f64 {
    alpha
        .iter()
        .zip(grad)
        .map(|(a, g)| a * (g - 1.0))
        .sum::<f64>()
        / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::svm::SvmKernel;

    #[test]
    fn a_small_row_cache_gives_the_same_solution() {
        let (n, dim) = (90, 4);
        let x: Vec<f32> = (0..n * dim)
            .map(|i| (((i * 7919) % 97) as f32 / 97.0 - 0.5) * 3.0)
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|i| if (i * 31) % 5 < 2 { 1.0 } else { -1.0 })
            .collect();
        let gram = Gram::new(&x, dim, &y, SvmKernel::Rbf { gamma: 0.3 });
        let full = solve(&gram, &y, 1.0, 1e-3);
        let mut small = RowCache::with_rows(n, 3);
        let evicting = solve_cached(&gram, &mut small, &y, 1.0, 1e-3, max_iterations(n));
        assert!(small.computed > n, "the small cache must have evicted rows");
        assert_eq!(full.alpha, evicting.alpha);
        assert_eq!(full.iterations, evicting.iterations);
        assert!(max_violation(&full.alpha, &full.grad, &y, 1.0) < 1e-3);
    }

    #[test]
    fn a_pathological_c_and_tolerance_stop_at_the_work_limit() {
        let (n, dim) = (60, 3);
        // Overlapping classes: no finite C separates them, so C = 1e12 with a tolerance of
        // 1e-300 never meets the stopping rule.
        let x: Vec<f32> = (0..n * dim)
            .map(|i| ((i * 7919) % 101) as f32 / 101.0)
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let gram = Gram::new(&x, dim, &y, SvmKernel::Rbf { gamma: 0.5 });
        let capped = solve_cached(&gram, &mut RowCache::new(n), &y, 1e12, 1e-300, 2_000);
        assert_eq!(capped.iterations, 2_000);
        assert!(capped.alpha.iter().all(|a| a.is_finite()));
    }

    #[test]
    fn the_work_limit_bounds_every_training_size() {
        // libsvm's cap, 10^7 iterations, is 2 * 10^10 gradient updates at n = 2000.
        for n in [
            1,
            10,
            768,
            2_000,
            farsight_proto::MAX_TRAINING_PATCHES_LIMIT as usize,
        ] {
            assert!(max_iterations(n) * n <= MAX_WORK, "{n}");
            assert!(
                max_iterations(n) >= 20 * n,
                "{n}: too few to converge on real frames"
            );
        }
    }
}
