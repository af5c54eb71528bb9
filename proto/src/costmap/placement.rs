//! Where a classified patch lies: the one implementation of the placement rules, shared
//! by the cost grid (`farsight-core`'s `pipeline/costmap.rs`, which fills the
//! quadrilateral of a patch's corners) and the ROS 2 clouds (`ros2::cloud`, one point at
//! the middle of those corners). Before issue 23 the clouds carried a copy of these
//! rules.
//!
//! - Where the patch has measured disparity (a quarter of the sampled pixels, every
//!   second row and column, of its top or its bottom half valid), at its measured 3-D
//!   position: an obstacle patch at the median disparity of its nearer half, as a line
//!   across its width at that half's centre row; a traversable patch through the medians
//!   of its two halves, extrapolated linearly to its top and bottom edges (exact on a
//!   plane), or one half's median for the whole patch ([`measured_halves`],
//!   [`measured_corners`]).
//! - Elsewhere, by the flat-ground rule: a traversable patch on the plane, an obstacle
//!   patch where its column meets the ground, at the foot of its run of obstacle patches
//!   ([`foot_rows`]).
//!
//! Pixel coordinates are those of pixel centres: a patch `(x0, y0, w, h)` spans
//! `u in [x0 - 0.5, x0 + w - 0.5]`, `v in [y0 - 0.5, y0 + h - 0.5]`.

use crate::labels::OBSTACLE;

/// A patch's pixels: `(x0, y0, width, height)`.
pub type Rect = (usize, usize, usize, usize);

/// A half patch's measured disparity: `(median disparity, centre row)`, if measured.
pub type Half = Option<(f64, f64)>;

/// A corner of a placed patch: `(u, v, disparity)`.
pub type Corner = (f64, f64, f64);

/// Into `out` (refilled, one per patch, row-major) the foot row of each obstacle patch:
/// the bottom pixel edge of the lowest obstacle patch of its run in its column (0 for
/// other patches). `codes` has a label code per patch of a `patches_x x patches_y` grid
/// whose patch `(px, py)` covers `rect(px, py)`.
pub fn foot_rows(
    codes: &[u8],
    (patches_x, patches_y): (usize, usize),
    rect: impl Fn(usize, usize) -> Rect,
    out: &mut Vec<f64>,
) {
    out.clear();
    out.resize(patches_x * patches_y, 0.0);
    if codes.len() != out.len() {
        return;
    }
    for px in 0..patches_x {
        for py in (0..patches_y).rev() {
            let index = py * patches_x + px;
            if codes[index] != OBSTACLE {
                continue;
            }
            let below = index + patches_x;
            out[index] = if py + 1 < patches_y && codes[below] == OBSTACLE {
                out[below]
            } else {
                let (_, y0, _, h) = rect(px, py);
                (y0 + h) as f64 - 0.5
            };
        }
    }
}

/// The medians of the valid disparities (`> 0`, finite) of the top and bottom halves of
/// the patch `rect` of a `width`-pixel-wide `disparity` map, sampling every second row
/// and column (a median of a quarter of the pixels places a patch as well at a quarter
/// of the cost); each half needs a quarter of its samples valid. `None` where neither
/// half has enough. `values` is scratch.
pub fn measured_halves(
    disparity: &[f32],
    width: usize,
    (x0, y0, w, h): Rect,
    values: &mut Vec<u32>,
) -> Option<(Half, Half)> {
    let half = h.div_ceil(2);
    let mut median_of_rows = |rows: std::ops::Range<usize>| {
        if rows.is_empty() {
            return None;
        }
        values.clear();
        for y in rows.clone().step_by(2) {
            let row = disparity.get(y * width + x0..y * width + x0 + w)?;
            for x in (0..w).step_by(2) {
                let d = row[x];
                if d > 0.0 && d.is_finite() {
                    // Positive floats order as their bits.
                    values.push(d.to_bits());
                }
            }
        }
        if values.len() < (rows.len().div_ceil(2) * w.div_ceil(2)).div_ceil(4) {
            return None;
        }
        let mid = values.len() / 2;
        let (_, median, _) = values.select_nth_unstable(mid);
        Some((
            f32::from_bits(*median) as f64,
            (rows.start + rows.end - 1) as f64 / 2.0,
        ))
    };
    let top = median_of_rows(y0..y0 + half);
    let bottom = median_of_rows(y0 + half..y0 + h);
    (top.is_some() || bottom.is_some()).then_some((top, bottom))
}

/// The corners `[top-left, top-right, bottom-left, bottom-right]` of a patch of label
/// `code` placed at its measured `halves` (module doc), spanning `u_left..u_right` and
/// `v_top..v_bottom`: an obstacle at the nearer half's disparity, a line across its
/// width; ground through both halves' medians, extrapolated to the patch's edges while
/// that stays a plausible plane (the edges' disparities above half the halves' smaller
/// one: a patch that straddles a depth edge keeps its halves' rows instead). `None` when
/// nothing positive was measured.
pub fn measured_corners(
    code: u8,
    (top, bottom): (Half, Half),
    (u_left, u_right): (f64, f64),
    (v_top, v_bottom): (f64, f64),
) -> Option<[Corner; 4]> {
    let line = |(d, v): (f64, f64)| {
        [
            (u_left, v, d),
            (u_right, v, d),
            (u_left, v, d),
            (u_right, v, d),
        ]
    };
    let corners = match (top, bottom) {
        (Some(t), Some(b)) if code == OBSTACLE => line(if t.0 >= b.0 { t } else { b }),
        (Some((dt, vt)), Some((db, vb))) => {
            let slope = (db - dt) / (vb - vt);
            let (mut d_top, mut d_bottom) =
                (dt + slope * (v_top - vt), db + slope * (v_bottom - vb));
            let (mut v_top, mut v_bottom) = (v_top, v_bottom);
            if d_top.min(d_bottom) <= 0.5 * dt.min(db) {
                (d_top, d_bottom, v_top, v_bottom) = (dt, db, vt, vb);
            }
            [
                (u_left, v_top, d_top),
                (u_right, v_top, d_top),
                (u_left, v_bottom, d_bottom),
                (u_right, v_bottom, d_bottom),
            ]
        }
        (Some(half), None) | (None, Some(half)) if code == OBSTACLE => line(half),
        (Some((d, _)), None) | (None, Some((d, _))) => [
            (u_left, v_top, d),
            (u_right, v_top, d),
            (u_left, v_bottom, d),
            (u_right, v_bottom, d),
        ],
        (None, None) => return None,
    };
    (corners
        .iter()
        .map(|c| c.2)
        .fold(f64::NEG_INFINITY, f64::max)
        > 0.0)
        .then_some(corners)
}

/// The middle `(u, v, disparity)` of `corners`.
pub fn middle(corners: &[Corner; 4]) -> Corner {
    let sum = corners
        .iter()
        .fold((0.0, 0.0, 0.0), |(u, v, d), c| (u + c.0, v + c.1, d + c.2));
    (sum.0 / 4.0, sum.1 / 4.0, sum.2 / 4.0)
}
