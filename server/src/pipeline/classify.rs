//! Patch decisions -> traversability mask (DESIGN.md step 10).

use farsight_proto::{GROUND, OBSTACLE, UNKNOWN};

use super::buffers::PatchGrid;

/// Label code of a patch decision value: positive = obstacle, else ground; a non-finite
/// value is unknown.
#[inline]
pub fn label_of(decision: f32) -> u8 {
    if !decision.is_finite() {
        UNKNOWN
    } else if decision > 0.0 {
        OBSTACLE
    } else {
        GROUND
    }
}

/// Paints every pixel of each patch with its patch's label code. `decisions` holds one
/// value per patch, row-major; `mask` is refilled with `width * height` codes.
pub fn paint_mask(decisions: &[f32], grid: PatchGrid, mask: &mut Vec<u8>) {
    assert_eq!(decisions.len(), grid.len(), "one decision per patch");
    mask.clear();
    mask.resize(grid.width * grid.height, UNKNOWN);
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let code = label_of(decisions[py * grid.patches_x + px]);
            let (x0, y0, w, h) = grid.patch_rect(px, py);
            for y in y0..y0 + h {
                mask[y * grid.width + x0..y * grid.width + x0 + w].fill(code);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patches_paint_their_pixels_including_partial_edges() {
        let grid = PatchGrid::new(3, 3, 2);
        let mut mask = Vec::new();
        paint_mask(&[0.5, -0.5, f32::NAN, 0.0], grid, &mut mask);
        #[rustfmt::skip]
        assert_eq!(mask, [
            1, 1, 0,
            1, 1, 0,
            2, 2, 0,
        ]);
    }
}
