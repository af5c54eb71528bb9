//! Centre-symmetric census transform over a 7x5 window, and the per-row matching cost.
//!
//! Each of the 17 bits compares one pair of pixels placed symmetrically about the centre
//! (`I(p + o) > I(p - o)`), as in Spangenberg et al., "Large scale semi-global matching on
//! the CPU" (2014): half the bits of a full census for nearly the same discrimination. The
//! matching cost of a disparity is the Hamming distance of the left and right codes,
//! `0..=CENSUS_BITS`. Measured on the stereo fixtures (tests/stereo_quality.rs), 7x5 beat
//! 5x5 on KITTI and 9x7 / 7x7 on Middlebury (less foreground fattening at object edges).

use super::aggregate::{Isa, IsaLevel};

/// Half-window sizes: 7 columns, 5 rows.
const HALF_W: isize = 3;
const HALF_H: isize = 2;

/// Bits in a census code, the largest matching cost: one per symmetric pair.
pub const CENSUS_BITS: u8 = (((2 * HALF_W + 1) * (2 * HALF_H + 1) - 1) / 2) as u8;

/// Writes the census codes of rows `rows` of `image` (`width` wide) into `out`, one row after
/// another; coordinates outside the image are clamped to its border.
///
/// One plain loop serves every ISA: the SIMD variants are the same code compiled with wider
/// vector features (the compiler vectorises the per-column comparisons), so they cannot
/// differ from the scalar build.
pub fn census_rows(
    isa: Isa,
    image: &[u8],
    width: usize,
    height: usize,
    rows: std::ops::Range<usize>,
    out: &mut Vec<u32>,
) {
    match isa.level() {
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx512 => {
            // Safety: an `Isa` at `Avx512` exists only where the CPU reported AVX-512 F/BW
            // and AVX2 (`IsaLevel::features`).
            unsafe { census_rows_avx512(image, width, height, rows, out) }
        }
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx2 => {
            // Safety: an `Isa` at `Avx2` exists only where the CPU reported AVX2.
            unsafe { census_rows_avx2(image, width, height, rows, out) }
        }
        _ => census_body(image, width, height, rows, out),
    }
}

/// [`census_body`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn census_rows_avx2(
    image: &[u8],
    width: usize,
    height: usize,
    rows: std::ops::Range<usize>,
    out: &mut Vec<u32>,
) {
    census_body(image, width, height, rows, out);
}

/// [`census_body`] compiled for AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F and BW.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx2")]
unsafe fn census_rows_avx512(
    image: &[u8],
    width: usize,
    height: usize,
    rows: std::ops::Range<usize>,
    out: &mut Vec<u32>,
) {
    census_body(image, width, height, rows, out);
}

/// The census loop of [`census_rows`].
#[inline(always)]
fn census_body(
    image: &[u8],
    width: usize,
    height: usize,
    rows: std::ops::Range<usize>,
    out: &mut Vec<u32>,
) {
    out.clear();
    out.resize(rows.len() * width, 0);
    let clamp_row = |y: isize| y.clamp(0, height as isize - 1) as usize;
    for (row_out, y) in out.chunks_exact_mut(width).zip(rows) {
        for dy in -HALF_H..=0 {
            let above = &image[clamp_row(y as isize + dy) * width..][..width];
            let below = &image[clamp_row(y as isize - dy) * width..][..width];
            let dx_end = if dy == 0 { -1 } else { HALF_W };
            for dx in -HALF_W..=dx_end {
                add_comparison_bit(above, below, dx, row_out);
            }
        }
    }
}

/// Shifts one bit into every code of the row: `above[x + dx] > below[x - dx]`.
#[inline(always)]
fn add_comparison_bit(above: &[u8], below: &[u8], dx: isize, codes: &mut [u32]) {
    let width = codes.len();
    let last = width as isize - 1;
    let at = |row: &[u8], x: isize| row[x.clamp(0, last) as usize];
    // Columns whose two samples are both inside the row, handled without clamping so the
    // loop vectorises; the few border columns go through `at`.
    let margin = dx.unsigned_abs();
    let inner = margin..width.saturating_sub(margin);
    for x in (0..width).filter(|x| !inner.contains(x)) {
        let xi = x as isize;
        codes[x] = (codes[x] << 1) | u32::from(at(above, xi + dx) > at(below, xi - dx));
    }
    if inner.is_empty() {
        return;
    }
    let (a_start, b_start) = (
        (inner.start as isize + dx) as usize,
        (inner.start as isize - dx) as usize,
    );
    let n = inner.len();
    let a = &above[a_start..a_start + n];
    let b = &below[b_start..b_start + n];
    for ((code, &a), &b) in codes[inner].iter_mut().zip(a).zip(b) {
        *code = (*code << 1) | u32::from(a > b);
    }
}

/// Bytes per census code, one byte plane each.
pub const PLANES: usize = (CENSUS_BITS as usize).div_ceil(8);

/// Stores a right-image row of codes as [`PLANES`] byte planes, each right to left and
/// padded with `d_max` zeros, so that plane `k` read at `width - 1 - x + d` holds byte `k` of
/// the code of column `x - d` for 32 consecutive `d` at once. `planes` gets
/// `PLANES * (width + d_max)` bytes.
pub fn right_planes(codes: &[u32], d_max: usize, planes: &mut [u8]) {
    let stride = codes.len() + d_max;
    for (k, plane) in planes.chunks_exact_mut(stride).enumerate() {
        for (p, &c) in plane.iter_mut().zip(codes.iter().rev()) {
            *p = (c >> (8 * k)) as u8;
        }
        plane[codes.len()..].fill(0);
    }
}

/// Matching costs of one row: `cost[x * d_max + d]` = Hamming distance between the left code
/// at `x` and the right code at `x - d`, or [`CENSUS_BITS`] where `x - d` is outside the image.
/// `right` holds the right row's planes (see [`right_planes`]).
pub fn cost_row(isa: Isa, left: &[u32], right: &[u8], d_max: usize, cost: &mut [u8]) {
    match isa.level() {
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx512 if d_max.is_multiple_of(64) => {
            // Safety: an `Isa` at `Avx512` exists only where the CPU reported AVX-512 F/BW.
            unsafe { avx512::cost_row(left, right, d_max, cost) }
        }
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx2 | IsaLevel::Avx512 => {
            // Safety: an `Isa` at `Avx2` or above exists only where the CPU reported AVX2.
            unsafe { avx2::cost_row(left, right, d_max, cost) }
        }
        _ => cost_row_scalar(left, right, d_max, cost),
    }
}

/// The reference of [`cost_row`].
pub fn cost_row_scalar(left: &[u32], right: &[u8], d_max: usize, cost: &mut [u8]) {
    let width = left.len();
    let stride = width + d_max;
    assert!(
        right.len() == PLANES * stride && cost.len() == width * d_max,
        "cost row sizes"
    );
    for (x, (&code, costs)) in left.iter().zip(cost.chunks_exact_mut(d_max)).enumerate() {
        let inside = (x + 1).min(d_max);
        let base = width - 1 - x;
        for (d, c) in costs[..inside].iter_mut().enumerate() {
            let mut bits = 0;
            for k in 0..PLANES {
                bits += ((code >> (8 * k)) as u8 ^ right[k * stride + base + d]).count_ones();
            }
            *c = bits as u8;
        }
        costs[inside..].fill(CENSUS_BITS);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{CENSUS_BITS, PLANES};
    use std::arch::x86_64::*;

    /// AVX2 [`super::cost_row_scalar`]: per plane, XOR 32 right bytes with the left byte and
    /// count bits with the nibble table (`pshufb`).
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn cost_row(left: &[u32], right: &[u8], d_max: usize, cost: &mut [u8]) {
        let width = left.len();
        let stride = width + d_max;
        assert!(
            d_max.is_multiple_of(32)
                && right.len() == PLANES * stride
                && cost.len() == width * d_max,
            "cost row sizes"
        );
        let table = _mm256_setr_epi8(
            0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4, 0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2,
            3, 3, 4,
        );
        let nibble = _mm256_set1_epi8(0x0f);
        for (x, (&code, costs)) in left.iter().zip(cost.chunks_exact_mut(d_max)).enumerate() {
            let base = width - 1 - x;
            let bytes: [__m256i; PLANES] =
                std::array::from_fn(|k| _mm256_set1_epi8((code >> (8 * k)) as i8));
            for chunk in 0..d_max / 32 {
                let mut acc = _mm256_setzero_si256();
                for (k, &b) in bytes.iter().enumerate() {
                    // Safety: base + 32 * chunk + 32 <= width + d_max = stride, so the load
                    // stays inside plane k (the padding covers columns left of the image).
                    let r = unsafe {
                        _mm256_loadu_si256(
                            right.as_ptr().add(k * stride + base + 32 * chunk).cast(),
                        )
                    };
                    let v = _mm256_xor_si256(r, b);
                    let lo = _mm256_shuffle_epi8(table, _mm256_and_si256(v, nibble));
                    let hi = _mm256_shuffle_epi8(
                        table,
                        _mm256_and_si256(_mm256_srli_epi16(v, 4), nibble),
                    );
                    acc = _mm256_add_epi8(acc, _mm256_add_epi8(lo, hi));
                }
                // Safety: 32 * chunk + 32 <= d_max = costs.len().
                unsafe { _mm256_storeu_si256(costs.as_mut_ptr().add(32 * chunk).cast(), acc) };
            }
            let inside = (x + 1).min(d_max);
            costs[inside..].fill(CENSUS_BITS);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{CENSUS_BITS, PLANES};
    use std::arch::x86_64::*;

    /// Bits set in each byte of `v`, by a nibble table (`vpshufb`): AVX-512 BW alone, as
    /// the development CPUs have no BITALG (`vpopcntb`).
    #[target_feature(enable = "avx512f,avx512bw")]
    #[inline]
    fn popcount_bytes(v: __m512i) -> __m512i {
        let table = _mm512_broadcast_i32x4(_mm_setr_epi8(
            0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4,
        ));
        let low = _mm512_set1_epi8(0x0f);
        let lo = _mm512_shuffle_epi8(table, _mm512_and_si512(v, low));
        let hi = _mm512_shuffle_epi8(table, _mm512_and_si512(_mm512_srli_epi16::<4>(v), low));
        _mm512_add_epi8(lo, hi)
    }

    /// AVX-512 [`super::cost_row_scalar`] for multiples of 64 disparities.
    ///
    /// # Safety
    /// The CPU must support AVX-512 F and BW.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub unsafe fn cost_row(left: &[u32], right: &[u8], d_max: usize, cost: &mut [u8]) {
        let width = left.len();
        let stride = width + d_max;
        assert!(
            d_max.is_multiple_of(64)
                && right.len() == PLANES * stride
                && cost.len() == width * d_max,
            "cost row sizes"
        );
        for (x, (&code, costs)) in left.iter().zip(cost.chunks_exact_mut(d_max)).enumerate() {
            let base = width - 1 - x;
            let bytes: [__m512i; PLANES] =
                std::array::from_fn(|k| _mm512_set1_epi8((code >> (8 * k)) as i8));
            for chunk in 0..d_max / 64 {
                let mut acc = _mm512_setzero_si512();
                for (k, &b) in bytes.iter().enumerate() {
                    // Safety: base + 64 * chunk + 64 <= width + d_max = stride, inside plane k.
                    let r = unsafe {
                        _mm512_loadu_si512(
                            right.as_ptr().add(k * stride + base + 64 * chunk).cast(),
                        )
                    };
                    acc = _mm512_add_epi8(acc, popcount_bytes(_mm512_xor_si512(r, b)));
                }
                // Safety: 64 * chunk + 64 <= d_max = costs.len().
                unsafe { _mm512_storeu_si512(costs.as_mut_ptr().add(64 * chunk).cast(), acc) };
            }
            let inside = (x + 1).min(d_max);
            costs[inside..].fill(CENSUS_BITS);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_image_has_zero_codes_and_costs() {
        let image = vec![7u8; 20 * 9];
        let mut codes = Vec::new();
        census_rows(Isa::scalar(), &image, 20, 9, 0..9, &mut codes);
        assert!(codes.iter().all(|&c| c == 0));
        let mut planes = vec![0u8; PLANES * (20 + 32)];
        right_planes(&codes[..20], 32, &mut planes);
        let mut cost = vec![0u8; 20 * 32];
        cost_row_scalar(&codes[..20], &planes, 32, &mut cost);
        for x in 0..20 {
            for d in 0..32 {
                let want = if d <= x { 0 } else { CENSUS_BITS };
                assert_eq!(cost[x * 32 + d], want, "x {x} d {d}");
            }
        }
    }

    #[test]
    fn shifted_texture_costs_zero_at_its_shift() {
        let (w, h, shift) = (40usize, 9usize, 3usize);
        let texture = |x: usize, y: usize| ((x * 37 + y * 11 + (x * x) % 13) % 251) as u8;
        let left: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).map(move |x| texture(x, y)))
            .collect();
        let right: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).map(move |x| texture(x + shift, y)))
            .collect();
        let (mut cl, mut cr) = (Vec::new(), Vec::new());
        census_rows(Isa::scalar(), &left, w, h, 4..5, &mut cl);
        census_rows(Isa::scalar(), &right, w, h, 4..5, &mut cr);
        let fast_sets: Vec<Isa> = crate::isa_coverage::fast_sets();
        // Recorded in the test output (`--nocapture`): which kernels were really compared.
        eprintln!("census: scalar compared with {fast_sets:?}");
        for &isa in &fast_sets {
            let mut fast = Vec::new();
            census_rows(isa, &left, w, h, 0..h, &mut fast);
            let mut reference = Vec::new();
            census_rows(Isa::scalar(), &left, w, h, 0..h, &mut reference);
            assert_eq!(fast, reference, "{isa:?}");
        }
        let mut planes = vec![0u8; PLANES * (w + 32)];
        right_planes(&cr, 32, &mut planes);
        let mut cost = vec![0u8; w * 32];
        cost_row_scalar(&cl, &planes, 32, &mut cost);
        // Away from the borders the right image at x - shift equals the left one at x.
        for x in 10..30 {
            assert_eq!(cost[x * 32 + shift], 0, "x {x}");
        }
        // Against a direct Hamming distance, and the fast kernel against the reference.
        for x in 0..w {
            for d in 0..=x.min(31) {
                assert_eq!(
                    u32::from(cost[x * 32 + d]),
                    (cl[x] ^ cr[x - d]).count_ones(),
                    "x {x} d {d}"
                );
            }
        }
        let mut fast = vec![0u8; w * 32];
        cost_row(Isa::at_most(IsaLevel::Avx2), &cl, &planes, 32, &mut fast);
        assert_eq!(cost, fast);
    }

    #[test]
    fn every_cost_kernel_matches_the_reference_at_every_width() {
        let (w, h) = (150usize, 9usize);
        let image: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        let right_image: Vec<u8> = (0..w * h).map(|i| ((i * 104_729) % 241) as u8).collect();
        let (mut cl, mut cr) = (Vec::new(), Vec::new());
        census_rows(Isa::scalar(), &image, w, h, 4..5, &mut cl);
        census_rows(Isa::scalar(), &right_image, w, h, 4..5, &mut cr);
        let fast_sets: Vec<Isa> = crate::isa_coverage::fast_sets();
        eprintln!("cost_row: scalar compared with {fast_sets:?} at 64..=256 disparities");
        for d_max in [64usize, 128, 192, 256] {
            let mut planes = vec![0u8; PLANES * (w + d_max)];
            right_planes(&cr, d_max, &mut planes);
            let mut want = vec![0u8; w * d_max];
            cost_row_scalar(&cl, &planes, d_max, &mut want);
            for &isa in &fast_sets {
                let mut got = vec![0u8; w * d_max];
                cost_row(isa, &cl, &planes, d_max, &mut got);
                assert_eq!(want, got, "{isa:?} d_max {d_max}");
            }
        }
    }
}
