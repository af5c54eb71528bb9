//! Scoring a traversability mask against hand labels: the paper's eq. 7-8.
//!
//! Positive means obstacle (label code 1), negative ground (code 0), as in the paper.
//! Only *labelled* pixels count: those whose hand label is ground or obstacle. Among them,
//! a pixel the mask leaves unknown is in no confusion cell; it lowers the
//! [`RegionScore::coverage`] instead (the fraction of labelled pixels given a class).
//!
//! Every frame is scored twice: over all labelled pixels, and over the **far field** only —
//! pixels beyond the near-field range or without valid disparity, which stereo could not
//! label and which near-to-far learning exists for. A pixel is near when its disparity
//! `d >= focal_px * baseline_m / near_range_m` ([`near_disparity`]); NaN is never near.
//!
//! ```
//! use farsight_client::metrics::{Confusion, score_pixels};
//!
//! // truth:  obstacle, obstacle, ground, ground, unknown
//! // mask:   obstacle, ground,   ground, unknown, obstacle
//! let s = score_pixels(&[1, 1, 0, 0, 2], &[1, 0, 0, 2, 1], &[true, false, true, true, true]);
//! assert_eq!(s.all.confusion, Confusion { tp: 1, fn_: 1, tn: 1, fp: 0 });
//! assert_eq!((s.all.labelled, s.all.decided), (4, 3));
//! assert_eq!(s.all.confusion.g_mean(), Some(0.5f64.sqrt()));
//! assert_eq!(s.far.confusion, Confusion { tp: 1, fn_: 0, tn: 1, fp: 0 });
//! ```

use farsight_proto::{Camera, GROUND, OBSTACLE};
use serde::{Deserialize, Serialize};

/// Confusion counts with obstacle as the positive class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Obstacle pixels classified obstacle.
    pub tp: u64,
    /// Obstacle pixels classified ground.
    #[serde(rename = "fn")]
    pub fn_: u64,
    /// Ground pixels classified ground.
    pub tn: u64,
    /// Ground pixels classified obstacle.
    pub fp: u64,
}

impl Confusion {
    /// `TP / (TP + FN)` (eq. 7); `None` without obstacle pixels.
    pub fn sensitivity(&self) -> Option<f64> {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// `TN / (TN + FP)` (eq. 7); `None` without ground pixels.
    pub fn specificity(&self) -> Option<f64> {
        ratio(self.tn, self.tn + self.fp)
    }

    /// `sqrt(sensitivity * specificity)` (eq. 8); `None` unless both classes occur.
    pub fn g_mean(&self) -> Option<f64> {
        Some((self.sensitivity()? * self.specificity()?).sqrt())
    }

    /// `(TP + TN) / all`; `None` when empty.
    pub fn accuracy(&self) -> Option<f64> {
        ratio(self.tp + self.tn, self.total())
    }

    /// Pixels counted.
    pub fn total(&self) -> u64 {
        self.tp + self.fn_ + self.tn + self.fp
    }

    /// Adds another confusion's counts.
    pub fn add(&mut self, other: &Confusion) {
        self.tp += other.tp;
        self.fn_ += other.fn_;
        self.tn += other.tn;
        self.fp += other.fp;
    }
}

fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

/// The score of one region (all pixels, or the far field).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionScore {
    /// Confusion over labelled pixels the mask classified.
    pub confusion: Confusion,
    /// Pixels with a ground or obstacle hand label.
    pub labelled: u64,
    /// Labelled pixels the mask classified (not unknown).
    pub decided: u64,
}

impl RegionScore {
    /// `decided / labelled`; `None` without labelled pixels.
    pub fn coverage(&self) -> Option<f64> {
        ratio(self.decided, self.labelled)
    }

    /// Adds another region's counts.
    pub fn add(&mut self, other: &RegionScore) {
        self.confusion.add(&other.confusion);
        self.labelled += other.labelled;
        self.decided += other.decided;
    }
}

/// A frame's score over all labelled pixels and over the far field.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameScore {
    /// Every labelled pixel.
    pub all: RegionScore,
    /// Labelled far-field pixels.
    pub far: RegionScore,
}

impl FrameScore {
    /// Adds another score's counts.
    pub fn add(&mut self, other: &FrameScore) {
        self.all.add(&other.all);
        self.far.add(&other.far);
    }
}

/// Scores `predicted` label codes against `truth` codes; `far_field[i]` marks far pixels.
/// Codes other than ground and obstacle count as unknown.
///
/// # Panics
/// When the three slices differ in length.
pub fn score_pixels(truth: &[u8], predicted: &[u8], far_field: &[bool]) -> FrameScore {
    assert_eq!(
        truth.len(),
        predicted.len(),
        "truth and mask lengths differ"
    );
    assert_eq!(
        truth.len(),
        far_field.len(),
        "truth and far-field lengths differ"
    );
    // counts[far][truth][predicted], codes clamped to 0..=2.
    let mut counts = [[[0u64; 3]; 3]; 2];
    for ((&t, &p), &far) in truth.iter().zip(predicted).zip(far_field) {
        counts[usize::from(far)][usize::from(t.min(2))][usize::from(p.min(2))] += 1;
    }
    let region = |c: &[[u64; 3]; 3]| {
        let (g, o) = (usize::from(GROUND), usize::from(OBSTACLE));
        let confusion = Confusion {
            tp: c[o][o],
            fn_: c[o][g],
            tn: c[g][g],
            fp: c[g][o],
        };
        RegionScore {
            confusion,
            labelled: c[g].iter().sum::<u64>() + c[o].iter().sum::<u64>(),
            decided: confusion.total(),
        }
    };
    let near = region(&counts[0]);
    let far = region(&counts[1]);
    let mut all = near;
    all.add(&far);
    FrameScore { all, far }
}

/// The disparity at the near-field limit: pixels with `d >=` it are near.
pub fn near_disparity(camera: &Camera, near_range_m: f64) -> f32 {
    camera.disparity_at(near_range_m) as f32
}

/// Fills `far_field` with one flag per pixel of `disparity`: true where the disparity is
/// invalid (NaN) or below `near_disparity`.
pub fn far_field_mask(disparity: &[f32], near_disparity: f32, far_field: &mut Vec<bool>) {
    far_field.clear();
    far_field.extend(disparity.iter().map(|&d| d.is_nan() || d < near_disparity));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed cases: (truth, mask, far, expected all, expected far).
    #[test]
    fn confusions_match_hand_counts() {
        struct Case {
            truth: &'static [u8],
            mask: &'static [u8],
            far: &'static [bool],
            all: (u64, u64, u64, u64, u64, u64),
            far_counts: (u64, u64, u64, u64, u64, u64),
        }
        let cases = [
            // Every cell once, plus an unknown truth and an unknown prediction.
            Case {
                truth: &[1, 1, 0, 0, 2, 0],
                mask: &[1, 0, 0, 1, 1, 2],
                far: &[false, true, true, false, true, true],
                all: (1, 1, 1, 1, 5, 4),
                far_counts: (0, 1, 1, 0, 3, 2),
            },
            // All unknown truth: nothing counts.
            Case {
                truth: &[2, 2],
                mask: &[0, 1],
                far: &[true, true],
                all: (0, 0, 0, 0, 0, 0),
                far_counts: (0, 0, 0, 0, 0, 0),
            },
        ];
        for case in &cases {
            let s = score_pixels(case.truth, case.mask, case.far);
            let flat = |r: &RegionScore| {
                let c = r.confusion;
                (c.tp, c.fn_, c.tn, c.fp, r.labelled, r.decided)
            };
            assert_eq!(flat(&s.all), case.all, "{:?}", case.truth);
            assert_eq!(flat(&s.far), case.far_counts, "{:?}", case.truth);
        }
    }

    #[test]
    fn rates_follow_equations_7_and_8() {
        let c = Confusion {
            tp: 30,
            fn_: 10,
            tn: 80,
            fp: 20,
        };
        assert_eq!(c.sensitivity(), Some(0.75));
        assert_eq!(c.specificity(), Some(0.8));
        assert!((c.g_mean().unwrap() - 0.6f64.sqrt()).abs() < 1e-12);
        assert_eq!(c.accuracy(), Some(110.0 / 140.0));
        let one_class = Confusion {
            tp: 3,
            fn_: 1,
            ..Default::default()
        };
        assert_eq!(one_class.specificity(), None);
        assert_eq!(one_class.g_mean(), None);
    }

    #[test]
    fn far_field_is_below_the_near_disparity_or_invalid() {
        let camera = Camera {
            focal_px: 700.0,
            baseline_m: 0.1,
        };
        let near = near_disparity(&camera, 7.0);
        assert_eq!(near, 10.0);
        let mut far = Vec::new();
        far_field_mask(&[12.0, 10.0, 9.99, f32::NAN], near, &mut far);
        assert_eq!(far, vec![false, false, true, true]);
    }

    #[test]
    fn coverage_counts_decided_labelled_pixels() {
        let s = score_pixels(&[0, 0, 1, 1], &[0, 2, 2, 2], &[false; 4]);
        assert_eq!(s.all.coverage(), Some(0.25));
        assert_eq!(s.far.coverage(), None);
    }
}
