//! RANSAC ground plane in disparity space (DESIGN.md step 3).
//!
//! A plane in the world is a plane in `(u, v, d)`: for a rectified camera with focal
//! length `f`, baseline `B` and principal point `(cx, cy)`,
//! a world plane `n . X = h` (unit normal `n` in camera coordinates, x right, y down,
//! z forward; `h` the camera's distance to it) appears as
//!
//! ```text
//! d = (B / h) * (n_x (u - cx) + n_y (v - cy) + n_z f)  =  a u + b v + c
//! ```
//!
//! so `(a, b, (c + a cx + b cy) / f) = (B / h) n`. From a fitted `(a, b, c)` the camera
//! height is `h = B / |(a, b, (c + a cx + b cy) / f)|` and the tilt is the angle between
//! `n` and the camera's down axis `(0, 1, 0)`. Plain most-inliers RANSAC happily picks a
//! wall or the side of a car on street scenes (seen on KITTI); every hypothesis whose
//! implied height or tilt is implausible is therefore rejected before it is scored.
//!
//! Hypotheses are scored on a fixed, seeded sample of at most [`SCORING_SAMPLE`]
//! near-field pixels (scoring all of a KITTI frame's ~100k near pixels for every
//! hypothesis costs tens of milliseconds and changes nothing); the winner is refitted by
//! least squares on all its inliers, twice. [`count_inliers_brute_force`] is the plain
//! reference the tests compare against.

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Largest number of near-field pixels used to score hypotheses.
pub const SCORING_SAMPLE: usize = 4096;

/// Hypotheses drawn per scored (plausible) hypothesis, at most.
pub const DRAWS_PER_ITERATION: u64 = 50;

/// Fewest near-field pixels needed to fit a plane.
pub const MIN_PLANE_POINTS: usize = 50;

/// RANSAC settings and the plausibility bounds of a ground plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacConfig {
    /// Hypotheses drawn.
    pub iterations: u32,
    /// Inlier band, disparity pixels.
    pub inlier_px: f32,
    /// Random seed.
    pub seed: u64,
    /// Largest tilt of the plane normal from the camera's down axis, degrees.
    pub max_tilt_deg: f64,
    /// Smallest plausible camera height, metres.
    pub min_height_m: f64,
    /// Largest plausible camera height, metres.
    pub max_height_m: f64,
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Baseline, metres.
    pub baseline_m: f64,
    /// Principal point column, pixels.
    pub cx_px: f64,
    /// Principal point row, pixels.
    pub cy_px: f64,
}

/// A plane `d = a*u + b*v + c` and what it implies about the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Disparity change per column.
    pub a: f64,
    /// Disparity change per row.
    pub b: f64,
    /// Disparity at pixel (0, 0).
    pub c: f64,
}

impl Plane {
    /// Expected disparity at `(u, v)`.
    #[inline]
    pub fn disparity(&self, u: f64, v: f64) -> f64 {
        self.a * u + self.b * v + self.c
    }

    /// The plane's scaled normal `(a, b, (c + a cx + b cy) / f) = (B / h) n` in camera
    /// coordinates (x right, y down, z forward), for a camera with focal length `f`,
    /// baseline `B` and principal point `(cx, cy)` (module doc).
    pub fn scaled_normal(&self, focal_px: f64, cx_px: f64, cy_px: f64) -> Vector3<f64> {
        Vector3::new(
            self.a,
            self.b,
            (self.c + self.a * cx_px + self.b * cy_px) / focal_px,
        )
    }

    /// `(camera height in m, tilt in degrees)` implied by the plane for the camera of
    /// `config`, or `None` when the plane faces away from the camera's down axis.
    pub fn geometry(&self, config: &RansacConfig) -> Option<(f64, f64)> {
        let n = self.scaled_normal(config.focal_px, config.cx_px, config.cy_px);
        let norm = n.norm();
        if !norm.is_finite() || norm <= 0.0 || self.b <= 0.0 {
            return None;
        }
        let tilt = (n.y / norm).clamp(-1.0, 1.0).acos().to_degrees();
        Some((config.baseline_m / norm, tilt))
    }
}

/// The fitted ground plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundFit {
    /// The plane.
    pub plane: Plane,
    /// Near-field pixels within the inlier band.
    pub inliers: usize,
    /// Implied camera height, metres.
    pub camera_height_m: f64,
    /// Implied tilt, degrees.
    pub tilt_deg: f64,
}

/// Near-field pixels `(u, v, d)` as three parallel columns (structure of arrays, so the
/// scoring loop vectorises).
#[derive(Debug, Default, Clone)]
pub struct NearPoints {
    /// Columns.
    pub u: Vec<f32>,
    /// Rows.
    pub v: Vec<f32>,
    /// Disparities.
    pub d: Vec<f32>,
}

impl NearPoints {
    /// Refills with the valid pixels of `disparity` whose value is at least `min_disparity`.
    pub fn collect(&mut self, disparity: &[f32], width: usize, min_disparity: f32) {
        self.u.clear();
        self.v.clear();
        self.d.clear();
        for (v, row) in disparity.chunks_exact(width).enumerate() {
            for (u, &d) in row.iter().enumerate() {
                // NaN compares false, so invalid pixels are skipped here.
                if d >= min_disparity {
                    self.u.push(u as f32);
                    self.v.push(v as f32);
                    self.d.push(d);
                }
            }
        }
    }

    /// Refills with every valid pixel (finite, positive disparity) on every `stride`-th
    /// row and column: the points of a frame-wide fit.
    pub fn collect_valid(&mut self, disparity: &[f32], width: usize, stride: usize) {
        self.u.clear();
        self.v.clear();
        self.d.clear();
        for (v, row) in disparity.chunks_exact(width).enumerate().step_by(stride) {
            for (u, &d) in row.iter().enumerate().step_by(stride) {
                if d > 0.0 && d.is_finite() {
                    self.u.push(u as f32);
                    self.v.push(v as f32);
                    self.d.push(d);
                }
            }
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.d.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.d.is_empty()
    }
}

/// Counts points within `band` of `plane`: the plain reference for the scoring loop.
pub fn count_inliers_brute_force(points: &NearPoints, plane: &Plane, band: f32) -> usize {
    (0..points.len())
        .filter(|&i| {
            let e = plane.disparity(points.u[i] as f64, points.v[i] as f64) - points.d[i] as f64;
            e.abs() <= band as f64
        })
        .count()
}

/// Counts points within `band` of `plane`: the fast scoring loop, in f32 over
/// contiguous columns so that it vectorises.
fn count_inliers(points: &NearPoints, plane: &Plane, band: f32) -> usize {
    let (a, b, c) = (plane.a as f32, plane.b as f32, plane.c as f32);
    points
        .u
        .iter()
        .zip(&points.v)
        .zip(&points.d)
        .map(|((&u, &v), &d)| ((a * u + b * v + c - d).abs() <= band) as usize)
        .sum()
}

/// The plane through three points, if they are not collinear.
fn plane_through(p: [(f64, f64, f64); 3]) -> Option<Plane> {
    let m = Matrix3::new(
        p[0].0, p[0].1, 1.0, p[1].0, p[1].1, 1.0, p[2].0, p[2].1, 1.0,
    );
    let rhs = Vector3::new(p[0].2, p[1].2, p[2].2);
    let x = m.lu().solve(&rhs)?;
    x.iter().all(|v| v.is_finite()).then(|| Plane {
        a: x[0],
        b: x[1],
        c: x[2],
    })
}

/// Least-squares plane through the points within `band` of `plane`, and their count.
fn refit(points: &NearPoints, plane: &Plane, band: f32) -> Option<(Plane, usize)> {
    // Normal equations of d = a u + b v + c, accumulated in f64 about the centroid-free
    // form; 3x3, so solving it is negligible next to the accumulation.
    // The nine distinct sums of the symmetric system, accumulated as plain scalars (a
    // 3x3 outer product per point through nalgebra cost three times as much).
    let [
        mut uu,
        mut uv,
        mut u1,
        mut vv,
        mut v1,
        mut ud,
        mut vd,
        mut d1,
    ] = [0.0f64; 8];
    let mut n = 0usize;
    for i in 0..points.len() {
        let (u, v, d) = (points.u[i] as f64, points.v[i] as f64, points.d[i] as f64);
        if (plane.disparity(u, v) - d).abs() <= band as f64 {
            (uu, uv, u1, vv, v1) = (uu + u * u, uv + u * v, u1 + u, vv + v * v, v1 + v);
            (ud, vd, d1) = (ud + u * d, vd + v * d, d1 + d);
            n += 1;
        }
    }
    if n < 3 {
        return None;
    }
    let ata = Matrix3::new(uu, uv, u1, uv, vv, v1, u1, v1, n as f64);
    let atb = Vector3::new(ud, vd, d1);
    let x = ata.cholesky()?.solve(&atb);
    Some((
        Plane {
            a: x[0],
            b: x[1],
            c: x[2],
        },
        n,
    ))
}

/// Reusable scratch for [`fit_ground_plane`].
#[derive(Debug, Default)]
pub struct GroundScratch {
    /// The near-field points of the current frame.
    pub points: NearPoints,
    /// The seeded subset hypotheses are drawn from and scored on, copied contiguously.
    sample: NearPoints,
}

/// Fits the ground plane to the near-field points already collected in
/// `scratch.points`. Returns `None` when fewer than [`MIN_PLANE_POINTS`] points exist or
/// no plausible plane is found. Deterministic for a given seed and input.
pub fn fit_ground_plane(scratch: &mut GroundScratch, config: &RansacConfig) -> Option<GroundFit> {
    let points = &scratch.points;
    let n = points.len();
    if n < MIN_PLANE_POINTS {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let sample = &mut scratch.sample;
    if n <= SCORING_SAMPLE {
        sample.clone_from(points);
    } else {
        sample.u.clear();
        sample.v.clear();
        sample.d.clear();
        for _ in 0..SCORING_SAMPLE {
            let i = rng.random_range(0..n);
            sample.u.push(points.u[i]);
            sample.v.push(points.v[i]);
            sample.d.push(points.d[i]);
        }
    }
    let sample = &*sample;
    let plausible = |plane: &Plane| match plane.geometry(config) {
        Some((h, tilt)) => {
            (config.min_height_m..=config.max_height_m).contains(&h) && tilt <= config.max_tilt_deg
        }
        None => false,
    };
    let mut best: Option<(Plane, usize)> = None;
    // `iterations` counts scored hypotheses. Implausible ones cost a few flops to reject,
    // so many more are drawn: on a street frame where the road is a tenth of the near
    // field, one triple in a thousand lies on it.
    let max_draws = config.iterations as u64 * DRAWS_PER_ITERATION;
    let (mut scored, mut draws) = (0u32, 0u64);
    while scored < config.iterations && draws < max_draws {
        draws += 1;
        let pick = |rng: &mut ChaCha8Rng| {
            let i = rng.random_range(0..sample.len());
            (sample.u[i] as f64, sample.v[i] as f64, sample.d[i] as f64)
        };
        let three = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
        let Some(plane) = plane_through(three) else {
            continue;
        };
        if !plausible(&plane) {
            continue;
        }
        scored += 1;
        let score = count_inliers(sample, &plane, config.inlier_px);
        if best.is_none_or(|(_, s)| score > s) {
            best = Some((plane, score));
        }
    }
    let (mut plane, _) = best?;
    let mut inliers = count_inliers_brute_force(points, &plane, config.inlier_px);
    // Least-squares refits, each kept only while it stays plausible and gains inliers:
    // near a bush or a kerb a refit can slide off the ground.
    for _ in 0..2 {
        match refit(points, &plane, config.inlier_px) {
            Some((p, k)) if plausible(&p) && k >= inliers => {
                plane = p;
                inliers = k;
            }
            _ => break,
        }
    }
    let (camera_height_m, tilt_deg) = plane.geometry(config)?;
    Some(GroundFit {
        plane,
        inliers,
        camera_height_m,
        tilt_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 320;
    const H: usize = 240;
    const F: f64 = 400.0;
    const B: f64 = 0.3;

    fn config(seed: u64) -> RansacConfig {
        RansacConfig {
            iterations: 300,
            inlier_px: 1.0,
            seed,
            max_tilt_deg: 30.0,
            min_height_m: 0.3,
            max_height_m: 4.0,
            focal_px: F,
            baseline_m: B,
            cx_px: (W as f64 - 1.0) / 2.0,
            cy_px: (H as f64 - 1.0) / 2.0,
        }
    }

    /// The disparity plane of a level camera `h` metres above flat ground.
    fn level_ground(h: f64) -> Plane {
        let cy = (H as f64 - 1.0) / 2.0;
        // d = (B / h) (v - cy)
        Plane {
            a: 0.0,
            b: B / h,
            c: -B / h * cy,
        }
    }

    fn xorshift(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    fn points_from(disparity: &[f32]) -> GroundScratch {
        let mut s = GroundScratch::default();
        s.points.collect(disparity, W, 0.5);
        s
    }

    #[test]
    fn geometry_of_a_level_plane_is_its_height_and_no_tilt() {
        let (h, tilt) = level_ground(1.5).geometry(&config(1)).unwrap();
        assert!((h - 1.5).abs() < 1e-9, "{h}");
        assert!(tilt.abs() < 1e-6, "{tilt}");
        // A plane whose disparity falls downwards faces the wrong way.
        let up = Plane {
            a: 0.0,
            b: -0.1,
            c: 20.0,
        };
        assert!(up.geometry(&config(1)).is_none());
    }

    #[test]
    fn recovers_a_known_plane_with_half_outliers() {
        let truth = Plane {
            a: 0.01,
            b: 0.2,
            c: -24.0 + 0.5,
        };
        let mut state = 0x1234_5678_9abc_def1;
        let mut disparity = vec![f32::NAN; W * H];
        for v in 0..H {
            for u in 0..W {
                let d = truth.disparity(u as f64, v as f64);
                if d < 1.0 {
                    continue;
                }
                let i = v * W + u;
                disparity[i] = if xorshift(&mut state) < 0.5 {
                    (d + (xorshift(&mut state) - 0.5) * 0.4) as f32
                } else {
                    (1.0 + xorshift(&mut state) * 60.0) as f32
                };
            }
        }
        let mut s = points_from(&disparity);
        let fit = fit_ground_plane(&mut s, &config(7)).expect("a plane");
        assert!((fit.plane.a - truth.a).abs() < 2e-3, "{:?}", fit.plane);
        assert!((fit.plane.b - truth.b).abs() < 2e-3, "{:?}", fit.plane);
        assert!((fit.plane.disparity(160.0, 200.0) - truth.disparity(160.0, 200.0)).abs() < 0.1);
        // Deterministic for a seed.
        let again = fit_ground_plane(&mut points_from(&disparity), &config(7)).unwrap();
        assert_eq!(fit, again);
    }

    #[test]
    fn ground_wins_over_a_larger_vertical_plane() {
        // Ground fills the bottom 60 rows; a wall (constant disparity, i.e. a
        // fronto-parallel plane, tilt 90 degrees) fills everything above, with more pixels.
        let ground = level_ground(1.2);
        let mut disparity = vec![f32::NAN; W * H];
        for v in 0..H {
            for u in 0..W {
                disparity[v * W + u] = if v >= H - 60 {
                    ground.disparity(u as f64, v as f64) as f32
                } else {
                    12.0 + 0.002 * u as f32
                };
            }
        }
        let mut s = points_from(&disparity);
        let wall_pixels = (H - 60) * W;
        assert!(wall_pixels > 60 * W);
        let fit = fit_ground_plane(&mut s, &config(3)).expect("the ground");
        // Wall pixels at its foot lie within the band of the ground's extension and pull
        // the refit slightly.
        assert!((fit.camera_height_m - 1.2).abs() < 0.05, "{fit:?}");
        assert!(fit.tilt_deg < 1.0, "{fit:?}");
        // By inlier count alone the wall would win.
        let wall = Plane {
            a: 0.002,
            b: 0.0,
            c: 12.0,
        };
        assert!(
            count_inliers_brute_force(&s.points, &wall, 1.0)
                > count_inliers_brute_force(&s.points, &fit.plane, 1.0)
        );
    }

    #[test]
    fn sampled_scoring_agrees_with_brute_force() {
        let ground = level_ground(1.0);
        let mut disparity = vec![f32::NAN; W * H];
        let mut state = 99;
        for (i, d) in disparity.iter_mut().enumerate() {
            let (u, v) = ((i % W) as f64, (i / W) as f64);
            let e = ground.disparity(u, v);
            if e > 1.0 {
                *d = (e + (xorshift(&mut state) - 0.5) * 3.0) as f32;
            }
        }
        let s = points_from(&disparity);
        for band in [0.25, 0.5, 1.0, 2.0] {
            // The fast path works in f32, the reference in f64: they may differ only on
            // points within rounding distance of the band's edge.
            let on_edge = (0..s.points.len())
                .filter(|&i| {
                    let (u, v, d) = (
                        s.points.u[i] as f64,
                        s.points.v[i] as f64,
                        s.points.d[i] as f64,
                    );
                    ((ground.disparity(u, v) - d).abs() - band as f64).abs() < 1e-4
                })
                .count();
            let fast = count_inliers(&s.points, &ground, band);
            let reference = count_inliers_brute_force(&s.points, &ground, band);
            assert!(
                fast.abs_diff(reference) <= on_edge,
                "band {band}: {fast} vs {reference}"
            );
            assert!(reference > 1000);
        }
    }

    #[test]
    fn too_few_points_or_no_plausible_plane_is_none() {
        let mut s = GroundScratch::default();
        s.points.collect(&[f32::NAN; 100], 10, 1.0);
        assert!(fit_ground_plane(&mut s, &config(1)).is_none());
        // Only a wall: no plausible plane.
        let wall = vec![20.0f32; W * H];
        let mut s = points_from(&wall);
        assert!(fit_ground_plane(&mut s, &config(1)).is_none());
    }
}
