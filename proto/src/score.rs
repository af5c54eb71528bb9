//! Scoring a mask against hand labels: paper eq. 7-8, positive = obstacle.
//!
//! Pixels count when both the hand label and the prediction are ground or obstacle;
//! [`Confusion::unscored`] counts hand-labelled pixels that the prediction left unknown
//! (they lower the coverage, not the G-means).

use serde::{Deserialize, Serialize};

use crate::labels::{GROUND, OBSTACLE};

/// Confusion counts, positive = obstacle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Obstacle predicted obstacle.
    pub tp: u64,
    /// Ground predicted obstacle.
    pub fp: u64,
    /// Ground predicted ground.
    pub tn: u64,
    /// Obstacle predicted ground.
    pub fn_: u64,
    /// Hand-labelled (0 or 1) pixels predicted unknown.
    pub unscored: u64,
}

impl Confusion {
    /// Adds the pixels `i` with `select(i)` true. `predicted` and `truth` are label codes
    /// of equal length.
    pub fn add(&mut self, predicted: &[u8], truth: &[u8], mut select: impl FnMut(usize) -> bool) {
        assert_eq!(
            predicted.len(),
            truth.len(),
            "mask and labels differ in size"
        );
        for (i, (&p, &t)) in predicted.iter().zip(truth).enumerate() {
            if (t != GROUND && t != OBSTACLE) || !select(i) {
                continue;
            }
            match (t, p) {
                (OBSTACLE, OBSTACLE) => self.tp += 1,
                (OBSTACLE, GROUND) => self.fn_ += 1,
                (GROUND, OBSTACLE) => self.fp += 1,
                (GROUND, GROUND) => self.tn += 1,
                _ => self.unscored += 1,
            }
        }
    }

    /// The counts of one mask against its labels, every pixel selected.
    pub fn of(predicted: &[u8], truth: &[u8]) -> Self {
        let mut c = Confusion::default();
        c.add(predicted, truth, |_| true);
        c
    }

    /// Sums two sets of counts.
    pub fn merge(&mut self, other: &Confusion) {
        self.tp += other.tp;
        self.fp += other.fp;
        self.tn += other.tn;
        self.fn_ += other.fn_;
        self.unscored += other.unscored;
    }

    /// Eq. 7 `TP / (TP + FN)`; `None` without obstacle pixels.
    pub fn sensitivity(&self) -> Option<f64> {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// Eq. 7 `TN / (TN + FP)`; `None` without ground pixels.
    pub fn specificity(&self) -> Option<f64> {
        ratio(self.tn, self.tn + self.fp)
    }

    /// Eq. 8 `sqrt(sensitivity * specificity)`; `None` unless both classes occur.
    pub fn gmeans(&self) -> Option<f64> {
        Some((self.sensitivity()? * self.specificity()?).sqrt())
    }

    /// Fraction of hand-labelled pixels that received a ground or obstacle prediction.
    pub fn coverage(&self) -> Option<f64> {
        let scored = self.tp + self.fp + self.tn + self.fn_;
        ratio(scored, scored + self.unscored)
    }
}

fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_confusion() {
        // truth:     1 1 1 0 0 0 0 2 1
        // predicted: 1 0 1 0 1 0 0 1 2
        let truth = [1, 1, 1, 0, 0, 0, 0, 2, 1];
        let pred = [1, 0, 1, 0, 1, 0, 0, 1, 2];
        let c = Confusion::of(&pred, &truth);
        assert_eq!(
            c,
            Confusion {
                tp: 2,
                fp: 1,
                tn: 3,
                fn_: 1,
                unscored: 1
            }
        );
        assert_eq!(c.sensitivity(), Some(2.0 / 3.0));
        assert_eq!(c.specificity(), Some(0.75));
        assert!((c.gmeans().unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(c.coverage(), Some(7.0 / 8.0));
    }

    #[test]
    fn selection_and_missing_classes() {
        let truth = [0, 0, 1];
        let pred = [0, 1, 1];
        let mut c = Confusion::default();
        c.add(&pred, &truth, |i| i < 2);
        assert_eq!((c.tn, c.fp, c.tp), (1, 1, 0));
        assert_eq!(c.sensitivity(), None);
        assert_eq!(c.gmeans(), None);
        assert_eq!(Confusion::default().coverage(), None);
    }
}
