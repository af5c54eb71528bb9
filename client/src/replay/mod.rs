//! Replaying datasets through a [`FrameProcessor`] and scoring every frame.
//!
//! For each frame of a dataset the replay runs one or more [`Row`]s (a labeling and a
//! weighting: one row normally, the paper's three with `--ablation`), scores each result
//! against the hand labels ([`crate::metrics`]) over all labelled pixels and over the far
//! field, and records a [`FrameRecord`]. Sampled frames are rendered as overlay figures.
//!
//! **Which disparity splits near from far.** The dataset's reference disparity when it
//! has one ([`Dataset::reference_disparity`]: a synthetic scene's exact disparity, a dir
//! dataset's `disp.png` beside a stereo pair); otherwise the frame's own disparity, for
//! image and disparity frames such as LAGR's. A stereo frame without either gets no
//! far-field score (`far_field_source = none`): the server does not return its matcher's
//! disparity.
//!
//! **Scoring in the ground frame.** Where the dataset has a reference disparity (the
//! geometry of the hand labels: a synthetic scene's exact disparity, a dir dataset's
//! `disp.png` beside a stereo pair) and the result carries a cost grid, the hand labels are
//! placed on the result's grid ([`metrics::truth_grid`]) and the grid is scored per cell:
//! G-means over the cells both know, coverage = the share of the labels' cells the grid
//! knows ([`FrameRecord::grid_score`]).
//!
//! **Parameters.** The base [`Params`] are the defaults with the command line's `--set`
//! applied; each row then sets `labeling` and `weighting`. A dataset's own per-frame
//! overrides (a dir dataset's `[pipeline]` table) apply on top, except for the keys the
//! command line sets explicitly ([`ReplayConfig::explicit_keys`]): the command line wins.

pub mod args;
pub mod cli;
mod processor;
#[cfg(feature = "embedded")]
mod record;
mod remote;

use std::collections::VecDeque;
use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, SyncSender, channel, sync_channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use farsight_proto::{
    Frame, FrameImages, FrameResult, Labeling, Memory, ModelSource, Params, Profile, Status,
    Weighting, pixels,
};
use serde::Serialize;

use crate::datasets::{Dataset, DatasetError};
use crate::metrics::{self, FrameScore};
use crate::report::overlay::{self, OverlayRef};

#[cfg(feature = "embedded")]
pub use processor::EmbeddedProcessor;
pub use processor::{FrameProcessor, ProcessError};
#[cfg(feature = "embedded")]
pub use record::RecordingProcessor;
pub use remote::{LatencyReport, RemoteProcessor};

/// One configuration of the learning cycle compared in the report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Row {
    /// Row name: `basic`, `confidence`, `confidence+saliency` or `basic+saliency`, with
    /// `+last` or `+ensemble` when the row uses model memory.
    pub name: String,
    /// Auto-labelling method.
    pub labeling: Labeling,
    /// Feature weighting.
    pub weighting: Weighting,
    /// Model memory.
    pub memory: Memory,
    /// The profile the row runs, when it sets one (the ablation's rows do); otherwise the
    /// replay's parameters decide.
    pub profile: Option<Profile>,
}

impl Row {
    /// The row of a labeling and weighting without model memory, named after them.
    pub fn new(labeling: Labeling, weighting: Weighting) -> Row {
        let name = match weighting {
            Weighting::None => labeling.to_string(),
            Weighting::Saliency => format!("{labeling}+saliency"),
        };
        Row {
            name,
            labeling,
            weighting,
            memory: Memory::None,
            profile: None,
        }
    }

    /// The row under profile `profile`.
    pub fn with_profile(mut self, profile: Profile) -> Row {
        self.profile = Some(profile);
        self
    }

    /// Sets what the row decides in `params`.
    pub fn apply(&self, params: &mut Params) {
        params.labeling = self.labeling;
        params.weighting = self.weighting;
        params.memory = self.memory;
        if let Some(profile) = self.profile {
            params.profile = profile;
        }
    }

    /// The row with model memory `memory` (its name gains `+last` or `+ensemble`).
    pub fn with_memory(mut self, memory: Memory) -> Row {
        if memory != Memory::None {
            self.name = format!("{}+{memory}", self.name);
        }
        self.memory = memory;
        self
    }

    /// The paper's ablation under profile `paper`: basic, confidence, confidence +
    /// saliency (Tables I and II), then the last with model memory, `last` and `ensemble`
    /// (ours); and last the default cycle, profile `robust`, as row `robust`.
    pub fn ablation() -> Vec<Row> {
        let paper = Profile::Paper;
        let full = Row::new(Labeling::Confidence, Weighting::Saliency);
        let mut robust = full.clone().with_profile(Profile::Robust);
        robust.name = "robust".into();
        vec![
            Row::new(Labeling::Basic, Weighting::None).with_profile(paper),
            Row::new(Labeling::Confidence, Weighting::None).with_profile(paper),
            full.clone().with_profile(paper),
            full.clone().with_memory(Memory::Last).with_profile(paper),
            full.with_memory(Memory::Ensemble).with_profile(paper),
            robust,
        ]
    }
}

/// Where a frame's far field came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FarFieldSource {
    /// The dataset's reference (ground-truth) disparity.
    Reference,
    /// The disparity carried by the frame.
    Frame,
    /// No disparity known: no far-field score.
    None,
}

impl FarFieldSource {
    /// The name used in CSV and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            FarFieldSource::Reference => "reference",
            FarFieldSource::Frame => "frame",
            FarFieldSource::None => "none",
        }
    }
}

/// How a frame's processing ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// A model was trained and the image classified.
    Ok,
    /// The service answered with a degenerate result; the reason's name.
    Degenerate(String),
    /// The processor failed; its message.
    Error(String),
    /// The frame was lost on the way (no answer from a stream that may lose frames, as
    /// ROS 2 topics may); its message. Counted, and the replay goes on.
    Lost(String),
}

impl Outcome {
    /// `ok`, `degenerate`, `error` or `lost`.
    pub fn status(&self) -> &'static str {
        match self {
            Outcome::Ok => "ok",
            Outcome::Degenerate(_) => "degenerate",
            Outcome::Error(_) => "error",
            Outcome::Lost(_) => "lost",
        }
    }

    /// The degenerate reason or error message, empty for `ok`.
    pub fn detail(&self) -> &str {
        match self {
            Outcome::Ok => "",
            Outcome::Degenerate(s) | Outcome::Error(s) | Outcome::Lost(s) => s,
        }
    }
}

/// `error` and its causes, `outer: cause: root cause`, each written once (a cause whose
/// text ends its parent's is not repeated): "HTTP transport: error sending request" alone
/// does not say that the connection was refused.
pub fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        let part = cause.to_string();
        if !text.ends_with(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        source = cause.source();
    }
    text
}

/// One frame processed with one row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameRecord {
    /// Dataset name.
    pub dataset: String,
    /// Frame name within the dataset.
    pub frame: String,
    /// Frame index.
    pub index: usize,
    /// Row name.
    pub row: String,
    /// How processing ended.
    pub outcome: Outcome,
    /// Support vectors of the models that classified the frame: its own SVM's and,
    /// with model memory, those of the past models that voted (0 when nothing did).
    pub support_vectors: u32,
    /// Which models classified the frame, when any did.
    pub model_source: Option<ModelSource>,
    /// Class flips against the previous frame of the same row, where both have hand
    /// labels and these agree (see [`metrics::class_flips`]).
    pub flips: Option<metrics::Flips>,
    /// The service's own time for the whole cycle, milliseconds.
    pub server_ms: f64,
    /// Wall-clock time of the call (including transport for remote processors), ms.
    pub wall_ms: f64,
    /// Score against the hand labels, when the frame has them and a result came back.
    pub score: Option<FrameScore>,
    /// Where the far field came from.
    pub far_field_source: FarFieldSource,
    /// Per-cell score of the cost grid against the hand labels placed on it, when the
    /// dataset has a reference disparity and the result a grid.
    pub grid_score: Option<metrics::Confusion>,
}

/// Settings of one replay.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// Base parameters (defaults with `--set` applied); rows set labeling and weighting.
    pub params: Params,
    /// Parameter names the command line set; a frame's overrides of them are dropped.
    pub explicit_keys: Vec<String>,
    /// The rows run on every frame.
    pub rows: Vec<Row>,
    /// At most this many frames per dataset.
    pub max_frames: Option<usize>,
    /// Frames per dataset rendered as overlay figures.
    pub overlays: usize,
    /// Directory for overlay images (`None`: no overlays are written).
    pub overlay_dir: Option<PathBuf>,
    /// Frames processed at once (`--concurrency`; 0 counts as 1).
    pub concurrency: usize,
    /// The replay stops after this many frames in a row failed in every row, as when the
    /// server is gone (`--stop-after-failures`; 0: never stops).
    pub stop_after_failures: usize,
}

/// The records of one dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetRun {
    /// Dataset name.
    pub name: String,
    /// Frames replayed.
    pub frames: usize,
    /// One record per frame and row, frame-major.
    pub records: Vec<FrameRecord>,
    /// Overlay figures written, relative to the output directory.
    pub overlays: Vec<OverlayRef>,
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A dataset frame could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A frame's images could not be decoded for scoring or overlays.
    #[error("frame {frame} of {dataset}: {message}")]
    Frame {
        /// Dataset name.
        dataset: String,
        /// Frame name.
        frame: String,
        /// What is wrong.
        message: String,
    },
    /// A processor could not be forked for another lane.
    #[error("cannot start another lane: {0}")]
    Fork(ProcessError),
    /// Too many frames in a row failed (every row of each): the replay stopped there
    /// instead of trying the rest.
    #[error(
        "stopped at frame {frame} of {dataset}: {failed} frames in a row failed \
         (--stop-after-failures 0 to go on); the last: {cause}"
    )]
    Stopped {
        /// Dataset name.
        dataset: String,
        /// The last frame tried.
        frame: String,
        /// Frames in a row that failed.
        failed: usize,
        /// The last frame's first error, with its causes.
        cause: String,
    },
    /// An overlay image could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Frame indices sampled for overlays: `count` evenly spaced ones among `frames`.
pub fn sampled_frames(frames: usize, count: usize) -> Vec<usize> {
    let count = count.min(frames);
    let mut picked: Vec<usize> = (0..count).map(|i| i * frames / count).collect();
    picked.dedup();
    picked
}

/// Why a frame's far-field disparity could not be had.
enum FarFieldError {
    Dataset(DatasetError),
    Decode(String),
}

/// The disparity that splits a frame's near and far field, and where it came from: the
/// dataset's reference disparity, else the frame's own, else none.
fn far_field_disparity(
    dataset: &mut dyn Dataset,
    index: usize,
    images: &FrameImages,
) -> Result<(Option<Vec<f32>>, FarFieldSource), FarFieldError> {
    if let Some(d) = dataset
        .reference_disparity(index)
        .map_err(FarFieldError::Dataset)?
    {
        return Ok((Some(d), FarFieldSource::Reference));
    }
    match images {
        FrameImages::Disparity { disparity, .. } => {
            let map = pixels::decode_disparity(disparity, pixels::DEFAULT_MAX_PIXELS)
                .map_err(|e| FarFieldError::Decode(e.to_string()))?;
            Ok((Some(map.data), FarFieldSource::Frame))
        }
        FrameImages::Stereo { .. } => Ok((None, FarFieldSource::None)),
    }
}

/// The outcome a result reports; a degenerate reason by its wire name.
fn outcome_of(result: &FrameResult) -> Outcome {
    match (&result.status, &result.degenerate) {
        (Status::Ok, _) => Outcome::Ok,
        (Status::Degenerate, Some(d)) => Outcome::Degenerate(
            serde_json::to_value(d.reason)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default(),
        ),
        (Status::Degenerate, None) => Outcome::Degenerate(String::new()),
    }
}

/// The per-cell score of a result's grid against a frame's hand labels placed on it,
/// when the frame has a reference disparity and the result a grid and a plane.
fn grid_score(
    reference: Option<&[f32]>,
    camera: &farsight_proto::Camera,
    labels: &[u8],
    result: &FrameResult,
) -> Option<metrics::Confusion> {
    let (reference, grid, plane) = (
        reference?,
        result.costmap.as_ref()?,
        result.frame_plane.as_ref()?,
    );
    let width = result.width as usize;
    let truth = metrics::truth_grid(labels, reference, width, camera, plane, grid)?;
    Some(metrics::score_grid(&truth, grid))
}

/// The frame a row sends: the frame itself, or, for a row with model memory among
/// several rows, a copy under the vehicle name `<vehicle>~<row>`: past models are kept per
/// vehicle, and each row must remember its own.
fn row_frame(frame: &Arc<Frame>, row: &Row, rows: usize) -> Arc<Frame> {
    if row.memory == Memory::None || rows == 1 {
        return Arc::clone(frame);
    }
    let mut copy = Frame::clone(frame);
    copy.vehicle = format!("{}~{}", frame.vehicle, row.name);
    Arc::new(copy)
}

/// One frame and row handed to a lane.
struct Job {
    index: usize,
    row: usize,
    frame: Arc<Frame>,
    params: Params,
}

/// A lane's answer to a [`Job`], with the wall-clock time of the call.
struct Done {
    index: usize,
    row: usize,
    result: Result<FrameResult, ProcessError>,
    wall_ms: f64,
}

/// A frame read from the dataset whose rows are out at the lanes.
struct PendingFrame {
    index: usize,
    name: String,
    frame: Arc<Frame>,
    labels: Option<Vec<u8>>,
    far_field: Vec<bool>,
    source: FarFieldSource,
    /// The reference disparity, when the far field came from one (for grid scoring).
    reference: Option<Vec<f32>>,
    /// Per row, once answered.
    done: Vec<Option<Done>>,
}

/// Takes jobs until the queue closes; a panic in the processor becomes that job's error
/// (the lane goes on), so the replay never waits for an answer that cannot come.
fn run_lane(processor: &mut dyn FrameProcessor, jobs: &Mutex<Receiver<Job>>, done: Sender<Done>) {
    loop {
        let job = match jobs.lock().unwrap_or_else(PoisonError::into_inner).recv() {
            Ok(job) => job,
            Err(_) => return,
        };
        let start = Instant::now();
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
            processor.process(&job.frame, &job.params)
        }))
        .unwrap_or_else(|panic| {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Err(ProcessError {
                processor: processor.describe(),
                source: format!("panicked: {message}").into(),
            })
        });
        let answer = Done {
            index: job.index,
            row: job.row,
            result,
            wall_ms: start.elapsed().as_secs_f64() * 1e3,
        };
        if done.send(answer).is_err() {
            return;
        }
    }
}

/// Replays `dataset` through `processor` with every row of `config`; `on_record` is
/// called after each frame and row (for a progress bar), in frame and row order.
///
/// With `config.concurrency` N > 1 the frames go to N lanes (the processor and N - 1
/// [`FrameProcessor::fork`]s, each on a thread of its own) while this thread reads
/// frames ahead and scores the answers in order; at most N + 1 frames are held at once.
/// The records are those of the sequential replay.
pub fn run_dataset(
    dataset: &mut dyn Dataset,
    processor: &mut dyn FrameProcessor,
    config: &ReplayConfig,
    on_record: &mut dyn FnMut(&FrameRecord),
) -> Result<DatasetRun, ReplayError> {
    let lanes = config.concurrency.max(1);
    let mut forks = (1..lanes)
        .map(|_| processor.fork())
        .collect::<Result<Vec<_>, _>>()
        .map_err(ReplayError::Fork)?;
    let (job_tx, job_rx) = sync_channel::<Job>(lanes);
    let job_rx = Mutex::new(job_rx);
    let (done_tx, done_rx) = channel::<Done>();
    std::thread::scope(|scope| {
        let lane_processors =
            std::iter::once(processor).chain(forks.iter_mut().map(|fork| fork.as_mut()));
        for lane in lane_processors {
            let (jobs, done) = (&job_rx, done_tx.clone());
            scope.spawn(move || run_lane(lane, jobs, done));
        }
        drop(done_tx);
        let mut replay = Replay::new(dataset.name().to_owned(), config, on_record);
        let outcome = replay.run(dataset, lanes, &job_tx, &done_rx);
        // Closing the queue ends the lanes (after the job each is on).
        drop(job_tx);
        outcome.map(|frames| replay.finish(frames))
    })
}

/// The scoring side of a replay: reads frames, queues their rows, and turns answers into
/// records and overlays in order.
struct Replay<'a> {
    name: String,
    config: &'a ReplayConfig,
    on_record: &'a mut dyn FnMut(&FrameRecord),
    sampled: Vec<usize>,
    records: Vec<FrameRecord>,
    overlays: Vec<OverlayRef>,
    /// Per row, the previous frame's hand labels and mask (for the class flips).
    previous: Vec<Option<(Vec<u8>, Vec<u8>)>>,
    /// Frames in a row, up to the last recorded, of which every row failed.
    failed_in_a_row: usize,
}

impl<'a> Replay<'a> {
    fn new(
        name: String,
        config: &'a ReplayConfig,
        on_record: &'a mut dyn FnMut(&FrameRecord),
    ) -> Self {
        Replay {
            name,
            config,
            on_record,
            sampled: Vec::new(),
            records: Vec::new(),
            overlays: Vec::new(),
            previous: vec![None; config.rows.len()],
            failed_in_a_row: 0,
        }
    }

    fn finish(self, frames: usize) -> DatasetRun {
        DatasetRun {
            name: self.name,
            frames,
            records: self.records,
            overlays: self.overlays,
        }
    }

    fn frame_error(&self, frame: &str, message: String) -> ReplayError {
        ReplayError::Frame {
            dataset: self.name.clone(),
            frame: frame.to_owned(),
            message,
        }
    }

    /// Replays every frame; returns how many.
    fn run(
        &mut self,
        dataset: &mut dyn Dataset,
        lanes: usize,
        jobs: &SyncSender<Job>,
        answers: &Receiver<Done>,
    ) -> Result<usize, ReplayError> {
        let config = self.config;
        let frames = config
            .max_frames
            .map_or(dataset.len(), |n| n.min(dataset.len()));
        if config.overlay_dir.is_some() {
            self.sampled = sampled_frames(frames, config.overlays);
        }
        self.records.reserve(frames * config.rows.len());
        let mut pending: VecDeque<PendingFrame> = VecDeque::new();
        for index in 0..frames {
            let frame = self.read_frame(dataset, index)?;
            for (row_index, row) in config.rows.iter().enumerate() {
                let mut params = config.params.clone();
                row.apply(&mut params);
                let job = Job {
                    index,
                    row: row_index,
                    frame: row_frame(&frame.frame, row, config.rows.len()),
                    params,
                };
                jobs.send(job).map_err(|_| self.lanes_gone(&frame.name))?;
            }
            pending.push_back(frame);
            while pending.len() > lanes {
                self.finish_oldest(&mut pending, answers)?;
            }
        }
        while !pending.is_empty() {
            self.finish_oldest(&mut pending, answers)?;
        }
        Ok(frames)
    }

    fn lanes_gone(&self, frame: &str) -> ReplayError {
        self.frame_error(frame, "the processing lanes stopped".into())
    }

    /// Reads frame `index` and its far field.
    fn read_frame(
        &self,
        dataset: &mut dyn Dataset,
        index: usize,
    ) -> Result<PendingFrame, ReplayError> {
        let config = self.config;
        let mut labeled = dataset.frame(index)?;
        labeled
            .frame
            .overrides
            .retain(|key, _| !config.explicit_keys.iter().any(|k| k == key));
        farsight_proto::validate_vehicle(&labeled.frame.vehicle)
            .map_err(|e| self.frame_error(&labeled.name, e.to_string()))?;
        let mut effective = config.params.clone();
        effective
            .apply_overrides(&labeled.frame.overrides)
            .map_err(|e| self.frame_error(&labeled.name, e.to_string()))?;
        let (disparity, source) = far_field_disparity(dataset, index, &labeled.frame.images)
            .map_err(|e| match e {
                FarFieldError::Dataset(e) => ReplayError::Dataset(e),
                FarFieldError::Decode(m) => self.frame_error(&labeled.name, m),
            })?;
        let pixels_of_frame = labeled.labels.as_ref().map(Vec::len);
        if let (Some(d), Some(n)) = (&disparity, pixels_of_frame)
            && d.len() != n
        {
            return Err(self.frame_error(
                &labeled.name,
                format!("{} hand labels but a disparity of {} pixels", n, d.len()),
            ));
        }
        // One far field for every row, from the replay's parameters: rows that label
        // different near fields are scored on the same pixels.
        let mut far_field = Vec::new();
        match &disparity {
            Some(d) => {
                let near = effective.near_disparity(&labeled.frame.camera);
                metrics::far_field_mask(d, near, &mut far_field);
            }
            None => far_field.resize(pixels_of_frame.unwrap_or(0), false),
        }
        let reference = disparity.filter(|_| source == FarFieldSource::Reference);
        Ok(PendingFrame {
            index,
            name: labeled.name,
            frame: Arc::new(labeled.frame),
            labels: labeled.labels,
            far_field,
            source,
            reference,
            done: (0..config.rows.len()).map(|_| None).collect(),
        })
    }

    /// Waits for every row of the oldest pending frame, then records and draws it.
    fn finish_oldest(
        &mut self,
        pending: &mut VecDeque<PendingFrame>,
        answers: &Receiver<Done>,
    ) -> Result<(), ReplayError> {
        let Some(first) = pending.front().map(|p| p.index) else {
            return Ok(());
        };
        while pending[0].done.iter().any(Option::is_none) {
            let done = answers
                .recv()
                .map_err(|_| self.lanes_gone(&pending[0].name))?;
            let (offset, row) = (done.index - first, done.row);
            pending[offset].done[row] = Some(done);
        }
        let frame = pending.pop_front().expect("a pending frame");
        self.record(frame)
    }

    /// Scores a frame's answers into records, and draws its overlay if it is sampled.
    fn record(&mut self, pending: PendingFrame) -> Result<(), ReplayError> {
        let sampled = self.sampled.contains(&pending.index);
        let mut masks: Vec<(String, Vec<u8>)> = Vec::new();
        let mut grids: Vec<(String, farsight_proto::Costmap)> = Vec::new();
        for (row_index, (row, done)) in self.config.rows.iter().zip(pending.done).enumerate() {
            let done = done.expect("every row answered");
            let mut record = FrameRecord {
                dataset: self.name.clone(),
                frame: pending.name.clone(),
                index: pending.index,
                row: row.name.clone(),
                outcome: Outcome::Ok,
                support_vectors: 0,
                model_source: None,
                flips: None,
                server_ms: 0.0,
                wall_ms: done.wall_ms,
                score: None,
                far_field_source: pending.source,
                grid_score: None,
            };
            match done.result {
                Ok(result) => {
                    record.outcome = outcome_of(&result);
                    record.support_vectors = result.support_vectors
                        + result
                            .memory_models
                            .iter()
                            .map(|m| m.support_vectors)
                            .sum::<u32>();
                    record.model_source = result.model_source;
                    record.server_ms = result.timings_ms.total;
                    if let Some(labels) = &pending.labels {
                        if labels.len() != result.mask.len() {
                            return Err(self.frame_error(
                                &pending.name,
                                format!(
                                    "{} hand labels but a mask of {} pixels",
                                    labels.len(),
                                    result.mask.len()
                                ),
                            ));
                        }
                        record.score = Some(metrics::score_pixels(
                            labels,
                            &result.mask,
                            &pending.far_field,
                        ));
                        record.grid_score = grid_score(
                            pending.reference.as_deref(),
                            &pending.frame.camera,
                            labels,
                            &result,
                        );
                        let previous = &mut self.previous[row_index];
                        record.flips = previous.as_ref().and_then(|(labels_before, before)| {
                            metrics::class_flips(labels_before, before, labels, &result.mask)
                        });
                        *previous = Some((labels.clone(), result.mask.clone()));
                    }
                    if sampled {
                        grids.extend(result.costmap.map(|grid| (row.name.clone(), grid)));
                        masks.push((row.name.clone(), result.mask));
                    }
                }
                Err(e) if e.is_lost() => record.outcome = Outcome::Lost(error_chain(&e)),
                Err(e) => record.outcome = Outcome::Error(error_chain(&e)),
            }
            (self.on_record)(&record);
            self.records.push(record);
        }
        if let (Some(dir), true) = (&self.config.overlay_dir, sampled) {
            let image = match &pending.frame.images {
                FrameImages::Stereo { left, .. } => left,
                FrameImages::Disparity { image, .. } => image,
            };
            let rgb = pixels::decode_rgb(image, pixels::DEFAULT_MAX_PIXELS)
                .map_err(|e| self.frame_error(&pending.name, e.to_string()))?;
            let figure = overlay::Figure {
                rgb: &rgb,
                labels: pending.labels.as_deref(),
                far_field: (pending.source != FarFieldSource::None)
                    .then_some(pending.far_field.as_slice()),
                results: &masks,
            };
            let written = overlay::write_figure(dir, &self.name, &pending.name, &figure, &grids)
                .map_err(|(path, source)| ReplayError::Write { path, source })?;
            self.overlays.push(written);
        }
        self.stop_after_repeated_failures(&pending.name)
    }

    /// Counts the frame just recorded towards the failures in a row; an error once there
    /// are `stop_after_failures` of them.
    fn stop_after_repeated_failures(&mut self, frame: &str) -> Result<(), ReplayError> {
        let rows = self.config.rows.len();
        let recorded = &self.records[self.records.len() - rows..];
        if recorded.is_empty()
            || !recorded
                .iter()
                .all(|r| matches!(r.outcome, Outcome::Error(_) | Outcome::Lost(_)))
        {
            self.failed_in_a_row = 0;
            return Ok(());
        }
        self.failed_in_a_row += 1;
        let limit = self.config.stop_after_failures;
        if limit == 0 || self.failed_in_a_row < limit {
            return Ok(());
        }
        Err(ReplayError::Stopped {
            dataset: self.name.clone(),
            frame: frame.to_owned(),
            failed: self.failed_in_a_row,
            cause: recorded[0].outcome.detail().to_owned(),
        })
    }
}
