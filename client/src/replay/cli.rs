//! What `farsight-replay` does with its parsed arguments.

use std::io::Write;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use super::args::{ReplayArgs, SynthArgs};
use super::{FrameProcessor, FrameRecord, Outcome, run_dataset};
use crate::datasets::Dataset;
use crate::datasets::dir::write_dataset;
use crate::datasets::synth::SynthDataset;
use crate::report::summary::{Summary, summarize};
use crate::report::{table, write_reports};

/// Writes `text` to stdout; a closed pipe (`| head`) is not an error.
fn print_stdout(text: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

fn progress_bar(total: u64, hidden: bool) -> ProgressBar {
    if hidden {
        return ProgressBar::hidden();
    }
    // Draws on stderr, and only when it is a terminal.
    let bar = ProgressBar::new(total);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>12} [{bar:32}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// Replays every dataset of `args` through `processor`: prints the tables (or, with
/// `--json`, the JSON summary) on stdout and writes the reports with `--out`. Frames lost
/// on the way (ROS 2 topics may lose some) are counted in the summary and named on
/// stderr, and the run goes on. Then, if any frame failed and `--allow-failures` is not
/// given, returns an error naming how many and the first failure with its causes (the
/// binary exits 1).
pub fn run_replay(
    args: &ReplayArgs,
    processor: &mut dyn FrameProcessor,
) -> anyhow::Result<Summary> {
    let config = args.config().context("bad parameters")?;
    let mut datasets: Vec<Box<dyn Dataset>> = Vec::new();
    for spec in &args.datasets {
        datasets.push(
            args.open_dataset(spec)
                .with_context(|| format!("dataset `{spec}`"))?,
        );
    }
    let frames_of = |d: &dyn Dataset| config.max_frames.map_or(d.len(), |n| n.min(d.len()));
    let total: usize = datasets
        .iter()
        .map(|d| frames_of(d.as_ref()) * config.rows.len())
        .sum();
    let bar = progress_bar(total as u64, args.no_progress);
    let mut runs = Vec::new();
    for dataset in &mut datasets {
        bar.set_message(dataset.name().to_owned());
        let run = run_dataset(dataset.as_mut(), processor, &config, &mut |_| bar.inc(1))
            .with_context(|| format!("replaying {}", dataset.name()))?;
        runs.push(run);
    }
    bar.finish_and_clear();
    let summary = summarize(&processor.describe(), &config.params, &config.rows, &runs);
    if let Some(out) = &args.out {
        write_reports(out, &summary, &runs)
            .map_err(|(path, e)| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    let text = if args.json {
        serde_json::to_string_pretty(&summary)? + "\n"
    } else {
        let mut text = table::render_text(&summary);
        if let Some(out) = &args.out {
            text += &format!("Reports in {}\n", out.display());
        }
        text
    };
    print_stdout(&text)?;
    let lost: Vec<&FrameRecord> = runs
        .iter()
        .flat_map(|run| &run.records)
        .filter(|r| matches!(r.outcome, Outcome::Lost(_)))
        .collect();
    if let Some(first) = lost.first() {
        // A stream that may lose frames lost some: said, counted (`lost` in the summary),
        // and not a failure of the run.
        eprintln!(
            "{} frame runs lost on the way and not scored; the first, {} {} ({}): {}",
            lost.len(),
            first.dataset,
            first.frame,
            first.row,
            first.outcome.detail(),
        );
    }
    let failed: Vec<&FrameRecord> = runs
        .iter()
        .flat_map(|run| &run.records)
        .filter(|r| matches!(r.outcome, Outcome::Error(_)))
        .collect();
    if let (Some(first), false) = (failed.first(), args.allow_failures) {
        let total: usize = runs.iter().map(|run| run.records.len()).sum();
        anyhow::bail!(
            "{} of {total} frame runs failed (--allow-failures to exit 0 anyway); the first, \
             {} {} ({}): {}",
            failed.len(),
            first.dataset,
            first.frame,
            first.row,
            first.outcome.detail(),
        );
    }
    Ok(summary)
}

/// Writes the synthetic dataset of `args` as a dir dataset; returns the frames written.
pub fn run_synth(args: &SynthArgs) -> anyhow::Result<usize> {
    let mut dataset = SynthDataset::new(args.scenario, args.options());
    let bar = progress_bar(args.frames as u64, false);
    bar.set_message(dataset.name().to_owned());
    let written = write_dataset(&mut dataset, &args.out, None, &mut |n| {
        bar.set_position(n as u64)
    })
    .with_context(|| format!("writing {}", args.out.display()))?;
    bar.finish_and_clear();
    print_stdout(&format!(
        "Wrote {written} frames of {} to {}\n",
        dataset.name(),
        args.out.display()
    ))?;
    Ok(written)
}
