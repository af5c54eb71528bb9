//! CIE LAB + Gabor bank -> 38 features per patch (DESIGN.md step 7).
//!
//! OWNED BY THE FEATURES HELPER: interface fixed, body to be written.

use super::buffers::{PatchGrid, Rgb8};

/// Reusable scratch for [`extract_features`]; one per worker.
#[derive(Debug, Default)]
pub struct FeatureScratch {}

/// Computes the 38 features of every patch of `image` on `grid`, patch-major:
/// `out[(py * grid.patches_x + px) * 38 + k]`. `out` is cleared and refilled.
pub fn extract_features(image: Rgb8<'_>, grid: PatchGrid, scratch: &mut FeatureScratch, out: &mut Vec<f32>) {
    let _ = (image, grid, scratch, out);
    todo!("features helper")
}
