//! The parameters of one learning cycle, with their documented defaults.
//!
//! Every parameter has one snake_case name, the same in TOML, JSON, CBOR and on every
//! command line (`--set KEY=VALUE`). [`Params::default`] is the single place the defaults
//! live; the field docs below state them.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Which learning cycle runs: the paper's exactly, or the default one made to transfer
/// near to far on real images (BENCHMARKS.md, "Accuracy on real scenes").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// The paper's cycle, bit for bit: a fixed near range (7 m unless `near_range_m`
    /// says otherwise), the label-fraction rule over all of a patch's pixels, no
    /// training-set floor, no spatial coherence.
    Paper,
    /// The default: the near field follows the disparity given (`near_disparity_floor_px`),
    /// a training patch is one in the near field (the label fraction counts only pixels
    /// with disparity) whose label the confident pixels decide, a class the confidence
    /// filter starves falls back to its basic labels (`min_class_patches`) or, for
    /// obstacles, to patches above the horizon (`horizon_prior`), texture features are
    /// read at the scale each patch's range calls for where the frame's self-validation
    /// says it helps (`distance_normalised`), and patch decisions may be smoothed over
    /// their neighbours (`coherence_radius`, off by default).
    Robust,
}

/// A robust-profile stage that is on, off, or chosen per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Choice {
    /// Never.
    Off,
    /// Always.
    On,
    /// Per frame, by self-validation: on when a model trained on the nearer training
    /// patches with the stage classifies the farthest ones better than one without it.
    Auto,
}

/// Which patches train (`farsight_core::pipeline::patches`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum PatchRule {
    /// The paper's: confident labels cover `min_label_fraction` of the patch's pixels.
    Paper,
    /// The robust profile's: the patch is in the near field (`min_label_fraction` of its
    /// pixels with disparity) and holds [`MIN_LABELLED_PIXELS`] confident labels.
    NearField,
}

/// The paper's near-field limit in metres (the LAGR stereo range), used by
/// [`Profile::Paper`] when `near_range_m` is 0.
pub const PAPER_NEAR_RANGE_M: f64 = 7.0;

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

/// Whether and how a vehicle's past models answer for it (the model memory).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Memory {
    /// The paper: every frame trains its own model; a degenerate frame has no mask.
    None,
    /// A degenerate frame is classified by the vehicle's last good model.
    Last,
    /// Each frame's own model and the best `memory_k` past models vote; a degenerate
    /// frame is classified by the past models alone.
    Ensemble,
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
text_enum!(Profile { Paper => "paper", Robust => "robust" });
text_enum!(Choice { Off => "off", On => "on", Auto => "auto" });
text_enum!(PatchRule { Paper => "paper", NearField => "near_field" });
text_enum!(Labeling { Basic => "basic", Confidence => "confidence" });
text_enum!(Weighting { None => "none", Saliency => "saliency" });
text_enum!(Kernel { Linear => "linear", Rbf => "rbf" });
text_enum!(Memory { None => "none", Last => "last", Ensemble => "ensemble" });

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

            /// Sets one parameter from its text form and re-validates the whole set; on
            /// an error `self` is left unchanged.
            pub fn set(&mut self, key: &str, value: &str) -> Result<(), ParamError> {
                self.apply_all([(key, value)])
            }

            /// Parses one parameter from its text form into `self`, without validating.
            fn assign(&mut self, key: &str, value: &str) -> Result<(), ParamError> {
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
                Ok(())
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
    /// `robust` (default) or `paper` ([`Profile`]): `paper` runs the paper's cycle
    /// exactly and ignores the robust profile's own parameters.
    profile: Profile = Profile::Robust,
    /// Near-field limit in metres, in `0..=1000`: pixels nearer than this, i.e. with
    /// disparity `>= focal_px * baseline_m / near_range_m`, are labelled. `0` (default)
    /// means derived: the paper profile's 7 m ([`PAPER_NEAR_RANGE_M`]), or under
    /// `robust` every pixel with disparity `>= near_disparity_floor_px`
    /// ([`Params::near_disparity`]).
    near_range_m: f64 = 0.0,
    /// Robust profile, with `near_range_m = 0`: the smallest disparity labelled, in
    /// pixels, in `1..=256` (default 8). The near field is then all the disparity a frame
    /// gives down to this floor: a sender whose stereo or lidar reaches 15 m gets a 15 m
    /// near field, and a full stereo map is labelled where one pixel of disparity error
    /// is at most 1/8 of the range. On the paper's camera (430 px, 0.12 m) 8 px is
    /// 6.5 m, near its 7 m.
    near_disparity_floor_px: f32 = 8.0,
    /// Eq. 1 threshold in disparity pixels, in `-256..=256` (default 0.5): a pixel whose measured
    /// disparity exceeds the ground plane's by at least this much is an obstacle. Chosen by
    /// validation, as the paper does: over synth:ds1 and synth:ds3 (20 frames each) and
    /// the LAGR fixture, the default cycle's mean G-means was 0.937 at 0.5 px, 0.933 at 1,
    /// 0.930 at 1.5, 0.929 at 2 and 0.926 at 3 (BENCHMARKS.md, "Choosing eps").
    eps_px: f32 = 0.5,
    /// Side of the square, non-overlapping patches in pixels, in `4..=64` (default 10).
    /// The floor bounds the patch count, and with it the feature memory, at
    /// `max_pixels / 16`.
    patch_size: u32 = 10,
    /// Fraction of a patch's pixels that must carry a kept label for the patch to be a
    /// training sample, in `(0, 1]` (default 0.5); its label is then their majority.
    /// Under `robust` it is the fraction of the patch's pixels with a valid disparity that
    /// are in the near field, and the patch needs [`MIN_LABELLED_PIXELS`] kept labels,
    /// whose majority is its label: a sparse sensor's patches train too, and the
    /// confidence filter, which keeps about half of each class's pixels, no longer drops
    /// most patches.
    min_label_fraction: f32 = 0.5,
    /// Robust profile: which patches train, `near_field` (default) or `paper`
    /// ([`PatchRule`]; `min_label_fraction` above).
    patch_rule: PatchRule = PatchRule::NearField,
    /// Robust profile: fewest training patches of each class, in `0..=5000` (default 30,
    /// 0 = off). When the confidence filter (eq. 2-3) leaves a class fewer, that class's
    /// patches come from its basic (eq. 1) labels instead, so a small near field does not
    /// starve the classifier.
    min_class_patches: u32 = 30,
    /// Fewest training patches for a model to be trained, at least 2 (default 10); fewer
    /// makes the frame degenerate.
    min_training_patches: u32 = 10,
    /// Most training patches used, `min_training_patches..=5000` (default 2000); above it
    /// an evenly spaced subset is taken, which bounds SVM training time on large frames.
    /// The ceiling is [`MAX_TRAINING_PATCHES_LIMIT`].
    max_training_patches: u32 = 2000,
    /// `basic` (eq. 1) or `confidence` (eq. 1-3, default).
    labeling: Labeling = Labeling::Confidence,
    /// `none` or `saliency` (eq. 4-5, default).
    weighting: Weighting = Weighting::Saliency,
    /// SVM kernel, `linear` or `rbf` (default).
    kernel: Kernel = Kernel::Rbf,
    /// SVM soft-margin cost C of eq. 6, in `1e-6..=1e6` (default 1.0).
    svm_c: f64 = 1.0,
    /// RBF width gamma, in `0..=1e6`; `0` (default) means `1 / (38 * variance of the
    /// training features)`, scikit-learn's `"scale"` rule.
    svm_gamma: f64 = 0.0,
    /// SVM stopping tolerance on the KKT violation, in `1e-6..=1` (default 1e-3, libsvm's).
    /// The solver also stops after a fixed amount of work, whatever the tolerance.
    svm_tolerance: f64 = 1e-3,
    /// RANSAC hypotheses drawn, in `1..=100000` (default 300).
    ransac_iterations: u32 = 300,
    /// RANSAC inlier band in disparity pixels, in `(0, 256]` (default 1.0).
    ransac_inlier_px: f32 = 1.0,
    /// RANSAC random seed; a given seed and frame give the same plane (default 1).
    ransac_seed: u64 = 1,
    /// Largest accepted angle between the plane normal and the camera's down axis, in
    /// degrees, in `0..=90` (default 20): walls and car sides are rejected, and so is the slanted face
    /// of a hedge, which wins on KITTI frame 000001 with a 25 degree bound.
    max_plane_tilt_deg: f64 = 20.0,
    /// Smallest plausible camera height above the plane in metres, `>= 0` and below
    /// `camera_height_max_m` (default 0.3).
    camera_height_min_m: f64 = 0.3,
    /// Largest plausible camera height above the plane in metres, at most 100 (default 4.0).
    camera_height_max_m: f64 = 4.0,
    /// Largest disparity the stereo matcher searches, in pixels: a multiple of 16 in
    /// `16..=256`, as OpenCV's StereoSGBM takes it (default 128).
    max_disparity: u32 = 128,
    /// SGM small-change penalty P1 in census-bit units, `1..=sgm_p2` (default 8).
    sgm_p1: u32 = 8,
    /// SGM large-change penalty P2 in census-bit units, `1..=238` ([`SGM_P2_MAX`]); shrunk
    /// at grey-level edges (default 128, best of 64..160 on the stereo fixtures).
    sgm_p2: u32 = 128,
    /// SGM aggregation paths, 4 or 8 (default 4: on the stereo fixtures 4 paths scored
    /// better than 8 on KITTI and at half the time).
    sgm_directions: u32 = 4,
    /// SGM uniqueness ratio in percent, `0..=99` (default 0 = off): the best cost must beat the second
    /// best, outside its neighbours, by this margin.
    sgm_uniqueness: u32 = 0,
    /// Largest left-right disagreement in pixels before a disparity is dropped, `0..=256`
    /// (default 128,
    /// which at the default range turns the check off: a missing estimate scores as badly as
    /// a wrong one, and the check dropped more right than wrong pixels on the fixtures).
    sgm_lr_max_diff: u32 = 128,
    /// Speckle filter: connected regions smaller than this many pixels are dropped
    /// (`0..=16777216`, default 0 = off; 100 is a typical value when holes are better than
    /// outliers).
    sgm_speckle_size: u32 = 0,
    /// Speckle filter: neighbours closer than this in disparity are one region, `0..=256`
    /// (default 1.0).
    sgm_speckle_range: f32 = 1.0,
    /// Resolution at which the cycle matches a stereo pair, in `0..=2`: 1 full, 2 half
    /// each way (a quarter of the pixels and half the disparities: an eighth of the cost
    /// cells), the disparity then brought back to full size. The cycle's labels, ground
    /// plane and grid are per 10x10 patch, which a half-resolution match still resolves.
    /// `0` (default) means derived: 1 under the paper profile, 2 under `robust`
    /// ([`Params::stereo_scale`]). The `disparity` command matches at full size unless
    /// given `--scale 2`.
    sgm_scale: u32 = 0,
    /// Whether each result carries the bird's-eye cost grid (default true).
    costmap_enabled: bool = true,
    /// Cost-grid cell side in metres (default 0.2), in 0.05..=5.
    costmap_resolution_m: f64 = 0.2,
    /// Cost-grid extent forward: x from 0 to this many metres (default 40), in 1..=200.
    costmap_range_m: f64 = 40.0,
    /// Cost-grid extent sideways: y from minus to plus this many metres (default 20), in
    /// 1..=100. The grid has at most `COSTMAP_MAX_CELLS` cells.
    costmap_half_width_m: f64 = 20.0,
    /// Robust profile: most training patches of each class, in `0..=5000` (default 400,
    /// 0 = no cap), evenly spaced over the class. The robust near field yields thousands
    /// of patches on a large frame; SVM training grows with the square of their number,
    /// and a few hundred of each class describe it.
    max_class_patches: u32 = 400,
    /// Robust profile, with `min_class_patches`: the horizon prior (default true). When
    /// the near field leaves fewer obstacle patches than `min_class_patches` even with its
    /// basic labels (open ground all round), patches wholly above the fitted plane's
    /// horizon, which cannot be ground on that plane, make up the obstacle class, so the
    /// frame still trains a model.
    horizon_prior: bool = true,
    /// Robust profile: distance-normalised texture features, `off`, `on` or `auto`
    /// (default): each patch's Gabor statistics are read at the scale its ground range
    /// calls for, so near and far road answer alike
    /// (`farsight_core::pipeline::perspective`). Always on, it gained 1.5-4 points of
    /// far-field G-means on the real KITTI frames but lost 5-9 on synth:ds1, synth:ds2 and
    /// sparse KITTI frames; `auto` lets each frame's self-validation decide
    /// (`farsight_core::pipeline::validate`; BENCHMARKS.md, "Accuracy on real scenes").
    distance_normalised: Choice = Choice::Auto,
    /// Robust profile: each patch's decision value becomes the mean over the patches
    /// within this many patches of it (a `(2r+1)^2` window), in `0..=8` (default 0 =
    /// off). Terrain is coherent over neighbouring patches and single-patch errors are
    /// not, but obstacles one patch wide vanish: radius 1 gained a point of far-field
    /// G-means on the real KITTI frames and lost 2-6 on synth:ds3, synth:ds4 and the LAGR
    /// fixture (BENCHMARKS.md, "Accuracy on real scenes").
    coherence_radius: u32 = 0,
    /// Model memory: `none` (default, the paper's per-frame cycle), `last` (a degenerate
    /// frame uses the vehicle's last good model) or `ensemble` (the frame's model and the
    /// best past ones vote). The service keeps the past models per vehicle.
    memory: Memory = Memory::None,
    /// Most past models kept per vehicle, in `1..=32` ([`MEMORY_MODELS_MAX`]; default 10).
    memory_models: u32 = 10,
    /// Past models that vote in `ensemble` mode, in `1..=32` (default 10); fewer vote
    /// while the bank holds fewer.
    memory_k: u32 = 10,
}

/// Fewest labelled pixels a patch needs to be a training sample under the robust
/// profile, whatever `min_label_fraction` gives over its valid pixels.
pub const MIN_LABELLED_PIXELS: u32 = 3;

/// Most past models a vehicle's bank may keep.
pub const MEMORY_MODELS_MAX: u32 = 32;

/// Most cells a cost grid may have (4 Mi: 16 MiB at most in JSON); larger extents at a
/// finer resolution are refused.
pub const COSTMAP_MAX_CELLS: u64 = 1 << 22;

/// Largest SGM P2: census costs (at most 17 bits of a 7x5 census) plus P2 must fit the
/// matcher's `u8` path costs, `255 - 17`. The server's matcher asserts that it agrees.
pub const SGM_P2_MAX: u32 = 238;

/// Most training patches a frame may use: up to here the RBF solver's kernel-row cache
/// holds the whole `n x n` matrix, so training costs one kernel row per patch.
pub const MAX_TRAINING_PATCHES_LIMIT: u32 = 5_000;

/// Checks `value` against an inclusive range whose bounds also write the message.
fn in_range<T: PartialOrd + fmt::Display>(
    key: &'static str,
    value: T,
    lo: T,
    hi: T,
) -> Result<(), ParamError> {
    if lo <= value && value <= hi {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            key,
            reason: format!("{value} is not in {lo}..={hi}"),
        })
    }
}

/// Checks one rule that is not a plain range.
fn rule(ok: bool, key: &'static str, reason: &str) -> Result<(), ParamError> {
    if ok {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            key,
            reason: reason.to_owned(),
        })
    }
}

impl Params {
    /// The disparity at the near-field limit for `camera`: pixels with disparity `>=` it
    /// are the near field, labelled by the ground plane. `near_range_m` when it is set,
    /// else the profile's rule (the field docs).
    pub fn near_disparity(&self, camera: &crate::Camera) -> f32 {
        match (self.near_range_m > 0.0, self.profile) {
            (true, _) => camera.disparity_at(self.near_range_m) as f32,
            (false, Profile::Paper) => camera.disparity_at(PAPER_NEAR_RANGE_M) as f32,
            (false, Profile::Robust) => self.near_disparity_floor_px,
        }
    }

    /// The scale the cycle's stereo matcher runs at, 1 or 2 (`sgm_scale`, or its
    /// profile's when 0).
    pub fn stereo_scale(&self) -> u32 {
        match (self.sgm_scale, self.profile) {
            (0, Profile::Paper) => 1,
            (0, Profile::Robust) => 2,
            (scale, _) => scale,
        }
    }

    /// Whether the robust profile's stages run.
    pub fn robust(&self) -> bool {
        self.profile == Profile::Robust
    }

    /// Checks every range rule of the whole set (the ranges are in the field docs and in
    /// docs/SETTINGS.md's parameter table); returns the first violation. NaN is outside every
    /// range and infinities outside every bounded one, so non-finite numbers are refused.
    pub fn validate(&self) -> Result<(), ParamError> {
        in_range("near_range_m", self.near_range_m, 0.0, 1000.0)?;
        in_range(
            "near_disparity_floor_px",
            self.near_disparity_floor_px,
            1.0,
            256.0,
        )?;
        in_range(
            "min_class_patches",
            self.min_class_patches,
            0,
            MAX_TRAINING_PATCHES_LIMIT,
        )?;
        in_range("coherence_radius", self.coherence_radius, 0, 8)?;
        in_range(
            "max_class_patches",
            self.max_class_patches,
            0,
            MAX_TRAINING_PATCHES_LIMIT,
        )?;
        in_range("eps_px", self.eps_px, -256.0, 256.0)?;
        in_range("patch_size", self.patch_size, 4, 64)?;
        in_range("min_label_fraction", self.min_label_fraction, 0.0, 1.0)?;
        rule(
            self.min_label_fraction > 0.0,
            "min_label_fraction",
            "must be > 0",
        )?;
        in_range(
            "min_training_patches",
            self.min_training_patches,
            2,
            MAX_TRAINING_PATCHES_LIMIT,
        )?;
        in_range(
            "max_training_patches",
            self.max_training_patches,
            self.min_training_patches,
            MAX_TRAINING_PATCHES_LIMIT,
        )?;
        in_range("svm_c", self.svm_c, 1e-6, 1e6)?;
        in_range("svm_gamma", self.svm_gamma, 0.0, 1e6)?;
        in_range("svm_tolerance", self.svm_tolerance, 1e-6, 1.0)?;
        in_range("ransac_iterations", self.ransac_iterations, 1, 100_000)?;
        in_range("ransac_inlier_px", self.ransac_inlier_px, 0.0, 256.0)?;
        rule(
            self.ransac_inlier_px > 0.0,
            "ransac_inlier_px",
            "must be > 0",
        )?;
        in_range("max_plane_tilt_deg", self.max_plane_tilt_deg, 0.0, 90.0)?;
        in_range("camera_height_max_m", self.camera_height_max_m, 0.0, 100.0)?;
        in_range(
            "camera_height_min_m",
            self.camera_height_min_m,
            0.0,
            self.camera_height_max_m,
        )?;
        rule(
            self.camera_height_min_m < self.camera_height_max_m,
            "camera_height_min_m",
            "must be below camera_height_max_m",
        )?;
        in_range("costmap_resolution_m", self.costmap_resolution_m, 0.05, 5.0)?;
        in_range("costmap_range_m", self.costmap_range_m, 1.0, 200.0)?;
        in_range(
            "costmap_half_width_m",
            self.costmap_half_width_m,
            1.0,
            100.0,
        )?;
        in_range("memory_models", self.memory_models, 1, MEMORY_MODELS_MAX)?;
        in_range("memory_k", self.memory_k, 1, MEMORY_MODELS_MAX)?;
        let (cols, rows) = self.costmap_cells();
        rule(
            cols as u64 * rows as u64 <= COSTMAP_MAX_CELLS,
            "costmap_resolution_m",
            "too fine for the grid's extent: over COSTMAP_MAX_CELLS (4194304) cells",
        )?;
        self.validate_stereo()
    }

    /// Checks the stereo matcher's rules alone (`max_disparity` and `sgm_*`): the one
    /// rule set both [`Params::validate`] and the server's matcher apply.
    pub fn validate_stereo(&self) -> Result<(), ParamError> {
        in_range("max_disparity", self.max_disparity, 16, 256)?;
        rule(
            self.max_disparity.is_multiple_of(16),
            "max_disparity",
            "must be a multiple of 16",
        )?;
        in_range("sgm_p2", self.sgm_p2, 1, SGM_P2_MAX)?;
        in_range("sgm_p1", self.sgm_p1, 1, self.sgm_p2)?;
        rule(
            self.sgm_directions == 4 || self.sgm_directions == 8,
            "sgm_directions",
            "must be 4 or 8",
        )?;
        in_range("sgm_uniqueness", self.sgm_uniqueness, 0, 99)?;
        in_range("sgm_lr_max_diff", self.sgm_lr_max_diff, 0, 256)?;
        in_range("sgm_speckle_size", self.sgm_speckle_size, 0, 1 << 24)?;
        in_range("sgm_speckle_range", self.sgm_speckle_range, 0.0, 256.0)?;
        in_range("sgm_scale", self.sgm_scale, 0, 2)?;
        Ok(())
    }

    /// The cost grid's `(width, height)` in cells: along x (`costmap_range_m`) and along
    /// y (twice `costmap_half_width_m`), rounded up to whole cells.
    pub fn costmap_cells(&self) -> (u32, u32) {
        let cells =
            |extent: f64| (extent / self.costmap_resolution_m - 1e-9).ceil().max(1.0) as u32;
        (
            cells(self.costmap_range_m),
            cells(2.0 * self.costmap_half_width_m),
        )
    }

    /// Applies `KEY=VALUE` assignments, as given to `--set`: all of them first, then one
    /// validation of the whole set, so that `sgm_p1=150 sgm_p2=200` works in either
    /// order. On an error `self` is left unchanged.
    pub fn apply_assignments<'a>(
        &mut self,
        assignments: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), ParamError> {
        let pairs = assignments
            .into_iter()
            .map(|assignment| {
                let (key, value) = assignment
                    .split_once('=')
                    .ok_or_else(|| ParamError::NotAnAssignment(assignment.to_owned()))?;
                Ok((key.trim(), value))
            })
            .collect::<Result<Vec<_>, ParamError>>()?;
        self.apply_all(pairs)
    }

    /// Applies a frame's overrides on top of these parameters: all of them first, then
    /// one validation of the whole set. On an error `self` is left unchanged.
    pub fn apply_overrides(
        &mut self,
        overrides: &BTreeMap<String, ParamValue>,
    ) -> Result<(), ParamError> {
        let texts: Vec<(&str, String)> = overrides
            .iter()
            .map(|(key, value)| (key.as_str(), value.to_string()))
            .collect();
        self.apply_all(texts.iter().map(|(key, value)| (*key, value.as_str())))
    }

    /// Parses every `(key, value)` into a copy, validates the copy once, then keeps it.
    fn apply_all<'a>(
        &mut self,
        pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Result<(), ParamError> {
        let mut next = self.clone();
        for (key, value) in pairs {
            next.assign(key, value)?;
        }
        next.validate()?;
        *self = next;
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
        assert_eq!(p.near_range_m, 0.0);
        assert_eq!(p.profile, Profile::Robust);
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

    #[test]
    fn overrides_are_validated_as_a_whole_set() {
        // Each of these is invalid one key at a time on top of the defaults, in map order.
        for pairs in [
            [("sgm_p1", 150), ("sgm_p2", 200)],
            [("max_training_patches", 5), ("min_training_patches", 3)],
        ] {
            let overrides: BTreeMap<String, ParamValue> = pairs
                .iter()
                .map(|&(k, v)| (k.to_owned(), ParamValue::Integer(v)))
                .collect();
            let mut p = Params::default();
            p.apply_overrides(&overrides).unwrap();
            let assignments: Vec<String> = pairs.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let mut q = Params::default();
            q.apply_assignments(assignments.iter().map(String::as_str))
                .unwrap();
            assert_eq!(p, q);
        }
        let overrides: BTreeMap<String, ParamValue> = [
            ("camera_height_max_m".to_owned(), ParamValue::Float(0.25)),
            ("camera_height_min_m".to_owned(), ParamValue::Float(0.1)),
        ]
        .into();
        let mut p = Params::default();
        p.apply_overrides(&overrides).unwrap();
        assert_eq!((p.camera_height_min_m, p.camera_height_max_m), (0.1, 0.25));
    }

    #[test]
    fn the_stereo_scale_follows_the_profile_unless_it_is_set() {
        let mut p = Params::default();
        assert_eq!(p.stereo_scale(), 2);
        p.set("profile", "paper").unwrap();
        assert_eq!(p.stereo_scale(), 1);
        for profile in ["paper", "robust"] {
            p.set("profile", profile).unwrap();
            for scale in [1, 2] {
                p.set("sgm_scale", &scale.to_string()).unwrap();
                assert_eq!(p.stereo_scale(), scale);
            }
            p.set("sgm_scale", "0").unwrap();
        }
        assert!(p.set("sgm_scale", "3").is_err());
    }

    #[test]
    fn the_near_field_follows_the_profile_unless_it_is_set() {
        let camera = crate::Camera::new(500.0, 0.12);
        let mut p = Params::default();
        // Robust: every given disparity down to the floor.
        assert_eq!(p.near_disparity(&camera), 8.0);
        p.set("near_disparity_floor_px", "12.5").unwrap();
        assert_eq!(p.near_disparity(&camera), 12.5);
        // Paper: its 7 m.
        p.set("profile", "paper").unwrap();
        assert_eq!(p.near_disparity(&camera), (60.0 / 7.0) as f32);
        // Set, the range wins under either profile.
        for profile in ["paper", "robust"] {
            p.set("profile", profile).unwrap();
            p.set("near_range_m", "15").unwrap();
            assert_eq!(p.near_disparity(&camera), 4.0);
        }
        assert!(p.set("near_range_m", "-1").is_err());
        assert!(p.set("near_disparity_floor_px", "0.5").is_err());
        assert!(p.set("distance_normalised", "maybe").is_err());
        p.set("distance_normalised", "on").unwrap();
        assert_eq!(p.distance_normalised, Choice::On);
    }

    #[test]
    fn a_refused_set_leaves_the_parameters_unchanged() {
        let mut p = Params::default();
        assert!(p.apply_assignments(["svm_c=2", "sgm_p2=300"]).is_err());
        assert!(p.set("svm_c", "0").is_err());
        assert_eq!(p, Params::default());
    }

    #[test]
    fn non_finite_numbers_are_refused() {
        for key in [
            "svm_c",
            "svm_gamma",
            "svm_tolerance",
            "near_range_m",
            "eps_px",
        ] {
            for value in ["inf", "-inf", "NaN"] {
                let mut p = Params::default();
                assert!(
                    matches!(p.set(key, value), Err(ParamError::OutOfRange { .. })),
                    "{key}={value}"
                );
                let overrides = [(key.to_owned(), ParamValue::Float(value.parse().unwrap()))];
                assert!(
                    p.apply_overrides(&overrides.into()).is_err(),
                    "{key}={value}"
                );
            }
        }
    }

    #[test]
    fn every_client_settable_number_has_a_ceiling() {
        for (key, over, at) in [
            ("svm_c", "1e7", "1e6"),
            ("svm_tolerance", "1e-300", "1e-6"),
            ("svm_gamma", "1e7", "1e6"),
            ("max_training_patches", "1000000000", "5000"),
            ("patch_size", "2", "4"),
            ("max_disparity", "512", "256"),
            ("ransac_iterations", "100001", "100000"),
            ("sgm_speckle_size", "16777217", "16777216"),
            ("near_range_m", "1e9", "1000"),
        ] {
            let mut p = Params::default();
            assert!(p.set(key, over).is_err(), "{key}={over}");
            p.set(key, at).unwrap_or_else(|e| panic!("{key}={at}: {e}"));
        }
    }

    #[test]
    fn stereo_ranges_are_the_matchers() {
        let mut p = Params::default();
        assert!(p.set("sgm_p2", "238").is_ok());
        assert!(p.set("sgm_p2", "239").is_err());
        assert!(p.set("sgm_uniqueness", "99").is_ok());
        assert!(p.set("sgm_uniqueness", "100").is_err());
        assert!(p.apply_assignments(["sgm_p1=100", "sgm_p2=100"]).is_ok());
        assert!(p.set("sgm_p1", "0").is_err());
    }
}
