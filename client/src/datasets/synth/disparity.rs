//! LAGR-like measured disparity from the exact one: foot-line smear, foreground fattening,
//! range-dependent Gaussian noise, and dropouts on weak texture, at long range and in blobs.

use farsight_proto::{GROUND, OBSTACLE};

use super::noise::{gaussian, hash3, smoothstep, unit, value2};

/// How a scene's simulated stereo matcher errs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StereoNoise {
    /// Disparity noise at zero range, px (1 sigma).
    pub(crate) sigma_px: f64,
    /// Growth of the noise with range, px per metre.
    pub(crate) sigma_per_m: f64,
    /// Height of an obstacle's foot whose disparity is smeared into the ground's, m.
    pub(crate) smear_m: f64,
    /// Foreground fattening at obstacle silhouettes, px.
    pub(crate) fatten_px: usize,
    /// Mean grey gradient (levels/px) below which matching starts to fail.
    pub(crate) texture_floor: f64,
    /// Range where dropouts start, and where nothing is matched any more, m.
    pub(crate) far_m: (f64, f64),
    /// Value-noise level above which a blob of pixels drops out (lower: more blobs).
    pub(crate) blob_threshold: f64,
    /// Probability of an isolated dropout.
    pub(crate) speckle: f64,
}

impl StereoNoise {
    /// Scene A: a good matcher on a well-textured field.
    pub(crate) fn easy() -> Self {
        Self {
            sigma_px: 0.2,
            sigma_per_m: 0.015,
            smear_m: 0.15,
            fatten_px: 1,
            texture_floor: 2.5,
            far_m: (30.0, 60.0),
            blob_threshold: 0.88,
            speckle: 0.02,
        }
    }

    /// Scene B: noisier, more smear at the feet of obstacles, shorter range.
    pub(crate) fn hard() -> Self {
        Self {
            sigma_px: 0.3,
            sigma_per_m: 0.03,
            smear_m: 0.3,
            fatten_px: 2,
            texture_floor: 3.5,
            far_m: (20.0, 40.0),
            blob_threshold: 0.82,
            speckle: 0.04,
        }
    }
}

/// The inputs of [`measure`], all `width * height`, row-major.
pub(crate) struct Exact<'a> {
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// Exact disparity, NaN for sky.
    pub(crate) disparity: &'a [f32],
    /// Disparity the terrain alone would have (NaN where no terrain).
    pub(crate) terrain: &'a [f32],
    /// Surface codes (`GROUND`, `OBSTACLE`, `UNKNOWN`).
    pub(crate) surface: &'a [u8],
    /// Left image, RGB.
    pub(crate) rgb: &'a [u8],
    /// `focal_px * baseline_m`.
    pub(crate) focal_baseline: f64,
    /// Baseline, m.
    pub(crate) baseline: f64,
}

/// Mean absolute grey gradient over a 5x5 window, per pixel, of the image smoothed over
/// 3x3 first (so sensor noise, which does not help a matcher, barely counts as texture).
fn texture_strength(rgb: &[u8], w: usize, h: usize) -> Vec<f32> {
    let grey: Vec<f32> = rgb
        .chunks_exact(3)
        .map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 3.0)
        .collect();
    let grey = box_mean(&box_mean_rows(&grey, w, h, 1), w, h, 1);
    let mut grad = vec![0.0f32; w * h];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let gx = if u + 1 < w {
                (grey[i + 1] - grey[i]).abs()
            } else {
                0.0
            };
            let gy = if v + 1 < h {
                (grey[i + w] - grey[i]).abs()
            } else {
                0.0
            };
            grad[i] = gx + gy;
        }
    }
    box_mean(&box_mean_rows(&grad, w, h, 2), w, h, 2)
}

/// Mean over a horizontal window of `2r + 1` (clipped at the edges).
fn box_mean_rows(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut out = vec![0.0; w * h];
    for v in 0..h {
        let row = &src[v * w..(v + 1) * w];
        for u in 0..w {
            let (a, b) = (u.saturating_sub(r), (u + r).min(w - 1));
            out[v * w + u] = row[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    }
    out
}

/// Mean over a vertical window of `2r + 1` (clipped at the edges).
fn box_mean(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut out = vec![0.0; w * h];
    for v in 0..h {
        let (a, b) = (v.saturating_sub(r), (v + r).min(h - 1));
        for u in 0..w {
            out[v * w + u] = (a..=b).map(|k| src[k * w + u]).sum::<f32>() / (b - a + 1) as f32;
        }
    }
    out
}

/// The measured disparity (NaN = invalid) a stereo matcher with `noise` would report.
pub(crate) fn measure(noise: &StereoNoise, exact: &Exact<'_>, seed: u64) -> Vec<f32> {
    let (w, h) = (exact.width, exact.height);
    let mut out = exact.disparity.to_vec();

    // Foot-line smear: the lowest `smear_m` of an obstacle standing on the ground takes on
    // the ground's disparity, blending back to its own over that height.
    for u in 0..w {
        let mut on_ground = false;
        let mut run = 0usize;
        for v in (0..h).rev() {
            let i = v * w + u;
            match exact.surface[i] {
                GROUND => {
                    on_ground = false;
                    run = 0;
                }
                OBSTACLE if run == 0 && v + 1 < h && exact.surface[i + w] == GROUND => {
                    // The obstacle's lower edge: a foot if it touches the ground there (not
                    // an overhang such as a tree crown seen against the ground behind it).
                    let (d, below) = (exact.disparity[i], exact.disparity[i + w]);
                    on_ground = (d - below).abs() < 0.5 + 0.1 * below;
                    run = 1;
                    if on_ground {
                        out[i] = exact.terrain[i].min(d);
                    }
                }
                OBSTACLE if on_ground => {
                    run += 1;
                    let d = exact.disparity[i] as f64;
                    let rows = noise.smear_m * d / exact.baseline;
                    let ground = exact.terrain[i] as f64;
                    if (run as f64) <= rows && ground.is_finite() {
                        let wgt = (run as f64 / rows).powi(2);
                        out[i] = (ground + (d - ground) * wgt) as f32;
                    }
                }
                _ => on_ground = false,
            }
        }
    }

    // Foreground fattening: obstacle disparity spills sideways over its silhouette.
    let smeared = out.clone();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if exact.surface[i] == OBSTACLE {
                continue;
            }
            let (a, b) = (
                u.saturating_sub(noise.fatten_px),
                (u + noise.fatten_px).min(w - 1),
            );
            for k in a..=b {
                let j = v * w + k;
                if exact.surface[j] == OBSTACLE && (out[i].is_nan() || smeared[j] > out[i]) {
                    out[i] = smeared[j];
                }
            }
        }
    }

    // Noise and dropouts.
    let texture = texture_strength(exact.rgb, w, h);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let d = out[i] as f64;
            if d.is_nan() || d <= 0.0 {
                out[i] = f32::NAN;
                continue;
            }
            let range = exact.focal_baseline / d;
            let hash = hash3(u as i64, v as i64, 0, seed);
            let p_texture = (1.0 - texture[i] as f64 / noise.texture_floor)
                .clamp(0.0, 1.0)
                .powi(2);
            let p_far = smoothstep(noise.far_m.0, noise.far_m.1, range);
            let blob = value2(u as f64 / 14.0, v as f64 / 14.0, seed + 1) > noise.blob_threshold;
            if blob || unit(hash) < p_texture.max(p_far).max(noise.speckle) {
                out[i] = f32::NAN;
                continue;
            }
            let sigma = noise.sigma_px + noise.sigma_per_m * range;
            let wave = 2.0 * (value2(u as f64 / 9.0, v as f64 / 9.0, seed + 2) - 0.5);
            let noisy = d + sigma * (gaussian(hash3(u as i64, v as i64, 1, seed)) + 0.6 * wave);
            out[i] = if noisy > 0.05 { noisy as f32 } else { f32::NAN };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use farsight_proto::UNKNOWN;

    use super::*;

    /// A matcher that only smears: no noise, no dropouts, no fattening.
    fn smear_only() -> StereoNoise {
        StereoNoise {
            sigma_px: 0.0,
            sigma_per_m: 0.0,
            smear_m: 0.3,
            fatten_px: 0,
            texture_floor: 1e-9,
            far_m: (1e3, 1e4),
            blob_threshold: 2.0,
            speckle: 0.0,
        }
    }

    /// One image column: sky rows, then an obstacle of disparity 20 from `obstacle.0` to
    /// `obstacle.1`, then ground whose disparity starts at `ground_top` and grows 0.5 px/row.
    fn column(obstacle: (usize, usize), ground_top: f32) -> (Vec<f32>, Vec<f32>, Vec<u8>) {
        let h = 40;
        let (mut d, mut terrain, mut surface) =
            (vec![f32::NAN; h], vec![f32::NAN; h], vec![UNKNOWN; h]);
        for v in obstacle.0..h {
            let ground = ground_top + (v as f32 - obstacle.1 as f32 - 1.0) * 0.5;
            terrain[v] = ground;
            if v <= obstacle.1 {
                (d[v], surface[v]) = (20.0, OBSTACLE);
            } else {
                (d[v], surface[v]) = (ground, GROUND);
            }
        }
        (d, terrain, surface)
    }

    fn run(d: &[f32], terrain: &[f32], surface: &[u8]) -> Vec<f32> {
        let rgb: Vec<u8> = (0..d.len())
            .flat_map(|v| [(v % 2 * 255) as u8; 3])
            .collect();
        let exact = Exact {
            width: 1,
            height: d.len(),
            disparity: d,
            terrain,
            surface,
            rgb: &rgb,
            focal_baseline: 100.0,
            baseline: 0.2,
        };
        measure(&smear_only(), &exact, 1)
    }

    #[test]
    fn the_foot_of_a_standing_obstacle_reads_as_ground() {
        let (d, terrain, surface) = column((10, 24), 20.0);
        let m = run(&d, &terrain, &surface);
        // Smear height: 0.3 m at 20 px disparity and 0.2 m baseline is 30 rows, more than
        // the obstacle's 15: all of it is pulled towards the ground behind it.
        assert_eq!(m[24], terrain[24]);
        for v in 10..24 {
            assert!(
                m[v] > terrain[v] && m[v] < d[v],
                "row {v}: {} vs {}..{}",
                m[v],
                terrain[v],
                d[v]
            );
            let lift = |r: usize| (m[r] - terrain[r]) / (d[r] - terrain[r]);
            assert!(lift(v) > lift(v + 1), "row {v}");
        }
        assert!(m[25..].iter().zip(&d[25..]).all(|(a, b)| a == b));
        assert!(m[..10].iter().all(|x| x.is_nan()));
    }

    #[test]
    fn an_overhang_above_farther_ground_is_not_smeared() {
        let (d, terrain, surface) = column((10, 19), 10.0);
        let m = run(&d, &terrain, &surface);
        assert_eq!(&m[10..20], &d[10..20]);
    }
}
