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
//! **Parameters.** The base [`Params`] are the defaults with the command line's `--set`
//! applied; each row then sets `labeling` and `weighting`. A dataset's own per-frame
//! overrides (a dir dataset's `[pipeline]` table) apply on top, except for the keys the
//! command line sets explicitly ([`ReplayConfig::explicit_keys`]): the command line wins.

pub mod args;
pub mod cli;
mod processor;
mod remote;

use std::path::PathBuf;
use std::time::Instant;

use farsight_proto::{FrameImages, FrameResult, Labeling, Params, Status, Weighting, pixels};
use serde::Serialize;

use crate::datasets::{Dataset, DatasetError};
use crate::metrics::{self, FrameScore};
use crate::report::overlay::{self, OverlayRef};

#[cfg(feature = "embedded")]
pub use processor::EmbeddedProcessor;
pub use processor::{FrameProcessor, ProcessError};
pub use remote::{LatencyReport, RemoteProcessor};

/// One configuration of the learning cycle compared in the report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Row {
    /// Row name: `basic`, `confidence`, `confidence+saliency` or `basic+saliency`.
    pub name: String,
    /// Auto-labelling method.
    pub labeling: Labeling,
    /// Feature weighting.
    pub weighting: Weighting,
}

impl Row {
    /// The row of a labeling and weighting, named after them.
    pub fn new(labeling: Labeling, weighting: Weighting) -> Row {
        let name = match weighting {
            Weighting::None => labeling.to_string(),
            Weighting::Saliency => format!("{labeling}+saliency"),
        };
        Row {
            name,
            labeling,
            weighting,
        }
    }

    /// The paper's ablation: basic, confidence, confidence + saliency (Tables I and II).
    pub fn ablation() -> Vec<Row> {
        vec![
            Row::new(Labeling::Basic, Weighting::None),
            Row::new(Labeling::Confidence, Weighting::None),
            Row::new(Labeling::Confidence, Weighting::Saliency),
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
}

impl Outcome {
    /// `ok`, `degenerate` or `error`.
    pub fn status(&self) -> &'static str {
        match self {
            Outcome::Ok => "ok",
            Outcome::Degenerate(_) => "degenerate",
            Outcome::Error(_) => "error",
        }
    }

    /// The degenerate reason or error message, empty for `ok`.
    pub fn detail(&self) -> &str {
        match self {
            Outcome::Ok => "",
            Outcome::Degenerate(s) | Outcome::Error(s) => s,
        }
    }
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
    /// Support vectors of the frame's SVM (0 unless `ok`).
    pub support_vectors: u32,
    /// The service's own time for the whole cycle, milliseconds.
    pub server_ms: f64,
    /// Wall-clock time of the call (including transport for remote processors), ms.
    pub wall_ms: f64,
    /// Score against the hand labels, when the frame has them and a result came back.
    pub score: Option<FrameScore>,
    /// Where the far field came from.
    pub far_field_source: FarFieldSource,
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

/// Replays `dataset` through `processor` with every row of `config`; `on_record` is
/// called after each frame and row (for a progress bar).
pub fn run_dataset(
    dataset: &mut dyn Dataset,
    processor: &mut dyn FrameProcessor,
    config: &ReplayConfig,
    on_record: &mut dyn FnMut(&FrameRecord),
) -> Result<DatasetRun, ReplayError> {
    let name = dataset.name().to_owned();
    let frames = config
        .max_frames
        .map_or(dataset.len(), |n| n.min(dataset.len()));
    let sampled = if config.overlay_dir.is_some() {
        sampled_frames(frames, config.overlays)
    } else {
        Vec::new()
    };
    let mut records = Vec::with_capacity(frames * config.rows.len());
    let mut overlays = Vec::new();
    let mut far_field = Vec::new();
    for index in 0..frames {
        let mut labeled = dataset.frame(index)?;
        labeled
            .frame
            .overrides
            .retain(|key, _| !config.explicit_keys.iter().any(|k| k == key));
        let frame_error = |message: String| ReplayError::Frame {
            dataset: name.clone(),
            frame: labeled.name.clone(),
            message,
        };
        let mut effective = config.params.clone();
        effective
            .apply_overrides(&labeled.frame.overrides)
            .map_err(|e| frame_error(e.to_string()))?;
        let (disparity, source) = far_field_disparity(dataset, index, &labeled.frame.images)
            .map_err(|e| match e {
                FarFieldError::Dataset(e) => ReplayError::Dataset(e),
                FarFieldError::Decode(m) => frame_error(m),
            })?;
        let near = metrics::near_disparity(&labeled.frame.camera, effective.near_range_m);
        let pixels_of_frame = labeled.labels.as_ref().map(Vec::len);
        match (&disparity, pixels_of_frame) {
            (Some(d), Some(n)) if d.len() != n => {
                return Err(frame_error(format!(
                    "{} hand labels but a disparity of {} pixels",
                    n,
                    d.len()
                )));
            }
            (Some(d), _) => metrics::far_field_mask(d, near, &mut far_field),
            (None, n) => {
                far_field.clear();
                far_field.resize(n.unwrap_or(0), false);
            }
        }
        let mut masks: Vec<(String, Vec<u8>)> = Vec::new();
        for row in &config.rows {
            let mut params = config.params.clone();
            params.labeling = row.labeling;
            params.weighting = row.weighting;
            let start = Instant::now();
            let result = processor.process(&labeled.frame, &params);
            let wall_ms = start.elapsed().as_secs_f64() * 1e3;
            let mut record = FrameRecord {
                dataset: name.clone(),
                frame: labeled.name.clone(),
                index,
                row: row.name.clone(),
                outcome: Outcome::Ok,
                support_vectors: 0,
                server_ms: 0.0,
                wall_ms,
                score: None,
                far_field_source: source,
            };
            match result {
                Ok(result) => {
                    record.outcome = outcome_of(&result);
                    record.support_vectors = result.support_vectors;
                    record.server_ms = result.timings_ms.total;
                    if let Some(labels) = &labeled.labels {
                        if labels.len() != result.mask.len() {
                            return Err(frame_error(format!(
                                "{} hand labels but a mask of {} pixels",
                                labels.len(),
                                result.mask.len()
                            )));
                        }
                        record.score =
                            Some(metrics::score_pixels(labels, &result.mask, &far_field));
                    }
                    if sampled.contains(&index) {
                        masks.push((row.name.clone(), result.mask));
                    }
                }
                Err(e) => record.outcome = Outcome::Error(e.to_string()),
            }
            on_record(&record);
            records.push(record);
        }
        if let (Some(dir), true) = (&config.overlay_dir, sampled.contains(&index)) {
            let image = match &labeled.frame.images {
                FrameImages::Stereo { left, .. } => left,
                FrameImages::Disparity { image, .. } => image,
            };
            let rgb = pixels::decode_rgb(image, pixels::DEFAULT_MAX_PIXELS)
                .map_err(|e| frame_error(e.to_string()))?;
            let figure = overlay::Figure {
                rgb: &rgb,
                labels: labeled.labels.as_deref(),
                far_field: (source != FarFieldSource::None).then_some(far_field.as_slice()),
                results: &masks,
            };
            let written = overlay::write_figure(dir, &name, &labeled.name, &figure)
                .map_err(|(path, source)| ReplayError::Write { path, source })?;
            overlays.push(written);
        }
    }
    Ok(DatasetRun {
        name,
        frames,
        records,
        overlays,
    })
}
