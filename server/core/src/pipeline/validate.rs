//! Per-frame self-validation (robust profile): choosing a setting by how well a model
//! trained on the nearer training patches classifies the farthest ones.
//!
//! Near-to-far learning asks a model trained near the vehicle to be right far from it.
//! Inside the near field the same question can be asked and answered with labels: train
//! on the nearer part of the training patches and score the model on the farthest
//! [`HELD_OUT_SHARE`] of them, the ones most like the far field. A setting that helps
//! that step is more likely to help the next one, into the far field, on this frame; a
//! whole-set cross-validation would reward settings that fit the near field alone.
//!
//! The score is the held-out patches' G-means (paper eq. 7), or the recall of the one
//! class they hold.

use farsight_proto::{FEATURE_COUNT, Params, Weighting};

use super::buffers::PatchGrid;
use super::ground::Plane;
use super::patches::TrainingPatch;
use super::saliency;
use super::svm;

/// The farthest share of the training patches held out to score a setting.
pub const HELD_OUT_SHARE: f64 = 0.3;

/// Fewest training patches for a validation split: fewer, and the frame keeps its
/// default.
pub const MIN_PATCHES: usize = 40;

/// The training patches split by range: `(nearer, farthest)`, as indices into
/// `training`, the farthest [`HELD_OUT_SHARE`] by the plane's disparity at each patch's
/// centre (smaller disparity is farther). `None` below [`MIN_PATCHES`] or when the
/// nearer side holds one class only.
pub fn split_by_range(
    training: &[TrainingPatch],
    grid: PatchGrid,
    plane: &Plane,
) -> Option<(Vec<usize>, Vec<usize>)> {
    if training.len() < MIN_PATCHES {
        return None;
    }
    let centre = |index: usize| {
        let (x0, y0, w, h) = grid.patch_rect(index % grid.patches_x, index / grid.patches_x);
        plane.disparity(x0 as f64 + w as f64 / 2.0, y0 as f64 + h as f64 / 2.0)
    };
    let mut order: Vec<usize> = (0..training.len()).collect();
    order.sort_by(|&a, &b| centre(training[b].index).total_cmp(&centre(training[a].index)));
    let held = ((training.len() as f64 * HELD_OUT_SHARE).round() as usize).max(1);
    let farthest = order.split_off(order.len() - held);
    let classes = |side: &[usize]| {
        let obstacle = side.iter().any(|&i| training[i].label > 0.0);
        let ground = side.iter().any(|&i| training[i].label < 0.0);
        (obstacle, ground)
    };
    (classes(&order) == (true, true)).then_some((order, farthest))
}

/// The held-out score of one feature set (`features`: unscaled rows of
/// [`FEATURE_COUNT`] values, one per grid patch): scaled positive and weighted as
/// `params` say, as the pipeline does but on the nearer patches alone, an SVM with
/// `params`' settings trained on them, and the farthest patches classified.
pub fn held_out_score(
    features: &[f32],
    training: &[TrainingPatch],
    split: &(Vec<usize>, Vec<usize>),
    params: &Params,
) -> Option<f64> {
    let (nearer, farthest) = split;
    let rows = |side: &[usize]| -> Vec<f32> {
        side.iter()
            .flat_map(|&i| {
                let p = training[i].index;
                features[p * FEATURE_COUNT..(p + 1) * FEATURE_COUNT]
                    .iter()
                    .copied()
            })
            .collect()
    };
    let (mut train, mut held) = (rows(nearer), rows(farthest));
    let labels: Vec<f64> = nearer.iter().map(|&i| training[i].label).collect();
    let scaling = saliency::scale_positive(&mut train, FEATURE_COUNT);
    scaling.apply_in_place(&mut held);
    if params.weighting == Weighting::Saliency {
        let weights = saliency::saliency_weights(&train, &labels, FEATURE_COUNT);
        saliency::weigh_in_place(&mut train, &weights);
        saliency::weigh_in_place(&mut held, &weights);
    }
    let svm_params = svm::SvmParams::of(params, &train, FEATURE_COUNT);
    let model = svm::train(&train, FEATURE_COUNT, &labels, &svm_params).ok()?;
    let mut decisions = vec![0f32; farthest.len()];
    model.decision_values(&held, &mut decisions);
    let (mut tp, mut fn_, mut tn, mut fp) = (0u32, 0u32, 0u32, 0u32);
    for (&i, &d) in farthest.iter().zip(&decisions) {
        match (training[i].label > 0.0, d > 0.0) {
            (true, true) => tp += 1,
            (true, false) => fn_ += 1,
            (false, false) => tn += 1,
            (false, true) => fp += 1,
        }
    }
    let recall =
        |hit: u32, miss: u32| (hit + miss > 0).then(|| f64::from(hit) / f64::from(hit + miss));
    match (recall(tp, fn_), recall(tn, fp)) {
        (Some(s), Some(t)) => Some((s * t).sqrt()),
        (one, other) => one.or(other),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_farthest_patches_are_held_out() {
        // d = v: a 1-wide column of 100 one-pixel patches; patch i has disparity i + 0.5.
        let plane = Plane {
            a: 0.0,
            b: 1.0,
            c: 0.0,
        };
        let grid = PatchGrid::new(1, 100, 1);
        let training: Vec<TrainingPatch> = (0..100)
            .map(|index| TrainingPatch {
                index,
                label: if index % 2 == 0 { 1.0 } else { -1.0 },
            })
            .collect();
        let (nearer, farthest) = split_by_range(&training, grid, &plane).unwrap();
        assert_eq!((nearer.len(), farthest.len()), (70, 30));
        // The smallest disparities (rows 0..30) are the farthest.
        let mut far: Vec<usize> = farthest.iter().map(|&i| training[i].index).collect();
        far.sort();
        assert_eq!(far, (0..30).collect::<Vec<_>>());
        assert_eq!(split_by_range(&training[..39], grid, &plane), None);
        // A nearer side of one class cannot train.
        let one_class: Vec<TrainingPatch> = (0..100)
            .map(|index| TrainingPatch {
                index,
                label: if index < 30 { 1.0 } else { -1.0 },
            })
            .collect();
        assert_eq!(split_by_range(&one_class, grid, &plane), None);
    }

    #[test]
    fn a_feature_that_separates_the_classes_scores_higher_than_noise() {
        let grid = PatchGrid::new(1, 100, 1);
        let plane = Plane {
            a: 0.0,
            b: 1.0,
            c: 0.0,
        };
        let training: Vec<TrainingPatch> = (0..100)
            .map(|index| TrainingPatch {
                index,
                label: if index % 2 == 0 { 1.0 } else { -1.0 },
            })
            .collect();
        let split = split_by_range(&training, grid, &plane).unwrap();
        // Feature 0 is the label (plus a little spread), the rest pseudo-random.
        let mut state = 7u32;
        let mut noise = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state % 1000) as f32 / 1000.0
        };
        let mut good = Vec::new();
        let mut bad = Vec::new();
        for p in &training {
            for k in 0..FEATURE_COUNT {
                let n = noise();
                good.push(if k == 0 { p.label as f32 + 0.1 * n } else { n });
                bad.push(noise());
            }
        }
        let params = Params {
            weighting: Weighting::None,
            ..Params::default()
        };
        let good = held_out_score(&good, &training, &split, &params).unwrap();
        let bad = held_out_score(&bad, &training, &split, &params).unwrap();
        assert!(good > 0.95 && bad < 0.8, "good {good}, noise {bad}");
    }
}
