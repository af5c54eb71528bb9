//! One step of SGM path aggregation, with a scalar reference and AVX2 and AVX-512 kernels.
//!
//! Along a path r, `L(p, d) = C(p, d) + min(L(p-r, d), L(p-r, d±1) + P1, min_k L(p-r, k) + P2)
//! - min_k L(p-r, k)` (Hirschmüller 2008, eq. 13). Subtracting the previous minimum first
//! keeps every value in `0..=C_max + P2`, so with census costs and `P2 <= super::MAX_P2` the
//! recursion runs exactly in saturating `u8` arithmetic: 32 disparities per AVX2 operation.
//! The step also adds `L` into the pixel's `u16` sum over paths (at most 8 x 255), or
//! starts it ([`STORE`], [`BASE`]), which spares clearing buffers, or leaves it ([`NONE`]).

/// The kernel sets, ordered from slowest: what an [`Isa`] token names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum IsaLevel {
    /// Plain Rust, the reference every fast kernel must match bit for bit.
    Scalar,
    /// AVX2 + SSE4.1 (`std::arch`).
    Avx2,
    /// AVX-512 F + BW on top of AVX2 (64 disparities per operation; disparity counts that
    /// are not a multiple of 64 use the AVX2 kernels).
    Avx512,
}

impl IsaLevel {
    /// The CPU features this level's kernels are compiled with (and detected for).
    pub fn features(self) -> &'static str {
        match self {
            IsaLevel::Scalar => "none",
            IsaLevel::Avx2 => "avx2, sse4.1",
            IsaLevel::Avx512 => "avx512f, avx512bw, avx2, sse4.1",
        }
    }
}

/// Which kernels run, as a proof that this CPU runs them: an `Isa` is only made from the
/// features detected at run time (once per process), so safe code that holds one can call
/// the `#[target_feature]` kernels it names. There is no way to make an `Isa` above what
/// the CPU reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Isa(IsaLevel);

impl Isa {
    /// The fastest kernels this CPU runs (detected once, then remembered).
    pub fn detect() -> Self {
        static DETECTED: std::sync::OnceLock<IsaLevel> = std::sync::OnceLock::new();
        Isa(*DETECTED.get_or_init(detect_level))
    }

    /// The plain reference kernels, which every CPU runs.
    pub fn scalar() -> Self {
        Isa(IsaLevel::Scalar)
    }

    /// `level` if this CPU runs it, else the best level below it that it runs.
    pub fn at_most(level: IsaLevel) -> Self {
        Isa(level.min(Isa::detect().0))
    }

    /// Every kernel set this CPU runs, slowest first (for tests and benches: a comparison
    /// across these says which sets it really compared).
    pub fn all() -> Vec<Isa> {
        [IsaLevel::Scalar, IsaLevel::Avx2, IsaLevel::Avx512]
            .into_iter()
            .filter(|&level| level <= Isa::detect().0)
            .map(Isa)
            .collect()
    }

    /// The kernel set.
    pub fn level(self) -> IsaLevel {
        self.0
    }
}

fn detect_level() -> IsaLevel {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("sse4.1") {
            let avx512 =
                is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512bw");
            return if avx512 {
                IsaLevel::Avx512
            } else {
                IsaLevel::Avx2
            };
        }
    }
    IsaLevel::Scalar
}

/// Step mode: no sum.
pub const NONE: u8 = 0;
/// Step mode: `sum = L`.
pub const STORE: u8 = 1;
/// Step mode: `sum += L`.
pub const ADD: u8 = 2;
/// Step mode: `sum = base + L` (`base` holds another path's `u8` costs).
pub const BASE: u8 = 3;

/// One path step for one pixel: `prev` is `L(p - r, ·)` with minimum `prev_min` (all zeros
/// with minimum 0 starts a path: `L = C`), `p2` the penalty already adapted to this step.
/// Writes `L(p, ·)` to `out`, updates `sum` as `MODE` says ([`NONE`], [`STORE`], [`ADD`],
/// [`BASE`]), and returns its minimum. All slices have the disparity count as length, except
/// that `sum` may be empty for [`NONE`] and `base` is read only for [`BASE`]; SIMD needs a
/// multiple of 32.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn step<const MODE: u8>(
    isa: Isa,
    prev: &[u8],
    prev_min: u8,
    cost: &[u8],
    p1: u8,
    p2: u8,
    out: &mut [u8],
    sum: &mut [u16],
    base: &[u8],
) -> u8 {
    match isa.level() {
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx512 if cost.len().is_multiple_of(64) => {
            // Safety: an `Isa` at `Avx512` exists only where the CPU reported AVX-512 F/BW,
            // AVX2 and SSE4.1 (`IsaLevel::features`); the kernel checks lengths.
            unsafe { avx512::step::<MODE>(prev, prev_min, cost, p1, p2, out, sum, base) }
        }
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx2 | IsaLevel::Avx512 => {
            // Safety: an `Isa` at `Avx2` or above exists only where the CPU reported AVX2 and
            // SSE4.1; the kernel checks lengths.
            unsafe { avx2::step::<MODE>(prev, prev_min, cost, p1, p2, out, sum, base) }
        }
        _ => step_scalar::<MODE>(prev, prev_min, cost, p1, p2, out, sum, base),
    }
}

/// What advancing a path by one row reads and writes (see [`vertical_row`]).
pub struct PathRow<'a> {
    /// Disparities per pixel.
    pub d_max: usize,
    /// Small-change penalty.
    pub p1: u8,
    /// P2 by the grey-level step `|ΔI|` along the path.
    pub p2_by_step: &'a [u8; 256],
    /// This row's matching costs, `width * d_max`.
    pub cost: &'a [u8],
    /// This row's grey levels.
    pub grey: &'a [u8],
    /// A path start: `d_max` zeros.
    pub zeros: &'a [u8],
    /// The pixels' sums over paths, updated as the step mode says (empty for [`NONE`]).
    pub sum: &'a mut [u16],
    /// Another path's costs for [`BASE`] (else empty).
    pub base: &'a [u8],
}

/// Advances a vertical or diagonal path by one row. Pixel `x` continues from column
/// `x + dx` of the previous row along the sweep, whose costs, minima and grey levels are
/// `prev` (`None` on the sweep's first row, or where `x + dx` is outside: the path starts).
/// Writes the row's path costs to `cur` and minima to `cur_min`.
#[allow(clippy::too_many_arguments)]
pub fn vertical_row<const MODE: u8>(
    isa: Isa,
    row: PathRow,
    dx: isize,
    prev: Option<(&[u8], &[u8], &[u8])>,
    cur: &mut [u8],
    cur_min: &mut [u8],
) {
    match isa.level() {
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx512 if row.d_max.is_multiple_of(64) => {
            // Safety: an `Isa` at `Avx512` exists only where the CPU reported AVX-512 F/BW,
            // AVX2 and SSE4.1 (`IsaLevel::features`).
            unsafe { avx512::vertical_row::<MODE>(row, dx, prev, cur, cur_min) }
        }
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx2 | IsaLevel::Avx512 => {
            // Safety: an `Isa` at `Avx2` or above exists only where the CPU reported AVX2 and
            // SSE4.1.
            unsafe { avx2::vertical_row::<MODE>(row, dx, prev, cur, cur_min) }
        }
        _ => vertical_body::<MODE>(row, dx, prev, cur, cur_min, step_scalar::<MODE>),
    }
}

/// Runs the left-to-right and the right-to-left path over each of `N` rows, each step
/// adding into the row's `sum` ([`ADD`]); `lines` is scratch for two pixels' costs per
/// direction and row. The rows' paths are independent: they run interleaved, `2 N`
/// dependency chains that keep the core busy while each step waits for the one before.
pub fn horizontal_rows<const N: usize>(
    isa: Isa,
    rows: [PathRow; N],
    lines: &mut [[Vec<u8>; 4]; N],
) {
    match isa.level() {
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx512 if rows.iter().all(|r| r.d_max.is_multiple_of(64)) => {
            // Safety: an `Isa` at `Avx512` exists only where the CPU reported AVX-512 F/BW,
            // AVX2 and SSE4.1 (`IsaLevel::features`).
            unsafe { avx512::horizontal_rows(rows, lines) }
        }
        #[cfg(target_arch = "x86_64")]
        IsaLevel::Avx2 | IsaLevel::Avx512 => {
            // Safety: an `Isa` at `Avx2` or above exists only where the CPU reported AVX2 and
            // SSE4.1.
            unsafe { avx2::horizontal_rows(rows, lines) }
        }
        _ => horizontal_body(rows, lines, step_scalar::<ADD>),
    }
}

/// The pixel loop of [`vertical_row`], shared by every ISA (inlined into each kernel set so
/// the steps inline too).
#[inline(always)]
fn vertical_body<const MODE: u8>(
    row: PathRow,
    dx: isize,
    prev: Option<(&[u8], &[u8], &[u8])>,
    cur: &mut [u8],
    cur_min: &mut [u8],
    step: impl Fn(&[u8], u8, &[u8], u8, u8, &mut [u8], &mut [u16], &[u8]) -> u8,
) {
    let d = row.d_max;
    let width = row.grey.len();
    for (x, &level) in row.grey.iter().enumerate() {
        let px = x as isize + dx;
        let cell = x * d..(x + 1) * d;
        let (from, from_min, p2) = match prev {
            Some((costs, mins, grey)) if px >= 0 && (px as usize) < width => {
                let px = px as usize;
                let p2 = row.p2_by_step[usize::from(level.abs_diff(grey[px]))];
                (&costs[px * d..(px + 1) * d], mins[px], p2)
            }
            _ => (row.zeros, 0, 0),
        };
        let sum = if MODE == NONE {
            &mut [][..]
        } else {
            &mut row.sum[cell.clone()]
        };
        let base = if MODE == BASE {
            &row.base[cell.clone()]
        } else {
            &[][..]
        };
        cur_min[x] = step(
            from,
            from_min,
            &row.cost[cell.clone()],
            row.p1,
            p2,
            &mut cur[cell],
            sum,
            base,
        );
    }
}

/// The pixel loop of [`horizontal_rows`], shared by every ISA.
#[inline(always)]
fn horizontal_body<const N: usize>(
    mut rows: [PathRow; N],
    lines: &mut [[Vec<u8>; 4]; N],
    step: impl Fn(&[u8], u8, &[u8], u8, u8, &mut [u8], &mut [u16], &[u8]) -> u8,
) {
    let width = rows.first().map_or(0, |r| r.grey.len());
    // Each step waits for the previous pixel's costs, so the directions and rows are
    // interleaved. The sums are exact integers, so the order of the additions does not
    // change them.
    let mut forward_min = [None; N];
    let mut backward_min = [None; N];
    for i in 0..width {
        for (r, (row, line)) in rows.iter_mut().zip(lines.iter_mut()).enumerate() {
            let d = row.d_max;
            let [fa, fb, ba, bb] = line;
            for (x, before, prev_min, a, b) in [
                (
                    i,
                    i.wrapping_sub(1),
                    &mut forward_min[r],
                    &mut *fa,
                    &mut *fb,
                ),
                (
                    width - 1 - i,
                    width - i,
                    &mut backward_min[r],
                    &mut *ba,
                    &mut *bb,
                ),
            ] {
                let cell = x * d..(x + 1) * d;
                let (from, min, p2) = match *prev_min {
                    Some(m) => (
                        &a[..],
                        m,
                        row.p2_by_step[usize::from(row.grey[x].abs_diff(row.grey[before]))],
                    ),
                    None => (row.zeros, 0, 0),
                };
                *prev_min = Some(step(
                    from,
                    min,
                    &row.cost[cell.clone()],
                    row.p1,
                    p2,
                    b,
                    &mut row.sum[cell],
                    &[],
                ));
                std::mem::swap(a, b);
            }
        }
    }
}

/// The reference step (see [`step`]).
#[allow(clippy::too_many_arguments)]
pub fn step_scalar<const MODE: u8>(
    prev: &[u8],
    prev_min: u8,
    cost: &[u8],
    p1: u8,
    p2: u8,
    out: &mut [u8],
    sum: &mut [u16],
    base: &[u8],
) -> u8 {
    let n = cost.len();
    assert!(
        lengths_fit::<MODE>(n, prev, out, sum, base),
        "step slices differ in length"
    );
    let q = |d: usize| prev[d] - prev_min;
    let mut min = u8::MAX;
    for d in 0..n {
        let below = if d > 0 { q(d - 1) } else { u8::MAX };
        let above = if d + 1 < n { q(d + 1) } else { u8::MAX };
        let best = q(d).min(below.min(above).saturating_add(p1)).min(p2);
        let l = best.saturating_add(cost[d]);
        out[d] = l;
        match MODE {
            STORE => sum[d] = u16::from(l),
            ADD => sum[d] += u16::from(l),
            BASE => sum[d] = u16::from(base[d]) + u16::from(l),
            _ => {}
        }
        min = min.min(l);
    }
    min
}

/// Whether the slices of a step in `MODE` have the lengths it reads and writes.
fn lengths_fit<const MODE: u8>(
    n: usize,
    prev: &[u8],
    out: &[u8],
    sum: &[u16],
    base: &[u8],
) -> bool {
    prev.len() == n
        && out.len() == n
        && (MODE == NONE || sum.len() == n)
        && (MODE != BASE || base.len() == n)
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{ADD, PathRow};

    /// [`super::vertical_row`] with this module's step.
    ///
    /// # Safety
    /// The CPU must support this module's features.
    #[target_feature(enable = "avx2,sse4.1")]
    pub unsafe fn vertical_row<const MODE: u8>(
        row: PathRow,
        dx: isize,
        prev: Option<(&[u8], &[u8], &[u8])>,
        cur: &mut [u8],
        cur_min: &mut [u8],
    ) {
        // Safety (of each step): this function has the step's target features.
        super::vertical_body::<MODE>(
            row,
            dx,
            prev,
            cur,
            cur_min,
            |a, b, c, d, e, f, g, h| unsafe { step::<MODE>(a, b, c, d, e, f, g, h) },
        );
    }

    /// [`super::horizontal_rows`] with this module's step.
    ///
    /// # Safety
    /// The CPU must support this module's features.
    #[target_feature(enable = "avx2,sse4.1")]
    pub unsafe fn horizontal_rows<const N: usize>(
        rows: [PathRow; N],
        lines: &mut [[Vec<u8>; 4]; N],
    ) {
        // Safety (of each step): this function has the step's target features.
        super::horizontal_body(rows, lines, |a, b, c, d, e, f, g, h| unsafe {
            step::<ADD>(a, b, c, d, e, f, g, h)
        });
    }

    /// AVX2 version of [`super::step_scalar`], same results.
    ///
    /// # Safety
    /// The CPU must support AVX2 and SSE4.1.
    #[target_feature(enable = "avx2,sse4.1")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn step<const MODE: u8>(
        prev: &[u8],
        prev_min: u8,
        cost: &[u8],
        p1: u8,
        p2: u8,
        out: &mut [u8],
        sum: &mut [u16],
        base: &[u8],
    ) -> u8 {
        let n = cost.len();
        assert!(
            n.is_multiple_of(32) && super::lengths_fit::<MODE>(n, prev, out, sum, base),
            "step slices differ in length or are not a multiple of 32"
        );
        let chunks = n / 32;
        let vmin = _mm256_set1_epi8(prev_min as i8);
        let vp1 = _mm256_set1_epi8(p1 as i8);
        let vp2 = _mm256_set1_epi8(p2 as i8);
        let ones = _mm256_set1_epi8(-1);
        let load = |k: usize| {
            // Safety: k < chunks, so bytes 32k..32k+32 lie inside `prev`.
            unsafe { _mm256_subs_epu8(_mm256_loadu_si256(prev.as_ptr().add(32 * k).cast()), vmin) }
        };
        let mut acc_min = ones;
        let mut q_before = ones;
        let mut q = load(0);
        for k in 0..chunks {
            let q_after = if k + 1 < chunks { load(k + 1) } else { ones };
            // Lane-crossing shifts by one byte: element i of `minus` is q[i - 1], of `plus` q[i + 1].
            let minus = _mm256_alignr_epi8(q, _mm256_permute2x128_si256(q_before, q, 0x21), 15);
            let plus = _mm256_alignr_epi8(_mm256_permute2x128_si256(q, q_after, 0x21), q, 1);
            let near = _mm256_adds_epu8(_mm256_min_epu8(minus, plus), vp1);
            let best = _mm256_min_epu8(_mm256_min_epu8(q, near), vp2);
            // Safety: as for `load`, 32k..32k+32 lies inside `cost`, `out`, and `sum` or `base`
            // where `MODE` uses them (lengths checked above).
            unsafe {
                let l =
                    _mm256_adds_epu8(best, _mm256_loadu_si256(cost.as_ptr().add(32 * k).cast()));
                _mm256_storeu_si256(out.as_mut_ptr().add(32 * k).cast(), l);
                acc_min = _mm256_min_epu8(acc_min, l);
                if MODE != super::NONE {
                    let s = sum.as_mut_ptr().add(32 * k);
                    let s_hi = s.add(16);
                    let mut lo = _mm256_cvtepu8_epi16(_mm256_castsi256_si128(l));
                    let mut hi = _mm256_cvtepu8_epi16(_mm256_extracti128_si256(l, 1));
                    if MODE == super::ADD {
                        lo = _mm256_add_epi16(_mm256_loadu_si256(s.cast()), lo);
                        hi = _mm256_add_epi16(_mm256_loadu_si256(s_hi.cast()), hi);
                    } else if MODE == super::BASE {
                        let b = _mm256_loadu_si256(base.as_ptr().add(32 * k).cast());
                        lo = _mm256_add_epi16(_mm256_cvtepu8_epi16(_mm256_castsi256_si128(b)), lo);
                        hi = _mm256_add_epi16(
                            _mm256_cvtepu8_epi16(_mm256_extracti128_si256(b, 1)),
                            hi,
                        );
                    }
                    _mm256_storeu_si256(s.cast(), lo);
                    _mm256_storeu_si256(s_hi.cast(), hi);
                }
            }
            q_before = q;
            q = q_after;
        }
        let m = _mm_min_epu8(
            _mm256_castsi256_si128(acc_min),
            _mm256_extracti128_si256(acc_min, 1),
        );
        let m = _mm_min_epu8(m, _mm_srli_epi16(m, 8));
        let m = _mm_and_si128(m, _mm_set1_epi16(0xff));
        _mm_cvtsi128_si32(_mm_minpos_epu16(m)) as u8
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{ADD, PathRow};

    /// [`super::vertical_row`] with this module's step.
    ///
    /// # Safety
    /// The CPU must support this module's features.
    #[target_feature(enable = "avx512f,avx512bw,avx2,sse4.1")]
    pub unsafe fn vertical_row<const MODE: u8>(
        row: PathRow,
        dx: isize,
        prev: Option<(&[u8], &[u8], &[u8])>,
        cur: &mut [u8],
        cur_min: &mut [u8],
    ) {
        // Safety (of each step): this function has the step's target features.
        super::vertical_body::<MODE>(
            row,
            dx,
            prev,
            cur,
            cur_min,
            |a, b, c, d, e, f, g, h| unsafe { step::<MODE>(a, b, c, d, e, f, g, h) },
        );
    }

    /// [`super::horizontal_rows`] with this module's step.
    ///
    /// # Safety
    /// The CPU must support this module's features.
    #[target_feature(enable = "avx512f,avx512bw,avx2,sse4.1")]
    pub unsafe fn horizontal_rows<const N: usize>(
        rows: [PathRow; N],
        lines: &mut [[Vec<u8>; 4]; N],
    ) {
        // Safety (of each step): this function has the step's target features.
        super::horizontal_body(rows, lines, |a, b, c, d, e, f, g, h| unsafe {
            step::<ADD>(a, b, c, d, e, f, g, h)
        });
    }

    /// `q` moved up by one byte, its byte 0 taken from byte 63 of `before` (element `i - 1`
    /// of (before, q)), with AVX-512 F/BW alone: `valignq` brings each 128-bit lane's lower
    /// neighbour beside it, then `vpalignr` shifts within lanes.
    #[target_feature(enable = "avx512f,avx512bw")]
    #[inline]
    fn minus_one(before: __m512i, q: __m512i) -> __m512i {
        let lower = _mm512_alignr_epi64::<6>(q, before);
        _mm512_alignr_epi8::<15>(q, lower)
    }

    /// `q` moved down by one byte, its byte 63 taken from byte 0 of `after` (element `i + 1`
    /// of (q, after)).
    #[target_feature(enable = "avx512f,avx512bw")]
    #[inline]
    fn plus_one(q: __m512i, after: __m512i) -> __m512i {
        let upper = _mm512_alignr_epi64::<2>(after, q);
        _mm512_alignr_epi8::<1>(upper, q)
    }

    /// AVX-512 version of [`super::step_scalar`], same results, for multiples of 64.
    ///
    /// # Safety
    /// The CPU must support AVX-512 F and BW, and AVX2 with SSE4.1.
    #[target_feature(enable = "avx512f,avx512bw,avx2,sse4.1")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn step<const MODE: u8>(
        prev: &[u8],
        prev_min: u8,
        cost: &[u8],
        p1: u8,
        p2: u8,
        out: &mut [u8],
        sum: &mut [u16],
        base: &[u8],
    ) -> u8 {
        let n = cost.len();
        assert!(
            n.is_multiple_of(64) && super::lengths_fit::<MODE>(n, prev, out, sum, base),
            "step slices differ in length or are not a multiple of 64"
        );
        let chunks = n / 64;
        let vmin = _mm512_set1_epi8(prev_min as i8);
        let vp1 = _mm512_set1_epi8(p1 as i8);
        let vp2 = _mm512_set1_epi8(p2 as i8);
        let ones = _mm512_set1_epi8(-1);
        let load = |k: usize| {
            // Safety: k < chunks, so bytes 64k..64k+64 lie inside `prev`.
            unsafe { _mm512_subs_epu8(_mm512_loadu_si512(prev.as_ptr().add(64 * k).cast()), vmin) }
        };
        let mut acc_min = ones;
        let mut q_before = ones;
        let mut q = load(0);
        for k in 0..chunks {
            let q_after = if k + 1 < chunks { load(k + 1) } else { ones };
            let minus = minus_one(q_before, q);
            let plus = plus_one(q, q_after);
            let near = _mm512_adds_epu8(_mm512_min_epu8(minus, plus), vp1);
            let best = _mm512_min_epu8(_mm512_min_epu8(q, near), vp2);
            // Safety: 64k..64k+64 lies inside `cost`, `out`, and `sum` or `base` where `MODE`
            // uses them (lengths checked above).
            unsafe {
                let l =
                    _mm512_adds_epu8(best, _mm512_loadu_si512(cost.as_ptr().add(64 * k).cast()));
                _mm512_storeu_si512(out.as_mut_ptr().add(64 * k).cast(), l);
                acc_min = _mm512_min_epu8(acc_min, l);
                if MODE != super::NONE {
                    let s = sum.as_mut_ptr().add(64 * k);
                    let s_hi = s.add(32);
                    let mut lo = _mm512_cvtepu8_epi16(_mm512_castsi512_si256(l));
                    let mut hi = _mm512_cvtepu8_epi16(_mm512_extracti64x4_epi64(l, 1));
                    if MODE == super::ADD {
                        lo = _mm512_add_epi16(_mm512_loadu_si512(s.cast()), lo);
                        hi = _mm512_add_epi16(_mm512_loadu_si512(s_hi.cast()), hi);
                    } else if MODE == super::BASE {
                        let b = _mm512_loadu_si512(base.as_ptr().add(64 * k).cast());
                        lo = _mm512_add_epi16(_mm512_cvtepu8_epi16(_mm512_castsi512_si256(b)), lo);
                        hi = _mm512_add_epi16(
                            _mm512_cvtepu8_epi16(_mm512_extracti64x4_epi64(b, 1)),
                            hi,
                        );
                    }
                    _mm512_storeu_si512(s.cast(), lo);
                    _mm512_storeu_si512(s_hi.cast(), hi);
                }
            }
            q_before = q;
            q = q_after;
        }
        let m = _mm256_min_epu8(
            _mm512_castsi512_si256(acc_min),
            _mm512_extracti64x4_epi64(acc_min, 1),
        );
        let m = _mm_min_epu8(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
        let m = _mm_min_epu8(m, _mm_srli_epi16(m, 8));
        let m = _mm_and_si128(m, _mm_set1_epi16(0xff));
        _mm_cvtsi128_si32(_mm_minpos_epu16(m)) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo_random(seed: u32, n: usize, max: u8) -> Vec<u8> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                ((s >> 24) % (max as u32 + 1)) as u8
            })
            .collect()
    }

    #[test]
    fn step_follows_the_recursion() {
        let prev = [10u8, 4, 9, 30];
        let cost = [1u8, 2, 3, 4];
        let (mut out, mut sum) = ([0u8; 4], [5u16; 4]);
        let min = step_scalar::<ADD>(&prev, 4, &cost, 2, 7, &mut out, &mut sum, &[]);
        // q = [6, 0, 5, 26]; best = [min(6, 0+2, 7), 0, min(5, 0+2), min(26, 5+2, 7)].
        assert_eq!(out, [3, 2, 5, 11]);
        assert_eq!(sum, [8, 7, 10, 16]);
        assert_eq!(min, 2);
        step_scalar::<BASE>(&prev, 4, &cost, 2, 7, &mut out, &mut sum, &[1, 1, 2, 2]);
        assert_eq!(sum, [4, 3, 7, 13]);
        step_scalar::<STORE>(&prev, 4, &cost, 2, 7, &mut out, &mut sum, &[]);
        assert_eq!(sum, [3, 2, 5, 11]);
    }

    /// One step in `MODE` on `isa` and on the reference, from the same inputs.
    #[allow(clippy::type_complexity)]
    fn both<const MODE: u8>(
        isa: Isa,
        prev: &[u8],
        cost: &[u8],
        p1: u8,
        p2: u8,
        base: &[u8],
    ) -> [(u8, Vec<u8>, Vec<u16>); 2] {
        let n = cost.len();
        let prev_min = *prev.iter().min().unwrap();
        let run = |fast: bool| {
            let (mut out, mut sum) = (
                vec![0u8; n],
                if MODE == NONE {
                    Vec::new()
                } else {
                    vec![3u16; n]
                },
            );
            let min = if fast {
                step::<MODE>(isa, prev, prev_min, cost, p1, p2, &mut out, &mut sum, base)
            } else {
                step_scalar::<MODE>(prev, prev_min, cost, p1, p2, &mut out, &mut sum, base)
            };
            (min, out, sum)
        };
        [run(false), run(true)]
    }

    #[test]
    fn simd_matches_scalar() {
        let fast: Vec<Isa> = crate::isa_coverage::fast_sets();
        // Recorded in the test output (`--nocapture`): which kernels were really compared.
        eprintln!("aggregate: scalar compared with {fast:?}");
        for (seed, n, isa) in fast
            .iter()
            .flat_map(|&isa| [32usize, 64, 128, 256].map(|n| (n as u32, n, isa)))
        {
            for (p1, p2) in [(8u8, 96u8), (3, 224), (0, 0), (40, 200)] {
                let prev = pseudo_random(seed, n, 255);
                let cost = pseudo_random(seed + 100, n, 31);
                let base = pseudo_random(seed + 200, n, 255);
                let label = format!("{isa:?} n {n} p1 {p1} p2 {p2}");
                let [a, b] = both::<NONE>(isa, &prev, &cost, p1, p2, &[]);
                assert_eq!(a, b, "none {label}");
                let [a, b] = both::<STORE>(isa, &prev, &cost, p1, p2, &[]);
                assert_eq!(a, b, "store {label}");
                let [a, b] = both::<ADD>(isa, &prev, &cost, p1, p2, &[]);
                assert_eq!(a, b, "add {label}");
                let [a, b] = both::<BASE>(isa, &prev, &cost, p1, p2, &base);
                assert_eq!(a, b, "base {label}");
            }
        }
    }
}
