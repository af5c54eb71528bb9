//! Training patches from pixel labels (DESIGN.md step 6).
//!
//! The rule: a patch is a training sample when the pixels carrying a kept label make up
//! at least `min_label_fraction` of its [`Base`]: the patch's pixels (the paper; a
//! partial edge patch counts only the pixels it covers), or the pixels of it that could
//! be labelled at all, those with a basic label (the robust profile: a sparse sensor's
//! patches have few of those, and would never train under the paper's rule). Its label
//! is the majority of those labels; a tie is no sample.

use super::buffers::PatchGrid;
use super::labels::{NEGATIVE, POSITIVE};

/// A training patch: its index in the grid (row-major) and its label (`+1` / `-1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainingPatch {
    /// `py * patches_x + px`.
    pub index: usize,
    /// `+1.0` obstacle, `-1.0` ground.
    pub label: f64,
}

/// Which rule makes a patch a training sample.
#[derive(Debug, Clone, Copy)]
pub enum Base<'a> {
    /// The paper's: kept labels cover at least `min_label_fraction` of the patch's
    /// pixels.
    Patch,
    /// The robust profile's: the patch is in the near field — at least
    /// `min_label_fraction` of its pixels with a valid disparity have a basic (eq. 1)
    /// label — and holds at least `min_kept` kept labels. The confidence filter keeps
    /// about half of a class's pixels, scattered, so the paper's rule over kept labels
    /// drops most patches (and every patch of a sparse sensor, whose patches have few
    /// measured pixels at all); here the filter decides a patch's label, not whether it
    /// may train.
    NearField {
        /// The basic labels, one per pixel.
        basic: &'a [i8],
        /// The frame's disparity, NaN invalid.
        disparity: &'a [f32],
        /// Fewest kept labels a sample needs.
        min_kept: usize,
    },
}

/// Fills `out` with the training patches of `labels` (one `i8` per pixel) on `grid`.
pub fn training_patches(
    labels: &[i8],
    grid: PatchGrid,
    min_label_fraction: f32,
    base: Base<'_>,
    out: &mut Vec<TrainingPatch>,
) {
    out.clear();
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let (x0, y0, w, h) = grid.patch_rect(px, py);
            let (mut pos, mut neg) = (0usize, 0usize);
            for y in y0..y0 + h {
                for &l in &labels[y * grid.width + x0..y * grid.width + x0 + w] {
                    pos += (l == POSITIVE) as usize;
                    neg += (l == NEGATIVE) as usize;
                }
            }
            let labelled = (pos + neg) as f32;
            let sample = match base {
                Base::Patch => labelled > 0.0 && labelled >= min_label_fraction * (w * h) as f32,
                Base::NearField {
                    basic,
                    disparity,
                    min_kept,
                } => {
                    let (mut near, mut measured) = (0usize, 0usize);
                    for y in y0..y0 + h {
                        let row = y * grid.width + x0..y * grid.width + x0 + w;
                        near += basic[row.clone()].iter().filter(|&&l| l != 0).count();
                        measured += disparity[row].iter().filter(|d| !d.is_nan()).count();
                    }
                    near > 0
                        && near as f32 >= min_label_fraction * measured as f32
                        && pos + neg >= min_kept.max(1)
                }
            };
            if !sample || pos == neg {
                continue;
            }
            out.push(TrainingPatch {
                index: py * grid.patches_x + px,
                label: if pos > neg { 1.0 } else { -1.0 },
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(
        labels: &[i8],
        width: usize,
        height: usize,
        size: usize,
        fraction: f32,
        want: &[(usize, f64)],
    ) {
        let mut out = Vec::new();
        training_patches(
            labels,
            PatchGrid::new(width, height, size),
            fraction,
            Base::Patch,
            &mut out,
        );
        let got: Vec<(usize, f64)> = out.iter().map(|p| (p.index, p.label)).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn majority_and_fraction_rules() {
        // 4x2 image, 2x2 patches: left patch 3 obstacle + 1 ground, right patch 1 ground.
        let labels = [1, 1, -1, 0, 1, -1, 0, 0];
        check(&labels, 4, 2, 2, 0.5, &[(0, 1.0)]);
        check(&labels, 4, 2, 2, 0.25, &[(0, 1.0), (1, -1.0)]);
        check(&labels, 4, 2, 2, 1.0, &[(0, 1.0)]);
    }

    #[test]
    fn ties_are_no_sample() {
        check(&[1, -1, 1, -1], 2, 2, 2, 0.5, &[]);
    }

    #[test]
    fn partial_edge_patches_count_only_their_pixels() {
        // 3x3 image, 2x2 patches: the right column patch (1 wide) and bottom row patch.
        #[rustfmt::skip]
        let labels = [
            0, 0, -1,
            0, 0, -1,
            1, 0, 0,
        ];
        // Patch (1,0) covers 2 pixels, both ground: fraction 1. Patch (0,1) covers 2
        // pixels, one obstacle: fraction 0.5. Patch (1,1) covers 1 pixel, unlabelled.
        check(&labels, 3, 3, 2, 0.5, &[(1, -1.0), (2, 1.0)]);
    }

    #[test]
    fn the_near_field_rule_counts_measured_pixels_and_kept_labels() {
        // 4x2 image, 2x2 patches. Left patch: one measured pixel, near, kept as ground.
        // Right patch: three measured pixels, one of them near (kept as obstacle).
        const N: f32 = f32::NAN;
        let disparity = [9.0, N, 1.0, 1.0, N, N, N, 9.0];
        let basic = [-1, 0, 0, 0, 0, 0, 0, 1];
        let kept = basic;
        let grid = PatchGrid::new(4, 2, 2);
        let run = |fraction, min_kept| {
            let mut out = Vec::new();
            let base = Base::NearField {
                basic: &basic,
                disparity: &disparity,
                min_kept,
            };
            training_patches(&kept, grid, fraction, base, &mut out);
            out.iter().map(|p| (p.index, p.label)).collect::<Vec<_>>()
        };
        // Left: 1 of 1 measured is near. Right: 1 of 3, under half.
        assert_eq!(run(0.5, 1), [(0, -1.0)]);
        assert_eq!(run(0.3, 1), [(0, -1.0), (1, 1.0)]);
        // Under the paper's rule neither patch reaches half of its four pixels.
        let mut out = Vec::new();
        training_patches(&kept, grid, 0.5, Base::Patch, &mut out);
        assert!(out.is_empty());
        // A floor of two kept labels drops both.
        assert_eq!(run(0.3, 2), []);
    }
}
