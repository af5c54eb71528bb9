//! The parameters of one learning cycle, with their documented defaults.
//!
//! Every parameter has one snake_case name, the same in TOML, JSON, CBOR and on every
//! command line (`--set KEY=VALUE`). [`Params::default`] is the single place the defaults
//! live; the field docs below state them.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// How near-field pixels are auto-labelled from the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Labeling {
    /// Paper eq. 1 alone: every valid near-field pixel gets a label.
    Basic,
    /// Eq. 1 followed by the confidence filter of eq. 2-3.
    Confidence,
}

/// How the features are weighted before training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// All features weigh 1.
    None,
    /// Saliency weights of paper eq. 4-5.
    Saliency,
}

/// The SVM kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    /// `K(x, z) = x . z`.
    Linear,
    /// `K(x, z) = exp(-gamma |x - z|^2)`.
    Rbf,
}

macro_rules! text_enum {
    ($ty:ident { $($variant:ident => $text:literal),* $(,)? }) => {
        impl $ty {
            /// The variant's name as written in configuration.
            pub fn as_str(self) -> &'static str {
                match self { $($ty::$variant => $text),* }
            }
        }
        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok($ty::$variant),)*
                    _ => Err(format!(
                        "expected one of: {}",
                        [$($text),*].join(", ")
                    )),
                }
            }
        }
    };
}
text_enum!(Labeling { Basic => "basic", Confidence => "confidence" });
text_enum!(Weighting { None => "none", Saliency => "saliency" });
text_enum!(Kernel { Linear => "linear", Rbf => "rbf" });

/// A parameter value as it travels in a frame's overrides (JSON or CBOR scalar).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(untagged)]
pub enum ParamValue {
    /// `true` / `false`.
    Bool(bool),
    /// A whole number.
    Integer(i64),
    /// A real number.
    Float(f64),
    /// Text, e.g. `"basic"`; numbers written as text are accepted too.
    Text(String),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Float(x) => write!(f, "{x}"),
            ParamValue::Text(s) => f.write_str(s),
        }
    }
}

/// A parameter that could not be set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// No parameter has that name.
    #[error("unknown parameter `{0}`")]
    Unknown(String),
    /// The value does not parse as the parameter's type.
    #[error("bad value `{value}` for parameter `{key}`: {reason}")]
    BadValue {
        /// Parameter name.
        key: String,
        /// The value given.
        value: String,
        /// Why it was refused.
        reason: String,
    },
    /// The value parses but is outside the parameter's range.
    #[error("parameter `{key}` out of range: {reason}")]
    OutOfRange {
        /// Parameter name.
        key: &'static str,
        /// The range rule that failed.
        reason: String,
    },
    /// A `KEY=VALUE` assignment without `=`.
    #[error("expected KEY=VALUE, got `{0}`")]
    NotAnAssignment(String),
}

macro_rules! params {
    ($( $(#[doc = $doc:literal])* $name:ident : $ty:ty = $default:expr ),* $(,)?) => {
        /// All parameters of one learning cycle. Missing fields take their defaults when
        /// deserialised, so `{"labeling": "basic"}` is a complete `Params`.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
        #[serde(default, deny_unknown_fields)]
        pub struct Params {
            $( $(#[doc = $doc])* pub $name: $ty, )*
        }

        impl Default for Params {
            fn default() -> Self {
                Params { $( $name: $default, )* }
            }
        }

        impl Params {
            /// Every parameter name, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$(stringify!($name)),*];

            /// Sets one parameter from its text form and re-validates.
            pub fn set(&mut self, key: &str, value: &str) -> Result<(), ParamError> {
                let bad = |reason: String| ParamError::BadValue {
                    key: key.to_owned(),
                    value: value.to_owned(),
                    reason,
                };
                match key {
                    $( stringify!($name) => {
                        self.$name = value.trim().parse::<$ty>().map_err(|e| bad(e.to_string()))?;
                    } )*
                    _ => return Err(ParamError::Unknown(key.to_owned())),
                }
                self.validate()
            }

            /// The current value of a parameter in its text form.
            pub fn get(&self, key: &str) -> Option<String> {
                match key {
                    $( stringify!($name) => Some(self.$name.to_string()), )*
                    _ => None,
                }
            }
        }
    };
}

params! {
    /// Near-field limit in metres (default 7.0, the paper's stereo range). Pixels nearer
    /// than this, i.e. with disparity `>= focal_px * baseline_m / near_range_m`, are labelled.
    near_range_m: f64 = 7.0,
    /// Eq. 1 threshold in disparity pixels (default 0.5): a pixel whose measured
    /// disparity exceeds the ground plane's by at least this much is an obstacle. Chosen by
    /// validation, as the paper does: over synth:ds1 and synth:ds3 (20 frames each) and
    /// the LAGR fixture, the default cycle's mean G-means was 0.937 at 0.5 px, 0.933 at 1,
    /// 0.930 at 1.5, 0.929 at 2 and 0.926 at 3 (README, "Choosing eps").
    eps_px: f32 = 0.5,
    /// Side of the square, non-overlapping patches in pixels (default 10).
    patch_size: u32 = 10,
    /// Fraction of a patch's pixels that must carry a kept label for the patch to be a
    /// training sample (default 0.5); its label is then their majority.
    min_label_fraction: f32 = 0.5,
    /// Fewest training patches for a model to be trained (default 10); fewer makes the
    /// frame degenerate.
    min_training_patches: u32 = 10,
    /// Most training patches used (default 2000); above it an evenly spaced subset is
    /// taken, which bounds SVM training time on large frames.
    max_training_patches: u32 = 2000,
    /// `basic` (eq. 1) or `confidence` (eq. 1-3, default).
    labeling: Labeling = Labeling::Confidence,
    /// `none` or `saliency` (eq. 4-5, default).
    weighting: Weighting = Weighting::Saliency,
    /// SVM kernel, `linear` or `rbf` (default).
    kernel: Kernel = Kernel::Rbf,
    /// SVM soft-margin cost C of eq. 6 (default 1.0).
    svm_c: f64 = 1.0,
    /// RBF width gamma; `0` (default) means `1 / (38 * variance of the training features)`,
    /// scikit-learn's `"scale"` rule.
    svm_gamma: f64 = 0.0,
    /// SVM stopping tolerance on the KKT violation (default 1e-3, libsvm's).
    svm_tolerance: f64 = 1e-3,
    /// RANSAC hypotheses drawn (default 300).
    ransac_iterations: u32 = 300,
    /// RANSAC inlier band in disparity pixels (default 1.0).
    ransac_inlier_px: f32 = 1.0,
    /// RANSAC random seed; a given seed and frame give the same plane (default 1).
    ransac_seed: u64 = 1,
    /// Largest accepted angle between the plane normal and the camera's down axis, in
    /// degrees (default 20): walls and car sides are rejected, and so is the slanted face
    /// of a hedge, which wins on KITTI frame 000001 with a 25 degree bound.
    max_plane_tilt_deg: f64 = 20.0,
    /// Smallest plausible camera height above the plane in metres (default 0.3).
    camera_height_min_m: f64 = 0.3,
    /// Largest plausible camera height above the plane in metres (default 4.0).
    camera_height_max_m: f64 = 4.0,
    /// Largest disparity the stereo matcher searches, in pixels: a multiple of 32 up to 256
    /// (default 128).
    max_disparity: u32 = 128,
    /// SGM small-change penalty P1 in census-bit units (default 8).
    sgm_p1: u32 = 8,
    /// SGM large-change penalty P2 in census-bit units, at most 238; shrunk at grey-level
    /// edges (default 128, best of 64..160 on the stereo fixtures).
    sgm_p2: u32 = 128,
    /// SGM aggregation paths, 4 or 8 (default 4: on the stereo fixtures 4 paths scored
    /// better than 8 on KITTI and at half the time).
    sgm_directions: u32 = 4,
    /// SGM uniqueness ratio in percent (default 0 = off): the best cost must beat the second
    /// best, outside its neighbours, by this margin.
    sgm_uniqueness: u32 = 0,
    /// Largest left-right disagreement in pixels before a disparity is dropped (default 128,
    /// which at the default range turns the check off: a missing estimate scores as badly as
    /// a wrong one, and the check dropped more right than wrong pixels on the fixtures).
    sgm_lr_max_diff: u32 = 128,
    /// Speckle filter: connected regions smaller than this many pixels are dropped
    /// (default 0 = off; 100 is a typical value when holes are better than outliers).
    sgm_speckle_size: u32 = 0,
    /// Speckle filter: neighbours closer than this in disparity are one region (default 1.0).
    sgm_speckle_range: f32 = 1.0,
}

impl Params {
    /// Checks every range rule; returns the first violation.
    pub fn validate(&self) -> Result<(), ParamError> {
        fn check(ok: bool, key: &'static str, reason: &str) -> Result<(), ParamError> {
            if ok {
                Ok(())
            } else {
                Err(ParamError::OutOfRange {
                    key,
                    reason: reason.to_owned(),
                })
            }
        }
        check(self.near_range_m > 0.0, "near_range_m", "must be > 0")?;
        check(self.eps_px.is_finite(), "eps_px", "must be finite")?;
        check(
            (2..=64).contains(&self.patch_size),
            "patch_size",
            "must be in 2..=64",
        )?;
        check(
            self.min_label_fraction > 0.0 && self.min_label_fraction <= 1.0,
            "min_label_fraction",
            "must be in (0, 1]",
        )?;
        check(
            self.min_training_patches >= 2,
            "min_training_patches",
            "must be >= 2",
        )?;
        check(
            self.max_training_patches >= self.min_training_patches,
            "max_training_patches",
            "must be >= min_training_patches",
        )?;
        check(self.svm_c > 0.0, "svm_c", "must be > 0")?;
        check(
            self.svm_gamma >= 0.0,
            "svm_gamma",
            "must be >= 0 (0 = scale rule)",
        )?;
        check(self.svm_tolerance > 0.0, "svm_tolerance", "must be > 0")?;
        check(
            (1..=100_000).contains(&self.ransac_iterations),
            "ransac_iterations",
            "must be in 1..=100000",
        )?;
        check(
            self.ransac_inlier_px > 0.0,
            "ransac_inlier_px",
            "must be > 0",
        )?;
        check(
            (0.0..=90.0).contains(&self.max_plane_tilt_deg),
            "max_plane_tilt_deg",
            "must be in 0..=90",
        )?;
        check(
            self.camera_height_min_m >= 0.0 && self.camera_height_min_m < self.camera_height_max_m,
            "camera_height_min_m",
            "must be >= 0 and below camera_height_max_m",
        )?;
        check(
            (32..=256).contains(&self.max_disparity) && self.max_disparity.is_multiple_of(32),
            "max_disparity",
            "must be a multiple of 32 in 32..=256",
        )?;
        check(
            self.sgm_p1 > 0 && self.sgm_p1 < self.sgm_p2,
            "sgm_p1",
            "must be in 1..sgm_p2",
        )?;
        check(self.sgm_p2 <= 4096, "sgm_p2", "must be <= 4096")?;
        check(
            self.sgm_directions == 4 || self.sgm_directions == 8,
            "sgm_directions",
            "must be 4 or 8",
        )?;
        check(
            self.sgm_uniqueness <= 100,
            "sgm_uniqueness",
            "must be in 0..=100",
        )?;
        check(
            self.sgm_speckle_range >= 0.0,
            "sgm_speckle_range",
            "must be >= 0",
        )?;
        Ok(())
    }

    /// Applies `KEY=VALUE` assignments, as given to `--set`.
    pub fn apply_assignments<'a>(
        &mut self,
        assignments: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), ParamError> {
        for assignment in assignments {
            let (key, value) = assignment
                .split_once('=')
                .ok_or_else(|| ParamError::NotAnAssignment(assignment.to_owned()))?;
            self.set(key.trim(), value)?;
        }
        Ok(())
    }

    /// Applies a frame's overrides on top of these parameters.
    pub fn apply_overrides(
        &mut self,
        overrides: &BTreeMap<String, ParamValue>,
    ) -> Result<(), ParamError> {
        for (key, value) in overrides {
            self.set(key, &value.to_string())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_named_as_in_design() {
        let p = Params::default();
        p.validate().unwrap();
        assert_eq!(p.near_range_m, 7.0);
        assert_eq!(p.patch_size, 10);
        for name in [
            "near_range_m",
            "eps_px",
            "patch_size",
            "min_label_fraction",
            "labeling",
            "weighting",
            "kernel",
            "svm_c",
            "svm_gamma",
            "ransac_iterations",
            "ransac_inlier_px",
            "ransac_seed",
            "max_plane_tilt_deg",
            "camera_height_min_m",
            "camera_height_max_m",
            "max_disparity",
        ] {
            assert!(Params::NAMES.contains(&name), "{name}");
            assert!(p.get(name).is_some());
        }
    }

    #[test]
    fn set_parses_typed_values_and_rejects_bad_ones() {
        let mut p = Params::default();
        p.apply_assignments(["labeling=basic", "svm_c = 2.5", "kernel=linear"])
            .unwrap();
        assert_eq!(p.labeling, Labeling::Basic);
        assert_eq!(p.svm_c, 2.5);
        assert_eq!(p.kernel, Kernel::Linear);
        assert!(matches!(p.set("nope", "1"), Err(ParamError::Unknown(_))));
        assert!(matches!(
            p.set("labeling", "fancy"),
            Err(ParamError::BadValue { .. })
        ));
        assert!(matches!(
            p.set("svm_c", "-1"),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.apply_assignments(["svm_c"]),
            Err(ParamError::NotAnAssignment(_))
        ));
    }

    #[test]
    fn overrides_apply_json_scalars() {
        let overrides: BTreeMap<String, ParamValue> =
            serde_json::from_str(r#"{"weighting":"none","svm_c":3,"eps_px":0.5}"#).unwrap();
        let mut p = Params::default();
        p.apply_overrides(&overrides).unwrap();
        assert_eq!(p.weighting, Weighting::None);
        assert_eq!(p.svm_c, 3.0);
        assert_eq!(p.eps_px, 0.5);
    }

    #[test]
    fn partial_json_takes_defaults() {
        let p: Params = serde_json::from_str(r#"{"labeling":"basic"}"#).unwrap();
        assert_eq!(p.labeling, Labeling::Basic);
        assert_eq!(p.patch_size, 10);
        assert!(serde_json::from_str::<Params>(r#"{"bogus":1}"#).is_err());
    }
}
