//! Classified patches -> a bird's-eye cost grid in the vehicle's ground frame.
//!
//! The ground frame and the grid's conventions are `farsight_proto::costmap`'s
//! ([`GroundFrame`] is the one implementation of the geometry, shared with the replay's
//! ground-frame scoring).
//!
//! **Placing a patch** (only patches the classifier labelled; ground above the plane's
//! horizon is unknown and placed nowhere): each of the patch's four corners gets a
//! disparity, and the quadrilateral of their ground points (z dropped) is filled:
//!
//! - where the patch has measured disparity (a quarter of the sampled pixels, every
//!   second row and column, of its top or its bottom half valid), at its measured 3-D
//!   position: an obstacle patch at the median disparity of its nearer half, as a line
//!   across its width at that half's centre row (an obstacle is a surface facing the
//!   camera; the nearer half is the obstacle where a patch straddles its top edge); a
//!   traversable patch through the medians of its two halves, extrapolated linearly to
//!   its top and bottom edges (exact on a plane, whose disparity is linear in `(u, v)`),
//!   or one half's median for the whole patch;
//! - elsewhere, by the flat-ground rule: a traversable patch lies on the plane (its
//!   corners take the plane's disparity), an obstacle patch stands where its column meets
//!   the ground, at the foot of the run of obstacle patches it belongs to (the bottom edge
//!   of the lowest obstacle patch below it in its column), as a line across its width.
//!
//! These rules are `farsight_proto::costmap::placement`'s, which the ROS 2 clouds place
//! their points by too.
//!
//! Corner disparities are clamped to at least that of the grid's farthest corner (times
//! 1.25), so a patch reaching the horizon fills the ground out to the end of the grid and
//! no further. Every cell the quadrilateral touches is marked (`fill_quad`).
//!
//! **A patch's cost** grows with the SVM's confidence: [`cost_of`] its decision value.
//!
//! **Several patches in one cell**: the cell takes the highest cost among them, the most
//! cautious value: one confident obstacle outweighs any number of free patches, and
//! among patches of one class the least favourable one wins. A cell no patch reaches is
//! `-1`, unknown.

pub use farsight_proto::costmap::{GroundFrame, cost_of};

use farsight_proto::costmap::COST_UNKNOWN;
use farsight_proto::costmap::placement::{foot_rows, measured_corners, measured_halves};
use farsight_proto::{Camera, Costmap, GROUND, OBSTACLE, Params};

use super::buffers::PatchGrid;
use super::ground::Plane;

/// The grid's extent and resolution, from the `costmap_*` parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Cell side, metres.
    pub resolution_m: f64,
    /// Cells along x, from x = 0.
    pub cols: usize,
    /// Cells along y, centred on y = 0.
    pub rows: usize,
}

impl GridSpec {
    /// The grid the parameters ask for.
    pub fn from_params(params: &Params) -> Self {
        let (cols, rows) = params.costmap_cells();
        GridSpec {
            resolution_m: params.costmap_resolution_m,
            cols: cols as usize,
            rows: rows as usize,
        }
    }

    /// Ground-frame y of the outer edge of row 0.
    pub fn origin_y_m(&self) -> f64 {
        -(self.rows as f64 * self.resolution_m) / 2.0
    }

    /// Distance from the origin to the grid's farthest corner, metres.
    fn farthest_m(&self) -> f64 {
        (self.cols as f64 * self.resolution_m).hypot(self.origin_y_m())
    }
}

/// What the cost grid is built from: the classified patches of one frame.
#[derive(Debug, Clone, Copy)]
pub struct CostmapInput<'a> {
    /// The patch grid.
    pub grid: PatchGrid,
    /// One label code per patch (after the horizon rule), row-major.
    pub codes: &'a [u8],
    /// One SVM decision value per patch, row-major.
    pub decisions: &'a [f32],
    /// The frame's disparity, `width * height`, NaN (or `<= 0`) invalid.
    pub disparity: &'a [f32],
    /// The fitted ground plane.
    pub plane: Plane,
    /// The camera.
    pub camera: Camera,
    /// The grid to fill.
    pub spec: GridSpec,
}

/// Reusable buffers for [`build_costmap`].
#[derive(Debug, Default)]
pub struct CostmapScratch {
    /// A half patch's valid disparities as bits (positive floats order as their bits).
    values: Vec<u32>,
    foot_rows: Vec<f64>,
}

/// Fills an all-unknown grid of `spec` and, with classified patches, places each of them
/// on the ground (module doc). `cells` is refilled with `spec.cols * spec.rows` values.
/// Returns false (and leaves every cell unknown) when the plane gives no ground frame.
pub fn build_costmap(
    input: &CostmapInput<'_>,
    scratch: &mut CostmapScratch,
    cells: &mut Vec<i8>,
) -> bool {
    let spec = input.spec;
    cells.clear();
    cells.resize(spec.cols * spec.rows, COST_UNKNOWN);
    let grid = input.grid;
    let plane = (input.plane.a, input.plane.b, input.plane.c);
    let Some(frame) = GroundFrame::new(plane, &input.camera, grid.width, grid.height) else {
        return false;
    };
    if input.codes.len() != grid.len() || input.decisions.len() != grid.len() {
        return true;
    }
    foot_rows(
        input.codes,
        (grid.patches_x, grid.patches_y),
        |px, py| grid.patch_rect(px, py),
        &mut scratch.foot_rows,
    );
    let min_disparity =
        input.camera.focal_px * input.camera.baseline_m / (1.25 * spec.farthest_m());
    let origin_y = spec.origin_y_m();
    // A ground point in cell coordinates (module doc of `fill_quad`).
    let to_cells =
        |[x, y, _]: [f64; 3]| [x / spec.resolution_m, (y - origin_y) / spec.resolution_m];
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let index = py * grid.patches_x + px;
            let code = input.codes[index];
            if code != GROUND && code != OBSTACLE {
                continue;
            }
            let (x0, y0, w, h) = grid.patch_rect(px, py);
            let (u_left, u_right) = (x0 as f64 - 0.5, (x0 + w) as f64 - 0.5);
            let (mut v_top, mut v_bottom) = (y0 as f64 - 0.5, (y0 + h) as f64 - 0.5);
            // Each corner as (u, v, disparity).
            let halves = measured_halves(
                input.disparity,
                grid.width,
                (x0, y0, w, h),
                &mut scratch.values,
            );
            let corners = match halves {
                Some(halves) => {
                    let Some(corners) =
                        measured_corners(code, halves, (u_left, u_right), (v_top, v_bottom))
                    else {
                        continue;
                    };
                    corners
                }
                None => {
                    if code == OBSTACLE {
                        let foot = scratch.foot_rows[index];
                        (v_top, v_bottom) = (foot, foot);
                    }
                    let on_plane = |u: f64, v: f64| (u, v, input.plane.disparity(u, v));
                    let corners = [
                        on_plane(u_left, v_top),
                        on_plane(u_right, v_top),
                        on_plane(u_left, v_bottom),
                        on_plane(u_right, v_bottom),
                    ];
                    if corners[2].2.max(corners[3].2) <= 0.0 {
                        continue; // Its bottom is beyond the horizon: nothing to place.
                    }
                    corners
                }
            };
            let corners =
                corners.map(|(u, v, d)| to_cells(frame.pixel_point(u, v, d.max(min_disparity))));
            let cost = cost_of(input.decisions[index]);
            fill_quad(corners, spec.cols, spec.rows, |row, col| {
                let cell = &mut cells[row * spec.cols + col];
                *cell = (*cell).max(cost);
            });
        }
    }
    true
}

/// Marks every cell that the quadrilateral `[top-left, top-right, bottom-left,
/// bottom-right]` (cell coordinates: cell `(col, row)` spans `[col, col + 1) x [row,
/// row + 1)`) touches, clipped to `cols x rows`, by scanlines: for each row of cells, the
/// x extent of the quadrilateral's edges within that row's strip. Exact for the convex
/// quadrilaterals a patch maps to (a degenerate one, a line, included); a non-convex one
/// gets its convex hull, the cautious side. Work grows with the cells touched, not with
/// the patch's size on the ground, so a patch reaching the horizon costs what its part
/// inside the grid covers.
///
/// Written by hand: no crate rasterises into a caller's grid with this rule.
fn fill_quad(corners: [[f64; 2]; 4], cols: usize, rows: usize, mut mark: impl FnMut(usize, usize)) {
    if corners.iter().flatten().any(|c| !c.is_finite()) {
        return;
    }
    let [tl, tr, bl, br] = corners;
    let ring = [tl, tr, br, bl];
    let (y_lo, y_hi) = ring
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
    if y_hi < 0.0 || y_lo >= rows as f64 {
        return;
    }
    let first_row = y_lo.max(0.0).floor() as usize;
    let last_row = (y_hi.floor() as usize).min(rows - 1);
    for row in first_row..=last_row {
        let (strip_lo, strip_hi) = (row as f64, row as f64 + 1.0);
        let (mut x_lo, mut x_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut take = |x: f64| (x_lo, x_hi) = (x_lo.min(x), x_hi.max(x));
        for k in 0..4 {
            let (p, q) = (ring[k], ring[(k + 1) % 4]);
            if p[1] == q[1] {
                if (strip_lo..=strip_hi).contains(&p[1]) {
                    take(p[0]);
                    take(q[0]);
                }
                continue;
            }
            // The edge's parameter range inside the strip.
            let (t0, t1) = (
                (strip_lo - p[1]) / (q[1] - p[1]),
                (strip_hi - p[1]) / (q[1] - p[1]),
            );
            let (t_lo, t_hi) = (t0.min(t1).max(0.0), t0.max(t1).min(1.0));
            if t_lo <= t_hi {
                take(p[0] + (q[0] - p[0]) * t_lo);
                take(p[0] + (q[0] - p[0]) * t_hi);
            }
        }
        if x_hi < 0.0 || x_lo >= cols as f64 || x_lo > x_hi {
            continue;
        }
        let last_col = (x_hi.floor() as usize).min(cols - 1);
        for col in x_lo.max(0.0).floor() as usize..=last_col {
            mark(row, col);
        }
    }
}

/// The [`Costmap`] of `cells`, its `frame_id` left for the caller to name
/// ([`farsight_proto::costmap::ground_frame_id`]).
pub fn to_costmap(spec: GridSpec, cells: Vec<i8>) -> Costmap {
    Costmap {
        frame_id: String::new(),
        resolution_m: spec.resolution_m,
        width: spec.cols as u32,
        height: spec.rows as u32,
        origin_x_m: 0.0,
        origin_y_m: spec.origin_y_m(),
        data: cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::ground::RansacConfig;

    const F: f64 = 500.0;
    const B: f64 = 0.2;
    const W: usize = 640;
    const H: usize = 480;
    const CX: f64 = 319.5;
    const CY: f64 = 239.5;
    /// A camera whose principal point is given (the image centre, written out).
    const CAMERA: Camera = Camera::new(F, B).with_principal_point(CX, CY);

    fn ground_frame(plane: &Plane) -> GroundFrame {
        GroundFrame::new((plane.a, plane.b, plane.c), &CAMERA, W, H).unwrap()
    }

    /// The disparity plane of ground `h` metres below a camera pitched down by `pitch`
    /// degrees: the ground's unit normal in camera coordinates is `(0, cos, sin)`.
    fn pitched_plane(h: f64, pitch_deg: f64) -> Plane {
        let (sin, cos) = pitch_deg.to_radians().sin_cos();
        let b = B / h * cos;
        Plane {
            a: 0.0,
            b,
            c: F * B / h * sin - b * CY,
        }
    }

    /// Pixel and disparity of the ground point `forward` m ahead and `left` m to the left,
    /// for the camera of [`pitched_plane`], computed by hand from the rotation.
    fn project(h: f64, pitch_deg: f64, forward: f64, left: f64) -> (f64, f64, f64) {
        let (sin, cos) = pitch_deg.to_radians().sin_cos();
        let (x, y, z) = (-left, -sin * forward + cos * h, cos * forward + sin * h);
        (CX + F * x / z, CY + F * y / z, F * B / z)
    }

    fn assert_close(got: [f64; 3], want: [f64; 3]) {
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() < 1e-9, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn a_level_camera_sees_hand_computed_ground_points() {
        let plane = pitched_plane(1.5, 0.0);
        let frame = ground_frame(&plane);
        assert!((frame.camera_height_m() - 1.5).abs() < 1e-12);
        // 50 rows below the principal point: d = (B / h) 50 = 6.667 px, Z = f B / d = 15 m.
        let d = plane.disparity(319.5, 289.5);
        assert!((d - 0.2 / 1.5 * 50.0).abs() < 1e-12);
        assert_close(frame.pixel_point(319.5, 289.5, d), [15.0, 0.0, 0.0]);
        // 100 columns right of the centre at 15 m: X = 100 * 15 / 500 = 3 m, i.e. y = -3.
        assert_close(frame.pixel_point(419.5, 289.5, d), [15.0, -3.0, 0.0]);
        // A point 1 m up a wall at 15 m (its disparity is the wall's, not the plane's).
        let v = 289.5 - F * 1.0 / 15.0;
        assert_close(frame.pixel_point(319.5, v, d), [15.0, 0.0, 1.0]);
    }

    #[test]
    fn a_pitched_camera_sees_hand_computed_ground_points() {
        let (h, pitch) = (1.2, 10.0);
        let plane = pitched_plane(h, pitch);
        let frame = ground_frame(&plane);
        assert!((frame.camera_height_m() - h).abs() < 1e-12);
        let config = RansacConfig {
            iterations: 1,
            inlier_px: 1.0,
            seed: 1,
            max_tilt_deg: 90.0,
            min_height_m: 0.0,
            max_height_m: 10.0,
            focal_px: F,
            baseline_m: B,
            cx_px: CX,
            cy_px: CY,
        };
        let (height, tilt) = plane.geometry(&config).unwrap();
        assert!((height - h).abs() < 1e-12 && (tilt - pitch).abs() < 1e-9);
        for (forward, left) in [(10.0, 2.0), (4.0, -1.5), (30.0, 0.0)] {
            let (u, v, d) = project(h, pitch, forward, left);
            assert!((plane.disparity(u, v) - d).abs() < 1e-9, "on the plane");
            assert_close(frame.pixel_point(u, v, d), [forward, left, 0.0]);
        }
    }

    #[test]
    fn costs_grow_with_confidence_and_split_at_50() {
        assert_eq!(cost_of(0.0), 49);
        assert_eq!(cost_of(-1.0), 12);
        assert_eq!(cost_of(-50.0), 0);
        assert_eq!(cost_of(1e-6), 50);
        assert_eq!(cost_of(1.0), 88);
        assert_eq!(cost_of(50.0), 100);
        let mut last = -1;
        for k in -300..300 {
            let c = cost_of(k as f32 / 100.0);
            assert!(c >= last && (0..=100).contains(&c));
            assert_eq!(c >= 50, k > 0);
            last = c;
        }
    }

    /// A level camera 1.5 m up on flat ground, a 40 px wide wall standing at `range` m
    /// (its foot on the ground) in columns 300..340, and decision values that call the
    /// wall an obstacle and the rest ground; disparity measured up to `measured_m`
    /// metres only (beyond it NaN, as in a LAGR frame's far field).
    fn wall_scene(range: f64, measured_m: f64) -> (Vec<f32>, Vec<u8>, Vec<f32>, PatchGrid) {
        let plane = pitched_plane(1.5, 0.0);
        let grid = PatchGrid::new(W, H, 10);
        let wall_d = F * B / range;
        let foot_v = CY + wall_d * 1.5 / B;
        let top_v = foot_v - F * 1.0 / range; // 1 m tall
        let min_d = F * B / measured_m;
        let mut disparity = vec![f32::NAN; W * H];
        for v in 0..H {
            for u in 0..W {
                let on_wall = (300..340).contains(&u) && (top_v..foot_v).contains(&(v as f64));
                let d = if on_wall {
                    wall_d
                } else {
                    plane.disparity(u as f64, v as f64)
                };
                if d >= min_d {
                    disparity[v * W + u] = d as f32;
                }
            }
        }
        let mut decisions = vec![-1.0f32; grid.len()];
        for py in 0..grid.patches_y {
            for px in 0..grid.patches_x {
                let (x0, y0, w, h) = grid.patch_rect(px, py);
                let centre = ((x0 + w / 2) as f64, (y0 + h / 2) as f64);
                if (300.0..340.0).contains(&centre.0) && (top_v..foot_v).contains(&centre.1) {
                    decisions[py * grid.patches_x + px] = 2.0;
                }
            }
        }
        let mut codes = Vec::new();
        super::super::classify::patch_codes(&decisions, grid, Some(&plane), &mut codes);
        (disparity, codes, decisions, grid)
    }

    fn grid_of(disparity: &[f32], codes: &[u8], decisions: &[f32], grid: PatchGrid) -> Costmap {
        let spec = GridSpec {
            resolution_m: 0.2,
            cols: 200,
            rows: 200,
        };
        let input = CostmapInput {
            grid,
            codes,
            decisions,
            disparity,
            plane: pitched_plane(1.5, 0.0),
            camera: CAMERA,
            spec,
        };
        let mut cells = Vec::new();
        assert!(build_costmap(
            &input,
            &mut CostmapScratch::default(),
            &mut cells
        ));
        {
            let mut map = to_costmap(spec, cells);
            map.frame_id = farsight_proto::costmap::ground_frame_id("ugv1");
            map
        }
    }

    /// The obstacle cells' x range; each must be within the wall's columns (u 300..340,
    /// i.e. |y| <= 20.5 px * range / f, plus a cell).
    fn obstacle_x_range(map: &Costmap, range: f64) -> (f64, f64) {
        let half_width = 20.5 * range / F + map.resolution_m;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for row in 0..map.height as usize {
            for col in 0..map.width as usize {
                let x = (col as f64 + 0.5) * map.resolution_m;
                let y = map.origin_y_m + (row as f64 + 0.5) * map.resolution_m;
                if map.get(col, row) >= 50 {
                    assert!(
                        y.abs() < half_width,
                        "obstacle off the wall's columns at y = {y}"
                    );
                    (lo, hi) = (lo.min(x), hi.max(x));
                }
            }
        }
        (lo, hi)
    }

    #[test]
    fn a_measured_wall_lands_at_its_range_and_the_ground_is_free() {
        let (disparity, codes, decisions, grid) = wall_scene(10.0, 1000.0);
        let map = grid_of(&disparity, &codes, &decisions, grid);
        assert_eq!(map.frame_id, "ugv1/ground");
        let (lo, hi) = obstacle_x_range(&map, 10.0);
        assert!(
            lo >= 9.5 && hi <= 10.5,
            "wall at 10 m, obstacle cells x in {lo}..{hi}"
        );
        // The wall's columns span y from -0.41 to 0.39: its cells are obstacles at 88.
        let (col, row) = map.cell_of(10.0, -0.3).unwrap();
        assert_eq!(map.get(col, row), cost_of(2.0));
        // Ground in front of it and beside it is free, at 12 (s = -1).
        for (x, y) in [(5.0, 0.0), (9.0, -0.4), (15.0, 5.0), (3.0, -2.0)] {
            let (col, row) = map.cell_of(x, y).unwrap();
            assert_eq!(map.get(col, row), cost_of(-1.0), "({x}, {y})");
        }
        // Behind the wall, hidden from the camera, is unknown; so is everything behind
        // the camera's field of view.
        let (col, row) = map.cell_of(15.0, 0.0).unwrap();
        assert_eq!(map.get(col, row), -1);
        let (col, row) = map.cell_of(1.0, 15.0).unwrap();
        assert_eq!(map.get(col, row), -1);
    }

    #[test]
    fn a_far_wall_without_disparity_stands_at_its_foot_on_the_plane() {
        // Disparity only within 7 m; the wall is at 25 m: placed by the flat-ground rule.
        let (disparity, codes, decisions, grid) = wall_scene(25.0, 7.0);
        let map = grid_of(&disparity, &codes, &decisions, grid);
        let (lo, hi) = obstacle_x_range(&map, 25.0);
        // The foot is a patch edge: within one patch row (at 25 m, 10 rows of a 1.5 m
        // high camera span about 4 m of ground) of the true foot.
        assert!(
            lo >= 23.0 && hi <= 27.0,
            "wall at 25 m, obstacle cells x in {lo}..{hi}"
        );
        // The far ground, placed on the plane, is free out to the grid's end.
        for x in [12.0, 20.0, 35.0, 39.9] {
            let (col, row) = map.cell_of(x, 5.0).unwrap();
            assert_eq!(map.get(col, row), cost_of(-1.0), "x = {x}");
        }
    }

    fn filled(corners: [[f64; 2]; 4], cols: usize, rows: usize) -> Vec<(usize, usize)> {
        let mut marked = Vec::new();
        fill_quad(corners, cols, rows, |row, col| marked.push((col, row)));
        marked
    }

    #[test]
    fn a_quad_marks_the_cells_it_touches_and_no_others() {
        // An axis-aligned rectangle inside row 2, across columns 1 to 3.
        let rect = [[1.5, 2.2], [3.5, 2.2], [1.5, 2.8], [3.5, 2.8]];
        assert_eq!(filled(rect, 10, 10), [(1, 2), (2, 2), (3, 2)]);
        // A line (an obstacle's quadrilateral) from (0.5, 0.5) to (2.5, 2.5): the
        // diagonal cells, and through the corners it passes exactly, the cells whose
        // lower edges hold them (cell (1, 0) holds (1, 1) as its top-left corner).
        let line = [[0.5, 0.5], [2.5, 2.5], [0.5, 0.5], [2.5, 2.5]];
        let mut cells = filled(line, 10, 10);
        cells.sort();
        assert_eq!(cells, [(0, 0), (1, 0), (1, 1), (2, 1), (2, 2)]);
        // Clipped to the grid; wholly outside marks nothing.
        assert_eq!(
            filled([[-5.0, -1.0], [0.5, -1.0], [-5.0, 0.5], [0.5, 0.5]], 3, 3),
            [(0, 0)]
        );
        assert!(filled([[4.0, 0.0], [9.0, 0.0], [4.0, 2.0], [9.0, 2.0]], 3, 3).is_empty());
        // A patch reaching far beyond the grid costs only the cells inside it.
        let huge = [[0.0, 0.0], [1e6, 0.0], [0.0, 1e6], [1e6, 1e6]];
        assert_eq!(filled(huge, 4, 3).len(), 12);
        assert!(filled([[f64::NAN, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], 3, 3).is_empty());
    }

    /// The reference: dense point sampling of the quadrilateral (bilinear between its
    /// corners, 1/16 cell apart) finds only cells `fill_quad` marks, and every marked cell
    /// lies within a cell of a sample.
    #[test]
    fn a_quad_covers_every_densely_sampled_point() {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..150 {
            let centre = [rng.random_range(-2.0..22.0), rng.random_range(-2.0..22.0)];
            let (along, across) = (rng.random_range(0.0..8.0), rng.random_range(0.0..3.0));
            let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let (s, c) = angle.sin_cos();
            // A trapezoid, like a patch seen in perspective (wider near than far).
            let corner = |a: f64, b: f64| [centre[0] + a * c - b * s, centre[1] + a * s + b * c];
            let quad = [
                corner(along, -across * 0.6),
                corner(along, across * 0.6),
                corner(-along, -across),
                corner(-along, across),
            ];
            let marked: std::collections::HashSet<_> = filled(quad, 20, 20).into_iter().collect();
            let mut sampled = std::collections::HashSet::new();
            let n = 16 * 20;
            for j in 0..=n {
                for i in 0..=n {
                    let (t, w) = (j as f64 / n as f64, i as f64 / n as f64);
                    let lerp = |a: [f64; 2], b: [f64; 2], t: f64| {
                        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
                    };
                    let p = lerp(lerp(quad[0], quad[2], t), lerp(quad[1], quad[3], t), w);
                    if (0.0..20.0).contains(&p[0]) && (0.0..20.0).contains(&p[1]) {
                        let cell = (p[0].floor() as usize, p[1].floor() as usize);
                        assert!(marked.contains(&cell), "{quad:?}: {p:?} not marked");
                        sampled.insert(cell);
                    }
                }
            }
            for &(col, row) in &marked {
                let near = |dc: i64, dr: i64| {
                    sampled.contains(&((col as i64 + dc) as usize, (row as i64 + dr) as usize))
                };
                assert!(
                    (-1..=1).any(|dc| (-1..=1).any(|dr| near(dc, dr))),
                    "{quad:?}: ({col}, {row}) marked far from every sample"
                );
            }
        }
    }

    #[test]
    fn an_unknown_plane_or_unclassified_patches_leave_every_cell_unknown() {
        let (disparity, _, decisions, grid) = wall_scene(10.0, 1000.0);
        let unknown = vec![farsight_proto::UNKNOWN; grid.len()];
        let map = grid_of(&disparity, &unknown, &decisions, grid);
        assert!(map.data.iter().all(|&c| c == -1));
    }
}
