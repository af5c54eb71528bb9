//! The HTML report: the tables and the overlay figures, one self-contained page that
//! refers to the overlay PNGs by relative path.

use std::fmt::Write;

use super::summary::Summary;
use super::table::{block_lines, column_headers, table_specs};

/// Escapes text for HTML.
pub fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Renders the report page.
pub fn render(summary: &Summary) -> String {
    let mut out = String::new();
    out.push_str(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>farsight replay</title><style>\
         body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin-bottom:2em}\
         td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}\
         td.l,th.l{text-align:left}tr.c td{background:#eee;text-align:left;font-weight:bold}\
         figure{margin:0 0 2em 0}img{max-width:100%}\
         figure.grid{display:inline-block;margin:0 1em 2em 0}\
         figure.grid img{width:300px;image-rendering:pixelated}\
         </style></head><body>\n<h1>farsight replay</h1>\n",
    );
    let _ = writeln!(
        out,
        "<p>Processor: {}. Our numbers, the paper's in brackets. G-means from confusion counts \
         pooled over each dataset's frames (positive = obstacle); far field = pixels beyond the \
         near field ({}) or without valid disparity.</p>",
        escape(&summary.processor),
        near_field_text(&summary.params)
    );
    let headers = column_headers(summary);
    for spec in table_specs(summary) {
        let _ = writeln!(
            out,
            "<h2>{}</h2>\n<table>\n<tr><th class=\"l\"></th>",
            escape(&spec.title)
        );
        for h in &headers {
            let _ = write!(out, "<th>{}</th>", escape(h));
        }
        out.push_str("</tr>\n");
        for row in &spec.rows {
            let _ = writeln!(
                out,
                "<tr class=\"c\"><td colspan=\"{}\">{}</td></tr>",
                headers.len() + 1,
                escape(row.caption)
            );
            for (label, cells) in block_lines(summary, row.row) {
                let _ = write!(out, "<tr><td class=\"l\">{}</td>", escape(label));
                for cell in cells {
                    let _ = write!(out, "<td>{}</td>", escape(&cell));
                }
                out.push_str("</tr>\n");
            }
        }
        out.push_str("</table>\n");
    }
    out.push_str(
        "<h2>Datasets</h2>\n<table>\n<tr><th class=\"l\">dataset</th><th>frames</th>\
         <th>far field from reference disparity</th><th>from the frame's disparity</th>\
         <th>unknown</th></tr>\n",
    );
    for d in &summary.datasets {
        let sources = d.far_field_sources;
        let _ = writeln!(
            out,
            "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&d.name),
            d.frames,
            sources.reference,
            sources.frame,
            sources.none
        );
    }
    out.push_str("</table>\n");
    out.push_str(
        "<h2>Overlays</h2>\n<p>Ground green, obstacle red, unknown dimmed; far field blue. \
         Cost grids: the vehicle's ground frame seen from above, forward up, the vehicle \
         (red) at the bottom centre; unknown grey, free white, obstacles dark to black by \
         cost.</p>\n",
    );
    for dataset in &summary.datasets {
        for figure in &dataset.overlays {
            let _ = writeln!(
                out,
                "<figure><img src=\"{}\" alt=\"{} {}\"><figcaption>{} {}: {}</figcaption></figure>",
                escape(&figure.path),
                escape(&figure.dataset),
                escape(&figure.frame),
                escape(&figure.dataset),
                escape(&figure.frame),
                escape(&figure.tiles.join(" | "))
            );
            for grid in &figure.grids {
                let _ = writeln!(
                    out,
                    "<figure class=\"grid\"><img src=\"{}\" alt=\"cost grid {}\">\
                     <figcaption>{} {}, {}: cost grid</figcaption></figure>",
                    escape(&grid.path),
                    escape(&grid.row),
                    escape(&figure.dataset),
                    escape(&figure.frame),
                    escape(&grid.row)
                );
            }
        }
    }
    out.push_str("</body></html>\n");
    out
}

/// The near field the run's parameters give, in words.
fn near_field_text(params: &farsight_proto::Params) -> String {
    if params.near_range_m > 0.0 {
        format!("{} m", params.near_range_m)
    } else if params.robust() {
        format!(
            "disparity >= {} px, all the disparity a frame gives",
            params.near_disparity_floor_px
        )
    } else {
        format!("{} m, the paper's", farsight_proto::PAPER_NEAR_RANGE_M)
    }
}
