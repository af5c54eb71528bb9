//! `extract_features` against a plain reference: CIE LAB in `f64` with `powf`, the
//! pyramid and Gabor bank of `pipeline::features::gabor`'s module doc computed by a
//! direct 2D complex correlation (no separability, no ring, no shifted sums), and
//! two-pass patch statistics over each patch's full-resolution pixels.
//!
//! Tolerance: `|fast - reference| <= 1e-3 * max(|reference|, 1)`, i.e. 1e-3 relative,
//! or 1e-3 absolute (in `L` units, where `L` spans 0..100) for values below 1 such as
//! the spread of a flat patch.

use farsight_core::pipeline::features::gabor::{ORIENTATIONS_DEG, RADIUS, SIGMA_PX, WAVELENGTH_PX};
use farsight_core::pipeline::features::{FeatureScratch, extract_features};
use farsight_core::pipeline::{PatchGrid, Rgb8};
use rand::{Rng, SeedableRng};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/stereo/kitti2015/image_2/000000_10.png"
);
const FEATURES: usize = 38;
const SCALES: usize = 4;

/// A row-major `f64` plane.
#[derive(Clone)]
struct Plane {
    w: usize,
    h: usize,
    v: Vec<f64>,
}

impl Plane {
    fn at(&self, x: i64, y: i64) -> f64 {
        let x = x.clamp(0, self.w as i64 - 1) as usize;
        let y = y.clamp(0, self.h as i64 - 1) as usize;
        self.v[y * self.w + x]
    }
}

/// Textbook sRGB -> CIE LAB (D65, white = the matrix's row sums).
fn reference_lab(rgb: [u8; 3]) -> [f64; 3] {
    const M: [[f64; 3]; 3] = [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ];
    let lin = rgb.map(|c| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    });
    let f = |t: f64| {
        let d = 6.0 / 29.0;
        if t > d * d * d {
            t.powf(1.0 / 3.0)
        } else {
            t / (3.0 * d * d) + 4.0 / 29.0
        }
    };
    let [fx, fy, fz] = M.map(|row| {
        let white: f64 = row.iter().sum();
        f(row.iter().zip(lin).map(|(m, c)| m * c).sum::<f64>() / white)
    });
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

fn decimate(p: &Plane) -> Plane {
    let (w, h) = (p.w.div_ceil(2), p.h.div_ceil(2));
    let mut v = Vec::with_capacity(w * h);
    for j in 0..h as i64 {
        for i in 0..w as i64 {
            let (x, y) = (2 * i, 2 * j);
            v.push(0.25 * (p.at(x, y) + p.at(x + 1, y) + p.at(x, y + 1) + p.at(x + 1, y + 1)));
        }
    }
    Plane { w, h, v }
}

/// The complex kernel `g(u, v)` of orientation `deg`, as `(re, im)` on a
/// `(2R + 1)^2` grid, `v` major.
fn kernel(deg: f64) -> Vec<(f64, f64)> {
    let r = RADIUS as i64;
    let k = std::f64::consts::TAU / WAVELENGTH_PX;
    let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
    let env = |t: i64| (-((t * t) as f64) / (2.0 * SIGMA_PX * SIGMA_PX)).exp();
    let norm: f64 = (-r..=r).map(env).sum();
    let mut g = Vec::new();
    for v in -r..=r {
        for u in -r..=r {
            let phase = k * (u as f64 * c + v as f64 * s);
            let e = env(u) * env(v) / (norm * norm);
            g.push((e, phase));
        }
    }
    let dc: f64 = g.iter().map(|(e, phase)| e * phase.cos()).sum();
    g.iter()
        .map(|(e, phase)| (e * (phase.cos() - dc), e * phase.sin()))
        .collect()
}

/// `|sum g(u, v) L(clamp(x + u), clamp(y + v))|` at every pixel.
fn gabor_magnitude(p: &Plane, g: &[(f64, f64)]) -> Plane {
    let r = RADIUS as i64;
    let mut v = Vec::with_capacity(p.w * p.h);
    for y in 0..p.h as i64 {
        for x in 0..p.w as i64 {
            let (mut re, mut im) = (0.0, 0.0);
            for dv in -r..=r {
                for du in -r..=r {
                    let (gr, gi) = g[((dv + r) * (2 * r + 1) + du + r) as usize];
                    let l = p.at(x + du, y + dv);
                    re += gr * l;
                    im += gi * l;
                }
            }
            v.push(re.hypot(im));
        }
    }
    Plane { w: p.w, h: p.h, v }
}

fn reference_features(rgb: &[u8], w: usize, h: usize, patch: usize) -> Vec<f64> {
    let labs: Vec<[f64; 3]> = rgb
        .chunks_exact(3)
        .map(|p| reference_lab([p[0], p[1], p[2]]))
        .collect();
    let lab_plane = |c: usize| Plane {
        w,
        h,
        v: labs.iter().map(|l| l[c]).collect(),
    };
    // (plane, scale shift, feature index) of every mean/std pair.
    let mut planes: Vec<(Plane, usize, usize)> = (0..3).map(|c| (lab_plane(c), 0, 2 * c)).collect();
    let mut level = lab_plane(0);
    for s in 0..SCALES {
        if s > 0 {
            level = decimate(&level);
        }
        for (o, deg) in ORIENTATIONS_DEG.iter().enumerate() {
            planes.push((
                gabor_magnitude(&level, &kernel(*deg)),
                s,
                6 + 2 * (4 * s + o),
            ));
        }
    }
    let grid = PatchGrid::new(w, h, patch);
    let mut out = vec![0.0; grid.len() * FEATURES];
    for py in 0..grid.patches_y {
        for px in 0..grid.patches_x {
            let (x0, y0, pw, ph) = grid.patch_rect(px, py);
            for (plane, s, k) in &planes {
                let values: Vec<f64> = (y0..y0 + ph)
                    .flat_map(|y| (x0..x0 + pw).map(move |x| (x, y)))
                    .map(|(x, y)| plane.v[(y >> s) * plane.w + (x >> s)])
                    .collect();
                let n = values.len() as f64;
                let mean = values.iter().sum::<f64>() / n;
                let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
                let o = (py * grid.patches_x + px) * FEATURES + k;
                out[o] = mean;
                out[o + 1] = var.sqrt();
            }
        }
    }
    out
}

/// Runs both implementations on one image and compares every feature.
fn check(name: &str, rgb: &[u8], w: usize, h: usize, patch: usize) {
    let grid = PatchGrid::new(w, h, patch);
    let mut got = Vec::new();
    let image = Rgb8 {
        width: w,
        height: h,
        data: rgb,
    };
    extract_features(image, grid, &mut FeatureScratch::default(), &mut got);
    let want = reference_features(rgb, w, h, patch);
    assert_eq!(got.len(), want.len(), "{name}: feature count");
    for (i, (g, r)) in got.iter().zip(&want).enumerate() {
        let err = (*g as f64 - r).abs();
        assert!(
            err <= 1e-3 * r.abs().max(1.0),
            "{name}: patch {} feature {}: fast {g}, reference {r}",
            i / FEATURES,
            i % FEATURES
        );
    }
}

/// A `w x h` crop of the KITTI image at `(x0, y0)`, as RGB bytes.
fn kitti_crop(x0: u32, y0: u32, w: u32, h: u32) -> Vec<u8> {
    let image = image::open(KITTI).expect("KITTI fixture").to_rgb8();
    image::imageops::crop_imm(&image, x0, y0, w, h)
        .to_image()
        .into_raw()
}

#[test]
fn fast_features_match_reference_on_a_kitti_crop() {
    // 123 x 77: partial patches, odd pyramid sizes (62x39, 31x20, 16x10).
    let rgb = kitti_crop(560, 180, 123, 77);
    for patch in [10, 7, 16] {
        check(&format!("kitti 123x77 patch {patch}"), &rgb, 123, 77, patch);
    }
}

#[test]
fn fast_features_match_reference_on_seeded_noise() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(38);
    let (w, h) = (41, 29);
    let rgb: Vec<u8> = (0..w * h * 3).map(|_| rng.random()).collect();
    check("noise 41x29", &rgb, w, h, 10);
}

#[test]
fn fast_features_match_reference_on_tiny_images_and_patches() {
    for (w, h, patch) in [(1, 1, 10), (3, 2, 10), (12, 5, 10), (12, 5, 3), (12, 5, 1)] {
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 97 % 256) as u8).collect();
        check(&format!("tiny {w}x{h} patch {patch}"), &rgb, w, h, patch);
    }
}

/// The reference itself: published LAB values, and a zero-DC kernel.
#[test]
fn reference_lab_and_kernel_are_right() {
    let published = [
        ([255, 0, 0], [53.24, 80.09, 67.20]),
        ([0, 0, 255], [32.30, 79.19, -107.86]),
        ([255, 255, 255], [100.0, 0.0, 0.0]),
    ];
    for (rgb, want) in published {
        let got = reference_lab(rgb);
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 0.01),
            "{rgb:?}: {got:?}"
        );
    }
    for deg in ORIENTATIONS_DEG {
        let (re, im) = kernel(deg)
            .iter()
            .fold((0.0, 0.0), |(a, b), (r, i)| (a + r, b + i));
        assert!(re.abs() < 1e-12 && im.abs() < 1e-12, "{deg}: DC {re} {im}");
    }
}
