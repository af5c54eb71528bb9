//! The JSON summary: per dataset and row, pooled scores, means and the paper's numbers.
//!
//! A dataset's G-means is computed from its confusion counts pooled over all frames
//! (`g_mean_all`, `g_mean_far`); the mean of the per-frame G-means, over frames where it
//! is defined, is given too (`mean_frame_g_mean_*`). Support vectors and times are means
//! over the frames that returned a result (`ok` or `degenerate`).

use farsight_proto::{Labeling, ModelSource, Params, Weighting};
use serde::Serialize;

use super::overlay::OverlayRef;
use super::paper::{PAPER_COLUMNS, paper_column, paper_row};
use crate::metrics::FrameScore;
use crate::replay::{DatasetRun, FarFieldSource, FrameRecord, Outcome, Row};

/// The whole replay.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// What processed the frames.
    pub processor: String,
    /// The base parameters (each row sets labeling and weighting).
    pub params: Params,
    /// The rows run on every frame.
    pub rows: Vec<Row>,
    /// One entry per dataset, in command-line order.
    pub datasets: Vec<DatasetSummary>,
}

/// One dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetSummary {
    /// Dataset name.
    pub name: String,
    /// The paper column it is compared with (`DS1` ... `DS4`), if any.
    pub paper_column: Option<&'static str>,
    /// Frames replayed.
    pub frames: usize,
    /// Frames whose far field came from a reference disparity, the frame's own, or none.
    pub far_field_sources: FarFieldSources,
    /// One entry per row.
    pub rows: Vec<RowSummary>,
    /// Overlay figures.
    pub overlays: Vec<OverlayRef>,
}

/// Counts of frames by far-field source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FarFieldSources {
    /// From the dataset's reference disparity.
    pub reference: usize,
    /// From the frame's disparity.
    pub frame: usize,
    /// No far field known.
    pub none: usize,
}

/// One row of one dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RowSummary {
    /// Row name.
    pub row: String,
    /// Labeling of the row.
    pub labeling: Labeling,
    /// Weighting of the row.
    pub weighting: Weighting,
    /// Frames with an `ok` result.
    pub ok: usize,
    /// Frames with a degenerate result.
    pub degenerate: usize,
    /// Frames the processor failed on.
    pub errors: usize,
    /// Frames lost on the way (no answer from a stream that may lose frames, such as ROS
    /// 2 topics): neither an error of the service nor scored.
    pub lost: usize,
    /// Of the `ok` frames, those classified by past models alone (model memory).
    pub from_memory: usize,
    /// Frames with a mask: `ok` over all frames of the row.
    pub frame_coverage: Option<f64>,
    /// Class flips between consecutive frames where the hand labels agree, pooled.
    pub flips: crate::metrics::Flips,
    /// The share of those pixels that flipped.
    pub flip_rate: Option<f64>,
    /// Frames with hand labels scored.
    pub scored: usize,
    /// Confusion counts pooled over the scored frames.
    pub score: FrameScore,
    /// G-means of the pooled confusion, all labelled pixels.
    pub g_mean_all: Option<f64>,
    /// G-means of the pooled confusion, far field.
    pub g_mean_far: Option<f64>,
    /// Sensitivity (obstacles found), all pixels.
    pub sensitivity_all: Option<f64>,
    /// Specificity (ground found), all pixels.
    pub specificity_all: Option<f64>,
    /// Fraction of labelled pixels classified, all pixels.
    pub coverage_all: Option<f64>,
    /// Fraction of labelled far-field pixels classified.
    pub coverage_far: Option<f64>,
    /// Frames whose cost grid was scored in the ground frame.
    pub grid_scored: usize,
    /// Per-cell confusion of the cost grids, pooled over those frames.
    pub grid_score: crate::metrics::Confusion,
    /// G-means of the pooled per-cell confusion.
    pub g_mean_grid: Option<f64>,
    /// Share of the hand labels' cells the grids know.
    pub coverage_grid: Option<f64>,
    /// Mean of per-frame G-means (all pixels) where defined.
    pub mean_frame_g_mean_all: Option<f64>,
    /// Mean of per-frame G-means (far field) where defined.
    pub mean_frame_g_mean_far: Option<f64>,
    /// The frame with the lowest far-field G-means, among those where it is defined: a
    /// planner is as good as its worst frame, which a pooled mean hides.
    pub worst_frame_far: Option<WorstFrame>,
    /// Mean support-vector count.
    pub mean_support_vectors: Option<f64>,
    /// Mean service time per frame, ms.
    pub mean_server_ms: Option<f64>,
    /// Mean wall-clock time per frame, ms.
    pub mean_wall_ms: Option<f64>,
    /// The paper's G-means for this row and dataset.
    pub paper_g_mean: Option<f64>,
    /// The paper's support-vector count for this row and dataset.
    pub paper_support_vectors: Option<u32>,
}

/// A row's worst frame on one measure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorstFrame {
    /// The frame's name.
    pub frame: String,
    /// Its G-means.
    pub g_mean: f64,
}

/// The record with the lowest far-field G-means, where any is defined.
fn worst_far(records: &[&FrameRecord]) -> Option<WorstFrame> {
    records
        .iter()
        .filter_map(|r| {
            let g_mean = r.score?.far.gmeans()?;
            Some(WorstFrame {
                frame: r.frame.clone(),
                g_mean,
            })
        })
        .min_by(|a, b| a.g_mean.total_cmp(&b.g_mean))
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Summarises the runs.
pub fn summarize(processor: &str, params: &Params, rows: &[Row], runs: &[DatasetRun]) -> Summary {
    let datasets = runs
        .iter()
        .map(|run| {
            let column = paper_column(&run.name);
            let mut sources = FarFieldSources::default();
            for record in run
                .records
                .iter()
                .filter(|r| Some(&r.row) == rows.first().map(|r| &r.name))
            {
                match record.far_field_source {
                    FarFieldSource::Reference => sources.reference += 1,
                    FarFieldSource::Frame => sources.frame += 1,
                    FarFieldSource::None => sources.none += 1,
                }
            }
            let rows = rows
                .iter()
                .map(|row| {
                    let records: Vec<_> =
                        run.records.iter().filter(|r| r.row == row.name).collect();
                    let count =
                        |f: fn(&Outcome) -> bool| records.iter().filter(|r| f(&r.outcome)).count();
                    let answered: Vec<_> = records
                        .iter()
                        .filter(|r| !matches!(r.outcome, Outcome::Error(_) | Outcome::Lost(_)))
                        .collect();
                    let scores: Vec<FrameScore> = records.iter().filter_map(|r| r.score).collect();
                    let mut score = FrameScore::default();
                    for s in &scores {
                        score.merge(s);
                    }
                    let mut grid_score = crate::metrics::Confusion::default();
                    let grid_scores: Vec<_> = records.iter().filter_map(|r| r.grid_score).collect();
                    for s in &grid_scores {
                        grid_score.merge(s);
                    }
                    let paper = column.and_then(|c| paper_row(&row.name).map(|p| p[c]));
                    let mut flips = crate::metrics::Flips::default();
                    for f in records.iter().filter_map(|r| r.flips.as_ref()) {
                        flips.merge(f);
                    }
                    let ok = count(|o| matches!(o, Outcome::Ok));
                    RowSummary {
                        row: row.name.clone(),
                        labeling: row.labeling,
                        weighting: row.weighting,
                        ok,
                        degenerate: count(|o| matches!(o, Outcome::Degenerate(_))),
                        errors: count(|o| matches!(o, Outcome::Error(_))),
                        lost: count(|o| matches!(o, Outcome::Lost(_))),
                        from_memory: records
                            .iter()
                            .filter(|r| r.model_source == Some(ModelSource::Memory))
                            .count(),
                        frame_coverage: (!records.is_empty())
                            .then(|| ok as f64 / records.len() as f64),
                        flip_rate: flips.rate(),
                        flips,
                        scored: scores.len(),
                        g_mean_all: score.all.gmeans(),
                        g_mean_far: score.far.gmeans(),
                        sensitivity_all: score.all.sensitivity(),
                        specificity_all: score.all.specificity(),
                        coverage_all: score.all.coverage(),
                        coverage_far: score.far.coverage(),
                        grid_scored: grid_scores.len(),
                        g_mean_grid: grid_score.gmeans(),
                        coverage_grid: grid_score.coverage(),
                        grid_score,
                        mean_frame_g_mean_all: mean(scores.iter().filter_map(|s| s.all.gmeans())),
                        mean_frame_g_mean_far: mean(scores.iter().filter_map(|s| s.far.gmeans())),
                        worst_frame_far: worst_far(&records),
                        mean_support_vectors: mean(
                            answered.iter().map(|r| r.support_vectors as f64),
                        ),
                        mean_server_ms: mean(answered.iter().map(|r| r.server_ms)),
                        mean_wall_ms: mean(answered.iter().map(|r| r.wall_ms)),
                        paper_g_mean: paper.map(|p| p.g_mean),
                        paper_support_vectors: paper.map(|p| p.support_vectors),
                        score,
                    }
                })
                .collect();
            DatasetSummary {
                name: run.name.clone(),
                paper_column: column.map(|c| PAPER_COLUMNS[c]),
                frames: run.frames,
                far_field_sources: sources,
                rows,
                overlays: run.overlays.clone(),
            }
        })
        .collect();
    Summary {
        processor: processor.to_owned(),
        params: params.clone(),
        rows: rows.to_vec(),
        datasets,
    }
}
