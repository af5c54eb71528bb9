//! Distance-normalised texture features (robust profile).
//!
//! A texture of metric wavelength `lambda` on the ground, seen at range `Z`, has an image
//! wavelength of `lambda f / Z` pixels: the same road answers the Gabor bank's scale `s`
//! at the near field's range and a finer scale far away, so a model trained on near
//! road does not recognise far road (Hadsell et al., "Learning long-range vision for
//! autonomous off-road driving", J. Field Robotics 2009, who extract features from a
//! distance-normalised pyramid for this reason). The bank's scales are octaves
//! (wavelength `4 * 2^s` px), so at range `Z` the scale that sees what scale `k` sees at
//! the reference range `Z_ref` is `k - log2(Z / Z_ref)`. [`normalise_scales`] replaces
//! each patch's Gabor statistics at scale `k` with those at that scale, interpolated
//! linearly between the two octaves around it and clamped to the bank (a far patch's
//! coarsest scales repeat its finest, a near patch's finest repeat its coarsest).
//!
//! A patch's range is that of the fitted ground plane under its centre; a patch at or
//! above the plane's horizon takes the farthest range below it. `Z_ref` is the median
//! range of the training patches, so the near field's features are nearly unchanged.
//! The bank's kernels are normalised alike at every level, so a texture's magnitude is
//! comparable across scales.

use farsight_proto::{GABOR_ORIENTATIONS, GABOR_SCALES};

use super::buffers::PatchGrid;
use super::ground::Plane;

/// Index of the first Gabor feature of a row (after the six colour features).
const GABOR_START: usize = 6;

/// Features per Gabor scale: a mean and a standard deviation per orientation.
const PER_SCALE: usize = 2 * GABOR_ORIENTATIONS;

/// The octave shift of every patch, `log2(Z / Z_ref)`, from the plane's disparity under
/// its centre: `Z = f B / d`, so `log2(Z / Z_ref) = log2(d_ref / d)`, with `d_ref` the
/// median plane disparity of the `reference` patches. Patches at or above the horizon
/// take the largest shift of the patches below it. `None` when no reference patch is
/// below the horizon.
pub fn octave_shifts(grid: PatchGrid, plane: &Plane, reference: &[usize]) -> Option<Vec<f32>> {
    let centre_disparity = |index: usize| {
        let (x0, y0, w, h) = grid.patch_rect(index % grid.patches_x, index / grid.patches_x);
        plane.disparity(x0 as f64 + w as f64 / 2.0, y0 as f64 + h as f64 / 2.0)
    };
    let mut near: Vec<f64> = reference
        .iter()
        .map(|&i| centre_disparity(i))
        .filter(|&d| d > 0.0)
        .collect();
    if near.is_empty() {
        return None;
    }
    near.sort_by(f64::total_cmp);
    let d_ref = near[near.len() / 2];
    let mut shifts: Vec<f32> = (0..grid.len())
        .map(|i| {
            let d = centre_disparity(i);
            if d > 0.0 {
                (d_ref / d).log2() as f32
            } else {
                f32::NAN
            }
        })
        .collect();
    let farthest = shifts
        .iter()
        .copied()
        .filter(|s| s.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    for s in &mut shifts {
        if !s.is_finite() {
            *s = farthest;
        }
    }
    Some(shifts)
}

/// Moves every patch's Gabor statistics by its octave shift (module doc): feature rows
/// of `row_len` values, patch-major, `shifts[i]` for patch `i`.
pub fn normalise_scales(features: &mut [f32], row_len: usize, shifts: &[f32]) {
    assert_eq!(
        features.len(),
        shifts.len() * row_len,
        "one shift per patch"
    );
    let top = (GABOR_SCALES - 1) as f32;
    let mut scales = [[0f32; PER_SCALE]; GABOR_SCALES];
    for (row, &shift) in features.chunks_exact_mut(row_len).zip(shifts) {
        if shift == 0.0 {
            continue;
        }
        let gabor = &mut row[GABOR_START..GABOR_START + GABOR_SCALES * PER_SCALE];
        for (s, scale) in scales.iter_mut().enumerate() {
            scale.copy_from_slice(&gabor[s * PER_SCALE..(s + 1) * PER_SCALE]);
        }
        for k in 0..GABOR_SCALES {
            let source = (k as f32 - shift).clamp(0.0, top);
            let low = source.floor() as usize;
            let high = (low + 1).min(GABOR_SCALES - 1);
            let t = source - low as f32;
            for j in 0..PER_SCALE {
                gabor[k * PER_SCALE + j] = (1.0 - t) * scales[low][j] + t * scales[high][j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use farsight_proto::FEATURE_COUNT;

    /// A row whose Gabor features at scale `s` all hold `10 s`, colour features 1.
    fn row() -> Vec<f32> {
        let mut r = vec![1.0; FEATURE_COUNT];
        for s in 0..GABOR_SCALES {
            r[GABOR_START + s * PER_SCALE..GABOR_START + (s + 1) * PER_SCALE].fill(10.0 * s as f32);
        }
        r
    }

    fn scale_values(r: &[f32]) -> Vec<f32> {
        (0..GABOR_SCALES)
            .map(|s| r[GABOR_START + s * PER_SCALE])
            .collect()
    }

    #[test]
    fn a_patch_twice_as_far_reads_one_octave_finer() {
        let mut features = [row(), row(), row()].concat();
        normalise_scales(&mut features, FEATURE_COUNT, &[0.0, 1.0, -0.5]);
        let rows: Vec<&[f32]> = features.chunks_exact(FEATURE_COUNT).collect();
        assert_eq!(scale_values(rows[0]), [0.0, 10.0, 20.0, 30.0]);
        // Twice as far: scale k takes scale k - 1; scale 0 repeats the finest.
        assert_eq!(scale_values(rows[1]), [0.0, 0.0, 10.0, 20.0]);
        // Nearer by half an octave: between k and k + 1, the coarsest repeats.
        assert_eq!(scale_values(rows[2]), [5.0, 15.0, 25.0, 30.0]);
        // Colour features and every orientation's mean and std move alike.
        assert!(rows.iter().all(|r| r[..GABOR_START] == [1.0; 6]));
        assert!(rows[1][GABOR_START + PER_SCALE..GABOR_START + 2 * PER_SCALE] == [0.0; 8]);
    }

    #[test]
    fn shifts_follow_the_plane_and_the_horizon_takes_the_farthest() {
        // d = v - 10 on a 1-wide, 40-row image of 10x10 patches: centres at rows 5, 15,
        // 25, 35 have plane disparities -5 (above the horizon), 5, 15, 25.
        let plane = Plane {
            a: 0.0,
            b: 1.0,
            c: -10.0,
        };
        let grid = PatchGrid::new(10, 40, 10);
        let shifts = octave_shifts(grid, &plane, &[2, 3]).unwrap();
        // d_ref is the upper median of 15 and 25: 25.
        let want = [
            (25.0f32 / 5.0).log2(),
            (25.0f32 / 5.0).log2(),
            (25.0f32 / 15.0).log2(),
            0.0,
        ];
        for (got, want) in shifts.iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{shifts:?}");
        }
        assert_eq!(octave_shifts(grid, &plane, &[0]), None);
    }
}
