//! Auto labels: basic labels (paper eq. 1) and the confidence filter (eq. 2-3).
//!
//! Per pixel, the label is an `i8`: `+1` obstacle, `-1` ground, `0` no label (invalid
//! disparity, outside the near field, or dropped by the filter).

use super::ground::Plane;

/// Obstacle label (the positive class).
pub const POSITIVE: i8 = 1;
/// Ground label (the negative class).
pub const NEGATIVE: i8 = -1;
/// No label.
pub const NONE: i8 = 0;

/// Eq. 1 over the valid near-field pixels (`d_m >= min_disparity`): obstacle where
/// `d_m >= d_e + eps`, ground otherwise. Fills `labels` and, per labelled pixel, the
/// eq. 2 score `f = |d_m - (d_e + eps)|` into `scores` (0 where unlabelled).
pub fn basic_labels(
    disparity: &[f32],
    width: usize,
    plane: &Plane,
    min_disparity: f32,
    eps: f32,
    labels: &mut Vec<i8>,
    scores: &mut Vec<f32>,
) {
    labels.clear();
    scores.clear();
    labels.resize(disparity.len(), NONE);
    scores.resize(disparity.len(), 0.0);
    let rows = disparity.chunks_exact(width).zip(
        labels
            .chunks_exact_mut(width)
            .zip(scores.chunks_exact_mut(width)),
    );
    for (v, (d_row, (l_row, f_row))) in rows.enumerate() {
        let row_base = plane.b * v as f64 + plane.c;
        for (u, ((&d_m, l), f)) in d_row.iter().zip(l_row).zip(f_row).enumerate() {
            // Invalid (NaN) and far pixels stay unlabelled.
            if d_m.is_nan() || d_m < min_disparity {
                continue;
            }
            let threshold = (plane.a * u as f64 + row_base) as f32 + eps;
            *l = if d_m >= threshold { POSITIVE } else { NEGATIVE };
            *f = (d_m - threshold).abs();
        }
    }
}

/// Eq. 3 thresholds `T_k = mean{f_k}` for the obstacle and ground classes, as
/// `(T_obstacle, T_ground)`; a class with no pixels has threshold 0.
pub fn class_thresholds(labels: &[i8], scores: &[f32]) -> (f32, f32) {
    let (mut sum_pos, mut n_pos, mut sum_neg, mut n_neg) = (0f64, 0u64, 0f64, 0u64);
    for (&l, &f) in labels.iter().zip(scores) {
        match l {
            POSITIVE => {
                sum_pos += f as f64;
                n_pos += 1;
            }
            NEGATIVE => {
                sum_neg += f as f64;
                n_neg += 1;
            }
            _ => {}
        }
    }
    let mean = |s: f64, n: u64| if n == 0 { 0.0 } else { (s / n as f64) as f32 };
    (mean(sum_pos, n_pos), mean(sum_neg, n_neg))
}

/// The confidence filter: drops (sets to [`NONE`]) every labelled pixel whose score is
/// below its class's eq. 3 threshold. Returns the thresholds used.
pub fn confidence_filter(labels: &mut [i8], scores: &[f32]) -> (f32, f32) {
    let (t_pos, t_neg) = class_thresholds(labels, scores);
    for (l, &f) in labels.iter_mut().zip(scores) {
        let threshold = match *l {
            POSITIVE => t_pos,
            NEGATIVE => t_neg,
            _ => continue,
        };
        if f < threshold {
            *l = NONE;
        }
    }
    (t_pos, t_neg)
}

/// `(ground, obstacle)` pixel counts.
pub fn count(labels: &[i8]) -> (u32, u32) {
    labels.iter().fold((0, 0), |(g, o), &l| match l {
        NEGATIVE => (g + 1, o),
        POSITIVE => (g, o + 1),
        _ => (g, o),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAN: f32 = f32::NAN;

    /// A flat plane at disparity 10 everywhere.
    const FLAT: Plane = Plane {
        a: 0.0,
        b: 0.0,
        c: 10.0,
    };

    #[test]
    fn eq1_labels_by_threshold_and_skips_invalid_and_far() {
        // eps = 1: obstacle iff d_m >= 11; min disparity 5 cuts the far field.
        let d = [10.0, 11.0, 12.5, 9.0, NAN, 4.0, 10.99];
        let (mut l, mut f) = (Vec::new(), Vec::new());
        basic_labels(&d, 7, &FLAT, 5.0, 1.0, &mut l, &mut f);
        assert_eq!(l, [-1, 1, 1, -1, 0, 0, -1]);
        let want = [1.0, 0.0, 1.5, 2.0, 0.0, 0.0, 0.01];
        for (got, want) in f.iter().zip(want) {
            assert!((got - want).abs() < 1e-5, "{f:?}");
        }
    }

    #[test]
    fn eq1_uses_the_plane_per_pixel() {
        // d_e = 2 * v on a 1-wide image: rows 0..4 expect 0, 2, 4, 6.
        let plane = Plane {
            a: 0.0,
            b: 2.0,
            c: 0.0,
        };
        let d = [1.0, 1.0, 4.5, 9.0];
        let (mut l, mut f) = (Vec::new(), Vec::new());
        basic_labels(&d, 1, &plane, 0.5, 0.5, &mut l, &mut f);
        assert_eq!(l, [1, -1, 1, 1]);
        assert_eq!(f, [0.5, 1.5, 0.0, 2.5]);
    }

    #[test]
    fn eq2_3_filter_matches_hand_computation() {
        // Obstacle scores 1, 2, 3, 6 -> T = 3: keep 3 and 6.
        // Ground scores 0.5, 0.5, 2 -> T = 1: keep 2.
        let mut l = vec![1, 1, 1, 1, -1, -1, -1, 0];
        let f = [1.0, 2.0, 3.0, 6.0, 0.5, 0.5, 2.0, 9.0];
        let (t_pos, t_neg) = confidence_filter(&mut l, &f);
        assert_eq!((t_pos, t_neg), (3.0, 1.0));
        assert_eq!(l, [0, 0, 1, 1, 0, 0, -1, 0]);
        assert_eq!(count(&l), (1, 2));
    }

    #[test]
    fn filter_on_one_class_or_nothing_is_safe() {
        let mut l = vec![-1, -1, 0];
        confidence_filter(&mut l, &[1.0, 3.0, 0.0]);
        assert_eq!(l, [0, -1, 0]);
        let mut empty: Vec<i8> = vec![];
        assert_eq!(confidence_filter(&mut empty, &[]), (0.0, 0.0));
    }
}
