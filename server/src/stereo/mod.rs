//! Rectified stereo pair -> disparity by semi-global matching.
//!
//! OWNED BY THE STEREO HELPER: interface fixed, body to be written.

/// Matcher parameters (from `Params`' `max_disparity` and `sgm_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmParams {
    /// Disparities searched: 0..max_disparity.
    pub max_disparity: usize,
    /// Small-change penalty.
    pub p1: u32,
    /// Large-change penalty.
    pub p2: u32,
    /// 4 or 8 paths.
    pub directions: usize,
    /// Uniqueness margin, percent.
    pub uniqueness: u32,
    /// Left-right tolerance, pixels.
    pub lr_max_diff: u32,
    /// Speckle filter region size (0 = off).
    pub speckle_size: usize,
    /// Speckle filter disparity range.
    pub speckle_range: f32,
}

/// A semi-global matcher that keeps its buffers between frames.
#[derive(Debug, Default)]
pub struct SgmMatcher {}

impl SgmMatcher {
    /// Computes the disparity of the left grey image into `out` (`width * height`, NaN invalid).
    pub fn compute(
        &mut self,
        params: &SgmParams,
        left: &[u8],
        right: &[u8],
        width: usize,
        height: usize,
        out: &mut Vec<f32>,
    ) {
        let _ = (params, left, right, width, height, out);
        todo!("stereo helper")
    }
}

/// Converts RGB to 8-bit grey (BT.601 luma).
pub fn rgb_to_grey(rgb: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(
        rgb.chunks_exact(3)
            .map(|p| ((p[0] as u32 * 77 + p[1] as u32 * 150 + p[2] as u32 * 29 + 128) >> 8) as u8),
    );
}
