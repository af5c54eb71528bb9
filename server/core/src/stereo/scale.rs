//! Matching at half resolution: the pair halved by 2x2 means, the disparity brought back to
//! full size.
//!
//! The cycle needs disparity per 10x10 patch (labels, ground plane, grid), not per pixel:
//! a half-size match resolves that with a quarter of the pixels and half the disparities,
//! an eighth of the matcher's cost cells (`sgm_scale`).

use super::SgmParams;

/// The half-size image of a `width x height` grey image: each pixel the rounded mean of a
/// 2x2 block (an odd last column or row is its own neighbour). Returns the half size.
pub fn halve(grey: &[u8], width: usize, height: usize, out: &mut Vec<u8>) -> (usize, usize) {
    let (half_w, half_h) = (width.div_ceil(2), height.div_ceil(2));
    out.clear();
    out.reserve(half_w * half_h);
    for y in 0..half_h {
        let top = &grey[2 * y * width..][..width];
        let bottom = &grey[(2 * y + 1).min(height - 1) * width..][..width];
        out.extend((0..half_w).map(|x| {
            let (a, b) = (2 * x, (2 * x + 1).min(width - 1));
            let sum = u16::from(top[a]) + u16::from(top[b]) + u16::from(bottom[a]);
            ((sum + u16::from(bottom[b]) + 2) / 4) as u8
        }));
    }
    (half_w, half_h)
}

/// The full-size disparity of a half-size one: each pixel takes its block's disparity,
/// doubled (NaN stays NaN).
pub fn double(half: &[f32], half_w: usize, width: usize, height: usize, out: &mut Vec<f32>) {
    out.clear();
    out.reserve(width * height);
    for y in 0..height {
        let row = &half[(y / 2) * half_w..][..half_w];
        out.extend((0..width).map(|x| 2.0 * row[x / 2]));
    }
}

/// The matcher's parameters at half size: half the search range (a multiple of 16, at
/// least 16), half the left-right tolerance and speckle range, a quarter of the speckle
/// area, all rounded up so that the half-size match is never the stricter one.
pub fn halved(params: &SgmParams) -> SgmParams {
    SgmParams {
        max_disparity: (params.max_disparity / 2).next_multiple_of(16).max(16),
        lr_max_diff: params.lr_max_diff.div_ceil(2),
        speckle_size: params.speckle_size.div_ceil(4),
        speckle_range: params.speckle_range / 2.0,
        ..*params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_averages_blocks_and_keeps_odd_edges() {
        // 3x3: blocks (0..2, 0..2), the odd column, the odd row, the corner.
        let grey = [10, 20, 30, 30, 40, 50, 70, 80, 90];
        let mut out = Vec::new();
        assert_eq!(halve(&grey, 3, 3, &mut out), (2, 2));
        assert_eq!(out, [25, 40, 75, 90]);
    }

    #[test]
    fn doubling_scales_and_repeats_each_block() {
        let half = [1.5, f32::NAN, 3.0, 4.0];
        let mut out = Vec::new();
        double(&half, 2, 3, 3, &mut out);
        assert_eq!(out[0], 3.0);
        assert_eq!(out[1], 3.0);
        assert!(out[2].is_nan());
        assert_eq!(&out[6..], &[6.0, 6.0, 8.0]);
    }

    #[test]
    fn halved_parameters_stay_in_the_matcher_range() {
        let p = SgmParams {
            max_disparity: 16,
            p1: 8,
            p2: 96,
            directions: 4,
            uniqueness: 0,
            lr_max_diff: 3,
            speckle_size: 101,
            speckle_range: 1.0,
        };
        let h = halved(&p);
        assert_eq!(
            (h.max_disparity, h.lr_max_diff, h.speckle_size),
            (16, 2, 26)
        );
        h.validate().expect("valid at half size");
        assert_eq!(
            halved(&SgmParams {
                max_disparity: 144,
                ..p
            })
            .max_disparity,
            80
        );
    }
}
