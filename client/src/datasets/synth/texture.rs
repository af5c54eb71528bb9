//! Procedural, band-limited albedo textures of the terrain (grass, dirt track, gravel) and
//! of the obstacles (straw, leaves, bark, rock, weathered wood). Colours are linear RGB.
//!
//! Every texture takes the pixel footprint in metres and drops detail finer than it (see
//! [`fbm2`]), so surfaces look different near and far, as in real imagery.

use super::geometry::Vec3;
use super::noise::{contrast, fbm2, fbm3, smoothstep};
use super::path::DrivenPath;
use super::shapes::Shape;

/// Obstacle surface materials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Material {
    /// Round hay bale straw (expects a cylinder).
    Hay,
    /// Bush foliage.
    Leaves,
    /// Tree crown foliage.
    Crown,
    /// Tree trunk.
    Bark,
    /// Rock.
    Rock,
    /// Weathered wooden post.
    Post,
}

/// Colours of a scene's ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TerrainLook {
    grass: [[f64; 3]; 2],
    dry_grass: [f64; 3],
    dry_amount: f64,
    dirt: [[f64; 3]; 2],
    gravel: [[f64; 3]; 2],
    /// Fraction of the field covered by gravel patches (roughly).
    gravel_amount: f64,
    /// Gravel mixed into the track, 0..1.
    track_gravel: f64,
}

impl TerrainLook {
    /// Scene A: lush green grass, a clearly brown track, few gravel patches.
    pub(crate) fn open_field() -> Self {
        Self {
            grass: [[0.07, 0.17, 0.03], [0.20, 0.34, 0.07]],
            dry_grass: [0.30, 0.30, 0.12],
            dry_amount: 0.3,
            dirt: [[0.36, 0.22, 0.11], [0.48, 0.32, 0.18]],
            gravel: [[0.25, 0.25, 0.24], [0.55, 0.54, 0.52]],
            gravel_amount: 0.25,
            track_gravel: 0.0,
        }
    }

    /// Scene B: patchy dry grass, a grey-brown gravelly track close in colour to the rocks
    /// and dead foliage, more gravel.
    pub(crate) fn cluttered() -> Self {
        Self {
            grass: [[0.09, 0.15, 0.04], [0.24, 0.29, 0.10]],
            dry_grass: [0.34, 0.30, 0.16],
            dry_amount: 0.75,
            dirt: [[0.24, 0.21, 0.15], [0.36, 0.32, 0.24]],
            gravel: [[0.20, 0.19, 0.17], [0.42, 0.40, 0.36]],
            gravel_amount: 0.6,
            track_gravel: 0.45,
        }
    }
}

fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scaled(c: [f64; 3], s: f64) -> [f64; 3] {
    [c[0] * s, c[1] * s, c[2] * s]
}

/// Albedo of the ground at `p`.
pub(crate) fn terrain_albedo(
    look: &TerrainLook,
    path: &DrivenPath,
    track_half_width_m: f64,
    p: Vec3,
    footprint: f64,
    seed: u64,
) -> [f64; 3] {
    let lateral = p.y - path.centre_y(p.x);
    let edge = track_half_width_m + 0.5 * (fbm2(p.x, 0.0, 0.4, 3, 0.5, footprint, seed + 1) - 0.5);
    let on_track = smoothstep(edge + 0.15, edge - 0.15, lateral.abs());

    // Only the layers that show are evaluated: this runs once per ground pixel.
    let speckle = || contrast(fbm2(p.x, p.y, 30.0, 3, 0.8, footprint, seed + 30), 3.5);
    let gravel = |speckle: f64| mix(look.gravel[0], look.gravel[1], speckle);
    let field = || {
        // Grass: high-frequency blades over low-frequency patches of greener and drier grass.
        let blades = contrast(fbm2(p.x, p.y, 10.0, 5, 0.9, footprint, seed + 10), 3.0);
        let tufts = contrast(fbm2(p.x, p.y, 1.2, 3, 0.6, footprint, seed + 11), 2.0);
        let patches = fbm2(p.x, p.y, 0.12, 3, 0.5, footprint, seed + 20);
        let mut grass = mix(look.grass[0], look.grass[1], blades);
        grass = scaled(grass, 0.75 + 0.5 * tufts);
        grass = mix(
            grass,
            look.dry_grass,
            smoothstep(0.42, 0.7, patches) * look.dry_amount,
        );
        // Gravel: grey speckle in patches.
        let patch = fbm2(p.x, p.y, 0.06, 2, 0.5, footprint, seed + 40);
        let gravel_patch = smoothstep(0.58, 0.66, patch) * look.gravel_amount.sqrt();
        if gravel_patch > 0.0 {
            mix(grass, gravel(speckle()), gravel_patch)
        } else {
            grass
        }
    };
    let track = || {
        // Dirt track: smooth brown, darker wheel ruts, some gravel in scene B.
        let clods = contrast(fbm2(p.x, p.y, 0.7, 4, 0.5, footprint, seed + 50), 2.0);
        let grit = contrast(fbm2(p.x, p.y, 12.0, 3, 0.7, footprint, seed + 51), 2.0);
        let rut = smoothstep(0.3, 0.0, (lateral.abs() - 0.75).abs()) * 0.25;
        let shade = (1.0 - rut) * (0.85 + 0.3 * grit);
        let dirt = scaled(mix(look.dirt[0], look.dirt[1], clods), shade);
        if look.track_gravel > 0.0 {
            let s = speckle();
            mix(dirt, gravel(s), look.track_gravel * smoothstep(0.4, 0.6, s))
        } else {
            dirt
        }
    };
    if on_track <= 0.0 {
        field()
    } else if on_track >= 1.0 {
        track()
    } else {
        mix(field(), track(), on_track)
    }
}

/// Albedo of an obstacle part at `p`.
pub(crate) fn part_albedo(
    shape: &Shape,
    material: Material,
    p: Vec3,
    footprint: f64,
    seed: u64,
) -> [f64; 3] {
    match material {
        Material::Hay => {
            let (axial, radial, e1, e2, on_end) = match *shape {
                Shape::Cylinder {
                    centre,
                    axis,
                    half_length,
                    ..
                } => {
                    let rel = p - centre;
                    let s = rel.dot(axis);
                    let e1 = if axis.z.abs() < 0.9 {
                        axis.cross(Vec3::new(0.0, 0.0, 1.0)).normalized()
                    } else {
                        Vec3::new(1.0, 0.0, 0.0)
                    };
                    let e2 = axis.cross(e1);
                    let radial = rel - axis * s;
                    let on_end = half_length - s.abs() < 1e-6;
                    (s, radial.length(), radial.dot(e1), radial.dot(e2), on_end)
                }
                _ => (p.z, 0.0, p.x, p.y, false),
            };
            // Straw wound round the bale: fine across the fibres, long along them; on the
            // flat ends, rings.
            let n = if on_end {
                fbm3(
                    radial * 12.0,
                    e1 * 0.8,
                    e2 * 0.8,
                    1.0,
                    4,
                    0.7,
                    footprint * 12.0,
                    seed + 61,
                )
            } else {
                fbm3(
                    axial * 16.0,
                    e1 * 1.5,
                    e2 * 1.5,
                    1.0,
                    4,
                    0.75,
                    footprint * 16.0,
                    seed + 60,
                )
            };
            let n = contrast(n, 3.0);
            let weather = fbm3(p.x, p.y, p.z, 1.2, 2, 0.5, footprint, seed + 62);
            let straw = mix([0.36, 0.26, 0.10], [0.74, 0.58, 0.28], n);
            scaled(straw, 0.8 + 0.35 * weather)
        }
        Material::Leaves | Material::Crown => {
            let n = contrast(fbm3(p.x, p.y, p.z, 4.0, 4, 0.75, footprint, seed + 70), 2.5);
            let gaps = contrast(fbm3(p.x, p.y, p.z, 7.0, 3, 0.7, footprint, seed + 71), 2.5);
            let (dark, light) = if material == Material::Leaves {
                ([0.03, 0.08, 0.02], [0.16, 0.26, 0.06])
            } else {
                ([0.02, 0.07, 0.03], [0.10, 0.22, 0.07])
            };
            let leaf = mix(dark, light, n);
            scaled(leaf, 0.35 + 0.65 * gaps)
        }
        Material::Bark => {
            let n = contrast(
                fbm3(
                    p.x * 14.0,
                    p.y * 14.0,
                    p.z * 1.5,
                    1.0,
                    3,
                    0.6,
                    footprint * 14.0,
                    seed + 80,
                ),
                2.5,
            );
            mix([0.10, 0.07, 0.05], [0.30, 0.22, 0.15], n)
        }
        Material::Rock => {
            let body = contrast(fbm3(p.x, p.y, p.z, 1.5, 3, 0.5, footprint, seed + 90), 2.0);
            let grain = contrast(fbm3(p.x, p.y, p.z, 25.0, 2, 0.7, footprint, seed + 91), 3.0);
            let rock = mix([0.22, 0.20, 0.17], [0.45, 0.42, 0.37], body);
            scaled(rock, 0.75 + 0.5 * grain)
        }
        Material::Post => {
            let grain = contrast(
                fbm3(
                    p.x * 25.0,
                    p.y * 25.0,
                    p.z * 2.0,
                    1.0,
                    3,
                    0.6,
                    footprint * 25.0,
                    seed + 100,
                ),
                2.5,
            );
            mix([0.28, 0.24, 0.19], [0.52, 0.47, 0.39], grain)
        }
    }
}
