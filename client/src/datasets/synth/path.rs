//! The driven path, the terrain under it, and the camera pose at each frame.

use super::geometry::Vec3;
use super::noise::{VALUE2_MAX_SLOPE, value2};

/// Height above the terrain of the left camera's centre, m.
pub(crate) const CAMERA_HEIGHT_M: f64 = 1.3;
/// Downward tilt of the camera relative to the vehicle, radians (7 degrees).
pub(crate) const CAMERA_TILT_RAD: f64 = 7.0 * std::f64::consts::PI / 180.0;
/// World `x` of frame 0.
pub(crate) const START_X_M: f64 = 0.0;

/// Spatial frequencies (cycles/m) of the terrain's two swell octaves.
const SWELL_FREQ: [f64; 2] = [0.025, 0.05];
/// Spatial frequencies (cycles/m) of the terrain's two bump octaves.
const BUMP_FREQ: [f64; 2] = [0.25, 0.6];

/// Gently undulating terrain `z = h(x, y)`: broad swells plus optional rough bumps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Terrain {
    /// Amplitude of the broad swells, m.
    pub(crate) undulation_m: f64,
    /// Amplitude of the metre-scale bumps, m.
    pub(crate) roughness_m: f64,
    /// Noise seed.
    pub(crate) seed: u64,
}

impl Terrain {
    /// Height of the ground at `(x, y)`.
    pub(crate) fn height(&self, x: f64, y: f64) -> f64 {
        self.swell(x, y) + self.bumps(x, y)
    }

    /// The broad swells alone.
    pub(crate) fn swell(&self, x: f64, y: f64) -> f64 {
        let [f0, f1] = SWELL_FREQ;
        self.undulation_m
            * ((value2(x * f0, y * f0, self.seed) - 0.5)
                + 0.6 * (value2(x * f1, y * f1, self.seed + 3) - 0.5))
    }

    /// The metre-scale bumps alone; `|bumps| <= max_bump()`.
    pub(crate) fn bumps(&self, x: f64, y: f64) -> f64 {
        let [f0, f1] = BUMP_FREQ;
        self.roughness_m
            * (2.0 * (value2(x * f0, y * f0, self.seed + 1) - 0.5)
                + (value2(x * f1, y * f1, self.seed + 2) - 0.5))
    }

    /// An upper bound of `|bumps|`.
    pub(crate) fn max_bump(&self) -> f64 {
        self.roughness_m * 1.5
    }

    /// An upper bound of `|h|`.
    pub(crate) fn max_abs_height(&self) -> f64 {
        self.undulation_m * 0.8 + self.max_bump()
    }

    /// An upper bound of the slope of the swells (a Lipschitz constant for ray marching).
    pub(crate) fn max_swell_slope(&self) -> f64 {
        self.undulation_m * (SWELL_FREQ[0] + 0.6 * SWELL_FREQ[1]) * VALUE2_MAX_SLOPE
    }

    /// An upper bound of the slope `|grad h|` (a Lipschitz constant for ray marching).
    pub(crate) fn max_slope(&self) -> f64 {
        let bumps = (2.0 * BUMP_FREQ[0] + BUMP_FREQ[1]) * VALUE2_MAX_SLOPE;
        self.max_swell_slope() + self.roughness_m * bumps
    }

    /// Unit surface normal at `(x, y)` whose height is `z`, by forward differences over
    /// `eps` metres.
    pub(crate) fn normal(&self, x: f64, y: f64, z: f64, eps: f64) -> Vec3 {
        let dx = (self.height(x + eps, y) - z) / eps;
        let dy = (self.height(x, y + eps) - z) / eps;
        Vec3::new(-dx, -dy, 1.0).normalized()
    }
}

/// Centre line of the dirt track the vehicle drives: `y = c(x)`, two slow sinusoids.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DrivenPath {
    /// Amplitudes (m), wavelengths (m) and phases of the two sinusoids.
    pub(crate) waves: [(f64, f64, f64); 2],
    /// Distance driven between frames, m.
    pub(crate) step_m: f64,
}

impl DrivenPath {
    /// Lateral position of the track centre at `x`.
    pub(crate) fn centre_y(&self, x: f64) -> f64 {
        self.waves
            .iter()
            .map(|&(a, wl, ph)| a * (std::f64::consts::TAU * x / wl + ph).sin())
            .sum()
    }

    /// `dc/dx`.
    fn slope(&self, x: f64) -> f64 {
        self.waves
            .iter()
            .map(|&(a, wl, ph)| {
                let k = std::f64::consts::TAU / wl;
                a * k * (k * x + ph).cos()
            })
            .sum()
    }

    /// World `x` of the vehicle at frame `index`.
    pub(crate) fn frame_x(&self, index: usize) -> f64 {
        START_X_M + index as f64 * self.step_m
    }
}

/// A camera pose: centre and axes (right, down, forward) in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Pose {
    pub(crate) origin: Vec3,
    pub(crate) right: Vec3,
    pub(crate) down: Vec3,
    pub(crate) forward: Vec3,
}

/// The left camera's pose at frame `index`: on the track centre line, `CAMERA_HEIGHT_M`
/// above the ground, facing along the track, pitched and rolled with the ground under the
/// vehicle and tilted down by `CAMERA_TILT_RAD`.
pub(crate) fn left_pose(path: &DrivenPath, terrain: &Terrain, index: usize) -> Pose {
    let x = path.frame_x(index);
    let y = path.centre_y(x);
    let heading = path.slope(x).atan();
    let fwd0 = Vec3::new(heading.cos(), heading.sin(), 0.0);
    let left0 = Vec3::new(-heading.sin(), heading.cos(), 0.0);
    let up0 = Vec3::new(0.0, 0.0, 1.0);
    let ground = |p: Vec3| terrain.height(p.x, p.y);
    let here = Vec3::new(x, y, 0.0);
    // Vehicle attitude from the ground under its wheels (1.2 m wheelbase, 1.0 m track).
    let pitch_up = ((ground(here + fwd0 * 0.6) - ground(here - fwd0 * 0.6)) / 1.2).atan();
    let roll_left_up = ((ground(here + left0 * 0.5) - ground(here - left0 * 0.5)) / 1.0).atan();
    let down_tilt = CAMERA_TILT_RAD - pitch_up;
    let forward = fwd0 * down_tilt.cos() - up0 * down_tilt.sin();
    let up1 = fwd0 * down_tilt.sin() + up0 * down_tilt.cos();
    let left = left0 * roll_left_up.cos() + up1 * roll_left_up.sin();
    let up = up1 * roll_left_up.cos() - left0 * roll_left_up.sin();
    Pose {
        origin: Vec3::new(x, y, ground(here) + CAMERA_HEIGHT_M),
        right: -left,
        down: -up,
        forward,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_bound_holds_and_pose_is_orthonormal() {
        let t = Terrain {
            undulation_m: 1.0,
            roughness_m: 0.12,
            seed: 5,
        };
        let (l, e) = (t.max_slope(), 0.01);
        for i in 0..4000 {
            let (x, y) = (i as f64 * 0.173, (i % 97) as f64 * 0.31 - 15.0);
            let dh = (t.height(x + e, y) - t.height(x, y)).abs() / e;
            assert!(dh <= l, "{dh} > {l}");
            assert!(t.height(x, y).abs() <= t.max_abs_height());
        }
        let path = DrivenPath {
            waves: [(3.0, 90.0, 0.4), (0.5, 30.0, 1.0)],
            step_m: 0.4,
        };
        let p = left_pose(&path, &t, 17);
        for (a, b) in [(p.right, p.down), (p.down, p.forward), (p.forward, p.right)] {
            assert!(a.dot(b).abs() < 1e-12);
        }
        assert!((p.right.cross(p.down).dot(p.forward) - 1.0).abs() < 1e-12);
        assert!(p.forward.z < 0.0, "camera looks slightly down");
    }
}
