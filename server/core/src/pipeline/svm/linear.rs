//! Exact solver for the linear-kernel dual, exploiting that `Q = Z Z^T` has rank at most
//! `dim` (`Z = diag(y) X`).
//!
//! SMO needs a huge number of pair updates on this ill-conditioned dual (libsvm: 329 000 on
//! the 768-sample fixture); here the optimum is found in two stages, both working in the
//! `dim + 1` primal unknowns `(w, b)`:
//!
//! 1. Newton's method on the primal with the hinge smoothed into a Huber loss of width `h`
//!    (quadratic on `1 - h < y f < 1`), for `h = 1, 0.1, 0.01, 0.001`, each warm-started from
//!    the previous one. Its dual variables `C clamp((1 - y f) / h, 0, 1)` give a guess of
//!    which samples sit at 0, at C, or on the margin.
//! 2. A primal active-set method on the exact dual, started from those dual variables
//!    (feasible for the box; the equality `y^T a = 0` is restored by the first full step).
//!    With the free set `F` fixed, the step solves the KKT system
//!    `[Q_FF y_F; y_F^T 0] (d, b) = (-g_F, -y^T a)` (`|F| + 1` unknowns, `|F|` about
//!    `rank + 1` at most), shortened by a ratio test so that `a` stays in `[0, C]`; a
//!    blocking variable goes to its bound. When the system is singular (more free samples
//!    than the data's rank allows, or duplicated rows), the objective is linear along the
//!    null direction, which is followed downhill to a bound. After a full step the bound
//!    variable violating its margin condition most is freed; none left means optimal.
//!
//! The caller checks the result with libsvm's stopping rule and falls back to SMO if it fails
//! (or if a stage does not converge), so this is an accelerator, never a different answer.

use nalgebra::{DMatrix, DVector};

/// Huber widths of the continuation.
const WIDTHS: [f64; 4] = [1.0, 0.1, 0.01, 0.001];
/// Newton iterations per width.
const MAX_NEWTON: usize = 100;
/// Active-set iterations.
const MAX_ACTIVE_SET: usize = 400;
/// A bound variable is released when its margin condition is violated by more than this.
const RELEASE_TOLERANCE: f64 = 1e-10;

/// Where a dual variable sits.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Bound {
    Zero,
    Free,
    Upper,
}

/// Solves the linear-kernel dual exactly. Returns the dual variables and the number of
/// Newton plus active-set iterations, or `None` when a stage fails to converge.
pub(super) fn solve(x: &[f32], dim: usize, y: &[f64], c: f64) -> Option<(Vec<f64>, usize)> {
    let n = y.len();
    let xt = super::kernel::transpose(x, n, dim);
    let mut wb = vec![0.0f64; dim + 1];
    let mut z = vec![0.0f64; n];
    let mut iterations = 0;
    for h in WIDTHS {
        iterations += huber_newton(x, &xt, dim, y, c, h, &mut wb, &mut z)?;
    }
    let h = WIDTHS[WIDTHS.len() - 1];
    let mut alpha: Vec<f64> = z
        .iter()
        .map(|&zi| c * ((1.0 - zi) / h).clamp(0.0, 1.0))
        .collect();
    let mut state: Vec<Bound> = alpha.iter().map(|&a| bound_of(a, c)).collect();
    for round in 0..MAX_ACTIVE_SET {
        let free: Vec<usize> = (0..n).filter(|&i| state[i] == Bound::Free).collect();
        let m = free.len();
        if m == 0 || m > 4 * (dim + 1) {
            return None;
        }
        let w = weight_vector(x, dim, y, &alpha);
        let row = |i: usize| &x[i * dim..(i + 1) * dim];
        // KKT system of the subproblem in the free variables, from the current point:
        // [Q_FF y_F; y_F^T 0] (d, b) = (-g_F, -y^T a).
        let mut kkt = DMatrix::<f64>::zeros(m + 1, m + 1);
        let mut rhs = DVector::<f64>::zeros(m + 1);
        for (a, &i) in free.iter().enumerate() {
            for (b, &j) in free.iter().enumerate().take(a + 1) {
                let v = y[i] * y[j] * dot64(row(i), row(j));
                kkt[(a, b)] = v;
                kkt[(b, a)] = v;
            }
            kkt[(a, m)] = y[i];
            kkt[(m, a)] = y[i];
            rhs[a] = 1.0 - y[i] * dot_mixed(row(i), &w);
        }
        rhs[m] = -alpha.iter().zip(y).map(|(a, yi)| a * yi).sum::<f64>();
        let newton = kkt
            .clone()
            .lu()
            .solve(&rhs)
            .filter(|s| s.iter().all(|v| v.is_finite()) && s.rows(0, m).amax() <= 1e3 * c);
        let (d, bias) = match newton {
            Some(sol) => (sol.rows(0, m).into_owned(), Some(sol[m])),
            // Singular (more free samples than the rank allows): the objective is linear
            // along the null direction; follow it downhill to a bound.
            None => {
                let svd = kkt.svd(false, true);
                let v_t = svd.v_t?;
                let k = svd.singular_values.argmin().0;
                let mut d = v_t.row(k).columns(0, m).transpose();
                // Downhill: g_F . d <= 0, with g_F = -rhs_F.
                if d.dot(&rhs.rows(0, m)) < 0.0 {
                    d = -d;
                }
                (d, None)
            }
        };
        // Ratio test: the longest step in [0, 1] (unbounded for a null direction) keeping
        // the free variables in [0, C].
        let mut t = if bias.is_some() { 1.0 } else { f64::INFINITY };
        let mut blocking = None;
        for (a, &i) in free.iter().enumerate() {
            let limit = if d[a] < 0.0 {
                alpha[i] / -d[a]
            } else if d[a] > 0.0 {
                (c - alpha[i]) / d[a]
            } else {
                continue;
            };
            if limit < t {
                t = limit;
                blocking = Some(a);
            }
        }
        if !t.is_finite() {
            return None;
        }
        for (a, &i) in free.iter().enumerate() {
            alpha[i] = (alpha[i] + t * d[a]).clamp(0.0, c);
        }
        if let Some(a) = blocking {
            let i = free[a];
            alpha[i] = if d[a] < 0.0 { 0.0 } else { c };
            state[i] = bound_of(alpha[i], c);
            continue;
        }
        // Full Newton step: the subproblem's optimum, with bias b. Release the bound
        // variable that violates its sign condition most, or stop.
        let b = bias?;
        let w = weight_vector(x, dim, y, &alpha);
        let mut worst = (RELEASE_TOLERANCE, None);
        for i in (0..n).filter(|&i| state[i] != Bound::Free) {
            let r = y[i] * (dot_mixed(row(i), &w) + b) - 1.0;
            let violation = if state[i] == Bound::Zero { -r } else { r };
            if violation > worst.0 {
                worst = (violation, Some(i));
            }
        }
        match worst.1 {
            Some(i) => state[i] = Bound::Free,
            None => return Some((alpha, iterations + round + 1)),
        }
    }
    None
}

fn bound_of(a: f64, c: f64) -> Bound {
    if a <= 0.0 {
        Bound::Zero
    } else if a >= c {
        Bound::Upper
    } else {
        Bound::Free
    }
}

/// `w = sum_i y_i a_i x_i` in f64.
pub(super) fn weight_vector(x: &[f32], dim: usize, y: &[f64], alpha: &[f64]) -> Vec<f64> {
    let mut w = vec![0.0f64; dim];
    for ((row, &yi), &a) in x.chunks_exact(dim).zip(y).zip(alpha) {
        if a != 0.0 {
            for (wk, &v) in w.iter_mut().zip(row) {
                *wk += yi * a * f64::from(v);
            }
        }
    }
    w
}

/// One Huber width: Newton with Armijo backtracking on
/// `1/2 |w|^2 + C sum_i l_h(y_i (w . x_i + b))`. `wb` is `(w, b)`, `z` the margins
/// `y_i f(x_i)`, both updated in place. Returns the iteration count (the cap when not
/// converged), `None` on a numerical failure.
#[allow(clippy::too_many_arguments)]
fn huber_newton(
    x: &[f32],
    xt: &[f32],
    dim: usize,
    y: &[f64],
    c: f64,
    h: f64,
    wb: &mut [f64],
    z: &mut [f64],
) -> Option<usize> {
    let n = y.len();
    let m = dim + 1;
    let mut dz = vec![0.0f64; n];
    let s = c / h;
    // Hessian I (w block) + C/h sum over the quadratic zone of (x, 1)(x, 1)^T, lower
    // triangle of an m x m array, kept up to date by rank-one updates as samples enter and
    // leave the zone. b is not regularised: a small curvature keeps the system definite
    // while no sample is in the zone (the line search then shortens the step).
    let mut hess = vec![0.0f64; m * m];
    for k in 0..dim {
        hess[k * m + k] = 1.0;
    }
    hess[dim * m + dim] = 1e-9 * s * n as f64;
    let mut in_zone = vec![false; n];
    let mut xe = vec![1.0f64; m];
    for it in 0..MAX_NEWTON {
        margins(xt, dim, y, &wb[..dim], wb[dim], z);
        let quad: Vec<Piece> = z.iter().map(|&zi| piece(zi, h)).collect();
        // Gradient: w + C sum l'(z_i) y_i x_i, and C sum l'(z_i) y_i for b.
        let mut g = DVector::<f64>::zeros(m);
        g.as_mut_slice()[..dim].copy_from_slice(&wb[..dim]);
        for (i, row) in x.chunks_exact(dim).enumerate() {
            let v = c * huber_slope(z[i], h) * y[i];
            if v != 0.0 {
                for (gk, &xv) in g.as_mut_slice().iter_mut().zip(row) {
                    *gk += v * f64::from(xv);
                }
                g[dim] += v;
            }
            let zone = quad[i] == Piece::Quadratic;
            if zone != in_zone[i] {
                in_zone[i] = zone;
                for (e, &xv) in xe.iter_mut().zip(row) {
                    *e = f64::from(xv);
                }
                let sign = if zone { s } else { -s };
                for a in 0..m {
                    let xa = sign * xe[a];
                    for (hb, &xb) in hess[a * m..a * m + a + 1].iter_mut().zip(&xe) {
                        *hb += xa * xb;
                    }
                }
            }
        }
        let full = DMatrix::from_fn(m, m, |a, b| hess[a.max(b) * m + a.min(b)]);
        let step = full.cholesky()?.solve(&-&g);
        let slope = g.dot(&step);
        if !slope.is_finite() {
            return None;
        }
        if slope > -1e-13 * (1.0 + primal(wb, z, c, h).abs()) {
            return Some(it);
        }
        // Margin change along the step: dz_i = y_i (x_i . dw + db).
        margins(xt, dim, y, &step.as_slice()[..dim], step[dim], &mut dz);
        let p0 = primal(wb, z, c, h);
        let mut t = 1.0f64;
        let mut trial: Vec<f64> = wb.iter().zip(step.iter()).map(|(a, d)| a + t * d).collect();
        let mut zt: Vec<f64> = z.iter().zip(&dz).map(|(a, d)| a + t * d).collect();
        while primal(&trial, &zt, c, h) > p0 + 1e-4 * t * slope {
            t *= 0.5;
            if t < 1e-20 {
                return Some(it);
            }
            for ((o, a), d) in trial.iter_mut().zip(wb.iter()).zip(step.iter()) {
                *o = a + t * d;
            }
            for ((o, a), d) in zt.iter_mut().zip(z.iter()).zip(&dz) {
                *o = a + t * d;
            }
        }
        wb.copy_from_slice(&trial);
        z.copy_from_slice(&zt);
        // A full step that stays in the same piece of the piecewise-quadratic objective
        // lands on that piece's exact minimiser: the optimum.
        if t == 1.0 && z.iter().zip(&quad).all(|(&zi, &p)| piece(zi, h) == p) {
            return Some(it + 1);
        }
    }
    // Not converged: the point is still a warm start; the active-set stage is exact.
    Some(MAX_NEWTON)
}

/// `out_i = y_i (x_i . w + b)` in f64, over the feature-major samples `xt`.
fn margins(xt: &[f32], dim: usize, y: &[f64], w: &[f64], b: f64, out: &mut [f64]) {
    let n = y.len();
    out.fill(b);
    for (k, &wk) in w.iter().enumerate().take(dim) {
        for (o, &v) in out.iter_mut().zip(&xt[k * n..(k + 1) * n]) {
            *o += wk * f64::from(v);
        }
    }
    for (o, &yi) in out.iter_mut().zip(y) {
        *o *= yi;
    }
}

/// The three pieces of the Huber-smoothed hinge.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Piece {
    /// `z >= 1`: no loss.
    Zero,
    /// `1 - h < z < 1`: quadratic.
    Quadratic,
    /// `z <= 1 - h`: linear.
    Linear,
}

fn piece(z: f64, h: f64) -> Piece {
    if z >= 1.0 {
        Piece::Zero
    } else if z > 1.0 - h {
        Piece::Quadratic
    } else {
        Piece::Linear
    }
}

/// Derivative of the Huber-smoothed hinge at margin `z`.
fn huber_slope(z: f64, h: f64) -> f64 {
    if z >= 1.0 {
        0.0
    } else if z > 1.0 - h {
        -(1.0 - z) / h
    } else {
        -1.0
    }
}

/// Smoothed primal objective from `(w, b)` and the margins.
fn primal(wb: &[f64], z: &[f64], c: f64, h: f64) -> f64 {
    let w = &wb[..wb.len() - 1];
    let loss: f64 = z
        .iter()
        .map(|&zi| {
            if zi >= 1.0 {
                0.0
            } else if zi > 1.0 - h {
                (1.0 - zi) * (1.0 - zi) / (2.0 * h)
            } else {
                1.0 - zi - h / 2.0
            }
        })
        .sum();
    0.5 * w.iter().map(|a| a * a).sum::<f64>() + c * loss
}

/// `a . b` in f64.
fn dot64(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&p, &q)| f64::from(p) * f64::from(q))
        .sum()
}

/// `a . w` in f64.
pub(super) fn dot_mixed(a: &[f32], w: &[f64]) -> f64 {
    a.iter().zip(w).map(|(&p, &q)| f64::from(p) * q).sum()
}
