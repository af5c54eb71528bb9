//! Past models of a vehicle classifying its new frame (parameter `memory`).
//!
//! The paper trains on each frame alone, so a frame whose near field holds one class, or
//! too few confident labels, gets no mask. Its own line of work keeps a library of past
//! models and lets those that explain the current near field best classify the frame:
//! M. J. Procopio, J. Mulligan and G. Grudic, *Long-term learning using multiple models
//! for outdoor autonomous robot navigation*, IROS 2007, and *Learning terrain segmentation
//! with classifier ensembles for autonomous robot navigation in unstructured
//! environments*, Journal of Field Robotics 26(2), 2009. This module is that rule, on
//! this pipeline's models; the pipeline never owns the models (the caller keeps them:
//! `crate::model_bank`), it takes them as [`Recalled`] and hands back the frame's own as a
//! [`StoredModel`].
//!
//! **The same features for an old model.** A model is stored with the feature scaling
//! ([`Scaling`]) and saliency weights of the frame it was trained on; a new frame's raw
//! features go through them (each column mapped by the old frame's minimum and maximum,
//! clamped to `[1, 2]`, then weighted) before the old model sees them, so it sees them
//! as it was trained.
//!
//! **The rule.** Every past model is scored on this frame's kept near-field training
//! patches (the auto labels after the confidence filter): the G-means of its signs
//! against the labels ([`score`]); where only one class is present, that class's recall;
//! where the frame has no training patches, every past model scores 1.
//!
//! - `ensemble`: the `memory_k` best past models with a score above 0 (the newer first
//!   among equal scores) vote with the frame's own model, when it has one (scored the
//!   same way, on its own training patches). Weights are the scores, normalised to sum 1;
//!   a patch's decision is `sum_i w_i clamp(f_i(x), -1, 1)` ([`combine`]): clamping at
//!   the margin bounds each model's vote to +-1, so no model's scale outvotes the others.
//!   A frame without a model of its own is classified by the past models alone; when
//!   none scores above 0 it stays degenerate.
//! - `last`: a frame without a model of its own is classified by the newest past model
//!   alone (its decision values as they are); a frame with one uses it alone.

use std::sync::Arc;

use super::saliency::Scaling;
use super::svm::SvmModel;

/// A trained model with what it needs to see another frame's features as it saw its own.
#[derive(Debug, Clone)]
pub struct StoredModel {
    model: SvmModel,
    scaling: Scaling,
    weights: Vec<f32>,
}

impl StoredModel {
    /// `model`, trained on rows scaled by `scaling` and multiplied by `weights`.
    ///
    /// # Panics
    ///
    /// If the dimensions of the three disagree.
    pub fn new(model: SvmModel, scaling: Scaling, weights: Vec<f32>) -> Self {
        assert!(
            model.dim() == scaling.dim() && weights.len() == scaling.dim(),
            "model, scaling and weights must agree on the feature count"
        );
        StoredModel {
            model,
            scaling,
            weights,
        }
    }

    /// Its support vectors.
    pub fn support_vectors(&self) -> u32 {
        self.model.support_vector_count() as u32
    }

    /// Bytes it holds.
    pub fn bytes(&self) -> usize {
        self.model.bytes() + self.scaling.bytes() + self.weights.capacity() * 4
    }

    /// Decision values of `raw` rows (unscaled features) into `out`, one per row;
    /// `scratch` holds the scaled rows.
    pub fn decide(&self, raw: &[f32], scratch: &mut Vec<f32>, out: &mut [f32]) {
        self.scaling.apply(raw, &self.weights, scratch);
        self.model.decision_values(scratch, out);
    }
}

/// A past model handed to the pipeline, with its age.
#[derive(Debug, Clone)]
pub struct Recalled {
    /// The model.
    pub model: Arc<StoredModel>,
    /// Frames of the vehicle since it was trained (1: the previous frame).
    pub age_frames: u32,
}

/// How well `decisions` (positive: obstacle) agree with `labels` (`> 0` obstacle, `< 0`
/// ground), in `[0, 1]`: the G-means `sqrt(TPR * TNR)` when both classes are present,
/// one class's recall when only it is, `None` when there are no labels.
pub fn score(decisions: &[f32], labels: &[f64]) -> Option<f64> {
    let (mut pos, mut pos_right, mut neg, mut neg_right) = (0usize, 0usize, 0usize, 0usize);
    for (&d, &y) in decisions.iter().zip(labels) {
        if y > 0.0 {
            pos += 1;
            pos_right += usize::from(d > 0.0);
        } else if y < 0.0 {
            neg += 1;
            neg_right += usize::from(d <= 0.0);
        }
    }
    let recall = |right: usize, all: usize| (all > 0).then(|| right as f64 / all as f64);
    match (recall(pos_right, pos), recall(neg_right, neg)) {
        (Some(tpr), Some(tnr)) => Some((tpr * tnr).sqrt()),
        (one, None) | (None, one) => one,
    }
}

/// The past models that vote, as `(index into the scores, score)`: the `k` highest
/// scores above 0, the lower index (the newer model) first among equal ones. A `None`
/// score (nothing to score against) counts as 1.
pub fn choose(scores: &[Option<f64>], k: usize) -> Vec<(usize, f64)> {
    let mut ranked: Vec<(usize, f64)> = scores
        .iter()
        .enumerate()
        .map(|(i, s)| (i, s.unwrap_or(1.0)))
        .filter(|&(_, s)| s > 0.0)
        .collect();
    // Stable: equal scores keep their order, newest first.
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
    ranked.truncate(k);
    ranked
}

/// The weighted vote of several models' decision values: `out[p] = sum_i w_i clamp(d_i[p],
/// -1, 1)` with the weights normalised to sum 1 (all equal when they sum to 0). Returns
/// the normalised weights.
///
/// # Panics
///
/// If `decisions` and `weights` differ in length or a decision slice is shorter than `out`.
pub fn combine(decisions: &[&[f32]], weights: &[f64], out: &mut [f32]) -> Vec<f64> {
    assert_eq!(decisions.len(), weights.len(), "one weight per model");
    let total: f64 = weights.iter().sum();
    let normalised: Vec<f64> = if total > 0.0 {
        weights.iter().map(|w| w / total).collect()
    } else {
        vec![1.0 / weights.len().max(1) as f64; weights.len()]
    };
    out.fill(0.0);
    let n = out.len();
    for (d, &w) in decisions.iter().zip(&normalised) {
        let w = w as f32;
        for (o, &v) in out.iter_mut().zip(&d[..n]) {
            *o += w * v.clamp(-1.0, 1.0);
        }
    }
    normalised
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_are_g_means_or_the_one_class_recall() {
        // Obstacles: 2 of 2 right; ground: 1 of 2 right.
        let labels = [1.0, 1.0, -1.0, -1.0];
        let got = score(&[0.5, 2.0, -1.0, 0.1], &labels).unwrap();
        assert!((got - 0.5f64.sqrt()).abs() < 1e-12);
        // Ground only: its recall.
        assert_eq!(
            score(&[-1.0, 1.0, -0.2], &[-1.0, -1.0, -1.0]),
            Some(2.0 / 3.0)
        );
        assert_eq!(score(&[1.0], &[0.0]), None);
        assert_eq!(score(&[], &[]), None);
    }

    #[test]
    fn the_best_k_vote_and_the_newer_wins_ties() {
        let scores = [Some(0.5), Some(0.9), Some(0.0), Some(0.5), None];
        assert_eq!(choose(&scores, 3), [(4, 1.0), (1, 0.9), (0, 0.5)]);
        assert_eq!(choose(&scores, 10).len(), 4, "a score of 0 never votes");
        assert!(choose(&[Some(0.0)], 1).is_empty());
    }

    /// A constructed case: three models on four patches. The first is sure of an
    /// obstacle everywhere (values far beyond the margin), the other two call patches 2
    /// and 3 ground; the clamp keeps the first from outvoting them.
    #[test]
    fn the_vote_is_the_weighted_mean_of_clamped_decisions() {
        let a = [50.0f32, 50.0, 50.0, 50.0];
        let b = [1.0f32, 0.5, -1.0, -0.8];
        let c = [0.6f32, 0.2, -2.0, -0.4];
        let mut out = [0.0f32; 4];
        let w = combine(&[&a, &b, &c], &[0.5, 0.25, 0.25], &mut out);
        assert_eq!(w, [0.5, 0.25, 0.25]);
        let want = [
            0.5 + 0.25 * 1.0 + 0.25 * 0.6,
            0.5 + 0.25 * 0.5 + 0.25 * 0.2,
            0.5 - 0.25 - 0.25,
            0.5 - 0.25 * 0.8 - 0.25 * 0.4,
        ];
        for (got, want) in out.iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{out:?}");
        }
        // Weights are normalised; all-zero weights vote equally.
        let w = combine(&[&b, &c], &[2.0, 6.0], &mut out);
        assert_eq!(w, [0.25, 0.75]);
        let w = combine(&[&b, &c], &[0.0, 0.0], &mut out);
        assert_eq!(w, [0.5, 0.5]);
        assert!((out[2] - -1.0).abs() < 1e-6);
    }
}
