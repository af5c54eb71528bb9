//! sRGB (8-bit) to CIE L\*a\*b\* planes.
//!
//! Conversion, per pixel:
//!
//! 1. Gamma decode each byte with the sRGB transfer curve (`c / 12.92` below `0.04045`,
//!    `((c + 0.055) / 1.055)^2.4` above), through a 256-entry table.
//! 2. Linear RGB to XYZ with the sRGB (D65) matrix, divided by the white point
//!    `(Xn, Yn, Zn) = M * (1, 1, 1) = (0.950470, 1.000000, 1.088830)`, so that sRGB white is
//!    exactly `L = 100, a = b = 0`.
//! 3. `f(t) = t^(1/3)` above `(6/29)^3`, `t / (3 (6/29)^2) + 4/29` below;
//!    `L = 116 f(Y) - 16`, `a = 500 (f(X) - f(Y))`, `b = 200 (f(Y) - f(Z))`.
//!
//! The cube root is an initial guess from the float's bits (as musl's `cbrtf`) refined by
//! two Halley steps in `f32`; it is within `3e-7` relative (about 2 ulp) of the true cube root on
//! `[(6/29)^3, 1]` (tested), far below the `0.05` tolerance asked of `L`, `a`, `b`.
//! `libm`'s `cbrtf` would be exact but is not vectorised, and it was the largest cost of
//! this stage; hence the hand-written root.

use std::sync::LazyLock;

use super::Isa;
use crate::pipeline::buffers::Rgb8;

/// The three CIE LAB planes of one image, each row-major `width * height`, reused
/// across frames (they only grow).
#[derive(Debug, Default, Clone)]
pub struct LabPlanes {
    width: usize,
    height: usize,
    l: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl LabPlanes {
    /// Image width of the last conversion.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height of the last conversion.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Lightness `L` in `[0, 100]`.
    pub fn l(&self) -> &[f32] {
        &self.l
    }

    /// Green-red axis `a`.
    pub fn a(&self) -> &[f32] {
        &self.a
    }

    /// Blue-yellow axis `b`.
    pub fn b(&self) -> &[f32] {
        &self.b
    }
}

/// Converts `image` to CIE LAB planes (D65), overwriting `lab`. Allocates only when the
/// image is larger than any before.
///
/// # Panics
///
/// If `image.data.len() != image.width * image.height * 3`.
///
/// ```
/// use farsight_core::pipeline::Rgb8;
/// use farsight_core::pipeline::features::lab::{LabPlanes, srgb_to_lab};
///
/// let mut lab = LabPlanes::default();
/// srgb_to_lab(Rgb8 { width: 1, height: 1, data: &[255, 0, 0] }, &mut lab);
/// assert!((lab.l()[0] - 53.24).abs() < 0.01 && (lab.a()[0] - 80.09).abs() < 0.01);
/// ```
pub fn srgb_to_lab(image: Rgb8<'_>, lab: &mut LabPlanes) {
    srgb_to_lab_with(Isa::detect(), image, lab);
}

/// [`srgb_to_lab`] on an explicit instruction set (tests compare them).
pub(super) fn srgb_to_lab_with(isa: Isa, image: Rgb8<'_>, lab: &mut LabPlanes) {
    let n = image.width * image.height;
    assert_eq!(
        image.data.len(),
        n * 3,
        "RGB buffer length must be width * height * 3"
    );
    lab.width = image.width;
    lab.height = image.height;
    // Every element is overwritten: resizing without clearing skips a fill.
    for plane in [&mut lab.l, &mut lab.a, &mut lab.b] {
        plane.resize(n, 0.0);
    }
    match isa {
        Isa::Baseline => convert(image.data, &mut lab.l, &mut lab.a, &mut lab.b),
        #[cfg(target_arch = "x86_64")]
        // Safety: `Isa::Avx2` is only constructed after `is_x86_feature_detected!("avx2")`.
        Isa::Avx2 => unsafe { convert_avx2(image.data, &mut lab.l, &mut lab.a, &mut lab.b) },
        #[cfg(target_arch = "x86_64")]
        // Safety: `Isa::Avx512` is only constructed after AVX2 and AVX-512 F are detected.
        Isa::Avx512 => unsafe { convert_avx512(image.data, &mut lab.l, &mut lab.a, &mut lab.b) },
    }
}

/// [`convert`] compiled with AVX-512 F (16 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
fn convert_avx512(rgb: &[u8], l: &mut [f32], a: &mut [f32], b: &mut [f32]) {
    convert(rgb, l, a, b);
}

/// [`convert`] compiled with AVX2 (8 lanes instead of SSE2's 4). Benefit, from the
/// features bench at 640x480: 1.47 ms (SSE2) -> 0.82 ms.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn convert_avx2(rgb: &[u8], l: &mut [f32], a: &mut [f32], b: &mut [f32]) {
    convert(rgb, l, a, b);
}

/// sRGB byte -> linear value in `[0, 1]`.
static SRGB_TO_LINEAR: LazyLock<[f32; 256]> = LazyLock::new(|| {
    std::array::from_fn(|i| {
        let c = i as f64 / 255.0;
        let lin = if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        };
        lin as f32
    })
});

/// The sRGB -> XYZ matrix (D65, IEC 61966-2-1), rows X, Y, Z.
const SRGB_TO_XYZ: [[f64; 3]; 3] = [
    [0.412_456_4, 0.357_576_1, 0.180_437_5],
    [0.212_672_9, 0.715_152_2, 0.072_175_0],
    [0.019_333_9, 0.119_192_0, 0.950_304_1],
];

/// [`SRGB_TO_XYZ`] with each row divided by its sum (the white point), in `f32`.
fn normalized_matrix() -> [[f32; 3]; 3] {
    SRGB_TO_XYZ.map(|row| {
        let white: f64 = row.iter().sum();
        row.map(|m| (m / white) as f32)
    })
}

/// `(6/29)^3`: below it `f` is linear.
const F_KNEE: f32 = 216.0 / 24_389.0;
/// Slope of the linear part, `1 / (3 (6/29)^2)`.
const F_SLOPE: f32 = 841.0 / 108.0;
/// Offset of the linear part, `4/29`.
const F_OFFSET: f32 = 4.0 / 29.0;

/// Cube root for `t` in `[F_KNEE, 1]` (any positive normal `t` works): bit-level guess
/// then two Halley steps, written so it vectorises.
#[inline(always)]
pub(super) fn cbrt_fast(t: f32) -> f32 {
    // musl cbrtf's B1: (127 - 127/3 - 0.03306235651) * 2^23.
    let mut y = f32::from_bits(t.to_bits() / 3 + 709_958_130);
    for _ in 0..2 {
        let y3 = y * y * y;
        y *= (y3 + 2.0 * t) / (2.0 * y3 + t);
    }
    y
}

/// The CIE `f` function.
#[inline(always)]
fn lab_f(t: f32) -> f32 {
    let root = cbrt_fast(t.max(F_KNEE));
    if t > F_KNEE {
        root
    } else {
        t * F_SLOPE + F_OFFSET
    }
}

/// Converts interleaved RGB bytes to the three planes, in blocks of [`BLOCK`] pixels: a
/// scalar table look-up into linear-RGB blocks, then a vectorisable colour transform.
#[inline(always)]
fn convert(rgb: &[u8], l: &mut [f32], a: &mut [f32], b: &mut [f32]) {
    const BLOCK: usize = 64;
    let lut = &*SRGB_TO_LINEAR;
    let m = normalized_matrix();
    let blocks = rgb
        .chunks(3 * BLOCK)
        .zip(l.chunks_mut(BLOCK))
        .zip(a.chunks_mut(BLOCK))
        .zip(b.chunks_mut(BLOCK));
    for (((px, l), a), b) in blocks {
        let n = l.len();
        let mut lin = [[0.0f32; BLOCK]; 3];
        for (i, p) in px.chunks_exact(3).enumerate() {
            lin[0][i] = lut[p[0] as usize];
            lin[1][i] = lut[p[1] as usize];
            lin[2][i] = lut[p[2] as usize];
        }
        let (r, g, bl) = (&lin[0][..n], &lin[1][..n], &lin[2][..n]);
        let (a, b) = (&mut a[..n], &mut b[..n]);
        for i in 0..n {
            let fx = lab_f(m[0][0] * r[i] + m[0][1] * g[i] + m[0][2] * bl[i]);
            let fy = lab_f(m[1][0] * r[i] + m[1][1] * g[i] + m[1][2] * bl[i]);
            let fz = lab_f(m[2][0] * r[i] + m[2][1] * g[i] + m[2][2] * bl[i]);
            l[i] = 116.0 * fy - 16.0;
            a[i] = 500.0 * (fx - fy);
            b[i] = 200.0 * (fy - fz);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab_of(isa: Isa, rgb: [u8; 3]) -> [f32; 3] {
        let mut lab = LabPlanes::default();
        srgb_to_lab_with(
            isa,
            Rgb8 {
                width: 1,
                height: 1,
                data: &rgb,
            },
            &mut lab,
        );
        [lab.l()[0], lab.a()[0], lab.b()[0]]
    }

    /// Published CIE LAB (D65) values of sRGB colours (e.g. brucelindbloom.com,
    /// colormine.org), to 0.05.
    #[test]
    fn lab_matches_published_values() {
        let cases: [([u8; 3], [f32; 3]); 8] = [
            ([255, 0, 0], [53.24, 80.09, 67.20]),
            ([0, 255, 0], [87.73, -86.18, 83.18]),
            ([0, 0, 255], [32.30, 79.19, -107.86]),
            ([255, 255, 255], [100.0, 0.0, 0.0]),
            ([0, 0, 0], [0.0, 0.0, 0.0]),
            ([128, 128, 128], [53.59, 0.0, 0.0]),
            ([1, 1, 1], [0.27, 0.0, 0.0]),
            ([255, 255, 0], [97.14, -21.55, 94.48]),
        ];
        for isa in std::iter::once(Isa::Baseline).chain(Isa::fast_sets()) {
            for (rgb, want) in cases {
                let got = lab_of(isa, rgb);
                for (g, w) in got.iter().zip(want) {
                    assert!(
                        (g - w).abs() < 0.05,
                        "{isa:?} {rgb:?}: got {got:?}, want {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn fast_cube_root_is_within_3e7_relative() {
        let steps = 1_000_000;
        for i in 0..=steps {
            let t = F_KNEE + (1.0 - F_KNEE) * i as f32 / steps as f32;
            let want = (t as f64).cbrt();
            let rel = ((cbrt_fast(t) as f64 - want) / want).abs();
            assert!(rel < 3e-7, "cbrt({t}) off by {rel:e}");
        }
    }

    #[test]
    fn every_instruction_set_gives_identical_planes() {
        let data: Vec<u8> = (0..97 * 3 * 5).map(|i| (i * 7919 % 256) as u8).collect();
        let image = Rgb8 {
            width: 97,
            height: 5,
            data: &data,
        };
        let mut want = LabPlanes::default();
        srgb_to_lab_with(Isa::Baseline, image, &mut want);
        for isa in Isa::fast_sets() {
            let mut got = LabPlanes::default();
            srgb_to_lab_with(isa, image, &mut got);
            assert_eq!(
                (got.l(), got.a(), got.b()),
                (want.l(), want.a(), want.b()),
                "{isa:?}"
            );
        }
    }
}
