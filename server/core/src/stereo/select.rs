//! From the aggregated costs of one row to disparities: winner-takes-all, uniqueness test,
//! sub-pixel parabola, and the left-right consistency check.

use super::aggregate::{Isa, IsaLevel};

/// Per-row decision parameters.
#[derive(Debug, Clone, Copy)]
pub struct Selection {
    /// Disparities per pixel in `sum`.
    pub d_max: usize,
    /// Disparities searched, `0..searched` (`<= d_max`, a multiple of 16): the rest is
    /// padding, never selected.
    pub searched: usize,
    /// Uniqueness margin in percent.
    pub uniqueness: u32,
    /// Largest left-right disagreement in pixels.
    pub lr_max_diff: u32,
}

/// Turns the summed costs of one row (`sum[x * d_max + d]`) into disparities `out[x]`
/// (NaN = rejected). `winners` and `right_best` (one entry per column) are scratch.
///
/// The left-right check follows OpenCV's StereoSGBM: the right image's disparity at column
/// `x - d` is the winner of the cheapest left pixel whose winner lands there, so the check
/// costs one pass over the row instead of a second search over all disparities.
pub fn select_row(
    isa: Isa,
    sel: &Selection,
    sum: &mut [u16],
    winners: &mut [(u16, u16)],
    right_best: &mut [(u16, u16)],
    out: &mut [f32],
) {
    let d_max = sel.d_max;
    // A tolerance of the whole search range rejects nothing (a pixel's own winner claims
    // its right column, so every right disparity found is within the range): the check,
    // off by default, then costs nothing.
    let check = (sel.lr_max_diff as usize) < sel.searched;
    if check {
        right_best.fill((u16::MAX, u16::MAX));
    }
    for (x, (costs, winner)) in sum
        .chunks_exact_mut(d_max)
        .zip(winners.iter_mut())
        .enumerate()
    {
        let costs = &mut costs[..sel.searched];
        let (best, d) = argmin(isa, costs);
        *winner = (best, d as u16);
        // A match beyond the left edge of the right image has no partner.
        if d > x || !unique(isa, sel.uniqueness, costs, best, d) {
            *winner = (best, u16::MAX);
            continue;
        }
        if check {
            let slot = &mut right_best[x - d];
            if best < slot.0 {
                *slot = (best, d as u16);
            }
        }
    }
    for (x, ((costs, &(best, d)), out)) in sum
        .chunks_exact(d_max)
        .zip(winners.iter())
        .zip(out.iter_mut())
        .enumerate()
    {
        *out = f32::NAN;
        if d == u16::MAX {
            continue;
        }
        let d = usize::from(d);
        if check && usize::from(right_best[x - d].1).abs_diff(d) > sel.lr_max_diff as usize {
            continue;
        }
        *out = refine(&costs[..sel.searched], best, d);
    }
}

/// The parabola through the costs around the winner `d`.
fn refine(costs: &[u16], best: u16, d: usize) -> f32 {
    if d == 0 || d + 1 == costs.len() {
        return d as f32;
    }
    let (a, b, c) = (
        i32::from(costs[d - 1]),
        i32::from(best),
        i32::from(costs[d + 1]),
    );
    let denom = a + c - 2 * b;
    if denom > 0 {
        d as f32 + (a - c) as f32 / (2 * denom) as f32
    } else {
        d as f32
    }
}

/// Whether the winner `d` (cost `best`) beats every disparity more than one away from it by
/// `uniqueness` percent. Briefly masks the winner's neighbourhood in `costs`.
fn unique(isa: Isa, uniqueness: u32, costs: &mut [u16], best: u16, d: usize) -> bool {
    if uniqueness == 0 {
        return true;
    }
    let near = d.saturating_sub(1)..(d + 2).min(costs.len());
    let mut saved = [0u16; 3];
    saved[..near.len()].copy_from_slice(&costs[near.clone()]);
    costs[near.clone()].fill(u16::MAX);
    let (rival, _) = argmin(isa, costs);
    costs[near.clone()].copy_from_slice(&saved[..near.len()]);
    u32::from(rival) * (100 - uniqueness) >= u32::from(best) * 100
}

/// The smallest value and its first index.
fn argmin(isa: Isa, costs: &[u16]) -> (u16, usize) {
    match isa.level() {
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx512 if costs.len().is_multiple_of(32) => {
            // Safety: an `Isa` at `Avx512` exists only where the CPU reported AVX-512 F/BW,
            // AVX2 and SSE4.1.
            unsafe { avx512::argmin(costs) }
        }
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx2 | IsaLevel::Avx512 => {
            // Safety: an `Isa` at `Avx2` or above exists only where the CPU reported AVX2 and
            // SSE4.1.
            unsafe { avx2::argmin(costs) }
        }
        _ => argmin_scalar(costs),
    }
}

/// The reference of [`argmin`].
fn argmin_scalar(costs: &[u16]) -> (u16, usize) {
    let (mut best, mut at) = (u16::MAX, 0);
    for (d, &c) in costs.iter().enumerate() {
        if c < best {
            best = c;
            at = d;
        }
    }
    (best, at)
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// AVX2 [`super::argmin_scalar`] for lengths that are multiples of 16.
    ///
    /// # Safety
    /// The CPU must support AVX2 and SSE4.1.
    #[target_feature(enable = "avx2,sse4.1")]
    pub unsafe fn argmin(costs: &[u16]) -> (u16, usize) {
        assert!(
            costs.len().is_multiple_of(16) && !costs.is_empty(),
            "argmin length"
        );
        let chunks = costs.len() / 16;
        // Safety: chunk k covers elements 16k..16k+16 < costs.len().
        let load = |k: usize| unsafe { _mm256_loadu_si256(costs.as_ptr().add(16 * k).cast()) };
        let mut m = load(0);
        for k in 1..chunks {
            m = _mm256_min_epu16(m, load(k));
        }
        let m = _mm_minpos_epu16(_mm_min_epu16(
            _mm256_castsi256_si128(m),
            _mm256_extracti128_si256(m, 1),
        ));
        let best = _mm_extract_epi16(m, 0) as u16;
        let target = _mm256_set1_epi16(best as i16);
        for k in 0..chunks {
            let mask = _mm256_movemask_epi8(_mm256_cmpeq_epi16(load(k), target)) as u32;
            if mask != 0 {
                return (best, 16 * k + mask.trailing_zeros() as usize / 2);
            }
        }
        unreachable!("the minimum occurs in the slice")
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// AVX-512 [`super::argmin_scalar`] for lengths that are multiples of 32: one pass
    /// keeps each lane's minimum, the reduction finds the smallest, and an equality mask
    /// over the (cached) costs names its first index.
    ///
    /// # Safety
    /// The CPU must support AVX-512 F and BW, AVX2 and SSE4.1.
    #[target_feature(enable = "avx512f,avx512bw,avx2,sse4.1")]
    pub unsafe fn argmin(costs: &[u16]) -> (u16, usize) {
        assert!(
            costs.len().is_multiple_of(32) && !costs.is_empty(),
            "argmin length"
        );
        let chunks = costs.len() / 32;
        // Safety: chunk k covers elements 32k..32k+32 <= costs.len().
        let load = |k: usize| unsafe { _mm512_loadu_si512(costs.as_ptr().add(32 * k).cast()) };
        let mut m = load(0);
        for k in 1..chunks {
            m = _mm512_min_epu16(m, load(k));
        }
        let m = _mm256_min_epu16(_mm512_castsi512_si256(m), _mm512_extracti64x4_epi64(m, 1));
        let m = _mm_minpos_epu16(_mm_min_epu16(
            _mm256_castsi256_si128(m),
            _mm256_extracti128_si256(m, 1),
        ));
        let best = _mm_extract_epi16(m, 0) as u16;
        let target = _mm512_set1_epi16(best as i16);
        for k in 0..chunks {
            let mask = _mm512_cmpeq_epu16_mask(load(k), target);
            if mask != 0 {
                return (best, 32 * k + mask.trailing_zeros() as usize);
            }
        }
        unreachable!("the minimum occurs in the slice")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(sel: &Selection, sum: &mut [u16]) -> Vec<f32> {
        let width = sum.len() / sel.d_max;
        let mut out = vec![0.0; width];
        let (mut winners, mut right) = (vec![(0, 0); width], vec![(0, 0); width]);
        select_row(Isa::scalar(), sel, sum, &mut winners, &mut right, &mut out);
        out
    }

    #[test]
    fn picks_the_minimum_with_a_sub_pixel_offset() {
        let sel = Selection {
            d_max: 16,
            searched: 16,
            uniqueness: 0,
            lr_max_diff: 1,
        };
        // Pixel 3: costs 9, 4, 2, 8 at d 0..4 -> winner 2, parabola (4 - 8) / (2 * (4 + 8 - 4)) = -0.25.
        let mut sum = vec![50u16; 16 * 4];
        sum[48..52].copy_from_slice(&[9, 4, 2, 8]);
        let out = run(&sel, &mut sum);
        assert_eq!(out[3], 1.75);
        // Pixels 0 and 2 choose d = 0 (first minimum) and agree with themselves; pixel 1
        // lands on right column 1, which the cheaper pixel 3 claims.
        assert_eq!((out[0], out[2]), (0.0, 0.0));
        assert!(out[1].is_nan());
    }

    #[test]
    fn uniqueness_rejects_an_ambiguous_pixel() {
        let mut costs = vec![60u16; 16];
        costs[0] = 10;
        costs[3] = 11;
        assert!(!unique(Isa::scalar(), 15, &mut costs, 10, 0));
        assert!(unique(Isa::scalar(), 5, &mut costs, 10, 0));
        assert_eq!((costs[0], costs[1]), (10, 60), "costs restored");
    }

    #[test]
    fn left_right_check_rejects_the_occluded_pixel() {
        // Pixels 4 (d 2) and 5 (d 3) both land on right column 2; pixel 5 is cheaper.
        let sel = Selection {
            d_max: 16,
            searched: 16,
            uniqueness: 0,
            lr_max_diff: 0,
        };
        let mut sum = vec![90u16; 16 * 6];
        sum[4 * 16 + 2] = 20;
        sum[5 * 16 + 3] = 10;
        let out = run(&sel, &mut sum);
        assert!(out[4].is_nan());
        assert_eq!(out[5], 3.0);
    }

    #[test]
    fn every_argmin_kernel_matches_scalar() {
        let sets = crate::isa_coverage::fast_sets();
        eprintln!("argmin: scalar compared with {sets:?}");
        for len in [16, 32, 48, 64, 128, 256] {
            for (first, second) in [(0, 5), (7, 3), (len - 1, 0), (len / 2, len / 2 + 1)] {
                let mut costs: Vec<u16> = (0..len as u32)
                    .map(|i| ((i * 7919) % 211) as u16 + 5)
                    .collect();
                costs[first] = 3;
                costs[second] = 3;
                let want = argmin_scalar(&costs);
                assert_eq!(want, (3, first.min(second)));
                for &isa in &sets {
                    assert_eq!(argmin(isa, &costs), want, "{isa:?}, {len}");
                }
            }
        }
    }
}
