//! The per-frame CSV: one line per frame and row.
//!
//! Columns: `dataset, frame, index, row, status, detail, support_vectors, server_ms,
//! wall_ms, far_field_source`, then for the region `all` and the region `far` the counts
//! `tp, fn, tn, fp, labelled, decided` and the frame's `g_mean` (empty when undefined or
//! when the frame has no hand labels), and the same for the cost grid's cells in the
//! ground frame (`grid_*`, empty when the grid was not scored), then `model_source`
//! (`frame`, `memory`, `frame+memory`, empty when nothing classified the frame) and the
//! class flips against the row's previous frame, `flips_compared, flips_flipped` (empty
//! without hand labels on both).

use std::fmt::Write;

use crate::metrics::{Confusion, labelled};
use crate::replay::FrameRecord;

/// The header line (without newline).
pub const HEADER: &str = "dataset,frame,index,row,status,detail,support_vectors,server_ms,wall_ms,\
far_field_source,tp,fn,tn,fp,labelled,decided,g_mean,far_tp,far_fn,far_tn,far_fp,\
far_labelled,far_decided,far_g_mean,grid_tp,grid_fn,grid_tn,grid_fp,grid_labelled,grid_decided,\
grid_g_mean,model_source,flips_compared,flips_flipped";

/// Quotes a field when it holds a comma, quote or line break (RFC 4180).
pub fn field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

fn region(out: &mut String, c: Option<&Confusion>) {
    match c {
        Some(c) => {
            let g = c.gmeans().map_or(String::new(), |g| format!("{g:.6}"));
            let _ = write!(
                out,
                ",{},{},{},{},{},{},{g}",
                c.tp,
                c.fn_,
                c.tn,
                c.fp,
                labelled(c),
                labelled(c) - c.unscored
            );
        }
        None => out.push_str(",,,,,,,"),
    }
}

/// The CSV text of `records`, header first.
pub fn render(records: &[FrameRecord]) -> String {
    let mut out = String::from(HEADER);
    out.push('\n');
    for r in records {
        let _ = write!(
            out,
            "{},{},{},{},{},{},{},{:.3},{:.3},{}",
            field(&r.dataset),
            field(&r.frame),
            r.index,
            field(&r.row),
            r.outcome.status(),
            field(r.outcome.detail()),
            r.support_vectors,
            r.server_ms,
            r.wall_ms,
            r.far_field_source.as_str(),
        );
        region(&mut out, r.score.as_ref().map(|s| &s.all));
        region(&mut out, r.score.as_ref().map(|s| &s.far));
        region(&mut out, r.grid_score.as_ref());
        let source = r.model_source.map_or(String::new(), |s| {
            serde_json::to_value(s)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default()
        });
        match &r.flips {
            Some(f) => {
                let _ = write!(out, ",{source},{},{}", f.compared, f.flipped);
            }
            None => {
                let _ = write!(out, ",{source},,");
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_with_separators_are_quoted() {
        assert_eq!(field("plain"), "plain");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }

    #[test]
    fn every_line_has_the_header_columns() {
        use crate::metrics::FrameScore;
        use crate::replay::{FarFieldSource, Outcome};
        let record = |score| FrameRecord {
            dataset: "d".into(),
            frame: "f".into(),
            index: 0,
            row: "basic".into(),
            outcome: Outcome::Error("no, really".into()),
            support_vectors: 0,
            model_source: None,
            flips: None,
            server_ms: 0.0,
            wall_ms: 1.0,
            score,
            far_field_source: FarFieldSource::None,
            grid_score: None,
        };
        let text = render(&[record(None), record(Some(FrameScore::default()))]);
        let columns = HEADER.split(',').count();
        for line in text.lines().skip(1) {
            // The quoted detail holds one comma.
            assert_eq!(line.split(',').count(), columns + 1, "{line}");
        }
    }
}
