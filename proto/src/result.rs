//! What the service answers for one frame.

use serde::{Deserialize, Serialize};

/// Whether a frame produced a classification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// The whole image was classified, by the frame's own model or from the vehicle's
    /// model memory (`model_source` says which).
    Ok,
    /// No model could be trained and none was remembered; the mask is all unknown and
    /// `degenerate` says why.
    Degenerate,
}

/// Which models classified a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub enum ModelSource {
    /// The model trained on this frame alone (the paper's cycle).
    #[serde(rename = "frame")]
    Frame,
    /// Past models of the vehicle alone: the frame could not train its own
    /// (`degenerate` says why).
    #[serde(rename = "memory")]
    Memory,
    /// The frame's own model and past models, voting.
    #[serde(rename = "frame+memory")]
    FrameAndMemory,
}

/// A past model that took part in classifying a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct MemoryModel {
    /// Frames of the vehicle since the model was trained (1: the previous frame).
    pub age_frames: u32,
    /// Its support vectors.
    pub support_vectors: u32,
    /// Its share of the vote, in `[0, 1]` (the weights of a frame's models sum to 1).
    pub weight: f32,
}

/// Why a frame was degenerate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum DegenerateReason {
    /// No pixel has valid disparity inside the near-field range.
    NoNearField,
    /// RANSAC found no plausible ground plane.
    NoGroundPlane,
    /// The training patches hold only one class.
    OneClass,
    /// Fewer training patches than the minimum.
    TooFewTrainingPatches,
}

/// The reason and a human-readable account of a degenerate frame.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Degenerate {
    /// Machine-readable reason.
    pub reason: DegenerateReason,
    /// Human-readable detail, e.g. the counts that fell short.
    pub message: String,
}

/// The fitted ground plane `d = a*u + b*v + c` (u = column, v = row, d = disparity px).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct GroundPlane {
    /// Disparity change per column.
    pub a: f64,
    /// Disparity change per row.
    pub b: f64,
    /// Disparity at pixel (0, 0).
    pub c: f64,
    /// Near-field pixels within the inlier band of the final plane.
    pub inliers: u32,
    /// Camera height above the plane implied by the fit, metres.
    pub camera_height_m: f64,
    /// Angle between the plane normal and the camera's down axis, degrees.
    pub tilt_deg: f64,
}

/// Label counts through the auto-labelling stages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LabelCounts {
    /// Valid near-field pixels.
    pub near_field_pixels: u32,
    /// Pixels labelled ground by eq. 1.
    pub basic_ground: u32,
    /// Pixels labelled obstacle by eq. 1.
    pub basic_obstacle: u32,
    /// Ground pixels kept after labelling (after the eq. 2-3 filter when it is on).
    pub kept_ground: u32,
    /// Obstacle pixels kept after labelling.
    pub kept_obstacle: u32,
    /// Training patches labelled ground.
    pub training_ground: u32,
    /// Training patches labelled obstacle.
    pub training_obstacle: u32,
}

/// Wall-clock time per pipeline stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Timings {
    /// Image decoding.
    pub decode: f64,
    /// Stereo matching (0 for image + disparity frames).
    pub stereo: f64,
    /// RANSAC ground plane.
    pub ground: f64,
    /// Auto labels and confidence filter.
    pub labels: f64,
    /// Patch feature extraction.
    pub features: f64,
    /// Saliency weights and feature scaling.
    pub saliency: f64,
    /// SVM training.
    pub svm_train: f64,
    /// Classification of every patch and the mask.
    pub classify: f64,
    /// Placing the classified patches on the ground: the cost grid.
    #[serde(default)]
    pub costmap: f64,
    /// The whole cycle.
    pub total: f64,
}

impl Timings {
    /// `(stage name, milliseconds)` in pipeline order, `total` last.
    pub fn stages(&self) -> [(&'static str, f64); 10] {
        [
            ("decode", self.decode),
            ("stereo", self.stereo),
            ("ground", self.ground),
            ("labels", self.labels),
            ("features", self.features),
            ("saliency", self.saliency),
            ("svm_train", self.svm_train),
            ("classify", self.classify),
            ("costmap", self.costmap),
            ("total", self.total),
        ]
    }
}

/// The result of one learning cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct FrameResult {
    /// Vehicle id, copied from the frame.
    pub vehicle: String,
    /// Sequence number, copied from the frame.
    pub seq: u64,
    /// `ok` or `degenerate`.
    pub status: Status,
    /// Why the frame was degenerate, when it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub degenerate: Option<Degenerate>,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Patch side in pixels.
    pub patch_size: u32,
    /// Patch columns, `ceil(width / patch_size)`.
    pub patches_x: u32,
    /// Patch rows, `ceil(height / patch_size)`.
    pub patches_y: u32,
    /// Per-pixel label codes (0 ground, 1 obstacle, 2 unknown), row-major, `width * height`.
    #[serde(with = "serde_bytes")]
    #[cfg_attr(feature = "schema", schemars(schema_with = "crate::schema::bytes"))]
    pub mask: Vec<u8>,
    /// Per-patch SVM decision values, row-major `patches_y * patches_x`; positive means
    /// obstacle. Empty for degenerate frames.
    pub decision_values: Vec<f32>,
    /// Support vectors of this frame's SVM.
    pub support_vectors: u32,
    /// Feature names, in the order of `feature_weights`.
    pub feature_names: Vec<String>,
    /// The 38 feature weights used for training (all 1 without saliency weighting).
    pub feature_weights: Vec<f32>,
    /// The ground plane fitted over the near field (the auto labels' plane), when one
    /// was found.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_plane: Option<GroundPlane>,
    /// The same fit (RANSAC with the same plausibility bounds) over every valid pixel of
    /// the frame (every 4th row and column, a tenth of the hypotheses), once the near field
    /// has a plane: it fixes the ground frame and the cost grid, and its camera height and
    /// tilt are the camera's.
    /// It is the near-field plane where the frame has no disparity beyond the near field,
    /// and when the cost grid is off (`costmap_enabled = false`), which skips the refit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_plane: Option<GroundPlane>,
    /// Label counts through the stages.
    pub label_counts: LabelCounts,
    /// Time per stage.
    pub timings_ms: Timings,
    /// Older frames of this vehicle dropped unprocessed since the previous result.
    #[serde(default)]
    pub skipped_frames: u32,
    /// The cost grid in the vehicle's ground frame, whenever the frame has a ground plane
    /// and `costmap_enabled` is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub costmap: Option<crate::Costmap>,
    /// Which models classified the frame; absent when nothing did (a degenerate frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_source: Option<ModelSource>,
    /// The past models that voted (parameter `memory`), newest first; empty when only the
    /// frame's own model did.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub memory_models: Vec<MemoryModel>,
    /// The weight of the frame's own model in the vote (1 when it classified alone, 0
    /// when it had none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub own_weight: Option<f32>,
}
