//! Label codes and feature names shared by masks, datasets and ground truth.

/// Ground / traversable (LAGR code 0).
pub const GROUND: u8 = 0;
/// Obstacle / non-traversable (LAGR code 1).
pub const OBSTACLE: u8 = 1;
/// Unknown / unlabelled (LAGR code 2).
pub const UNKNOWN: u8 = 2;

/// Number of features per patch.
pub const FEATURE_COUNT: usize = 38;

/// Gabor scales in the feature bank.
pub const GABOR_SCALES: usize = 4;
/// Gabor orientations in the feature bank.
pub const GABOR_ORIENTATIONS: usize = 4;

/// The 38 feature names, in feature-vector order: LAB mean and standard deviation, then
/// for each Gabor scale `s` and orientation `o` (0, 45, 90, 135 degrees) the mean and
/// standard deviation of the filter-response magnitude.
pub const FEATURE_NAMES: [&str; FEATURE_COUNT] = [
    "l_mean",
    "l_std",
    "a_mean",
    "a_std",
    "b_mean",
    "b_std",
    "gabor_s0_o0_mean",
    "gabor_s0_o0_std",
    "gabor_s0_o45_mean",
    "gabor_s0_o45_std",
    "gabor_s0_o90_mean",
    "gabor_s0_o90_std",
    "gabor_s0_o135_mean",
    "gabor_s0_o135_std",
    "gabor_s1_o0_mean",
    "gabor_s1_o0_std",
    "gabor_s1_o45_mean",
    "gabor_s1_o45_std",
    "gabor_s1_o90_mean",
    "gabor_s1_o90_std",
    "gabor_s1_o135_mean",
    "gabor_s1_o135_std",
    "gabor_s2_o0_mean",
    "gabor_s2_o0_std",
    "gabor_s2_o45_mean",
    "gabor_s2_o45_std",
    "gabor_s2_o90_mean",
    "gabor_s2_o90_std",
    "gabor_s2_o135_mean",
    "gabor_s2_o135_std",
    "gabor_s3_o0_mean",
    "gabor_s3_o0_std",
    "gabor_s3_o45_mean",
    "gabor_s3_o45_std",
    "gabor_s3_o90_mean",
    "gabor_s3_o90_std",
    "gabor_s3_o135_mean",
    "gabor_s3_o135_std",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_names_follow_the_design_order() {
        assert_eq!(
            &FEATURE_NAMES[..6],
            &["l_mean", "l_std", "a_mean", "a_std", "b_mean", "b_std"]
        );
        for s in 0..GABOR_SCALES {
            for (o, deg) in [0, 45, 90, 135].into_iter().enumerate() {
                let i = 6 + 2 * (s * GABOR_ORIENTATIONS + o);
                assert_eq!(FEATURE_NAMES[i], format!("gabor_s{s}_o{deg}_mean"));
                assert_eq!(FEATURE_NAMES[i + 1], format!("gabor_s{s}_o{deg}_std"));
            }
        }
    }
}
