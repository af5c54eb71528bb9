//! Patch decisions -> traversability mask (DESIGN.md step 10).
//!
//! A patch is obstacle where its decision value is positive, ground otherwise — except
//! that ground is impossible above the ground plane's horizon (where the plane's
//! disparity is zero or negative, the plane lies at or beyond infinity): a patch whose
//! bottom edge is above the horizon and that the SVM calls ground is marked unknown.
//! This keeps the sky, which the near-field labels never see, from being reported
//! traversable; obstacles above the horizon (tree crowns) stay obstacles.

use farsight_proto::{GROUND, OBSTACLE, UNKNOWN};

use super::buffers::PatchGrid;
use super::ground::Plane;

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
/// value per patch, row-major; `mask` is refilled with `width * height` codes. With a
/// ground plane, ground above its horizon becomes unknown (module doc).
pub fn paint_mask(decisions: &[f32], grid: PatchGrid, plane: Option<&Plane>, mask: &mut Vec<u8>) {
    assert_eq!(decisions.len(), grid.len(), "one decision per patch");
    mask.clear();
    mask.resize(grid.width * grid.height, UNKNOWN);
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let (x0, y0, w, h) = grid.patch_rect(px, py);
            let mut code = label_of(decisions[py * grid.patches_x + px]);
            let bottom_centre = ((x0 + w / 2) as f64, (y0 + h - 1) as f64);
            if code == GROUND
                && plane.is_some_and(|p| p.disparity(bottom_centre.0, bottom_centre.1) <= 0.0)
            {
                code = UNKNOWN;
            }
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
        paint_mask(&[0.5, -0.5, f32::NAN, 0.0], grid, None, &mut mask);
        #[rustfmt::skip]
        assert_eq!(mask, [
            1, 1, 0,
            1, 1, 0,
            2, 2, 0,
        ]);
    }

    #[test]
    fn ground_above_the_horizon_is_unknown_obstacles_stay() {
        // d = v - 2: rows 0..=2 are at or above the horizon.
        let plane = Plane {
            a: 0.0,
            b: 1.0,
            c: -2.0,
        };
        let grid = PatchGrid::new(2, 6, 1);
        let decisions = [
            -1.0, 1.0, -1.0, 1.0, -1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0, -1.0,
        ];
        let mut mask = Vec::new();
        paint_mask(&decisions, grid, Some(&plane), &mut mask);
        #[rustfmt::skip]
        assert_eq!(mask, [
            2, 1,
            2, 1,
            2, 2,
            0, 1,
            0, 0,
            0, 0,
        ]);
    }
}
