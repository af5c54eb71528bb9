//! Overlay figures like the paper's Fig. 1, 3 and 4: the input image, the hand labels and
//! each row's result side by side, in one PNG per sampled frame.
//!
//! Tiles are laid out three per line, in this order: input, hand labels, far field (the
//! scored far-field region tinted blue), then one tile per row (`basic`, `confidence`, ...).
//! In label tiles ground is tinted green, obstacles red, and unknown pixels are dimmed.
//! Beside each figure, each row's cost grid is drawn as its own picture
//! ([`farsight_proto::Costmap::picture`]: forward up, the vehicle at the bottom centre).

use std::path::{Path, PathBuf};

use farsight_proto::Costmap;
use farsight_proto::overlay::{Unknown, blend, tint_mask};
use farsight_proto::pixels::{self, Pixels};
use serde::Serialize;

use crate::datasets::vehicle_id;

/// Tiles per line of a figure.
pub const TILES_PER_LINE: usize = 3;
/// White gap between tiles, pixels.
pub const GAP: usize = 4;

const FAR_TINT: [u8; 3] = [40, 80, 255];

/// What one figure shows.
#[derive(Debug, Clone, Copy)]
pub struct Figure<'a> {
    /// The input image (3 channels).
    pub rgb: &'a Pixels,
    /// Hand labels, when known.
    pub labels: Option<&'a [u8]>,
    /// Far-field flags, when known.
    pub far_field: Option<&'a [bool]>,
    /// `(row name, mask)` per row.
    pub results: &'a [(String, Vec<u8>)],
}

/// A figure written to disk.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct OverlayRef {
    /// Dataset name.
    pub dataset: String,
    /// Frame name.
    pub frame: String,
    /// The PNG's path relative to the output directory.
    pub path: String,
    /// Tile captions, in layout order.
    pub tiles: Vec<String>,
    /// Each row's cost grid as a picture, where the result had one.
    pub grids: Vec<GridRef>,
}

/// A cost-grid picture written to disk.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct GridRef {
    /// Row name.
    pub row: String,
    /// The PNG's path relative to the output directory.
    pub path: String,
}

/// A mask drawn over the image: ground green, obstacle red, unknown dimmed.
fn label_tile(rgb: &[u8], mask: &[u8], out: &mut Vec<u8>) {
    tint_mask(rgb, mask, Unknown::Dim, out);
}

/// The far field tinted blue over the image.
fn far_tile(rgb: &[u8], far: &[bool], out: &mut Vec<u8>) {
    out.clear();
    for (px, &f) in rgb.chunks_exact(3).zip(far) {
        out.extend_from_slice(&if f {
            blend(px, FAR_TINT)
        } else {
            [px[0], px[1], px[2]]
        });
    }
}

/// Renders the figure's tiles into one RGB canvas; returns `(width, height, pixels, captions)`.
pub fn render(figure: &Figure<'_>) -> (usize, usize, Vec<u8>, Vec<String>) {
    let (w, h) = (figure.rgb.width, figure.rgb.height);
    let n = w * h;
    let rgb = &figure.rgb.data;
    let mut tiles: Vec<(String, Vec<u8>)> = vec![("input".into(), rgb.clone())];
    let mut scratch = Vec::with_capacity(n * 3);
    if let Some(labels) = figure.labels.filter(|l| l.len() == n) {
        label_tile(rgb, labels, &mut scratch);
        tiles.push(("hand labels".into(), scratch.clone()));
    }
    if let Some(far) = figure.far_field.filter(|f| f.len() == n) {
        far_tile(rgb, far, &mut scratch);
        tiles.push(("far field (scored)".into(), scratch.clone()));
    }
    for (name, mask) in figure.results.iter().filter(|(_, m)| m.len() == n) {
        label_tile(rgb, mask, &mut scratch);
        tiles.push((name.clone(), scratch.clone()));
    }
    let columns = tiles.len().min(TILES_PER_LINE);
    let lines = tiles.len().div_ceil(TILES_PER_LINE);
    let cw = columns * w + (columns - 1) * GAP;
    let ch = lines * h + (lines - 1) * GAP;
    let mut canvas = vec![255u8; cw * ch * 3];
    for (t, (_, tile)) in tiles.iter().enumerate() {
        let (x0, y0) = (
            (t % TILES_PER_LINE) * (w + GAP),
            (t / TILES_PER_LINE) * (h + GAP),
        );
        for y in 0..h {
            let dst = ((y0 + y) * cw + x0) * 3;
            canvas[dst..dst + w * 3].copy_from_slice(&tile[y * w * 3..(y + 1) * w * 3]);
        }
    }
    let captions = tiles.into_iter().map(|(name, _)| name).collect();
    (cw, ch, canvas, captions)
}

/// Writes the figure of `frame` of `dataset` as `overlays/<dataset>_<frame>.png` under
/// `out_dir`.
/// and each row's cost grid (`grids`: `(row name, grid)`) as
/// `overlays/<dataset>_<frame>_<row>_grid.png`.
pub fn write_figure(
    out_dir: &Path,
    dataset: &str,
    frame: &str,
    figure: &Figure<'_>,
    grids: &[(String, Costmap)],
) -> Result<OverlayRef, (PathBuf, std::io::Error)> {
    let dir = out_dir.join("overlays");
    std::fs::create_dir_all(&dir).map_err(|e| (dir.clone(), e))?;
    let stem = format!("{}_{}", vehicle_id(dataset), vehicle_id(frame));
    let write = |file: &str,
                 (w, h, rgb): (usize, usize, Vec<u8>)|
     -> Result<String, (PathBuf, std::io::Error)> {
        let path = dir.join(file);
        std::fs::write(&path, pixels::encode_rgb_png(w, h, rgb)).map_err(|e| (path, e))?;
        Ok(format!("overlays/{file}"))
    };
    let (w, h, canvas, tiles) = render(figure);
    let path = write(&format!("{stem}.png"), (w, h, canvas))?;
    let grids = grids
        .iter()
        .map(|(row, grid)| {
            let path = write(
                &format!("{stem}_{}_grid.png", vehicle_id(row)),
                grid.picture(),
            )?;
            Ok::<_, (PathBuf, std::io::Error)>(GridRef {
                row: row.clone(),
                path,
            })
        })
        .collect::<Result<Vec<_>, (PathBuf, std::io::Error)>>()?;
    Ok(OverlayRef {
        dataset: dataset.to_owned(),
        frame: frame.to_owned(),
        path,
        tiles,
        grids,
    })
}

#[cfg(test)]
mod tests {
    use farsight_proto::{GROUND, OBSTACLE};

    use super::*;

    #[test]
    fn tiles_are_laid_out_three_per_line_with_tints() {
        let rgb = Pixels {
            width: 2,
            height: 1,
            channels: 3,
            data: vec![100, 100, 100, 200, 200, 200],
        };
        let results = vec![("basic".to_string(), vec![OBSTACLE, 2])];
        let figure = Figure {
            rgb: &rgb,
            labels: Some(&[GROUND, OBSTACLE]),
            far_field: Some(&[true, false]),
            results: &results,
        };
        let (w, h, canvas, captions) = render(&figure);
        assert_eq!(
            captions,
            ["input", "hand labels", "far field (scored)", "basic"]
        );
        assert_eq!((w, h), (3 * 2 + 2 * GAP, 2 + GAP));
        let px = |x: usize, y: usize| &canvas[(y * w + x) * 3..(y * w + x) * 3 + 3];
        assert_eq!(px(0, 0), [100, 100, 100]);
        // Hand labels: ground tinted green at (2 + GAP, 0).
        assert_eq!(px(2 + GAP, 0), [50, 150, 50]);
        // Second line, first tile: basic result, obstacle red then unknown dimmed.
        assert_eq!(px(0, 1 + GAP), [165, 50, 50]);
        assert_eq!(px(1, 1 + GAP), [100, 100, 100]);
        // The gap is white.
        assert_eq!(px(2, 0), [255, 255, 255]);
    }
}
