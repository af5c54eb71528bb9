//! Training patches from pixel labels (DESIGN.md step 6).
//!
//! The rule: a patch is a training sample when the pixels carrying a kept label make up
//! at least `min_label_fraction` of the patch's pixels (a partial edge patch counts only
//! the pixels it covers). Its label is the majority of those labels; a tie is no sample.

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

/// Fills `out` with the training patches of `labels` (one `i8` per pixel) on `grid`.
pub fn training_patches(
    labels: &[i8],
    grid: PatchGrid,
    min_label_fraction: f32,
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
            if labelled == 0.0 || labelled < min_label_fraction * (w * h) as f32 || pos == neg {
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
}
