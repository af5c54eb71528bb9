//! The results laid out like the paper's Tables I and II, our numbers beside the paper's.
//!
//! With the ablation rows, Table I compares `basic` with `confidence` and Table II
//! `basic` (no feature biasing) with `confidence+saliency` (feature biasing), as in the
//! paper. Otherwise one table lists the rows that ran. Each dataset is a column; the
//! paper's number for that column (matched by `DS1`..`DS4` in the dataset name) follows in
//! brackets.

use super::summary::{RowSummary, Summary};

/// One block of a table: a caption and the row it shows.
#[derive(Debug, Clone, Copy)]
pub struct TableRow<'a> {
    /// Caption, e.g. `SSL with basic auto labeling`.
    pub caption: &'a str,
    /// Name of the replay row.
    pub row: &'a str,
}

/// A table's title and rows.
#[derive(Debug, Clone)]
pub struct TableSpec<'a> {
    /// Title line.
    pub title: String,
    /// Rows, in order.
    pub rows: Vec<TableRow<'a>>,
}

/// The tables to print for the rows that ran.
pub fn table_specs(summary: &Summary) -> Vec<TableSpec<'_>> {
    let has = |name: &str| summary.rows.iter().any(|r| r.name == name);
    let mut specs = Vec::new();
    if has("basic") && has("confidence") {
        specs.push(TableSpec {
            title: "Table I. Confidence-based auto labeling".into(),
            rows: vec![
                TableRow {
                    caption: "SSL with basic auto labeling",
                    row: "basic",
                },
                TableRow {
                    caption: "SSL with confidence-based auto labeling",
                    row: "confidence",
                },
            ],
        });
    }
    if has("basic") && has("confidence+saliency") {
        specs.push(TableSpec {
            title: "Table II. Biologically based feature biasing".into(),
            rows: vec![
                TableRow {
                    caption: "SSL with no feature biasing",
                    row: "basic",
                },
                TableRow {
                    caption: "SSL with feature biasing",
                    row: "confidence+saliency",
                },
            ],
        });
    }
    let memory_rows = ["confidence+saliency+last", "confidence+saliency+ensemble"];
    if has("confidence+saliency") && memory_rows.iter().any(|r| has(r)) {
        let mut rows = vec![TableRow {
            caption: "per frame (the paper)",
            row: "confidence+saliency",
        }];
        for (caption, row) in [
            ("degenerate frames use the last model", memory_rows[0]),
            ("ensemble of past models", memory_rows[1]),
        ] {
            if has(row) {
                rows.push(TableRow { caption, row });
            }
        }
        specs.push(TableSpec {
            title: "Model memory (ours; not in the paper)".into(),
            rows,
        });
    }
    if has("confidence+saliency") && has("robust") {
        specs.push(TableSpec {
            title: "The default cycle (ours; not in the paper)".into(),
            rows: vec![
                TableRow {
                    caption: "the paper's cycle (profile paper)",
                    row: "confidence+saliency",
                },
                TableRow {
                    caption: "the default cycle (profile robust)",
                    row: "robust",
                },
            ],
        });
    }
    if specs.is_empty() {
        specs.push(TableSpec {
            title: "Results".into(),
            rows: summary
                .rows
                .iter()
                .map(|r| TableRow {
                    caption: &r.name,
                    row: &r.name,
                })
                .collect(),
        });
    }
    specs
}

/// A fraction as a percentage with one decimal, `-` when undefined.
pub fn percent(value: Option<f64>) -> String {
    value.map_or("-".into(), |v| format!("{:.1}%", 100.0 * v))
}

fn number(value: Option<f64>, decimals: usize) -> String {
    value.map_or("-".into(), |v| format!("{v:.decimals$}"))
}

/// The lines of one table block: `(label, one cell per dataset)`.
pub fn block_lines(summary: &Summary, row: &str) -> Vec<(&'static str, Vec<String>)> {
    let cells = |f: &dyn Fn(&RowSummary) -> String| -> Vec<String> {
        summary
            .datasets
            .iter()
            .map(|d| d.rows.iter().find(|r| r.row == row).map_or("-".into(), f))
            .collect()
    };
    let with_paper = |ours: String, paper: Option<String>| match paper {
        Some(p) => format!("{ours} [{p}]"),
        None => ours,
    };
    vec![
        (
            "G-means, all",
            cells(&|r| {
                with_paper(
                    percent(r.g_mean_all),
                    r.paper_g_mean.map(|p| percent(Some(p))),
                )
            }),
        ),
        ("G-means, far field", cells(&|r| percent(r.g_mean_far))),
        (
            "worst frame, far field",
            cells(&|r| {
                r.worst_frame_far.as_ref().map_or("-".into(), |w| {
                    format!("{} ({})", percent(Some(w.g_mean)), w.frame)
                })
            }),
        ),
        ("G-means, ground grid", cells(&|r| percent(r.g_mean_grid))),
        ("grid coverage", cells(&|r| percent(r.coverage_grid))),
        (
            "No. of SVs",
            cells(&|r| {
                with_paper(
                    number(r.mean_support_vectors, 1),
                    r.paper_support_vectors.map(|p| p.to_string()),
                )
            }),
        ),
        (
            "ms per frame (service)",
            cells(&|r| number(r.mean_server_ms, 1)),
        ),
        ("coverage, all", cells(&|r| percent(r.coverage_all))),
        (
            "frames ok/degenerate/error/lost",
            cells(&|r| format!("{}/{}/{}/{}", r.ok, r.degenerate, r.errors, r.lost)),
        ),
        (
            "frames with a mask (from memory)",
            cells(&|r| format!("{} ({})", percent(r.frame_coverage), r.from_memory)),
        ),
        (
            "class flips, frame to frame",
            cells(&|r| percent(r.flip_rate)),
        ),
    ]
}

/// Column headers: the dataset name and, when it has one, its paper column.
pub fn column_headers(summary: &Summary) -> Vec<String> {
    summary
        .datasets
        .iter()
        .map(|d| match d.paper_column {
            Some(c) => format!("{} ({c})", d.name),
            None => d.name.clone(),
        })
        .collect()
}

/// Renders every table as plain text.
pub fn render_text(summary: &Summary) -> String {
    let headers = column_headers(summary);
    let mut out = String::new();
    for spec in table_specs(summary) {
        let blocks: Vec<_> = spec
            .rows
            .iter()
            .map(|r| (r.caption, block_lines(summary, r.row)))
            .collect();
        let label_width = blocks
            .iter()
            .flat_map(|(caption, lines)| {
                std::iter::once(caption.len()).chain(lines.iter().map(|(l, _)| l.len() + 2))
            })
            .max()
            .unwrap_or(0);
        let widths: Vec<usize> = (0..headers.len())
            .map(|c| {
                blocks
                    .iter()
                    .flat_map(|(_, lines)| lines.iter().map(move |(_, cells)| cells[c].len()))
                    .chain([headers[c].len()])
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        out.push_str(&format!("{}: ours [paper]\n", spec.title));
        out.push_str(&format!("{:label_width$}", ""));
        for (h, w) in headers.iter().zip(&widths) {
            out.push_str(&format!("  {h:>w$}"));
        }
        out.push('\n');
        for (caption, lines) in &blocks {
            out.push_str(caption);
            out.push('\n');
            for (label, cells) in lines {
                out.push_str(&format!("{:label_width$}", format!("  {label}")));
                for (cell, w) in cells.iter().zip(&widths) {
                    out.push_str(&format!("  {cell:>w$}"));
                }
                out.push('\n');
            }
        }
        out.push('\n');
    }
    out
}
