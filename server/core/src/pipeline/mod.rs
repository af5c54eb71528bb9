//! The paper's per-frame learning cycle, one module per stage.
//!
//! [`Pipeline::run`] takes an [`Input`] (decoded images and the camera) and [`Params`]
//! and returns a [`FrameResult`]:
//!
//! 1. a stereo pair goes through the semi-global matcher ([`crate::stereo`]); an image
//!    comes with its disparity;
//! 2. fit the ground plane in the near field ([`ground`]);
//! 3. auto-label near-field pixels (eq. 1) and filter them by confidence (eq. 2-3) ([`labels`]);
//! 4. pick the training patches ([`patches`]);
//! 5. compute 38 features for every patch ([`features`]);
//! 6. scale them positive and weight them by saliency (eq. 4-5) ([`saliency`]);
//! 7. train the SVM (eq. 6) on the training patches and classify every patch ([`svm`]);
//! 8. paint the mask ([`classify`]);
//! 9. place every classified patch on the ground: the bird's-eye cost grid in the
//!    vehicle's ground frame ([`costmap`]), when the frame has a ground plane.
//!
//! With model memory (parameter `memory`, off by default) the vehicle's past models,
//! handed in by the caller, vote in stage 7 or stand in for a model the frame could not
//! train ([`recall`], [`Pipeline::run_with_memory`]).
//!
//! The stages are pure functions over plain buffers; only this module reads the clock,
//! to time them. A frame for which no model can be trained is not an error: it comes
//! back with status `degenerate`, the reason, and an all-unknown mask.
//!
//! The pipeline knows nothing of vehicles or encodings: the result's `vehicle`, `seq`
//! and the cost grid's `frame_id` are left empty for the caller ([`crate::wire`] decodes
//! a wire frame and names its result).

pub mod budget;
pub mod buffers;
pub mod classify;
pub mod costmap;
pub mod features;
pub mod ground;
pub mod labels;
pub mod patches;
pub mod perspective;
pub mod recall;
pub mod saliency;
pub mod svm;
pub mod validate;

use std::time::Instant;

use farsight_proto::pixels::{PixelError, Pixels};
use farsight_proto::{
    Camera, Choice, Degenerate, DegenerateReason, FEATURE_COUNT, FEATURE_NAMES, FrameResult,
    GroundPlane, LabelCounts, Labeling, Memory, MemoryModel, ModelSource, ParamError, Params,
    PatchRule, Status, Timings, UNKNOWN, Weighting,
};

pub use budget::FrameLimits;
pub use buffers::{PatchGrid, Rgb8};

use crate::stereo::{self, SgmMatcher, SgmParams, StereoError};

/// Why a frame could not be processed at all (a degenerate frame is not an error: it is
/// an `Ok` result with status `degenerate`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// An image part could not be decoded.
    #[error("image part `{part}`: {source}")]
    Image {
        /// `left`, `right`, `image` or `disparity`.
        part: &'static str,
        /// Decoder error (`PixelError::TooLarge` for size limits).
        source: PixelError,
    },
    /// A buffer's length is not what its width and height make.
    #[error("image part `{part}` holds {got} values, {width}x{height} needs {expected}")]
    BufferLength {
        /// The part whose buffer is off.
        part: &'static str,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// `width * height` times the values per pixel.
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
    /// Two image parts differ in size.
    #[error("image part `{part}` is {got_width}x{got_height}, the reference is {width}x{height}")]
    SizeMismatch {
        /// The part that differs.
        part: &'static str,
        /// Reference width.
        width: usize,
        /// Reference height.
        height: usize,
        /// The part's width.
        got_width: usize,
        /// The part's height.
        got_height: usize,
    },
    /// The frame's overrides are invalid.
    #[error("invalid parameters: {0}")]
    Params(#[from] ParamError),
    /// The camera geometry is unusable (non-positive focal length or baseline).
    #[error("invalid camera: {0}")]
    Camera(String),
    /// The stereo matcher refused the pair or its parameters.
    #[error("stereo: {0}")]
    Stereo(#[from] StereoError),
    /// The frame would need more working memory than the pipeline may use
    /// ([`budget::frame_bytes`]); refused before its images are decoded.
    #[error(
        "the frame would need {} MiB of working memory, over the limit of {} MiB (a smaller image, max_disparity, sgm_directions or max_training_patches, or a larger patch_size, needs less)",
        needed.div_ceil(1 << 20),
        limit >> 20
    )]
    OverBudget {
        /// The frame's bound, in bytes.
        needed: u64,
        /// The limit, in bytes.
        limit: u64,
    },
    /// The SVM trainer refused the training set the stages built (an internal fault,
    /// never a property of the scene: a one-class set is a degenerate result).
    #[error("SVM training: {0}")]
    Svm(svm::SvmError),
    /// Nobody waits for the answer any more (its request timed out): the run stopped
    /// at a stage boundary.
    #[error("abandoned before the {stage} stage: nobody waits for the answer any more")]
    Abandoned {
        /// The stage that was not started.
        stage: &'static str,
    },
}

/// A borrowed disparity map: `data.len() == width * height`, in pixels, NaN invalid.
#[derive(Debug, Clone, Copy)]
pub struct DisparityView<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major disparities.
    pub data: &'a [f32],
}

/// A frame's decoded images.
#[derive(Debug, Clone, Copy)]
pub enum Images<'a> {
    /// A rectified stereo pair: the matcher computes the left image's disparity.
    Stereo {
        /// The reference (left) colour image.
        left: Rgb8<'a>,
        /// The right image, of the same size.
        right: Rgb8<'a>,
    },
    /// A colour image and its disparity (the LAGR shape).
    Disparity {
        /// The reference colour image.
        image: Rgb8<'a>,
        /// Its disparity, of the same size.
        disparity: DisparityView<'a>,
    },
}

impl Images<'_> {
    /// The reference (left) colour image.
    pub fn reference(&self) -> Rgb8<'_> {
        match *self {
            Images::Stereo { left, .. } => left,
            Images::Disparity { image, .. } => image,
        }
    }

    /// The memory budget's shape of this input.
    pub fn kind(&self) -> budget::Input {
        match self {
            Images::Stereo { .. } => budget::Input::Stereo,
            Images::Disparity { .. } => budget::Input::Disparity,
        }
    }
}

/// What one learning cycle runs on: decoded images and the camera that took them.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// The images.
    pub images: Images<'a>,
    /// The camera's geometry (focal length and baseline turn metres into disparity).
    pub camera: Camera,
}

impl<'a> Rgb8<'a> {
    /// A view of a decoded RGB image ([`farsight_proto::pixels::decode_rgb`]).
    pub fn from_pixels(pixels: &'a Pixels) -> Self {
        Rgb8 {
            width: pixels.width,
            height: pixels.height,
            data: &pixels.data,
        }
    }
}

/// Everything the learning stages need, decoded.
#[derive(Debug, Clone, Copy)]
pub struct DecodedFrame<'a> {
    /// Reference colour image.
    pub image: Rgb8<'a>,
    /// Its disparity, `width * height`, NaN invalid.
    pub disparity: &'a [f32],
    /// Camera geometry.
    pub camera: Camera,
}

/// One worker's pipeline: owns the buffers reused across frames, so a warm pipeline
/// allocates only for decoding and for the result it returns.
#[derive(Debug)]
pub struct Pipeline {
    limits: FrameLimits,
    matcher: SgmMatcher,
    grey_left: Vec<u8>,
    grey_right: Vec<u8>,
    disparity: Vec<f32>,
    ground: ground::GroundScratch,
    frame_ground: ground::GroundScratch,
    labels: Vec<i8>,
    /// The eq. 1 labels before the confidence filter (robust profile only).
    basic_labels: Vec<i8>,
    scores: Vec<f32>,
    training: Vec<patches::TrainingPatch>,
    feature_scratch: features::FeatureScratch,
    features: Vec<f32>,
    train_rows: Vec<f32>,
    train_labels: Vec<f64>,
    decisions: Vec<f32>,
    /// Smoothed decisions (robust profile's spatial coherence), swapped with `decisions`.
    smoothed: Vec<f32>,
    codes: Vec<u8>,
    costmap: costmap::CostmapScratch,
    /// The frame's unscaled features, kept for past models (model memory only).
    raw_features: Vec<f32>,
    /// Rows scaled for one past model.
    recalled_rows: Vec<f32>,
    /// Decision values of the voting past models, one frame's worth each.
    recalled_decisions: Vec<Vec<f32>>,
}

impl Default for Pipeline {
    fn default() -> Self {
        Pipeline::with_limits(FrameLimits::default())
    }
}

/// Every how many rows and columns a frame-wide ground fit samples the disparity (4:
/// 19 200 points of a full 640x480 map, plenty for three plane parameters, and a quarter
/// of the least-squares refits' work at stride 2).
pub const FRAME_PLANE_STRIDE: usize = 4;

/// RANSAC hypotheses of the frame-wide ground fit, out of the near field's `iterations`:
/// a tenth (at least 1; 30 of the default 300). The frame-wide points are mostly
/// ground, so a plausible hypothesis is on it far more often than in a cluttered near
/// field (on KITTI the camera height comes out within 2 cm of a 300-hypothesis fit).
pub fn frame_plane_iterations(iterations: u32) -> u32 {
    (iterations / FRAME_PLANE_ITERATION_SHARE).max(1)
}

/// The near field's hypotheses per frame-wide one ([`frame_plane_iterations`]).
const FRAME_PLANE_ITERATION_SHARE: u32 = 10;

/// What the learning stages produced.
struct Learned {
    /// The own model's support vectors, or why the frame has no model of its own.
    status: Result<u32, Degenerate>,
    /// The own model, for the caller's memory (model memory only).
    model: Option<recall::StoredModel>,
    /// How past models took part, when they did.
    recall: Option<Recall>,
    plane: Option<GroundPlane>,
    /// The frame-wide refit that fixes the ground frame ([`FrameResult::frame_plane`]).
    frame_plane: Option<GroundPlane>,
    counts: LabelCounts,
    weights: Vec<f32>,
}

/// How past models took part in classifying a frame.
struct Recall {
    source: ModelSource,
    models: Vec<MemoryModel>,
    own_weight: f32,
}

/// Adds up to `wanted` obstacle training patches, evenly spaced among the patches wholly
/// above `plane`'s horizon ([`classify::above_horizon`]) that are not training patches
/// already. Such patches are sky, tree crowns, buildings, distant hills: not ground on
/// this plane, whatever they are.
fn add_above_horizon(
    grid: PatchGrid,
    plane: &ground::Plane,
    wanted: usize,
    training: &mut Vec<patches::TrainingPatch>,
) {
    let taken: std::collections::HashSet<usize> = training.iter().map(|p| p.index).collect();
    let candidates: Vec<usize> = (0..grid.len())
        .filter(|&i| {
            !taken.contains(&i)
                && classify::above_horizon(grid, plane, i % grid.patches_x, i / grid.patches_x)
        })
        .collect();
    let step = (candidates.len() as f64 / wanted.max(1) as f64).max(1.0);
    let picked = (0..wanted.min(candidates.len())).map(|k| candidates[(k as f64 * step) as usize]);
    training.extend(picked.map(|index| patches::TrainingPatch { index, label: 1.0 }));
    training.sort_by_key(|p| p.index);
}

/// The training-patch rule of `params`: the paper's, or under the robust profile
/// `patch_rule` ([`patches::Base`]).
fn patch_rule<'a>(params: &Params, basic: &'a [i8], disparity: &'a [f32]) -> patches::Base<'a> {
    if params.robust() && params.patch_rule == PatchRule::NearField {
        patches::Base::NearField {
            basic,
            disparity,
            min_kept: farsight_proto::MIN_LABELLED_PIXELS as usize,
        }
    } else {
        patches::Base::Patch
    }
}

fn degenerate(reason: DegenerateReason, message: String) -> Result<u32, Degenerate> {
    Err(Degenerate { reason, message })
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    /// A pipeline with empty scratch buffers and the default limits.
    pub fn new() -> Self {
        Pipeline::default()
    }

    /// A pipeline refusing images of more than `max_pixels` pixels (the default memory
    /// budget).
    pub fn with_max_pixels(max_pixels: u64) -> Self {
        Pipeline::with_limits(FrameLimits {
            max_pixels,
            ..FrameLimits::default()
        })
    }

    /// The limits this pipeline refuses frames over.
    pub fn limits(&self) -> FrameLimits {
        self.limits
    }

    /// A pipeline refusing frames over `limits`.
    pub fn with_limits(limits: FrameLimits) -> Self {
        Pipeline {
            limits,
            matcher: single_threaded_matcher(),
            grey_left: Vec::new(),
            grey_right: Vec::new(),
            disparity: Vec::new(),
            ground: ground::GroundScratch::default(),
            frame_ground: ground::GroundScratch::default(),
            labels: Vec::new(),
            basic_labels: Vec::new(),
            scores: Vec::new(),
            training: Vec::new(),
            feature_scratch: features::FeatureScratch::default(),
            features: Vec::new(),
            train_rows: Vec::new(),
            train_labels: Vec::new(),
            decisions: Vec::new(),
            smoothed: Vec::new(),
            codes: Vec::new(),
            costmap: costmap::CostmapScratch::default(),
            raw_features: Vec::new(),
            recalled_rows: Vec::new(),
            recalled_decisions: Vec::new(),
        }
    }

    /// Splits a stereo pair's match into `bands` row bands, run on rayon's current pool
    /// (the default 1: the calling thread alone, as the service's workers run, one
    /// pipeline per core). With more bands an idle core can take part of one frame,
    /// which shortens its latency; the bands overlap, so the disparity depends slightly
    /// on their count (never on scheduling).
    pub fn set_stereo_bands(&mut self, bands: usize) {
        self.matcher.set_threads(bands.max(1));
    }

    /// Runs one full learning cycle on `input` with `params`, without model memory.
    pub fn run(&mut self, input: &Input<'_>, params: &Params) -> Result<FrameResult, FrameError> {
        self.run_with_memory(input, params, &[], &|| false)
            .map(|(result, _)| result)
    }

    /// [`Pipeline::run`] with the vehicle's past models, newest first (used as parameter
    /// `memory` says; [`recall`]). Returns the result and, when `memory` is on and the
    /// frame trained a model of its own, that model for the caller to keep.
    ///
    /// `abandoned` is asked at every stage boundary; once it says true the run stops
    /// there with [`FrameError::Abandoned`] (a timed-out request frees its worker).
    pub fn run_with_memory(
        &mut self,
        input: &Input<'_>,
        params: &Params,
        bank: &[recall::Recalled],
        abandoned: &dyn Fn() -> bool,
    ) -> Result<(FrameResult, Option<recall::StoredModel>), FrameError> {
        params.validate()?;
        check_camera(&input.camera)?;
        check_buffers(&input.images)?;
        let image = input.images.reference();
        let needed = check_size(
            image.width as u32,
            image.height as u32,
            input.images.kind(),
            params,
            self.limits,
        )?;
        let outcome = self.run_within_budget(input, params, bank, abandoned);
        if needed > budget::KEEP_SCRATCH_BYTES {
            self.free_scratch();
        }
        outcome
    }

    /// Frees every scratch buffer (a fresh pipeline with the same limits), and returns
    /// what the allocator can of it to the system.
    fn free_scratch(&mut self) {
        let bands = self.matcher.threads();
        *self = Pipeline::with_limits(self.limits);
        self.set_stereo_bands(bands);
        // glibc keeps freed memory below its mmap threshold (up to 32 MiB a block) in
        // its arenas; `malloc_trim` hands it back. It only reads and edits the
        // allocator's own state, under its locks: sound from any thread at any time.
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        unsafe {
            libc::malloc_trim(0);
        }
    }

    /// [`Pipeline::run_with_memory`] once the parameters, the camera and the buffers are
    /// checked and the frame is known to fit the budget.
    fn run_within_budget(
        &mut self,
        input: &Input<'_>,
        params: &Params,
        bank: &[recall::Recalled],
        abandoned: &dyn Fn() -> bool,
    ) -> Result<(FrameResult, Option<recall::StoredModel>), FrameError> {
        let start = Instant::now();
        let checkpoint = |stage: &'static str| {
            if abandoned() {
                Err(FrameError::Abandoned { stage })
            } else {
                Ok(())
            }
        };
        let camera = input.camera;
        let mut timings = Timings::default();
        let (image, given_disparity) = match input.images {
            Images::Stereo { left, right } => {
                checkpoint("stereo")?;
                let t = Instant::now();
                stereo::rgb_to_grey(left.data, &mut self.grey_left);
                stereo::rgb_to_grey(right.data, &mut self.grey_right);
                self.matcher.compute_at_scale(
                    &SgmParams::from_params(params),
                    params.stereo_scale(),
                    &self.grey_left,
                    &self.grey_right,
                    left.width,
                    left.height,
                    &mut self.disparity,
                )?;
                timings.stereo = ms_since(t);
                (left, None)
            }
            Images::Disparity { image, disparity } => (image, Some(disparity.data)),
        };
        // Out of `self` while the stages borrow it mutably; put back at the end.
        let computed = std::mem::take(&mut self.disparity);
        let disparity = given_disparity.unwrap_or(&computed);
        let decoded = DecodedFrame {
            image,
            disparity,
            camera,
        };
        checkpoint("ground")?;
        let mut learned = self.learn(decoded, params, &mut timings, &checkpoint)?;
        if params.memory != Memory::None && !bank.is_empty() {
            checkpoint("memory")?;
            let t = Instant::now();
            learned.recall = self.recall(decoded, params, bank, learned.status.is_ok());
            timings.classify += ms_since(t);
        }
        let grid = PatchGrid::new(image.width, image.height, params.patch_size as usize);
        let plane = learned.plane.as_ref().map(plane_of);
        let mut mask = Vec::new();
        let classified = learned.status.is_ok() || learned.recall.is_some();
        let (support_vectors, degenerate) = match learned.status {
            Ok(support_vectors) => (support_vectors, None),
            Err(why) => (0, Some(why)),
        };
        let (status, decision_values) = if classified {
            checkpoint("classify")?;
            let t = Instant::now();
            if params.robust() && params.coherence_radius > 0 {
                classify::smooth_decisions(
                    &self.decisions,
                    grid,
                    params.coherence_radius as usize,
                    &mut self.smoothed,
                );
                std::mem::swap(&mut self.decisions, &mut self.smoothed);
            }
            classify::patch_codes(&self.decisions, grid, plane.as_ref(), &mut self.codes);
            classify::paint_mask(&self.codes, grid, &mut mask);
            timings.classify += ms_since(t);
            (Status::Ok, self.decisions.clone())
        } else {
            self.codes.clear();
            self.codes.resize(grid.len(), UNKNOWN);
            mask.resize(image.width * image.height, UNKNOWN);
            (Status::Degenerate, Vec::new())
        };
        let (model_source, memory_models, own_weight) = match learned.recall {
            Some(recall) => (Some(recall.source), recall.models, Some(recall.own_weight)),
            None if support_vectors > 0 => (Some(ModelSource::Frame), Vec::new(), Some(1.0)),
            None => (None, Vec::new(), None),
        };
        let frame_plane = learned.frame_plane.as_ref().map(plane_of);
        let costmap = match frame_plane {
            Some(frame_plane) if params.costmap_enabled => {
                checkpoint("costmap")?;
                let t = Instant::now();
                let spec = costmap::GridSpec::from_params(params);
                let input = costmap::CostmapInput {
                    grid,
                    codes: &self.codes,
                    decisions: &decision_values,
                    disparity,
                    plane: frame_plane,
                    camera,
                    spec,
                };
                let mut cells = Vec::new();
                costmap::build_costmap(&input, &mut self.costmap, &mut cells);
                timings.costmap = ms_since(t);
                Some(costmap::to_costmap(spec, cells))
            }
            _ => None,
        };
        self.disparity = computed;
        timings.total = ms_since(start);
        let result = FrameResult {
            vehicle: String::new(),
            seq: 0,
            status,
            degenerate,
            width: image.width as u32,
            height: image.height as u32,
            patch_size: params.patch_size,
            patches_x: grid.patches_x as u32,
            patches_y: grid.patches_y as u32,
            mask,
            decision_values,
            support_vectors,
            feature_names: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            feature_weights: learned.weights,
            ground_plane: learned.plane,
            frame_plane: learned.frame_plane,
            label_counts: learned.counts,
            timings_ms: timings,
            skipped_frames: 0,
            costmap,
            model_source,
            memory_models,
            own_weight,
        };
        Ok((result, learned.model))
    }

    /// Stages 2-7 on a decoded frame: leaves the per-patch decisions in `self.decisions`
    /// and returns the support-vector count, or why the frame is degenerate; stops with
    /// the `checkpoint`'s error at a stage boundary.
    fn learn(
        &mut self,
        frame: DecodedFrame<'_>,
        params: &Params,
        timings: &mut Timings,
        checkpoint: &dyn Fn(&'static str) -> Result<(), FrameError>,
    ) -> Result<Learned, FrameError> {
        let (width, height) = (frame.image.width, frame.image.height);
        let mut learned = Learned {
            status: Ok(0),
            model: None,
            recall: None,
            plane: None,
            frame_plane: None,
            counts: LabelCounts::default(),
            weights: vec![1.0; FEATURE_COUNT],
        };

        // No training patches until the labels stage finds some (past models are scored
        // on them).
        self.training.clear();

        // Ground plane over the near field.
        let t = Instant::now();
        let near_disparity = params.near_disparity(&frame.camera);
        self.ground
            .points
            .collect(frame.disparity, width, near_disparity);
        learned.counts.near_field_pixels = self.ground.points.len() as u32;
        if self.ground.points.len() < ground::MIN_PLANE_POINTS {
            timings.ground = ms_since(t);
            learned.status = degenerate(
                DegenerateReason::NoNearField,
                format!(
                    "{} valid pixels with disparity >= {near_disparity:.2} px (range <= {:.1} m); {} needed",
                    self.ground.points.len(),
                    frame.camera.focal_px * frame.camera.baseline_m / f64::from(near_disparity),
                    ground::MIN_PLANE_POINTS
                ),
            );
            return Ok(learned);
        }
        let (cx_px, cy_px) = frame.camera.principal_point(width, height);
        let config = ground::RansacConfig {
            iterations: params.ransac_iterations,
            inlier_px: params.ransac_inlier_px,
            seed: params.ransac_seed,
            max_tilt_deg: params.max_plane_tilt_deg,
            min_height_m: params.camera_height_min_m,
            max_height_m: params.camera_height_max_m,
            focal_px: frame.camera.focal_px,
            baseline_m: frame.camera.baseline_m,
            cx_px,
            cy_px,
        };
        let fit = ground::fit_ground_plane(&mut self.ground, &config);
        if fit.is_some() && params.costmap_enabled {
            // The ground frame's plane (needed by the cost grid alone, so fitted only when
            // the grid is on): the same fit over every valid pixel of the frame.
            // The near field alone is a narrow band of rows that leaves the plane's slope
            // loose (on KITTI it implies a 1.9 m camera height where the frame-wide fit
            // gives 1.69 m, against the true 1.65 m); LAGR-style frames have little
            // disparity beyond it, and there the two fits agree.
            self.frame_ground
                .points
                .collect_valid(frame.disparity, width, FRAME_PLANE_STRIDE);
            let frame_config = ground::RansacConfig {
                iterations: frame_plane_iterations(config.iterations),
                ..config
            };
            learned.frame_plane = ground::fit_ground_plane(&mut self.frame_ground, &frame_config)
                .map(|fit| ground_plane_of(&fit));
        }
        timings.ground = ms_since(t);
        let Some(fit) = fit else {
            learned.status = degenerate(
                DegenerateReason::NoGroundPlane,
                format!(
                    "no plane with camera height in {}..{} m and tilt <= {} deg among {} near-field pixels",
                    params.camera_height_min_m,
                    params.camera_height_max_m,
                    params.max_plane_tilt_deg,
                    self.ground.points.len()
                ),
            );
            return Ok(learned);
        };
        learned.plane = Some(ground_plane_of(&fit));
        learned.frame_plane = learned.frame_plane.or(learned.plane);

        // Auto labels and training patches.
        checkpoint("labels")?;
        let t = Instant::now();
        labels::basic_labels(
            frame.disparity,
            width,
            &fit.plane,
            near_disparity,
            params.eps_px,
            &mut self.labels,
            &mut self.scores,
        );
        (learned.counts.basic_ground, learned.counts.basic_obstacle) = labels::count(&self.labels);
        let robust = params.robust();
        if robust {
            self.basic_labels.clone_from(&self.labels);
        }
        if params.labeling == Labeling::Confidence {
            labels::confidence_filter(&mut self.labels, &self.scores);
        }
        (learned.counts.kept_ground, learned.counts.kept_obstacle) = labels::count(&self.labels);
        let grid = PatchGrid::new(width, height, params.patch_size as usize);
        let base = patch_rule(params, &self.basic_labels, frame.disparity);
        patches::training_patches(
            &self.labels,
            grid,
            params.min_label_fraction,
            base,
            &mut self.training,
        );
        if robust && params.labeling == Labeling::Confidence && params.min_class_patches > 0 {
            self.feed_starved_classes(
                grid,
                frame.disparity,
                &fit.plane,
                params,
                &mut learned.counts,
            );
        }
        if robust && params.max_class_patches > 0 {
            cap_classes(&mut self.training, params.max_class_patches as usize);
        }
        subsample_evenly(&mut self.training, params.max_training_patches as usize);
        let obstacle = self.training.iter().filter(|p| p.label > 0.0).count() as u32;
        learned.counts.training_obstacle = obstacle;
        learned.counts.training_ground = self.training.len() as u32 - obstacle;
        timings.labels = ms_since(t);
        if self.training.len() < params.min_training_patches as usize {
            learned.status = degenerate(
                DegenerateReason::TooFewTrainingPatches,
                format!(
                    "{} training patches, {} needed",
                    self.training.len(),
                    params.min_training_patches
                ),
            );
            return Ok(learned);
        }
        if obstacle == 0 || learned.counts.training_ground == 0 {
            learned.status = degenerate(
                DegenerateReason::OneClass,
                format!(
                    "training patches: {} ground, {} obstacle",
                    learned.counts.training_ground, obstacle
                ),
            );
            return Ok(learned);
        }

        // Features of every patch, scaled positive and weighted.
        checkpoint("features")?;
        let t = Instant::now();
        features::extract_features(
            frame.image,
            grid,
            &mut self.feature_scratch,
            &mut self.features,
        );
        if robust && params.distance_normalised != Choice::Off {
            self.normalise_distance(grid, &fit.plane, params);
        }
        timings.features = ms_since(t);
        checkpoint("saliency")?;
        let t = Instant::now();
        if params.memory != Memory::None {
            self.raw_features.clone_from(&self.features);
        }
        let scaling = saliency::scale_positive(&mut self.features, FEATURE_COUNT);
        self.gather_training_rows();
        if params.weighting == Weighting::Saliency {
            learned.weights =
                saliency::saliency_weights(&self.train_rows, &self.train_labels, FEATURE_COUNT);
            saliency::weigh_in_place(&mut self.features, &learned.weights);
            saliency::weigh_in_place(&mut self.train_rows, &learned.weights);
        }
        timings.saliency = ms_since(t);

        // SVM on this frame alone, then every patch.
        checkpoint("svm")?;
        let t = Instant::now();
        let svm_params = svm::SvmParams::of(params, &self.train_rows, FEATURE_COUNT);
        let model = svm::train(
            &self.train_rows,
            FEATURE_COUNT,
            &self.train_labels,
            &svm_params,
        );
        timings.svm_train = ms_since(t);
        let model = match model {
            Ok(model) => model,
            Err(e @ svm::SvmError::OneClass) => {
                learned.status = degenerate(
                    DegenerateReason::OneClass,
                    format!("SVM training failed: {e}"),
                );
                return Ok(learned);
            }
            // The stages hand the trainer consistent, finite rows: this is a bug, not a
            // degenerate scene, and is reported as one.
            Err(e @ svm::SvmError::InvalidInput(_)) => return Err(FrameError::Svm(e)),
        };
        let t = Instant::now();
        self.decisions.clear();
        self.decisions.resize(grid.len(), 0.0);
        model.decision_values(&self.features, &mut self.decisions);
        timings.classify = ms_since(t);
        learned.status = Ok(model.support_vector_count() as u32);
        if params.memory != Memory::None {
            learned.model = Some(recall::StoredModel::new(
                model,
                scaling,
                learned.weights.clone(),
            ));
        }
        Ok(learned)
    }

    /// The robust profile's distance-normalised features ([`perspective`]): applied to
    /// `self.features` when `distance_normalised` is `on`, or `auto` and the frame's
    /// self-validation ([`validate`]) scores them above the plain ones.
    fn normalise_distance(&mut self, grid: PatchGrid, plane: &ground::Plane, params: &Params) {
        let reference: Vec<usize> = self.training.iter().map(|p| p.index).collect();
        let Some(shifts) = perspective::octave_shifts(grid, plane, &reference) else {
            return;
        };
        if params.distance_normalised == Choice::On {
            perspective::normalise_scales(&mut self.features, FEATURE_COUNT, &shifts);
            return;
        }
        let Some(split) = validate::split_by_range(&self.training, grid, plane) else {
            return;
        };
        let mut normalised = self.features.clone();
        perspective::normalise_scales(&mut normalised, FEATURE_COUNT, &shifts);
        let score =
            |features: &[f32]| validate::held_out_score(features, &self.training, &split, params);
        if let (Some(plain), Some(with)) = (score(&self.features), score(&normalised))
            && with > plain
        {
            self.features = normalised;
        }
    }

    /// The robust profile's training-set floor: a class the confidence filter left with
    /// fewer than `min_class_patches` training patches takes its basic (eq. 1) labels
    /// back, and the patches are chosen again. The filter keeps the pixels farthest from
    /// the eq. 1 threshold; where the near field is small that can be a few dozen patches
    /// of a class, too few to learn its look from. The kept-label counts then include the
    /// restored pixels. When obstacles are still short and `horizon_prior` is on, patches
    /// wholly above the plane's horizon, which cannot be ground on it, make up the
    /// difference ([`add_above_horizon`]): a near field of open ground then still trains
    /// a model that tells ground from what is not.
    fn feed_starved_classes(
        &mut self,
        grid: PatchGrid,
        disparity: &[f32],
        plane: &ground::Plane,
        params: &Params,
        counts: &mut LabelCounts,
    ) {
        let floor = params.min_class_patches as usize;
        let obstacle = self.training.iter().filter(|p| p.label > 0.0).count();
        let ground = self.training.len() - obstacle;
        let starved = |class: i8| match class {
            labels::POSITIVE => obstacle < floor,
            _ => ground < floor,
        };
        let restore = [labels::POSITIVE, labels::NEGATIVE].map(starved);
        if !restore.contains(&true) {
            return;
        }
        for (kept, &basic) in self.labels.iter_mut().zip(&self.basic_labels) {
            let class_restored = match basic {
                labels::POSITIVE => restore[0],
                labels::NEGATIVE => restore[1],
                _ => false,
            };
            if class_restored {
                *kept = basic;
            }
        }
        (counts.kept_ground, counts.kept_obstacle) = labels::count(&self.labels);
        patches::training_patches(
            &self.labels,
            grid,
            params.min_label_fraction,
            patch_rule(params, &self.basic_labels, disparity),
            &mut self.training,
        );
        let obstacle = self.training.iter().filter(|p| p.label > 0.0).count();
        if params.horizon_prior && obstacle < floor {
            add_above_horizon(grid, plane, floor - obstacle, &mut self.training);
        }
    }

    /// The past models' part in classifying the frame (module [`memory`]): leaves the
    /// decisions to use in `self.decisions` and says how they were made, or `None` when
    /// the frame keeps its own model alone (or stays degenerate).
    fn recall(
        &mut self,
        frame: DecodedFrame<'_>,
        params: &Params,
        bank: &[recall::Recalled],
        has_own: bool,
    ) -> Option<Recall> {
        if params.memory == Memory::Last && has_own {
            return None;
        }
        let grid = PatchGrid::new(
            frame.image.width,
            frame.image.height,
            params.patch_size as usize,
        );
        if !has_own {
            // The learning stages stopped before the features.
            features::extract_features(
                frame.image,
                grid,
                &mut self.feature_scratch,
                &mut self.raw_features,
            );
        }
        let patches = grid.len();
        self.train_labels.clear();
        self.train_labels
            .extend(self.training.iter().map(|p| p.label));
        // Whole-frame decisions of the bank's models, `decided[i]` for bank model `i`
        // (an index into `recalled_decisions`), made once each.
        let mut decided: Vec<Option<usize>> = vec![None; bank.len()];
        let mut made = 0;
        // Decides the whole frame with bank model `i` into the next free slot.
        let decide_frame = |i: usize,
                            made: &mut usize,
                            slots: &mut Vec<Vec<f32>>,
                            rows: &mut Vec<f32>,
                            raw: &[f32]| {
            if slots.len() <= *made {
                slots.push(Vec::new());
            }
            let slot = &mut slots[*made];
            slot.clear();
            slot.resize(patches, 0.0);
            bank[i].model.decide(raw, rows, slot);
            *made += 1;
            *made - 1
        };
        // (index into the bank, score), the voters.
        let chosen: Vec<(usize, f64)> = match params.memory {
            Memory::None => return None,
            Memory::Last => vec![(0, 1.0)],
            Memory::Ensemble if params.memory_k as usize >= bank.len() => {
                // Every model votes unless it scores 0: decide the whole frame with each
                // and score on the training patches' share of it.
                let scores: Vec<Option<f64>> = (0..bank.len())
                    .map(|i| {
                        let slot = decide_frame(
                            i,
                            &mut made,
                            &mut self.recalled_decisions,
                            &mut self.recalled_rows,
                            &self.raw_features,
                        );
                        decided[i] = Some(slot);
                        let on_training: Vec<f32> = self
                            .training
                            .iter()
                            .map(|p| self.recalled_decisions[slot][p.index])
                            .collect();
                        recall::score(&on_training, &self.train_labels)
                    })
                    .collect();
                recall::choose(&scores, params.memory_k as usize)
            }
            Memory::Ensemble => {
                // Score every model on the training patches alone, then decide the whole
                // frame with the chosen few.
                self.train_rows.clear();
                for p in &self.training {
                    self.train_rows.extend_from_slice(
                        &self.raw_features[p.index * FEATURE_COUNT..(p.index + 1) * FEATURE_COUNT],
                    );
                }
                let mut on_training = vec![0.0f32; self.training.len()];
                let scores: Vec<Option<f64>> = bank
                    .iter()
                    .map(|past| {
                        past.model.decide(
                            &self.train_rows,
                            &mut self.recalled_rows,
                            &mut on_training,
                        );
                        recall::score(&on_training, &self.train_labels)
                    })
                    .collect();
                recall::choose(&scores, params.memory_k as usize)
            }
        };
        if chosen.is_empty() {
            return None;
        }
        for &(i, _) in &chosen {
            if decided[i].is_none() {
                decided[i] = Some(decide_frame(
                    i,
                    &mut made,
                    &mut self.recalled_decisions,
                    &mut self.recalled_rows,
                    &self.raw_features,
                ));
            }
        }
        let mut voters: Vec<&[f32]> = chosen
            .iter()
            .map(|&(i, _)| self.recalled_decisions[decided[i].expect("decided")].as_slice())
            .collect();
        let mut weights: Vec<f64> = chosen.iter().map(|&(_, s)| s).collect();
        let own_decisions = std::mem::take(&mut self.decisions);
        if has_own {
            let own: Vec<f32> = self
                .training
                .iter()
                .map(|p| own_decisions[p.index])
                .collect();
            voters.push(&own_decisions);
            weights.push(recall::score(&own, &self.train_labels).unwrap_or(1.0));
        }
        self.decisions.resize(patches, 0.0);
        let normalised = if params.memory == Memory::Last {
            self.decisions.copy_from_slice(voters[0]);
            vec![1.0]
        } else {
            recall::combine(&voters, &weights, &mut self.decisions)
        };
        let models = chosen
            .iter()
            .zip(&normalised)
            .map(|(&(i, _), &w)| MemoryModel {
                age_frames: bank[i].age_frames,
                support_vectors: bank[i].model.support_vectors(),
                weight: w as f32,
            })
            .collect();
        Some(Recall {
            source: if has_own {
                ModelSource::FrameAndMemory
            } else {
                ModelSource::Memory
            },
            models,
            own_weight: if has_own {
                normalised[chosen.len()] as f32
            } else {
                0.0
            },
        })
    }

    /// Copies the training patches' feature rows and labels into the training buffers.
    fn gather_training_rows(&mut self) {
        self.train_rows.clear();
        self.train_labels.clear();
        for p in &self.training {
            self.train_rows.extend_from_slice(
                &self.features[p.index * FEATURE_COUNT..(p.index + 1) * FEATURE_COUNT],
            );
            self.train_labels.push(p.label);
        }
    }
}

/// Checks a `width x height` frame of shape `input` against `limits`: its pixels, then
/// its memory bound ([`budget::frame_bytes`] with `params`), which it returns. `part`
/// names the reference image in the error.
pub fn check_size(
    width: u32,
    height: u32,
    input: budget::Input,
    params: &Params,
    limits: FrameLimits,
) -> Result<u64, FrameError> {
    if width as u64 * height as u64 > limits.max_pixels {
        let part = match input {
            budget::Input::Stereo => "left",
            budget::Input::Disparity => "image",
        };
        let source = PixelError::TooLarge {
            width: width as u64,
            height: height as u64,
            limit: limits.max_pixels,
        };
        return Err(FrameError::Image { part, source });
    }
    let needed = budget::frame_bytes(width, height, input, params);
    if needed > limits.max_frame_bytes {
        return Err(FrameError::OverBudget {
            needed,
            limit: limits.max_frame_bytes,
        });
    }
    Ok(needed)
}

/// Refuses a camera whose geometry cannot turn metres into disparity: a focal length or
/// baseline that is not positive and finite, or a non-finite principal point.
pub fn check_camera(camera: &Camera) -> Result<(), FrameError> {
    let positive = |x: f64| x > 0.0 && x.is_finite();
    if !positive(camera.focal_px) || !positive(camera.baseline_m) {
        return Err(FrameError::Camera(format!(
            "focal_px {} and baseline_m {} must be positive",
            camera.focal_px, camera.baseline_m
        )));
    }
    for (name, value) in [("cx_px", camera.cx_px), ("cy_px", camera.cy_px)] {
        if let Some(value) = value.filter(|v| !v.is_finite()) {
            return Err(FrameError::Camera(format!("{name} {value} must be finite")));
        }
    }
    Ok(())
}

/// Checks that every buffer of `images` holds what its size makes and that the second
/// image (right, or disparity) is the reference's size.
fn check_buffers(images: &Images<'_>) -> Result<(), FrameError> {
    let rgb = |part, image: Rgb8<'_>| length(part, image.width, image.height, 3, image.data.len());
    match *images {
        Images::Stereo { left, right } => {
            rgb("left", left)?;
            rgb("right", right)?;
            same_size("right", left, right.width, right.height)
        }
        Images::Disparity { image, disparity } => {
            rgb("image", image)?;
            let DisparityView {
                width,
                height,
                data,
            } = disparity;
            length("disparity", width, height, 1, data.len())?;
            same_size("disparity", image, width, height)
        }
    }
}

fn length(
    part: &'static str,
    width: usize,
    height: usize,
    channels: usize,
    got: usize,
) -> Result<(), FrameError> {
    let expected = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(channels));
    if expected == Some(got) {
        Ok(())
    } else {
        Err(FrameError::BufferLength {
            part,
            width,
            height,
            expected: expected.unwrap_or(usize::MAX),
            got,
        })
    }
}

/// The plane of a wire-form fit.
fn plane_of(p: &GroundPlane) -> ground::Plane {
    ground::Plane {
        a: p.a,
        b: p.b,
        c: p.c,
    }
}

/// The wire form of a fit.
fn ground_plane_of(fit: &ground::GroundFit) -> GroundPlane {
    GroundPlane {
        a: fit.plane.a,
        b: fit.plane.b,
        c: fit.plane.c,
        inliers: fit.inliers as u32,
        camera_height_m: fit.camera_height_m,
        tilt_deg: fit.tilt_deg,
    }
}

/// A matcher on the calling thread alone: the service runs one pipeline per core, so a
/// frame never fans out across threads of its own.
fn single_threaded_matcher() -> SgmMatcher {
    let mut matcher = SgmMatcher::default();
    matcher.set_threads(1);
    matcher
}

/// Keeps at most `max` evenly spaced elements, in order.
fn subsample_evenly<T: Copy>(items: &mut Vec<T>, max: usize) {
    let n = items.len();
    if n <= max {
        return;
    }
    for k in 0..max {
        items[k] = items[k * n / max];
    }
    items.truncate(max);
}

/// Keeps at most `cap` training patches of each class, evenly spaced within the class in
/// grid order (the robust profile's `max_class_patches`).
fn cap_classes(training: &mut Vec<patches::TrainingPatch>, cap: usize) {
    let mut obstacles: Vec<_> = training.iter().copied().filter(|p| p.label > 0.0).collect();
    let mut ground: Vec<_> = training
        .iter()
        .copied()
        .filter(|p| p.label <= 0.0)
        .collect();
    if obstacles.len() <= cap && ground.len() <= cap {
        return;
    }
    subsample_evenly(&mut obstacles, cap);
    subsample_evenly(&mut ground, cap);
    training.clear();
    training.extend(obstacles);
    training.extend(ground);
    training.sort_by_key(|p| p.index);
}

fn same_size(
    part: &'static str,
    reference: Rgb8<'_>,
    width: usize,
    height: usize,
) -> Result<(), FrameError> {
    if (reference.width, reference.height) == (width, height) {
        Ok(())
    } else {
        Err(FrameError::SizeMismatch {
            part,
            width: reference.width,
            height: reference.height,
            got_width: width,
            got_height: height,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsampling_keeps_even_spacing() {
        let mut v: Vec<u32> = (0..10).collect();
        subsample_evenly(&mut v, 4);
        assert_eq!(v, [0, 2, 5, 7]);
        let mut short = vec![1, 2];
        subsample_evenly(&mut short, 4);
        assert_eq!(short, [1, 2]);
    }

    #[test]
    fn the_class_cap_thins_each_class_alone_and_keeps_grid_order() {
        let patch = |index, label| patches::TrainingPatch { index, label };
        // Obstacles at 0..8, ground at 8..10.
        let mut training: Vec<_> = (0..10)
            .map(|i| patch(i, if i < 8 { 1.0 } else { -1.0 }))
            .collect();
        cap_classes(&mut training, 4);
        let kept: Vec<(usize, f64)> = training.iter().map(|p| (p.index, p.label)).collect();
        assert_eq!(
            kept,
            [(0, 1.0), (2, 1.0), (4, 1.0), (6, 1.0), (8, -1.0), (9, -1.0)]
        );
    }

    #[test]
    fn the_horizon_prior_adds_only_patches_above_the_horizon() {
        // d = v - 20 on a 10x40 image of 10x10 patches: rows 0 and 1 are above it.
        let plane = ground::Plane {
            a: 0.0,
            b: 1.0,
            c: -20.0,
        };
        let grid = PatchGrid::new(10, 40, 10);
        let mut training = vec![patches::TrainingPatch {
            index: 3,
            label: -1.0,
        }];
        add_above_horizon(grid, &plane, 5, &mut training);
        let got: Vec<(usize, f64)> = training.iter().map(|p| (p.index, p.label)).collect();
        assert_eq!(got, [(0, 1.0), (1, 1.0), (3, -1.0)]);
    }
}
