//! The ray caster: one ray per pixel against the heightfield terrain and the obstacle
//! primitives, shaded with sun (shadow rays) and ambient light, haze, and sensor noise.

use farsight_proto::{GROUND, OBSTACLE, UNKNOWN};
use rayon::prelude::*;

use super::geometry::Vec3;
use super::noise::{fbm2, gaussian, hash3, smoothstep};
use super::path::{Pose, Terrain};
use super::scene::Scene;
use super::texture::{part_albedo, terrain_albedo};

/// Nearest depth rendered, m.
const NEAR_M: f64 = 0.05;
/// Farthest depth rendered, m; rays that hit nothing closer see the sky.
pub(crate) const FAR_M: f64 = 400.0;

/// A pinhole camera: pose, focal length and principal point, all in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct View {
    pub(crate) pose: Pose,
    pub(crate) focal: f64,
    pub(crate) width: usize,
    pub(crate) height: usize,
}

impl View {
    /// Ray direction through the centre of pixel `(u, v)`, scaled so that the ray
    /// parameter is depth along the optical axis.
    pub(crate) fn dir(&self, u: usize, v: usize) -> Vec3 {
        let x = (u as f64 + 0.5 - self.width as f64 / 2.0) / self.focal;
        let y = (v as f64 + 0.5 - self.height as f64 / 2.0) / self.focal;
        self.pose.forward + self.pose.right * x + self.pose.down * y
    }
}

/// What one camera saw, per pixel, row-major.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Buffers {
    /// 8-bit RGB.
    pub(crate) rgb: Vec<u8>,
    /// Depth of the visible surface, m (infinite for sky).
    pub(crate) depth: Vec<f32>,
    /// Depth of the terrain along the same ray, ignoring obstacles (infinite if none).
    pub(crate) terrain_depth: Vec<f32>,
    /// What was hit: `GROUND`, `OBSTACLE` or `UNKNOWN` (sky).
    pub(crate) surface: Vec<u8>,
}

/// Screen rectangle (inclusive pixel bounds) that may contain a part.
#[derive(Debug, Clone, Copy)]
struct Footprint {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    part: u32,
}

/// Screen rectangles of the parts in front of the camera (conservative: the projection of
/// each part's bounding box).
fn cull(scene: &Scene, view: &View) -> Vec<Footprint> {
    let (w, h) = (view.width as f64, view.height as f64);
    let pose = &view.pose;
    let mut out = Vec::new();
    for (i, part) in scene.parts.iter().enumerate() {
        let (c, r) = part.bound;
        let rel = c - pose.origin;
        let (x, y, z) = (
            rel.dot(pose.right),
            rel.dot(pose.down),
            rel.dot(pose.forward),
        );
        if z + r < NEAR_M || z - r > FAR_M {
            continue;
        }
        let (u0, u1, v0, v1) = if z - r <= NEAR_M {
            (0.0, w - 1.0, 0.0, h - 1.0)
        } else {
            let span = |a: f64, centre: f64| {
                let cands = [
                    (a - r) / (z - r),
                    (a - r) / (z + r),
                    (a + r) / (z - r),
                    (a + r) / (z + r),
                ];
                let lo = cands.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = cands.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                (
                    centre + view.focal * lo - 1.5,
                    centre + view.focal * hi + 0.5,
                )
            };
            let (u0, u1) = span(x, w / 2.0);
            let (v0, v1) = span(y, h / 2.0);
            (u0, u1, v0, v1)
        };
        if u1 < 0.0 || v1 < 0.0 || u0 > w - 1.0 || v0 > h - 1.0 {
            continue;
        }
        out.push(Footprint {
            u0: u0.max(0.0) as usize,
            u1: u1.min(w - 1.0) as usize,
            v0: v0.max(0.0) as usize,
            v1: v1.min(h - 1.0) as usize,
            part: i as u32,
        });
    }
    out
}

/// First crossing of the ray `o + t d` with the terrain, `NEAR_M < t < t_max`.
///
/// Sphere tracing on a heightfield: the gap `g(t) = z(t) - h(x(t), y(t))` can shrink no
/// faster than `slope * |d_xy| - d_z` per unit `t`, so stepping by `g / rate` cannot pass
/// through the ground. Two levels: while the ray is above the swells plus the largest bump,
/// only the (cheap, gentle) swells are evaluated and their smaller slope bound used; inside
/// that band, the full height. A floor on the step (2% of the range) bounds the work on
/// grazing rays at the price of possibly skipping bumps thinner than that; bisection and a
/// final linear interpolation refine the crossing.
fn march_terrain(terrain: &Terrain, o: Vec3, d: Vec3, t_max: f64) -> Option<f64> {
    let top = terrain.max_abs_height();
    let band = terrain.max_bump();
    let dxy = d.x.hypot(d.y);
    let swell_rate = terrain.max_swell_slope() * dxy - d.z;
    let full_rate = terrain.max_slope() * dxy - d.z;
    let gap = |t: f64| {
        let p = o + d * t;
        p.z - terrain.height(p.x, p.y)
    };
    let (mut t, mut prev_t, mut prev_g) = (NEAR_M, NEAR_M, f64::INFINITY);
    loop {
        let p = o + d * t;
        if full_rate <= 0.0 || (d.z >= 0.0 && p.z > top) || t > t_max {
            return None;
        }
        let above_swell = p.z - terrain.swell(p.x, p.y);
        let step = if above_swell > band && swell_rate > 0.0 {
            (above_swell - band) / swell_rate
        } else {
            let g = above_swell - terrain.bumps(p.x, p.y);
            if g <= 0.0 {
                if t == NEAR_M {
                    return Some(t);
                }
                let (mut lo, mut hi, mut g_lo, mut g_hi) = (prev_t, t, prev_g, g);
                for _ in 0..6 {
                    let mid = 0.5 * (lo + hi);
                    let g_mid = gap(mid);
                    if g_mid > 0.0 {
                        (lo, g_lo) = (mid, g_mid);
                    } else {
                        (hi, g_hi) = (mid, g_mid);
                    }
                }
                return Some(if g_lo.is_finite() && g_lo > g_hi {
                    lo + (hi - lo) * g_lo / (g_lo - g_hi)
                } else {
                    hi
                });
            }
            prev_g = g;
            g / full_rate
        };
        if above_swell > band {
            // Not yet near the ground: the true gap is unknown here, only positive.
            prev_g = f64::INFINITY;
        }
        prev_t = t;
        t += step.max(0.02 * t + 0.005);
    }
}

/// True when the sun is hidden from `p` by an obstacle.
fn in_shadow(scene: &Scene, p: Vec3) -> bool {
    let sun = scene.lighting.sun_dir;
    scene.shadow_grid.candidates(p.x, p.y).iter().any(|&i| {
        scene.parts[i as usize]
            .shape
            .intersect(p, sun, 1e-4, 1e3)
            .is_some()
    })
}

fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Sky radiance in unit direction `dir`.
fn sky(scene: &Scene, dir: Vec3) -> [f64; 3] {
    let l = &scene.lighting;
    let mut c = mix(l.sky_horizon, l.sky_zenith, smoothstep(-0.02, 0.6, dir.z));
    if dir.z > 0.01 {
        let (px, py) = (dir.x / dir.z, dir.y / dir.z);
        let n = fbm2(px * 0.8, py * 0.8, 1.0, 4, 0.55, 0.0, scene.seed + 200);
        let cover = l.clouds * smoothstep(0.45, 0.75, n) * smoothstep(0.01, 0.15, dir.z);
        c = mix(c, [0.9, 0.9, 0.92], cover);
    }
    if l.shadows {
        let glow = dir.dot(l.sun_dir).max(0.0).powi(64) * 0.6;
        c = [c[0] + glow, c[1] + glow, c[2] + glow * 0.9];
    }
    c
}

/// Lit, hazed colour of a surface point.
fn shade(scene: &Scene, p: Vec3, normal: Vec3, albedo: [f64; 3], distance: f64) -> [f64; 3] {
    let l = &scene.lighting;
    let ndl = normal.dot(l.sun_dir).max(0.0);
    let direct = if ndl > 0.0 && l.shadows && in_shadow(scene, p + normal * 0.01) {
        0.0
    } else {
        ndl
    };
    let sky_view = 0.75 + 0.25 * normal.z;
    let lit = [
        albedo[0] * (l.ambient[0] * sky_view + l.sun[0] * direct),
        albedo[1] * (l.ambient[1] * sky_view + l.sun[1] * direct),
        albedo[2] * (l.ambient[2] * sky_view + l.sun[2] * direct),
    ];
    let fog = 1.0 - (-distance / l.haze_m).exp();
    let grey = (lit[0] + lit[1] + lit[2]) / 3.0;
    let washed = mix(lit, [grey, grey, grey], 0.6 * fog);
    mix(washed, l.sky_horizon, fog)
}

/// One traced pixel.
struct Sample {
    colour: [f64; 3],
    depth: f64,
    terrain_depth: f64,
    surface: u8,
}

fn trace(scene: &Scene, view: &View, u: usize, v: usize, candidates: &[Footprint]) -> Sample {
    let o = view.pose.origin;
    let d = view.dir(u, v);
    let d_len = d.length();
    let terrain_t = march_terrain(&scene.terrain, o, d, FAR_M);
    let mut best_t = terrain_t.unwrap_or(FAR_M);
    let mut best_part = None;
    for fp in candidates {
        if u < fp.u0 || u > fp.u1 {
            continue;
        }
        let part = &scene.parts[fp.part as usize];
        if let Some(hit) = part.shape.intersect(o, d, NEAR_M, best_t) {
            best_t = hit.t;
            best_part = Some((part, hit.normal));
        }
    }
    let terrain_depth = terrain_t.unwrap_or(f64::INFINITY);
    let distance = best_t * d_len;
    // Pixel footprint on the surface, m: the geometric mean of its two axes (one stretched
    // by the grazing angle), so oblique ground keeps its detail across the view.
    let footprint =
        |normal: Vec3| distance / view.focal / (normal.dot(d).abs() / d_len).max(0.05).sqrt();
    if let Some((part, normal)) = best_part {
        let p = o + d * best_t;
        let albedo = part_albedo(&part.shape, part.material, p, footprint(normal), scene.seed);
        Sample {
            colour: shade(scene, p, normal, albedo, distance),
            depth: best_t,
            terrain_depth,
            surface: OBSTACLE,
        }
    } else if let Some(t) = terrain_t {
        let p = o + d * t;
        let normal = scene
            .terrain
            .normal(p.x, p.y, scene.terrain.height(p.x, p.y), 0.05);
        let albedo = terrain_albedo(
            &scene.look,
            &scene.path,
            scene.track_half_width_m,
            p,
            footprint(normal),
            scene.seed,
        );
        Sample {
            colour: shade(scene, p, normal, albedo, distance),
            depth: t,
            terrain_depth,
            surface: GROUND,
        }
    } else {
        Sample {
            colour: sky(scene, d * (1.0 / d_len)),
            depth: f64::INFINITY,
            terrain_depth,
            surface: UNKNOWN,
        }
    }
}

/// Renders one camera. `noise_seed` drives the sensor noise (give each camera its own).
pub(crate) fn render(scene: &Scene, view: &View, noise_seed: u64) -> Buffers {
    let (w, h) = (view.width, view.height);
    let mut out = Buffers {
        rgb: vec![0; w * h * 3],
        depth: vec![0.0; w * h],
        terrain_depth: vec![0.0; w * h],
        surface: vec![0; w * h],
    };
    let footprints = cull(scene, view);
    let sigma = scene.lighting.sensor_noise;
    out.rgb
        .par_chunks_mut(w * 3)
        .zip(out.depth.par_chunks_mut(w))
        .zip(out.terrain_depth.par_chunks_mut(w))
        .zip(out.surface.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            Vec::new,
            |row_parts, (v, (((rgb, depth), terrain_depth), surface))| {
                row_parts.clear();
                row_parts.extend(
                    footprints
                        .iter()
                        .filter(|f| f.v0 <= v && v <= f.v1)
                        .copied(),
                );
                for u in 0..w {
                    let s = trace(scene, view, u, v, row_parts);
                    depth[u] = s.depth as f32;
                    terrain_depth[u] = s.terrain_depth as f32;
                    surface[u] = s.surface;
                    for (c, &value) in s.colour.iter().enumerate() {
                        let n = gaussian(hash3(u as i64, v as i64, c as i64, noise_seed)) * sigma;
                        let encoded = 255.0 * value.clamp(0.0, 1.0).powf(1.0 / 2.2) + n;
                        rgb[u * 3 + c] = encoded.round().clamp(0.0, 255.0) as u8;
                    }
                }
            },
        );
    out
}
