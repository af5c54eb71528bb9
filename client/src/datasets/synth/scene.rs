//! The two scenes (A: open field with hay bales; B: cluttered, rough ground), their two
//! lightings, and the deterministic placement of obstacles along the driven path.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::Scenario;
use super::disparity::StereoNoise;
use super::geometry::Vec3;
use super::path::{DrivenPath, START_X_M, Terrain};
use super::shapes::Shape;
use super::texture::{Material, TerrainLook};

/// How far beyond the last frame obstacles are placed, m (they are seen from afar).
const LOOK_AHEAD_M: f64 = 90.0;

/// One obstacle primitive with its material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Part {
    pub(crate) shape: Shape,
    pub(crate) material: Material,
    /// Bounding sphere centre and radius (cached from the shape).
    pub(crate) bound: (Vec3, f64),
}

/// Light of a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lighting {
    /// Unit direction towards the sun (or the bright part of an overcast sky).
    pub(crate) sun_dir: Vec3,
    /// Direct light colour (linear RGB).
    pub(crate) sun: [f64; 3],
    /// Ambient (sky) light colour.
    pub(crate) ambient: [f64; 3],
    /// Whether direct light casts shadows (sunny) or not (overcast).
    pub(crate) shadows: bool,
    /// Sky colour at the horizon and at the zenith.
    pub(crate) sky_horizon: [f64; 3],
    /// Sky colour overhead.
    pub(crate) sky_zenith: [f64; 3],
    /// Strength of cloud texture in the sky, 0..1.
    pub(crate) clouds: f64,
    /// Distance over which haze reaches 63%, m.
    pub(crate) haze_m: f64,
    /// Sensor noise, grey levels (1 sigma).
    pub(crate) sensor_noise: f64,
}

impl Lighting {
    fn sunny() -> Self {
        let (elev, azim) = (35f64.to_radians(), 110f64.to_radians());
        Self {
            sun_dir: Vec3::new(elev.cos() * azim.cos(), elev.cos() * azim.sin(), elev.sin()),
            sun: [1.25, 1.15, 0.98],
            ambient: [0.30, 0.35, 0.45],
            shadows: true,
            sky_horizon: [0.78, 0.85, 0.95],
            sky_zenith: [0.22, 0.42, 0.82],
            clouds: 0.15,
            haze_m: 320.0,
            sensor_noise: 1.5,
        }
    }

    fn overcast() -> Self {
        Self {
            sun_dir: Vec3::new(0.2, 0.3, 0.93).normalized(),
            sun: [0.20, 0.20, 0.21],
            ambient: [0.62, 0.63, 0.66],
            shadows: false,
            sky_horizon: [0.74, 0.75, 0.78],
            sky_zenith: [0.55, 0.57, 0.61],
            clouds: 0.6,
            haze_m: 220.0,
            sensor_noise: 2.0,
        }
    }
}

/// A complete static scene and the path driven through it.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    pub(crate) terrain: Terrain,
    pub(crate) path: DrivenPath,
    /// Half-width of the dirt track, m.
    pub(crate) track_half_width_m: f64,
    pub(crate) look: TerrainLook,
    pub(crate) lighting: Lighting,
    pub(crate) noise: StereoNoise,
    pub(crate) parts: Vec<Part>,
    pub(crate) shadow_grid: ShadowGrid,
    /// Seed of all texture noise.
    pub(crate) seed: u64,
}

impl Scene {
    /// The scene of `scenario`, generated from `seed`, with obstacles covering `frames` frames.
    pub(crate) fn new(scenario: Scenario, seed: u64, frames: usize) -> Self {
        let cluttered = matches!(scenario, Scenario::Ds3 | Scenario::Ds4);
        let sunny = matches!(scenario, Scenario::Ds1 | Scenario::Ds3);
        // The scene (terrain, obstacles) depends on the seed and on A/B only, so DS1 and DS2
        // (and DS3 and DS4) are the same place under two lightings, as in the paper.
        let scene_seed = super::noise::mix64(seed ^ if cluttered { 0xB0B } else { 0xA0A });
        let mut rng = ChaCha8Rng::seed_from_u64(scene_seed);
        let (terrain, path, track_half_width_m, look, noise) = if cluttered {
            (
                Terrain {
                    undulation_m: 1.1,
                    roughness_m: 0.10,
                    seed: scene_seed,
                },
                DrivenPath {
                    waves: [
                        (4.0, 70.0, rng.random_range(0.0..6.3)),
                        (1.0, 26.0, rng.random_range(0.0..6.3)),
                    ],
                    step_m: 0.35,
                },
                1.1,
                TerrainLook::cluttered(),
                StereoNoise::hard(),
            )
        } else {
            (
                Terrain {
                    undulation_m: 0.5,
                    roughness_m: 0.02,
                    seed: scene_seed,
                },
                DrivenPath {
                    waves: [(3.0, 110.0, rng.random_range(0.0..6.3)), (0.0, 1.0, 0.0)],
                    step_m: 0.4,
                },
                1.4,
                TerrainLook::open_field(),
                StereoNoise::easy(),
            )
        };
        let lighting = if sunny {
            Lighting::sunny()
        } else {
            Lighting::overcast()
        };
        let mut scene = Self {
            terrain,
            path,
            track_half_width_m,
            look,
            lighting,
            noise,
            parts: Vec::new(),
            shadow_grid: ShadowGrid::default(),
            seed: scene_seed,
        };
        let x_end = path.frame_x(frames.saturating_sub(1)) + LOOK_AHEAD_M;
        if cluttered {
            scene.place_clutter(&mut rng, x_end);
        } else {
            scene.place_bales(&mut rng, x_end);
        }
        scene.shadow_grid = ShadowGrid::build(&scene.parts, scene.lighting.sun_dir);
        scene
    }

    fn push(&mut self, shape: Shape, material: Material) {
        self.parts.push(Part {
            shape,
            material,
            bound: shape.bound(),
        });
    }

    /// Ground height at `(x, y)`, lowered to the lowest point within `radius`, so that an
    /// object set there does not float on a slope.
    fn footing(&self, x: f64, y: f64, radius: f64) -> f64 {
        let mut h = self.terrain.height(x, y);
        for k in 0..8 {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            h = h.min(
                self.terrain
                    .height(x + radius * a.cos(), y + radius * a.sin()),
            );
        }
        h
    }

    /// A point `lateral` metres beside the track centre at `x` (positive = left).
    fn beside(&self, x: f64, lateral: f64) -> (f64, f64) {
        (x, self.path.centre_y(x) + lateral)
    }

    fn bale(&mut self, rng: &mut ChaCha8Rng, x: f64, y: f64) {
        let radius = rng.random_range(0.6..0.75);
        let half_length = rng.random_range(0.55..0.65);
        if rng.random_bool(0.7) {
            let yaw: f64 = rng.random_range(0.0..std::f64::consts::PI);
            let ground = self.footing(x, y, radius);
            self.push(
                Shape::Cylinder {
                    centre: Vec3::new(x, y, ground + radius - 0.06),
                    axis: Vec3::new(yaw.cos(), yaw.sin(), 0.0),
                    radius,
                    half_length,
                },
                Material::Hay,
            );
        } else {
            let ground = self.footing(x, y, radius);
            self.push(
                Shape::Cylinder {
                    centre: Vec3::new(x, y, ground + half_length - 0.06),
                    axis: Vec3::new(0.0, 0.0, 1.0),
                    radius,
                    half_length,
                },
                Material::Hay,
            );
        }
    }

    /// Lateral offset from the track centre for an obstacle of `radius`: clear of the track,
    /// biased towards it so that many obstacles pass through the near field.
    fn lateral(&self, rng: &mut ChaCha8Rng, radius: f64, spread: f64) -> f64 {
        let u: f64 = rng.random();
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        side * (self.track_half_width_m + 0.7 + radius + spread * u * u)
    }

    /// Scene A: an open field, round hay bales alone or in small groups.
    fn place_bales(&mut self, rng: &mut ChaCha8Rng, x_end: f64) {
        let mut x = START_X_M + 5.0;
        while x < x_end {
            let lateral = self.lateral(rng, 0.8, 6.0);
            let group = rng.random_range(1..=3);
            for k in 0..group {
                let dx = k as f64 * rng.random_range(1.6..2.2);
                let dy = lateral.signum() * k as f64 * rng.random_range(0.0..0.8);
                let (bx, by) = self.beside(x + dx, lateral + dy);
                self.bale(rng, bx, by);
            }
            x += rng.random_range(5.0..10.0);
        }
    }

    /// Scene B: bushes, trees, rocks, posts and a few bales close to the track, a tree line
    /// further out.
    fn place_clutter(&mut self, rng: &mut ChaCha8Rng, x_end: f64) {
        let mut x = START_X_M + 3.0;
        while x < x_end {
            let kind: f64 = rng.random();
            if kind < 0.33 {
                let lateral = self.lateral(rng, 0.9, 7.0);
                let (bx, by) = self.beside(x, lateral);
                self.bush(rng, bx, by, 1.0);
            } else if kind < 0.58 {
                let lateral = self.lateral(rng, 0.6, 6.0);
                let (rx, ry) = self.beside(x, lateral);
                let radii = Vec3::new(
                    rng.random_range(0.3..0.8),
                    rng.random_range(0.3..0.7),
                    rng.random_range(0.25..0.55),
                );
                let ground = self.footing(rx, ry, radii.x.max(radii.y));
                self.push(
                    Shape::Ellipsoid {
                        centre: Vec3::new(rx, ry, ground + radii.z * 0.45),
                        radii,
                        yaw: rng.random_range(0.0..std::f64::consts::PI),
                    },
                    Material::Rock,
                );
            } else if kind < 0.72 {
                let lateral = self.lateral(rng, 1.5, 10.0);
                let (tx, ty) = self.beside(x, lateral);
                self.tree(rng, tx, ty);
            } else if kind < 0.9 {
                let lateral = self.lateral(rng, 0.1, 6.0);
                let (px, py) = self.beside(x, lateral);
                let half = rng.random_range(0.5..0.7);
                let ground = self.footing(px, py, 0.1);
                self.push(
                    Shape::Cylinder {
                        centre: Vec3::new(px, py, ground + half - 0.1),
                        axis: Vec3::new(0.0, 0.0, 1.0),
                        radius: rng.random_range(0.05..0.08),
                        half_length: half,
                    },
                    Material::Post,
                );
            } else {
                let lateral = self.lateral(rng, 0.8, 8.0);
                let (bx, by) = self.beside(x, lateral);
                self.bale(rng, bx, by);
            }
            x += rng.random_range(1.5..4.0);
        }
        // A loose tree line and scattered bushes well off the track.
        let mut x = START_X_M;
        while x < x_end + 40.0 {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let (tx, ty) = self.beside(x, side * rng.random_range(16.0..40.0));
            if rng.random_bool(0.6) {
                self.tree(rng, tx, ty);
            } else {
                self.bush(rng, tx, ty, 1.4);
            }
            x += rng.random_range(4.0..9.0);
        }
    }

    fn bush(&mut self, rng: &mut ChaCha8Rng, x: f64, y: f64, scale: f64) {
        let ground = self.footing(x, y, 0.6 * scale);
        for _ in 0..rng.random_range(3..=5) {
            let radius = rng.random_range(0.35..0.65) * scale;
            let centre = Vec3::new(
                x + rng.random_range(-0.45..0.45) * scale,
                y + rng.random_range(-0.45..0.45) * scale,
                ground + radius * rng.random_range(0.55..0.9),
            );
            self.push(Shape::Sphere { centre, radius }, Material::Leaves);
        }
    }

    fn tree(&mut self, rng: &mut ChaCha8Rng, x: f64, y: f64) {
        let ground = self.footing(x, y, 0.2);
        let height = rng.random_range(2.2..3.6);
        self.push(
            Shape::Cylinder {
                centre: Vec3::new(x, y, ground + height / 2.0 - 0.1),
                axis: Vec3::new(0.0, 0.0, 1.0),
                radius: rng.random_range(0.12..0.2),
                half_length: height / 2.0,
            },
            Material::Bark,
        );
        for _ in 0..rng.random_range(2..=4) {
            let radius = rng.random_range(0.9..1.5);
            let centre = Vec3::new(
                x + rng.random_range(-0.6..0.6),
                y + rng.random_range(-0.6..0.6),
                ground + height + rng.random_range(-0.2..0.7),
            );
            self.push(Shape::Sphere { centre, radius }, Material::Crown);
        }
    }
}

/// A uniform 2-D grid over the ground listing, per cell, the parts whose shadow can fall on
/// points above that cell (so a shadow ray tests a handful of parts, not all of them).
#[derive(Debug, Clone, Default)]
pub(crate) struct ShadowGrid {
    origin: (f64, f64),
    dims: (usize, usize),
    cells: Vec<Vec<u32>>,
}

/// Shadow grid cell size, m.
const SHADOW_CELL_M: f64 = 2.0;
/// How far below its bounding sphere a part's shadow is followed, m.
const SHADOW_DROP_M: f64 = 2.5;

impl ShadowGrid {
    fn build(parts: &[Part], sun: Vec3) -> Self {
        if parts.is_empty() || sun.z <= 0.0 {
            return Self::default();
        }
        // Horizontal shadow displacement per metre of drop.
        let (sx, sy) = (-sun.x / sun.z, -sun.y / sun.z);
        let rects: Vec<[f64; 4]> = parts
            .iter()
            .map(|p| {
                let (c, r) = p.bound;
                let drop = 2.0 * r + SHADOW_DROP_M;
                let (ex, ey) = (c.x + sx * drop, c.y + sy * drop);
                [
                    c.x.min(ex) - r,
                    c.y.min(ey) - r,
                    c.x.max(ex) + r,
                    c.y.max(ey) + r,
                ]
            })
            .collect();
        let x0 = rects.iter().map(|r| r[0]).fold(f64::INFINITY, f64::min);
        let y0 = rects.iter().map(|r| r[1]).fold(f64::INFINITY, f64::min);
        let x1 = rects.iter().map(|r| r[2]).fold(f64::NEG_INFINITY, f64::max);
        let y1 = rects.iter().map(|r| r[3]).fold(f64::NEG_INFINITY, f64::max);
        let nx = ((x1 - x0) / SHADOW_CELL_M).ceil() as usize + 1;
        let ny = ((y1 - y0) / SHADOW_CELL_M).ceil() as usize + 1;
        let mut cells = vec![Vec::new(); nx * ny];
        for (i, r) in rects.iter().enumerate() {
            let cx0 = ((r[0] - x0) / SHADOW_CELL_M) as usize;
            let cy0 = ((r[1] - y0) / SHADOW_CELL_M) as usize;
            let cx1 = ((r[2] - x0) / SHADOW_CELL_M) as usize;
            let cy1 = ((r[3] - y0) / SHADOW_CELL_M) as usize;
            for cy in cy0..=cy1.min(ny - 1) {
                for cx in cx0..=cx1.min(nx - 1) {
                    cells[cy * nx + cx].push(i as u32);
                }
            }
        }
        Self {
            origin: (x0, y0),
            dims: (nx, ny),
            cells,
        }
    }

    /// The parts that may shadow a point above `(x, y)`.
    pub(crate) fn candidates(&self, x: f64, y: f64) -> &[u32] {
        let fx = (x - self.origin.0) / SHADOW_CELL_M;
        let fy = (y - self.origin.1) / SHADOW_CELL_M;
        if fx < 0.0 || fy < 0.0 {
            return &[];
        }
        let (cx, cy) = (fx as usize, fy as usize);
        if cx >= self.dims.0 || cy >= self.dims.1 {
            return &[];
        }
        &self.cells[cy * self.dims.0 + cx]
    }
}
