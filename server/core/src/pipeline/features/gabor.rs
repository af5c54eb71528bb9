//! A 4-scale x 4-orientation bank of complex, zero-DC Gabor filters on an image pyramid.
//!
//! # Definition
//!
//! The bank filters the CIE `L` plane (values in `[0, 100]`, see [`super::lab`]).
//!
//! **Pyramid.** Level 0 is `L`. Level `s + 1` is level `s` halved by 2x2 box averaging:
//! its size is `(ceil(w / 2), ceil(h / 2))` and pixel `(i, j)` is the mean of level-`s`
//! pixels `(2i + di, 2j + dj)`, `di, dj` in `{0, 1}`, coordinates clamped to the level
//! (odd sizes repeat the last column or row). Scale `s` is filtered on level `s`.
//!
//! **Kernel** (the same at every level, in that level's pixels):
//!
//! ```text
//! g(u, v) = G(u) G(v) (exp(i k (u cos th + v sin th)) - K_th),   u, v in -R..=R
//! G(t)    = exp(-t^2 / (2 sigma^2)) / sum_{t=-R..=R} exp(-t^2 / (2 sigma^2))
//! K_th    = sum_{u,v} G(u) G(v) cos(k (u cos th + v sin th))   (exact zero DC)
//! ```
//!
//! with `u` along the columns (x, to the right), `v` along the rows (y, down), and
//!
//! | parameter | value | at full resolution, scale `s` |
//! |---|---|---|
//! | wavelength `2 pi / k` | [`WAVELENGTH_PX`] = 4 px | `4 * 2^s` = 4, 8, 16, 32 px |
//! | envelope `sigma` | [`SIGMA_PX`] = 2.25 px (0.56 wavelength: one-octave bandwidth) | 2.25, 4.5, 9, 18 px |
//! | radius `R` | [`RADIUS`] = 7 (15 x 15 taps, 3.1 sigma) | 15, 30, 60, 120 px wide |
//! | orientations `th` | 0, 45, 90, 135 degrees | |
//!
//! Orientation `th = 0` has its wave vector along x: it answers vertical stripes and
//! edges. `K_th` is the kernel's own DC over its truncated support, so `g` sums to zero
//! exactly (a uniform image gives zero response).
//!
//! **Response** at level pixel `(x, y)`: `|sum_{u,v} g(u, v) L_s(clamp(x + u), clamp(y + v))|`,
//! the magnitude of the complex correlation with clamp-to-edge borders (`clamp` to the
//! level's own size). The magnitude planes are kept at level resolution; a full-resolution
//! pixel `(x, y)` has the value of level pixel `(x >> s, y >> s)` (nearest neighbour).
//! `tests/features_reference.rs` computes exactly this with a direct 2D convolution.
//!
//! # Fast path
//!
//! An isotropic envelope makes every orientation separable, and the DC term is a plain
//! Gaussian blur:
//! `g = [G(u) e^{i k cos(th) u}] [G(v) e^{i k sin(th) v}] - K_th [G(u)] [G(v)]`.
//! One row pass per source row computes five real 1D correlations (`G`, `G cos(k u)`,
//! `G sin(k u)`, `G cos(k u / sqrt 2)`, `G sin(k u / sqrt 2)`); 135 degrees reuses
//! 45 degrees' row responses conjugated, since `L` is real. A column pass then forms nine
//! real column correlations from which all four complex responses and the shared blur
//! follow. Every 1D kernel is even or odd, so each tap pair costs one add or subtract and
//! one multiply. Row responses live in a ring of `2R + 1` rows, so the pass streams
//! through the image once per level. Loops run over blocks of 64 pixels and
//! auto-vectorise; on x86-64 with AVX2 the same code is compiled a second time with
//! AVX2 enabled and picked at run time.

use std::sync::LazyLock;

use super::Isa;
use farsight_proto::{GABOR_ORIENTATIONS, GABOR_SCALES};

/// Carrier wavelength in pixels of the level being filtered (full resolution: `4 * 2^s`).
pub const WAVELENGTH_PX: f64 = 4.0;
/// Gaussian envelope standard deviation in level pixels.
pub const SIGMA_PX: f64 = 2.25;
/// Kernel radius in level pixels: the kernel is `(2 RADIUS + 1)^2`.
pub const RADIUS: usize = 7;
/// Orientations of the bank, in degrees from the x axis towards y (down).
pub const ORIENTATIONS_DEG: [f64; GABOR_ORIENTATIONS] = [0.0, 45.0, 90.0, 135.0];

/// Rows in the ring of row responses: one kernel height.
const RING: usize = 2 * RADIUS + 1;
/// Pixels per block of the row and column passes (their accumulators live on the stack).
const BLOCK: usize = 64;
/// One-sided taps `t = 0..=RADIUS`.
const TAPS: usize = RADIUS + 1;
/// Row-response planes per ring row.
const ROW_PLANES: usize = 5;

/// The one-sided 1D kernels `k[t]`, `t = 0..=R` (even kernels: `k[-t] = k[t]`, odd ones:
/// `k[-t] = -k[t]`), and the DC factors.
#[derive(Debug)]
struct Taps {
    /// `G(t)`, sums to 1 over `-R..=R`.
    g: [f32; TAPS],
    /// `G(t) cos(k t)` and `G(t) sin(k t)`: the axis-aligned carrier.
    cos_axis: [f32; TAPS],
    sin_axis: [f32; TAPS],
    /// `G(t) cos(k t / sqrt 2)` and `G(t) sin(k t / sqrt 2)`: the diagonal carrier.
    cos_diag: [f32; TAPS],
    sin_diag: [f32; TAPS],
    /// `K` of 0 and 90 degrees: `sum_t G(t) cos(k t)`.
    dc_axis: f32,
    /// `K` of 45 and 135 degrees: `(sum_t G(t) cos(k t / sqrt 2))^2`.
    dc_diag: f32,
}

static BANK_TAPS: LazyLock<Taps> = LazyLock::new(|| {
    let k = std::f64::consts::TAU / WAVELENGTH_PX;
    let kd = k * std::f64::consts::FRAC_1_SQRT_2;
    let envelope = |t: f64| (-t * t / (2.0 * SIGMA_PX * SIGMA_PX)).exp();
    let norm: f64 = (-(RADIUS as i64)..=RADIUS as i64)
        .map(|t| envelope(t as f64))
        .sum();
    let g = |t: usize| envelope(t as f64) / norm;
    let taps = |f: &dyn Fn(f64) -> f64| std::array::from_fn(|t| (g(t) * f(t as f64)) as f32);
    let dc = |freq: f64| -> f64 {
        (-(RADIUS as i64)..=RADIUS as i64)
            .map(|t| g(t.unsigned_abs() as usize) * (freq * t as f64).cos())
            .sum()
    };
    Taps {
        g: taps(&|_| 1.0),
        cos_axis: taps(&|t| (k * t).cos()),
        sin_axis: taps(&|t| (k * t).sin()),
        cos_diag: taps(&|t| (kd * t).cos()),
        sin_diag: taps(&|t| (kd * t).sin()),
        dc_axis: dc(k) as f32,
        dc_diag: dc(kd).powi(2) as f32,
    }
});

/// One pyramid level: its image (empty for level 0, which is the caller's `L`) and its
/// four magnitude planes, orientation-major.
#[derive(Debug, Default, Clone)]
struct Level {
    width: usize,
    height: usize,
    image: Vec<f32>,
    magnitude: Vec<f32>,
}

/// The bank's output and working memory: per scale, four magnitude planes at that
/// scale's pyramid resolution. Reused across frames; it allocates only when an image is
/// larger than any before.
#[derive(Debug, Default, Clone)]
pub struct GaborPyramid {
    levels: [Level; GABOR_SCALES],
    pad: Vec<f32>,
    ring: Vec<f32>,
}

impl GaborPyramid {
    /// Filters the `width x height` lightness plane `l` (row-major) with the whole bank.
    ///
    /// # Panics
    ///
    /// If `l.len() != width * height`.
    ///
    /// ```
    /// use farsight_core::pipeline::features::gabor::GaborPyramid;
    ///
    /// // Vertical stripes with a 4-pixel period excite the 0-degree filter of scale 0.
    /// let (w, h) = (32, 32);
    /// let l: Vec<f32> = (0..w * h).map(|i| 50.0 + 10.0 * [1.0, 0.0, -1.0, 0.0][i % 4]).collect();
    /// let mut bank = GaborPyramid::default();
    /// bank.compute(&l, w, h);
    /// let centre = 16 * w + 16;
    /// assert!(bank.magnitude(0, 0)[centre] > 4.0 && bank.magnitude(0, 2)[centre] < 0.5);
    /// ```
    pub fn compute(&mut self, l: &[f32], width: usize, height: usize) {
        self.compute_with(Isa::detect(), l, width, height);
    }

    /// `(width, height)` of scale `s`'s pyramid level (`s < 4`).
    pub fn level_size(&self, s: usize) -> (usize, usize) {
        (self.levels[s].width, self.levels[s].height)
    }

    /// Magnitude plane of scale `s` and orientation `o` (index into
    /// [`ORIENTATIONS_DEG`]), row-major at [`GaborPyramid::level_size`].
    pub fn magnitude(&self, s: usize, o: usize) -> &[f32] {
        let level = &self.levels[s];
        let n = level.width * level.height;
        &level.magnitude[o * n..][..n]
    }

    /// [`GaborPyramid::compute`] on an explicit instruction set.
    pub(super) fn compute_with(&mut self, isa: Isa, l: &[f32], width: usize, height: usize) {
        assert_eq!(
            l.len(),
            width * height,
            "L plane length must be width * height"
        );
        match isa {
            Isa::Baseline => self.compute_impl(l, width, height),
            #[cfg(target_arch = "x86_64")]
            // Safety: `Isa::Avx2` is only constructed after `is_x86_feature_detected!("avx2")`.
            Isa::Avx2 => unsafe { self.compute_avx2(l, width, height) },
            #[cfg(target_arch = "x86_64")]
            // Safety: `Isa::Avx512` is only constructed after AVX2 and AVX-512 F are
            // detected.
            Isa::Avx512 => unsafe { self.compute_avx512(l, width, height) },
        }
    }

    /// [`GaborPyramid::compute_impl`] compiled with AVX-512 F (16 lanes).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2")]
    fn compute_avx512(&mut self, l: &[f32], width: usize, height: usize) {
        self.compute_impl(l, width, height);
    }

    /// [`GaborPyramid::compute_impl`] compiled with AVX2 (8 lanes instead of 4). Benefit,
    /// from the features bench at 640x480 (thread CPU): about 5.0 ms (SSE2) -> 4.2 ms.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn compute_avx2(&mut self, l: &[f32], width: usize, height: usize) {
        self.compute_impl(l, width, height);
    }

    #[inline(always)]
    fn compute_impl(&mut self, l: &[f32], width: usize, height: usize) {
        let taps = &*BANK_TAPS;
        let (mut w, mut h) = (width, height);
        for s in 0..GABOR_SCALES {
            let (done, rest) = self.levels.split_at_mut(s);
            let level = &mut rest[0];
            if let Some(prev) = done.last() {
                let src = if s == 1 { l } else { &prev.image };
                decimate(src, prev.width, prev.height, &mut level.image, w, h);
            }
            level.width = w;
            level.height = h;
            let src = if s == 0 { l } else { &level.image };
            filter_level(
                src,
                w,
                h,
                taps,
                &mut self.pad,
                &mut self.ring,
                &mut level.magnitude,
            );
            w = w.div_ceil(2);
            h = h.div_ceil(2);
        }
    }
}

/// 2x2 box decimation with clamped coordinates (see the module doc).
#[inline(always)]
fn decimate(src: &[f32], sw: usize, sh: usize, dst: &mut Vec<f32>, dw: usize, dh: usize) {
    // Every element is overwritten: resizing without clearing skips a fill.
    dst.resize(dw * dh, 0.0);
    if dw == 0 || dh == 0 {
        return;
    }
    for (j, out) in dst.chunks_exact_mut(dw).enumerate() {
        let r0 = &src[2 * j * sw..][..sw];
        let r1 = &src[(2 * j + 1).min(sh - 1) * sw..][..sw];
        for (i, o) in out.iter_mut().enumerate() {
            let (c0, c1) = (2 * i, (2 * i + 1).min(sw - 1));
            *o = 0.25 * ((r0[c0] + r0[c1]) + (r1[c0] + r1[c1]));
        }
    }
}

/// Filters one level: streams row responses through the ring and writes the four
/// magnitude planes.
#[inline(always)]
fn filter_level(
    src: &[f32],
    w: usize,
    h: usize,
    taps: &Taps,
    pad: &mut Vec<f32>,
    ring: &mut Vec<f32>,
    magnitude: &mut Vec<f32>,
) {
    // Every element is overwritten below: resizing without clearing skips a fill.
    magnitude.resize(GABOR_ORIENTATIONS * w * h, 0.0);
    if w == 0 || h == 0 {
        return;
    }
    // Ring rows are padded to whole blocks so every block loop has a constant trip
    // count; the padding columns hold clamped values and are never output.
    let stride = w.next_multiple_of(BLOCK);
    pad.resize(stride + 2 * RADIUS, 0.0);
    ring.resize(RING * ROW_PLANES * stride, 0.0);
    let mut next_row = 0;
    for y in 0..h {
        while next_row <= (y + RADIUS).min(h - 1) {
            let slot = &mut ring[(next_row % RING) * ROW_PLANES * stride..][..ROW_PLANES * stride];
            row_pass(&src[next_row * w..][..w], taps, pad, slot);
            next_row += 1;
        }
        column_pass(y, w, h, taps, ring, magnitude);
    }
}

/// The five row responses of one source row into one ring slot (`slot[p * stride..]`,
/// planes `p`: `G`, `G cos`, `G sin` axis, `G cos`, `G sin` diagonal).
#[inline(always)]
fn row_pass(row: &[f32], taps: &Taps, pad: &mut [f32], slot: &mut [f32]) {
    let w = row.len();
    let stride = slot.len() / ROW_PLANES;
    pad[..RADIUS].fill(row[0]);
    pad[RADIUS..RADIUS + w].copy_from_slice(row);
    pad[RADIUS + w..].fill(row[w - 1]);
    for x0 in (0..stride).step_by(BLOCK) {
        let centre: &[f32; BLOCK] = block(pad, RADIUS + x0);
        let mut g_acc: [f32; BLOCK] = std::array::from_fn(|i| taps.g[0] * centre[i]);
        let mut ca_acc: [f32; BLOCK] = std::array::from_fn(|i| taps.cos_axis[0] * centre[i]);
        let mut cd_acc: [f32; BLOCK] = std::array::from_fn(|i| taps.cos_diag[0] * centre[i]);
        // Odd kernels vanish at the centre.
        let mut sa_acc = [0.0f32; BLOCK];
        let mut sd_acc = [0.0f32; BLOCK];
        for t in 1..=RADIUS {
            let hi = block(pad, RADIUS + x0 + t);
            let lo = block(pad, RADIUS + x0 - t);
            let (g, ca, sa) = (taps.g[t], taps.cos_axis[t], taps.sin_axis[t]);
            let (cd, sd) = (taps.cos_diag[t], taps.sin_diag[t]);
            for i in 0..BLOCK {
                let even = hi[i] + lo[i];
                let odd = hi[i] - lo[i];
                g_acc[i] += g * even;
                ca_acc[i] += ca * even;
                sa_acc[i] += sa * odd;
                cd_acc[i] += cd * even;
                sd_acc[i] += sd * odd;
            }
        }
        for (p, acc) in [g_acc, ca_acc, sa_acc, cd_acc, sd_acc].iter().enumerate() {
            slot[p * stride + x0..][..BLOCK].copy_from_slice(acc);
        }
    }
}

/// The [`BLOCK`] values of `s` from `start`.
#[inline(always)]
fn block(s: &[f32], start: usize) -> &[f32; BLOCK] {
    s[start..start + BLOCK]
        .try_into()
        .expect("slice of BLOCK elements")
}

/// Column correlations of the ring around row `y`, then the four magnitudes of row `y`.
#[inline(always)]
fn column_pass(y: usize, w: usize, h: usize, taps: &Taps, ring: &[f32], magnitude: &mut [f32]) {
    let stride = w.next_multiple_of(BLOCK);
    // Ring offsets of the source rows `y + t` and `y - t` (clamped), `t = 0..=R`.
    let base = |r: usize| (r % RING) * ROW_PLANES * stride;
    let up: [usize; TAPS] = std::array::from_fn(|t| base((y + t).min(h - 1)));
    let down: [usize; TAPS] = std::array::from_fn(|t| base(y.saturating_sub(t)));
    let row = |base: usize, p: usize, x0: usize| block(ring, base + p * stride + x0);
    for x0 in (0..stride).step_by(BLOCK) {
        // Accumulators: blur, G row x (cos, sin) axis column (90 degrees),
        // (cos, sin) axis row x G column (0 degrees), and the four diagonal products
        // cos-row x cos-col, sin x sin, cos x sin, sin x cos.
        let (rg, rca, rsa, rcd, rsd) = (
            row(up[0], 0, x0),
            row(up[0], 1, x0),
            row(up[0], 2, x0),
            row(up[0], 3, x0),
            row(up[0], 4, x0),
        );
        let (g0, c0) = (taps.g[0], taps.cos_axis[0]);
        let mut blur: [f32; BLOCK] = std::array::from_fn(|i| g0 * rg[i]);
        let mut v_re: [f32; BLOCK] = std::array::from_fn(|i| c0 * rg[i]);
        let mut h_re: [f32; BLOCK] = std::array::from_fn(|i| g0 * rca[i]);
        let mut h_im: [f32; BLOCK] = std::array::from_fn(|i| g0 * rsa[i]);
        let mut cc: [f32; BLOCK] = std::array::from_fn(|i| taps.cos_diag[0] * rcd[i]);
        let mut sc: [f32; BLOCK] = std::array::from_fn(|i| taps.cos_diag[0] * rsd[i]);
        // Products with an odd column kernel vanish at the centre.
        let (mut v_im, mut cs, mut ss) = ([0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK]);
        for t in 1..=RADIUS {
            let (up, down) = (up[t], down[t]);
            let (g_u, g_d) = (row(up, 0, x0), row(down, 0, x0));
            let (ca_u, ca_d) = (row(up, 1, x0), row(down, 1, x0));
            let (sa_u, sa_d) = (row(up, 2, x0), row(down, 2, x0));
            let (cd_u, cd_d) = (row(up, 3, x0), row(down, 3, x0));
            let (sd_u, sd_d) = (row(up, 4, x0), row(down, 4, x0));
            let (g, ca, sa) = (taps.g[t], taps.cos_axis[t], taps.sin_axis[t]);
            let (cd, sd) = (taps.cos_diag[t], taps.sin_diag[t]);
            for i in 0..BLOCK {
                let (g_even, g_odd) = (g_u[i] + g_d[i], g_u[i] - g_d[i]);
                blur[i] += g * g_even;
                v_re[i] += ca * g_even;
                v_im[i] += sa * g_odd;
                h_re[i] += g * (ca_u[i] + ca_d[i]);
                h_im[i] += g * (sa_u[i] + sa_d[i]);
                let (c_even, c_odd) = (cd_u[i] + cd_d[i], cd_u[i] - cd_d[i]);
                let (s_even, s_odd) = (sd_u[i] + sd_d[i], sd_u[i] - sd_d[i]);
                cc[i] += cd * c_even;
                cs[i] += sd * c_odd;
                sc[i] += cd * s_even;
                ss[i] += sd * s_odd;
            }
        }
        // `stride - BLOCK < w`, so every block has output pixels.
        let n = BLOCK.min(w - x0);
        let (ka, kd) = (taps.dc_axis, taps.dc_diag);
        let at = y * w + x0;
        let (m0, rest) = magnitude.split_at_mut(w * h);
        let (m45, rest) = rest.split_at_mut(w * h);
        let (m90, m135) = rest.split_at_mut(w * h);
        let (m0, m45) = (&mut m0[at..at + n], &mut m45[at..at + n]);
        let (m90, m135) = (&mut m90[at..at + n], &mut m135[at..at + n]);
        for i in 0..n {
            // 0 degrees: (cos + i sin) row x G column.
            m0[i] = (h_re[i] - ka * blur[i]).hypot_fast(h_im[i]);
            // 45 degrees: (C + iS)_row (C + iS)_col = CC - SS + i (CS + SC).
            m45[i] = (cc[i] - ss[i] - kd * blur[i]).hypot_fast(cs[i] + sc[i]);
            // 90 degrees: G row x (cos + i sin) column.
            m90[i] = (v_re[i] - ka * blur[i]).hypot_fast(v_im[i]);
            // 135 degrees: (C - iS)_row (C + iS)_col = CC + SS + i (CS - SC).
            m135[i] = (cc[i] + ss[i] - kd * blur[i]).hypot_fast(cs[i] - sc[i]);
        }
    }
}

/// `sqrt(a^2 + b^2)` without `hypot`'s overflow guard (values here are at most ~100),
/// so that it vectorises.
trait HypotFast {
    fn hypot_fast(self, other: f32) -> f32;
}

impl HypotFast for f32 {
    #[inline(always)]
    fn hypot_fast(self, other: f32) -> f32 {
        (self * self + other * other).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bank(isa: Isa, l: &[f32], w: usize, h: usize) -> GaborPyramid {
        let mut bank = GaborPyramid::default();
        bank.compute_with(isa, l, w, h);
        bank
    }

    #[test]
    fn level_sizes_halve_rounding_up() {
        let b = bank(Isa::Baseline, &vec![0.0; 21 * 9], 21, 9);
        let sizes: Vec<_> = (0..4).map(|s| b.level_size(s)).collect();
        assert_eq!(sizes, [(21, 9), (11, 5), (6, 3), (3, 2)]);
    }

    #[test]
    fn uniform_image_gives_zero_response_at_every_scale() {
        let (w, h) = (40, 30);
        let b = bank(Isa::Baseline, &vec![73.5; w * h], w, h);
        for s in 0..4 {
            for o in 0..4 {
                let max = b.magnitude(s, o).iter().fold(0.0f32, |m, &v| m.max(v));
                assert!(max < 1e-4, "scale {s} orientation {o}: {max}");
            }
        }
    }

    /// A grating of wavelength `4 * 2^s` along orientation `o` peaks at filter `(s, o)`.
    #[test]
    fn gratings_select_their_own_scale_and_orientation() {
        let (w, h) = (96, 96);
        for s in 0..3 {
            for (o, deg) in ORIENTATIONS_DEG.iter().enumerate() {
                let (c, sn) = (deg.to_radians().cos(), deg.to_radians().sin());
                let k = std::f64::consts::TAU / (WAVELENGTH_PX * (1 << s) as f64);
                let l: Vec<f32> = (0..w * h)
                    .map(|i| {
                        let (x, y) = ((i % w) as f64, (i / w) as f64);
                        (50.0 + 10.0 * (k * (x * c + y * sn)).cos()) as f32
                    })
                    .collect();
                let b = bank(Isa::Baseline, &l, w, h);
                let (lw, lh) = b.level_size(s);
                let centre = (lh / 2) * lw + lw / 2;
                let responses: Vec<f32> = (0..4).map(|q| b.magnitude(s, q)[centre]).collect();
                // A cosine of amplitude 10 gives magnitude ~10/2 at the tuned filter.
                assert!(responses[o] > 3.5, "s{s} o{deg}: {responses:?}");
                for (q, r) in responses.iter().enumerate() {
                    if q != o {
                        assert!(*r < 0.35 * responses[o], "s{s} o{deg}: {responses:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn every_instruction_set_gives_identical_planes() {
        let (w, h) = (131, 45);
        let l: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 1000) as f32 / 10.0)
            .collect();
        let want = bank(Isa::Baseline, &l, w, h);
        for isa in Isa::fast_sets() {
            let got = bank(isa, &l, w, h);
            for s in 0..4 {
                for o in 0..4 {
                    assert_eq!(
                        got.magnitude(s, o),
                        want.magnitude(s, o),
                        "{isa:?} s{s} o{o}"
                    );
                }
            }
        }
    }
}
