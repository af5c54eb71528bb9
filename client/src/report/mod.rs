//! Reports of a replay: the per-frame CSV, the JSON summary, overlay figures and an HTML
//! page, plus the text tables printed on the terminal.
//!
//! Files written by [`write_reports`] under the output directory:
//!
//! | file | content |
//! |---|---|
//! | `frames.csv` | one line per frame and row ([`csv`]) |
//! | `summary.json` | [`summary::Summary`] |
//! | `report.html` | the tables and the overlays ([`html`]) |
//! | `overlays/*.png` | figures like the paper's Fig. 1, 3, 4 ([`overlay`]), written during the replay |

pub mod csv;
pub mod html;
pub mod overlay;
pub mod paper;
pub mod summary;
pub mod table;

use std::path::{Path, PathBuf};

use crate::replay::DatasetRun;
use summary::Summary;

/// Writes `frames.csv`, `summary.json` and `report.html` into `out_dir` (created if
/// needed); on failure returns the file and the cause.
pub fn write_reports(
    out_dir: &Path,
    summary: &Summary,
    runs: &[DatasetRun],
) -> Result<(), (PathBuf, std::io::Error)> {
    std::fs::create_dir_all(out_dir).map_err(|e| (out_dir.to_owned(), e))?;
    let write = |name: &str, text: String| {
        let path = out_dir.join(name);
        std::fs::write(&path, text).map_err(|e| (path, e))
    };
    let records: Vec<_> = runs
        .iter()
        .flat_map(|r| r.records.iter().cloned())
        .collect();
    write("frames.csv", csv::render(&records))?;
    let json = serde_json::to_string_pretty(summary)
        .map_err(|e| (out_dir.join("summary.json"), e.into()))?;
    write("summary.json", json + "\n")?;
    write("report.html", html::render(summary))?;
    Ok(())
}
