//! Scoring a traversability mask against hand labels over all pixels and the far field.
//!
//! The counts themselves are [`farsight_proto::score::Confusion`] (paper eq. 7-8,
//! positive = obstacle; hand-labelled pixels the mask leaves unknown are `unscored` and
//! lower the coverage, not the G-means), shared with the server's `run-frame` command.
//! This module adds the far field: every frame is scored over all labelled pixels and
//! over the **far field** only — pixels beyond the near-field range or without valid
//! disparity, which stereo could not label and which near-to-far learning exists for. A
//! pixel is near when its disparity is at least the parameters' near-field disparity
//! ([`farsight_proto::Params::near_disparity`]); NaN is never near.
//!
//! ```
//! use farsight_client::metrics::{Confusion, score_pixels};
//!
//! // truth:  obstacle, obstacle, ground, ground,  unknown
//! // mask:   obstacle, ground,   ground, unknown, obstacle
//! let s = score_pixels(&[1, 1, 0, 0, 2], &[1, 0, 0, 2, 1], &[true, false, true, true, true]);
//! assert_eq!(s.all, Confusion { tp: 1, fn_: 1, tn: 1, fp: 0, unscored: 1 });
//! assert_eq!(s.all.gmeans(), Some(0.5f64.sqrt()));
//! assert_eq!(s.all.coverage(), Some(0.75));
//! assert_eq!(s.far, Confusion { tp: 1, fn_: 0, tn: 1, fp: 0, unscored: 1 });
//! ```

use farsight_proto::costmap::{COST_OBSTACLE, GroundFrame};
pub use farsight_proto::score::Confusion;
use farsight_proto::{Camera, Costmap, GROUND, GroundPlane, OBSTACLE, UNKNOWN};
use serde::{Deserialize, Serialize};

/// A frame's confusion over all labelled pixels and over the far field.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameScore {
    /// Every labelled pixel.
    pub all: Confusion,
    /// Labelled far-field pixels.
    pub far: Confusion,
}

impl FrameScore {
    /// Adds another score's counts.
    pub fn merge(&mut self, other: &FrameScore) {
        self.all.merge(&other.all);
        self.far.merge(&other.far);
    }
}

/// Class flips between two consecutive frames' masks (frame-to-frame stability).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Flips {
    /// Pixels compared: hand-labelled alike (ground or obstacle) in both frames and
    /// classified in both masks.
    pub compared: u64,
    /// Of those, pixels whose class differs between the masks.
    pub flipped: u64,
}

impl Flips {
    /// Adds `other`'s counts.
    pub fn merge(&mut self, other: &Flips) {
        self.compared += other.compared;
        self.flipped += other.flipped;
    }

    /// The share of compared pixels that flipped, when any were compared.
    pub fn rate(&self) -> Option<f64> {
        (self.compared > 0).then(|| self.flipped as f64 / self.compared as f64)
    }
}

/// The class flips from `before` to `mask` (label codes per pixel) over the pixels whose
/// hand labels are the same class in both frames: where the truth did not change, a
/// stable classifier does not change its answer either. `None` when the frames differ in
/// size.
pub fn class_flips(
    labels_before: &[u8],
    before: &[u8],
    labels: &[u8],
    mask: &[u8],
) -> Option<Flips> {
    let n = mask.len();
    if [labels_before.len(), before.len(), labels.len()] != [n, n, n] {
        return None;
    }
    let classified = |c: u8| c == GROUND || c == OBSTACLE;
    let mut flips = Flips::default();
    for i in 0..n {
        if labels[i] == labels_before[i]
            && classified(labels[i])
            && classified(before[i])
            && classified(mask[i])
        {
            flips.compared += 1;
            flips.flipped += u64::from(before[i] != mask[i]);
        }
    }
    Some(flips)
}

/// Hand-labelled pixels of a confusion: scored plus unscored.
pub fn labelled(c: &Confusion) -> u64 {
    c.tp + c.fn_ + c.tn + c.fp + c.unscored
}

/// Scores `predicted` label codes against `truth` codes; `far_field[i]` marks far pixels.
///
/// # Panics
/// When the three slices differ in length.
pub fn score_pixels(truth: &[u8], predicted: &[u8], far_field: &[bool]) -> FrameScore {
    assert_eq!(
        truth.len(),
        far_field.len(),
        "truth and far-field lengths differ"
    );
    let all = Confusion::of(predicted, truth);
    let mut far = Confusion::default();
    far.add(predicted, truth, |i| far_field[i]);
    FrameScore { all, far }
}

/// Fills `far_field` with one flag per pixel of `disparity`: true where the disparity is
/// invalid (NaN) or below `near_disparity`.
pub fn far_field_mask(disparity: &[f32], near_disparity: f32, far_field: &mut Vec<bool>) {
    far_field.clear();
    far_field.extend(disparity.iter().map(|&d| d.is_nan() || d < near_disparity));
}

/// The label code a cost-grid cell stands for: unknown (`-1`), obstacle (`>= 50`) or
/// ground.
pub fn cell_code(cost: i8) -> u8 {
    match cost {
        c if c < 0 => UNKNOWN,
        c if c >= COST_OBSTACLE => OBSTACLE,
        _ => GROUND,
    }
}

/// The hand labels placed on the result's grid: every labelled pixel with a valid
/// reference disparity goes to the cell under its 3-D point, in the ground frame of the
/// result's own plane (`farsight_proto::costmap::GroundFrame`); a cell holding any
/// obstacle pixel is obstacle, one holding only ground pixels ground, the others unknown
/// (the grid's own most-cautious rule). `None` when the plane gives no ground frame.
pub fn truth_grid(
    labels: &[u8],
    reference_disparity: &[f32],
    width: usize,
    camera: &Camera,
    plane: &GroundPlane,
    grid: &Costmap,
) -> Option<Vec<u8>> {
    let height = labels.len() / width.max(1);
    let frame = GroundFrame::new((plane.a, plane.b, plane.c), camera, width, height)?;
    let mut truth = vec![UNKNOWN; grid.data.len()];
    for (i, (&label, &d)) in labels.iter().zip(reference_disparity).enumerate() {
        if (label != GROUND && label != OBSTACLE) || !(d > 0.0 && d.is_finite()) {
            continue;
        }
        let [x, y, _] = frame.pixel_point((i % width) as f64, (i / width) as f64, d as f64);
        if let Some((col, row)) = grid.cell_of(x, y) {
            let cell = &mut truth[row * grid.width as usize + col];
            if *cell != OBSTACLE {
                *cell = label;
            }
        }
    }
    Some(truth)
}

/// Scores a cost grid against [`truth_grid`]: cells both know are counted, cells the
/// truth knows and the grid leaves unknown are `unscored` (so `coverage` is the share of
/// the truth's cells the grid covers).
pub fn score_grid(truth: &[u8], grid: &Costmap) -> Confusion {
    let predicted: Vec<u8> = grid.data.iter().map(|&c| cell_code(c)).collect();
    Confusion::of(&predicted, truth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_labels_land_in_the_cells_under_them_and_obstacles_win() {
        // A level camera 1.5 m up: d = (B / h) (v - cy) on the ground.
        let (w, h) = (640usize, 480usize);
        let camera = Camera::new(500.0, 0.2);
        let plane = GroundPlane {
            a: 0.0,
            b: 0.2 / 1.5,
            c: -0.2 / 1.5 * 239.5,
            inliers: 0,
            camera_height_m: 1.5,
            tilt_deg: 0.0,
        };
        let mut grid = Costmap {
            frame_id: "t/ground".into(),
            resolution_m: 1.0,
            width: 40,
            height: 40,
            origin_x_m: 0.0,
            origin_y_m: -20.0,
            data: vec![-1; 1600],
        };
        let mut labels = vec![UNKNOWN; w * h];
        let mut disparity = vec![f32::NAN; w * h];
        let ground_d = |v: usize| (0.2 / 1.5 * (v as f64 - 239.5)) as f32;
        // Ground and an obstacle pixel at 15.2 m, both in cell (15, 19); ground at 7.5 m.
        for (u, v, label) in [(320, 289, GROUND), (330, 289, OBSTACLE), (320, 340, GROUND)] {
            labels[v * w + u] = label;
            disparity[v * w + u] = ground_d(v);
        }
        // An unlabelled pixel and a labelled one without disparity count nowhere.
        disparity[300 * w + 100] = ground_d(300);
        labels[400 * w + 100] = OBSTACLE;
        let truth = truth_grid(&labels, &disparity, w, &camera, &plane, &grid).unwrap();
        let at = |col: usize, row: usize| truth[row * 40 + col];
        assert_eq!((at(15, 19), at(7, 19)), (OBSTACLE, GROUND));
        assert_eq!(truth.iter().filter(|&&c| c != UNKNOWN).count(), 2);
        grid.data[19 * 40 + 15] = 88;
        grid.data[19 * 40 + 30] = 10; // known to the grid only: not counted
        let score = score_grid(&truth, &grid);
        assert_eq!(
            score,
            Confusion {
                tp: 1,
                fn_: 0,
                tn: 0,
                fp: 0,
                unscored: 1
            }
        );
        assert_eq!(score.coverage(), Some(0.5));
        assert_eq!(
            (cell_code(-1), cell_code(49), cell_code(50)),
            (UNKNOWN, GROUND, OBSTACLE)
        );
    }

    /// Hand-computed cases: truth, mask, far flags, expected (tp, fn, tn, fp, unscored)
    /// over all pixels and over the far field.
    #[test]
    fn confusions_match_hand_counts() {
        type Counts = (u64, u64, u64, u64, u64);
        type Case = (
            &'static [u8],
            &'static [u8],
            &'static [bool],
            Counts,
            Counts,
        );
        let cases: [Case; 3] = [
            // Every cell once, an unknown truth (ignored) and an unknown prediction.
            (
                &[1, 1, 0, 0, 2, 0],
                &[1, 0, 0, 1, 1, 2],
                &[false, true, true, false, true, true],
                (1, 1, 1, 1, 1),
                (0, 1, 1, 0, 1),
            ),
            // All unknown truth: nothing counts.
            (
                &[2, 2],
                &[0, 1],
                &[true, true],
                (0, 0, 0, 0, 0),
                (0, 0, 0, 0, 0),
            ),
            // Codes other than 0 and 1 in the mask are unknown.
            (
                &[0, 1, 1],
                &[7, 1, 1],
                &[true, false, true],
                (2, 0, 0, 0, 1),
                (1, 0, 0, 0, 1),
            ),
        ];
        let flat = |c: &Confusion| (c.tp, c.fn_, c.tn, c.fp, c.unscored);
        for (truth, mask, far, all, far_counts) in cases {
            let s = score_pixels(truth, mask, far);
            assert_eq!(flat(&s.all), all, "{truth:?} {mask:?}");
            assert_eq!(flat(&s.far), far_counts, "{truth:?} {mask:?}");
            assert_eq!(
                labelled(&s.all),
                truth.iter().filter(|&&t| t < 2).count() as u64
            );
        }
    }

    #[test]
    fn far_field_is_below_the_near_disparity_or_invalid() {
        let camera = Camera::new(700.0, 0.1);
        let near = camera.disparity_at(7.0) as f32;
        assert_eq!(near, 10.0);
        let mut far = vec![true; 9];
        far_field_mask(&[12.0, 10.0, 9.99, f32::NAN], near, &mut far);
        assert_eq!(far, vec![false, false, true, true]);
    }

    #[test]
    fn frame_scores_pool_by_adding_counts() {
        let mut pooled = score_pixels(&[1, 0], &[1, 1], &[true, false]);
        pooled.merge(&score_pixels(&[1, 0], &[0, 0], &[false, true]));
        assert_eq!(
            pooled.all,
            Confusion {
                tp: 1,
                fn_: 1,
                tn: 1,
                fp: 1,
                unscored: 0
            }
        );
        assert_eq!(pooled.all.gmeans(), Some(0.5));
        assert_eq!((pooled.far.tp, pooled.far.tn), (1, 1));
    }

    #[test]
    fn class_flips_count_where_the_truth_stayed() {
        let (g, o, u) = (GROUND, OBSTACLE, UNKNOWN);
        let labels_before = [g, g, o, o, g, u];
        let labels = [g, g, o, g, g, u];
        let before = [g, o, o, o, u, g];
        let mask = [o, o, g, g, g, o];
        // Pixel 3's truth changed, 4 was unclassified before, 5 has no label: 0, 1, 2
        // compared; 0 and 2 flipped.
        let flips = class_flips(&labels_before, &before, &labels, &mask).unwrap();
        assert_eq!(
            flips,
            Flips {
                compared: 3,
                flipped: 2
            }
        );
        assert_eq!(flips.rate(), Some(2.0 / 3.0));
        assert_eq!(class_flips(&labels, &before, &labels[..2], &mask), None);
    }
}
