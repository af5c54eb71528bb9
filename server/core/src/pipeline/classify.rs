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

/// The label code of every patch: [`label_of`] its decision value, except that ground
/// whose bottom-centre pixel is at or above the plane's horizon is unknown (module doc).
/// `codes` is refilled with one code per patch, row-major.
pub fn patch_codes(decisions: &[f32], grid: PatchGrid, plane: Option<&Plane>, codes: &mut Vec<u8>) {
    assert_eq!(decisions.len(), grid.len(), "one decision per patch");
    codes.clear();
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let mut code = label_of(decisions[py * grid.patches_x + px]);
            if code == GROUND && plane.is_some_and(|p| above_horizon(grid, p, px, py)) {
                code = UNKNOWN;
            }
            codes.push(code);
        }
    }
}

/// Whether patch `(px, py)` lies wholly above the plane's horizon: the plane's disparity
/// at its bottom-centre pixel is zero or negative, so no pixel of it can be ground on
/// that plane.
pub fn above_horizon(grid: PatchGrid, plane: &Plane, px: usize, py: usize) -> bool {
    let (x0, y0, w, h) = grid.patch_rect(px, py);
    plane.disparity((x0 + w / 2) as f64, (y0 + h - 1) as f64) <= 0.0
}

/// Spatial coherence (robust profile): `out[i]` is the mean of the finite decision values
/// of the patches within `radius` patches of patch `i` (a `(2r+1)^2` window cut at the
/// grid's edges), NaN where none is finite. Neighbouring patches mostly see the same
/// terrain, so a lone patch against its neighbours is more often an error than a find;
/// an obstacle several patches wide keeps its sign. `out` is refilled.
pub fn smooth_decisions(decisions: &[f32], grid: PatchGrid, radius: usize, out: &mut Vec<f32>) {
    assert_eq!(decisions.len(), grid.len(), "one decision per patch");
    let (nx, ny) = (grid.patches_x, grid.patches_y);
    out.clear();
    out.reserve(decisions.len());
    for py in 0..ny {
        let rows = py.saturating_sub(radius)..(py + radius + 1).min(ny);
        for px in 0..nx {
            let cols = px.saturating_sub(radius)..(px + radius + 1).min(nx);
            let (mut sum, mut n) = (0f32, 0u32);
            for y in rows.clone() {
                for &d in &decisions[y * nx + cols.start..y * nx + cols.end] {
                    if d.is_finite() {
                        sum += d;
                        n += 1;
                    }
                }
            }
            out.push(if n == 0 { f32::NAN } else { sum / n as f32 });
        }
    }
}

/// Paints every pixel of each patch with its patch's code. `codes` holds one code per
/// patch, row-major ([`patch_codes`]); `mask` is refilled with `width * height` codes.
pub fn paint_mask(codes: &[u8], grid: PatchGrid, mask: &mut Vec<u8>) {
    assert_eq!(codes.len(), grid.len(), "one code per patch");
    mask.clear();
    mask.resize(grid.width * grid.height, UNKNOWN);
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let (x0, y0, w, h) = grid.patch_rect(px, py);
            let code = codes[py * grid.patches_x + px];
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
        let (mut codes, mut mask) = (Vec::new(), Vec::new());
        patch_codes(&[0.5, -0.5, f32::NAN, 0.0], grid, None, &mut codes);
        paint_mask(&codes, grid, &mut mask);
        #[rustfmt::skip]
        assert_eq!(mask, [
            1, 1, 0,
            1, 1, 0,
            2, 2, 0,
        ]);
    }

    #[test]
    fn smoothing_averages_the_window_and_skips_non_finite_values() {
        // 3x2 patches; radius 1 covers the whole grid from the middle column.
        let grid = PatchGrid::new(3, 2, 1);
        let decisions = [1.0, -1.0, -1.0, f32::NAN, -1.0, 4.0];
        let mut out = Vec::new();
        smooth_decisions(&decisions, grid, 1, &mut out);
        // Patch (0,0): 1, -1, NaN, -1 -> -1/3. Patch (1,0): all five finite -> 2/5.
        let want = [-1.0 / 3.0, 0.4, 0.25, -1.0 / 3.0, 0.4, 0.25];
        for (got, want) in out.iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{out:?}");
        }
        // A lone obstacle among ground loses its sign; radius 0 changes nothing.
        smooth_decisions(&[-1.0, 1.0, -1.0, -1.0, -1.0, -1.0], grid, 1, &mut out);
        assert!(out[1] < 0.0);
        smooth_decisions(&decisions, grid, 0, &mut out);
        assert_eq!(out[..3], decisions[..3]);
        assert!(out[3].is_nan());
        smooth_decisions(&[f32::NAN; 6], grid, 1, &mut out);
        assert!(out.iter().all(|d| d.is_nan()));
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
        let (mut codes, mut mask) = (Vec::new(), Vec::new());
        patch_codes(&decisions, grid, Some(&plane), &mut codes);
        paint_mask(&codes, grid, &mut mask);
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
