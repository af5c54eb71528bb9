//! CIE LAB + Gabor bank -> 38 features per patch (DESIGN.md step 7).
//!
//! [`extract_features`] turns an RGB image into one row of [`FEATURE_COUNT`] values per
//! patch of a [`PatchGrid`], in [`farsight_proto::FEATURE_NAMES`] order:
//!
//! - `0..6`: mean and standard deviation of CIE `L`, `a`, `b` ([`lab`]);
//! - `6..38`: for scale `s` in `0..4` and orientation `o` in 0, 45, 90, 135 degrees, at
//!   `6 + 2 (4 s + o)`, the mean and standard deviation of the Gabor magnitude
//!   ([`gabor`], which documents the bank's parameters).
//!
//! Statistics are over the patch's own pixels (partial patches at the right and bottom
//! edges use only the pixels that exist); the standard deviation is the population one
//! (divide by `n`). A coarse scale's value at a full-resolution pixel is that of the
//! pyramid pixel covering it, so each pyramid pixel counts once per full-resolution pixel
//! it covers inside the patch.
//!
//! **Allocation.** All working memory lives in [`FeatureScratch`] and `out`; once they
//! have seen an image at least as large, a call allocates nothing.
//!
//! **Speed.** `cargo bench -p farsight-core --bench features` times the stages: on the
//! (shared, 2-core) development machine a 640x480 frame takes about 7.5 ms of thread CPU
//! time (LAB 0.8, Gabor 4.4, patch statistics the rest), single-threaded with AVX2.
//! `tests/compare/features_opencv.py` puts OpenCV's filter2D beside it. The fast paths
//! are checked against a direct 2D-convolution reference in
//! `server/tests/features_reference.rs`.

pub mod gabor;
pub mod lab;

use farsight_proto::{FEATURE_COUNT, GABOR_ORIENTATIONS, GABOR_SCALES};

use super::buffers::{PatchGrid, Rgb8};
use gabor::GaborPyramid;
use lab::LabPlanes;

/// Reusable scratch for [`extract_features`]; one per worker.
#[derive(Debug, Default, Clone)]
pub struct FeatureScratch {
    lab: LabPlanes,
    gabor: GaborPyramid,
    stats: StatsScratch,
}

/// Computes the 38 features of every patch of `image` on `grid`, patch-major:
/// `out[(py * grid.patches_x + px) * 38 + k]`. `out` is cleared and refilled.
///
/// # Panics
///
/// If `grid` was not made for the image's size, or `image.data.len()` is not
/// `width * height * 3`.
///
/// ```
/// use farsight_core::pipeline::{PatchGrid, Rgb8};
/// use farsight_core::pipeline::features::{FeatureScratch, extract_features};
///
/// let data = [255u8, 0, 0].repeat(25 * 12); // a red 25x12 image
/// let grid = PatchGrid::new(25, 12, 10);
/// let mut out = Vec::new();
/// extract_features(Rgb8 { width: 25, height: 12, data: &data }, grid, &mut FeatureScratch::default(), &mut out);
/// assert_eq!(out.len(), 6 * 38);
/// let last_patch = &out[5 * 38..];
/// assert!((last_patch[0] - 53.24).abs() < 0.01); // L mean of red
/// assert!(last_patch[1] < 1e-4 && last_patch[6] < 1e-4); // no spread, no texture
/// ```
pub fn extract_features(
    image: Rgb8<'_>,
    grid: PatchGrid,
    scratch: &mut FeatureScratch,
    out: &mut Vec<f32>,
) {
    extract_features_with(Isa::detect(), image, grid, scratch, out);
}

/// [`extract_features`] on an explicit instruction set.
fn extract_features_with(
    isa: Isa,
    image: Rgb8<'_>,
    grid: PatchGrid,
    scratch: &mut FeatureScratch,
    out: &mut Vec<f32>,
) {
    assert_eq!(
        (grid.width, grid.height),
        (image.width, image.height),
        "patch grid and image sizes differ"
    );
    lab::srgb_to_lab_with(isa, image, &mut scratch.lab);
    out.clear();
    out.resize(grid.len() * FEATURE_COUNT, 0.0);
    if grid.is_empty() {
        return;
    }
    let lab = &scratch.lab;
    let gabor = &mut scratch.gabor;
    gabor.compute_with(isa, lab.l(), image.width, image.height);
    let stats = &mut scratch.stats;
    for (k, plane) in [lab.l(), lab.a(), lab.b()].into_iter().enumerate() {
        let plane = LevelPlane {
            values: plane,
            width: image.width,
            shift: 0,
        };
        stats.accumulate(isa, plane, grid, 2 * k, out);
    }
    for s in 0..GABOR_SCALES {
        let (lw, _) = gabor.level_size(s);
        for o in 0..GABOR_ORIENTATIONS {
            let k = 6 + 2 * (s * GABOR_ORIENTATIONS + o);
            let plane = LevelPlane {
                values: gabor.magnitude(s, o),
                width: lw,
                shift: s as u32,
            };
            stats.accumulate(isa, plane, grid, k, out);
        }
    }
}

/// Instruction set of the vectorised loops. The same Rust loops are compiled once for
/// the target's baseline (SSE2 on x86-64) and, on x86-64, once more with AVX2 and once
/// with AVX-512 F, picked at run time; all give bit-identical results (tested), since no
/// step is reassociated or fused differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    /// The compile target's own features.
    Baseline,
    /// x86-64 with AVX2, detected at run time.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// x86-64 with AVX-512 F (and AVX2), detected at run time: the same loops in 16
    /// lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The best instruction set of this CPU.
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("avx2") {
            if is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            return Isa::Avx2;
        }
        Isa::Baseline
    }

    /// The instruction sets above the baseline that this CPU runs, for the tests that
    /// compare them with it; fails when the machine is expected to run AVX2
    /// ([`crate::isa_coverage`]) and the list would be empty.
    #[cfg(test)]
    fn fast_sets() -> Vec<Isa> {
        use crate::stereo::aggregate::IsaLevel;
        let sets: Vec<Isa> = match Isa::detect() {
            Isa::Baseline => vec![],
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => vec![Isa::Avx2],
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => vec![Isa::Avx2, Isa::Avx512],
        };
        assert!(
            !sets.is_empty() || crate::isa_coverage::expected_level() < IsaLevel::Avx2,
            "the machine is expected to run AVX2 (FARSIGHT_EXPECT_ISA) but the features \
             detect only the baseline: the fast kernels would not be compared"
        );
        sets
    }
}

/// A plane of pyramid level `shift`: full-resolution pixel `(x, y)` reads
/// `values[(y >> shift) * width + (x >> shift)]`.
#[derive(Debug, Clone, Copy)]
struct LevelPlane<'a> {
    values: &'a [f32],
    width: usize,
    shift: u32,
}

/// Row buffers of the per-patch statistics, one full-resolution row each.
#[derive(Debug, Default, Clone)]
struct StatsScratch {
    /// Per-pixel shift: the value at its patch's top-left pixel.
    shift: Vec<f32>,
    /// Column sums of `value - shift` over a patch row.
    sum: Vec<f32>,
    /// Column sums of `(value - shift)^2` over a patch row.
    sum_sq: Vec<f32>,
    /// A coarse level's row expanded to full resolution.
    expanded: Vec<f32>,
}

impl StatsScratch {
    /// Writes mean and standard deviation of `plane` into features `k` and `k + 1` of
    /// every patch.
    fn accumulate(
        &mut self,
        isa: Isa,
        plane: LevelPlane<'_>,
        grid: PatchGrid,
        k: usize,
        out: &mut [f32],
    ) {
        match isa {
            Isa::Baseline => self.accumulate_impl(plane, grid, k, out),
            #[cfg(target_arch = "x86_64")]
            // Safety: `Isa::Avx2` is only constructed after `is_x86_feature_detected!("avx2")`.
            Isa::Avx2 => unsafe { self.accumulate_avx2(plane, grid, k, out) },
            #[cfg(target_arch = "x86_64")]
            // Safety: `Isa::Avx512` is only constructed after AVX2 and AVX-512 F are
            // detected.
            Isa::Avx512 => unsafe { self.accumulate_avx512(plane, grid, k, out) },
        }
    }

    /// [`StatsScratch::accumulate_impl`] compiled with AVX-512 F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2")]
    fn accumulate_avx512(
        &mut self,
        plane: LevelPlane<'_>,
        grid: PatchGrid,
        k: usize,
        out: &mut [f32],
    ) {
        self.accumulate_impl(plane, grid, k, out);
    }

    /// [`StatsScratch::accumulate_impl`] compiled with AVX2: together with the other two
    /// stages, `extract_features` at 640x480 goes from about 9.2 ms (SSE2) to 7.2 ms.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn accumulate_avx2(
        &mut self,
        plane: LevelPlane<'_>,
        grid: PatchGrid,
        k: usize,
        out: &mut [f32],
    ) {
        self.accumulate_impl(plane, grid, k, out);
    }

    /// Shifted single-pass sums: with `d = value - c` and `c` the patch's top-left
    /// value, `var = E[d^2] - E[d]^2`. Since `(c - mean)^2 <= n var`, the cancellation
    /// costs at most a factor `n + 1` of `f32` precision, and a flat patch gives exactly 0.
    /// Column sums over the patch row run along whole image rows (vectorised); each
    /// level row is weighted by how many full-resolution rows of the patch row it covers.
    #[inline(always)]
    fn accumulate_impl(
        &mut self,
        plane: LevelPlane<'_>,
        grid: PatchGrid,
        k: usize,
        out: &mut [f32],
    ) {
        let LevelPlane {
            values,
            width: level_width,
            shift,
        } = plane;
        let w = grid.width;
        // `sum` and `sum_sq` are zeroed per patch row; the others are overwritten.
        for buf in [
            &mut self.shift,
            &mut self.sum,
            &mut self.sum_sq,
            &mut self.expanded,
        ] {
            buf.resize(w, 0.0);
        }
        let level_row = |j: usize| &values[j * level_width..][..level_width];
        for py in 0..grid.patches_y {
            let (_, y0, _, ph) = grid.patch_rect(0, py);
            let top = level_row(y0 >> shift);
            for px in 0..grid.patches_x {
                let (x0, _, pw, _) = grid.patch_rect(px, py);
                self.shift[x0..x0 + pw].fill(top[x0 >> shift]);
            }
            self.sum.fill(0.0);
            self.sum_sq.fill(0.0);
            for j in (y0 >> shift)..=((y0 + ph - 1) >> shift) {
                let covered = ((j + 1) << shift).min(y0 + ph) - (j << shift).max(y0);
                let weight = covered as f32;
                let row: &[f32] = if shift == 0 {
                    &level_row(j)[..w]
                } else {
                    let run = 1 << shift;
                    for (e, &v) in self.expanded.chunks_mut(run).zip(level_row(j)) {
                        e.fill(v);
                    }
                    &self.expanded
                };
                let (c, sum, sum_sq) =
                    (&self.shift[..w], &mut self.sum[..w], &mut self.sum_sq[..w]);
                for x in 0..w {
                    let d = row[x] - c[x];
                    sum[x] += weight * d;
                    sum_sq[x] += weight * (d * d);
                }
            }
            for px in 0..grid.patches_x {
                let (x0, _, pw, _) = grid.patch_rect(px, py);
                let n = (pw * ph) as f32;
                let s: f32 = self.sum[x0..x0 + pw].iter().sum();
                let q: f32 = self.sum_sq[x0..x0 + pw].iter().sum();
                let mean_d = s / n;
                let var = (q / n - mean_d * mean_d).max(0.0);
                let o = (py * grid.patches_x + px) * FEATURE_COUNT + k;
                out[o] = self.shift[x0] + mean_d;
                out[o + 1] = var.sqrt();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_image(w: usize, h: usize) -> Vec<u8> {
        (0..w * h * 3)
            .map(|i| ((i * 2_654_435_761usize) >> 13) as u8)
            .collect()
    }

    #[test]
    fn every_instruction_set_gives_identical_features() {
        let (w, h) = (83, 47);
        let data = test_image(w, h);
        let image = Rgb8 {
            width: w,
            height: h,
            data: &data,
        };
        let grid = PatchGrid::new(w, h, 10);
        let mut want = Vec::new();
        extract_features_with(
            Isa::Baseline,
            image,
            grid,
            &mut FeatureScratch::default(),
            &mut want,
        );
        for isa in Isa::fast_sets() {
            let mut got = Vec::new();
            extract_features_with(isa, image, grid, &mut FeatureScratch::default(), &mut got);
            assert_eq!(got, want, "{isa:?}");
        }
    }

    /// Statistics against a plain two-pass mean/std over each patch's expanded pixels.
    #[test]
    fn patch_stats_match_two_pass_over_expanded_pixels() {
        let (w, h) = (23usize, 17usize);
        for (shift, patch) in [(0u32, 10usize), (1, 10), (2, 7), (3, 4), (2, 30)] {
            let (lw, lh) = (w.div_ceil(1 << shift), h.div_ceil(1 << shift));
            let plane: Vec<f32> = (0..lw * lh)
                .map(|i| ((i * 37) % 11) as f32 + 40.0)
                .collect();
            let grid = PatchGrid::new(w, h, patch);
            let mut out = vec![0.0; grid.len() * FEATURE_COUNT];
            let level = LevelPlane {
                values: &plane,
                width: lw,
                shift,
            };
            StatsScratch::default().accumulate(Isa::detect(), level, grid, 6, &mut out);
            for py in 0..grid.patches_y {
                for px in 0..grid.patches_x {
                    let (x0, y0, pw, ph) = grid.patch_rect(px, py);
                    let values: Vec<f64> = (y0..y0 + ph)
                        .flat_map(|y| (x0..x0 + pw).map(move |x| (x, y)))
                        .map(|(x, y)| plane[(y >> shift) * lw + (x >> shift)] as f64)
                        .collect();
                    let n = values.len() as f64;
                    let mean = values.iter().sum::<f64>() / n;
                    let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
                    let o = (py * grid.patches_x + px) * FEATURE_COUNT + 6;
                    assert!(
                        (out[o] as f64 - mean).abs() < 1e-4,
                        "shift {shift} patch {patch}"
                    );
                    assert!(
                        (out[o + 1] as f64 - std).abs() < 1e-4,
                        "shift {shift} patch {patch}"
                    );
                }
            }
        }
    }

    #[test]
    fn warm_scratch_does_not_reallocate() {
        let (w, h) = (64, 48);
        let data = test_image(w, h);
        let image = Rgb8 {
            width: w,
            height: h,
            data: &data,
        };
        let grid = PatchGrid::new(w, h, 10);
        let mut scratch = FeatureScratch::default();
        let mut out = Vec::new();
        extract_features(image, grid, &mut scratch, &mut out);
        let pointers = |s: &FeatureScratch, out: &Vec<f32>| {
            let mut p = vec![out.as_ptr(), s.lab.l().as_ptr(), s.stats.sum.as_ptr()];
            p.extend((0..4).map(|l| s.gabor.magnitude(l, 0).as_ptr()));
            p
        };
        let before = pointers(&scratch, &out);
        // A smaller frame after a larger one also reuses the buffers.
        let small = Rgb8 {
            width: 30,
            height: 20,
            data: &data[..30 * 20 * 3],
        };
        extract_features(small, PatchGrid::new(30, 20, 10), &mut scratch, &mut out);
        extract_features(image, grid, &mut scratch, &mut out);
        assert_eq!(pointers(&scratch, &out), before);
    }

    #[test]
    fn empty_image_gives_no_features() {
        let mut out = vec![1.0];
        let image = Rgb8 {
            width: 0,
            height: 5,
            data: &[],
        };
        extract_features(
            image,
            PatchGrid::new(0, 5, 10),
            &mut FeatureScratch::default(),
            &mut out,
        );
        assert!(out.is_empty());
    }
}
