//! Top-down feature weights (paper eq. 4-5, DESIGN.md step 8).
//!
//! OWNED BY THE FEATURES HELPER: interface fixed, body to be written.

/// Rescales every feature column of `features` (rows of `dim` values) in place to a
/// positive range, so that the ratios of eq. 4 are defined.
pub fn scale_positive(features: &mut [f32], dim: usize) {
    let _ = (features, dim);
    todo!("features helper")
}

/// Eq. 4-5 weights from the (already positive) training rows and their labels
/// (`+1` obstacle, `-1` ground); the weights average 1.
pub fn saliency_weights(train: &[f32], labels: &[f64], dim: usize) -> Vec<f32> {
    let _ = (train, labels, dim);
    todo!("features helper")
}
