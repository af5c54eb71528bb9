//! The bird's-eye cost grid of a frame, in the vehicle's ground frame.
//!
//! **Ground frame** (`<vehicle>/ground`): the origin is the point of the fitted ground
//! plane straight below the camera's optical centre; x points forward (the optical axis
//! projected onto the plane), y left, z up (ROS REP-103). Metres.
//!
//! From the fitted ground plane `d = a u + b v + c` and the camera (focal length `f`,
//! baseline `B`, principal point `(cx, cy)`), in camera coordinates (x right, y down, z
//! forward), the plane's scaled normal is `m = (a, b, (c + a cx + b cy) / f) = (B / h) n`
//! (a world plane `n . X = h` seen in disparity space), so [`GroundFrame`] is
//!
//! ```text
//! n = m / |m|          unit normal, pointing from the camera down to the ground
//! h = B / |m|          camera height above the plane
//! origin  = h n
//! up      = -n
//! forward = (e_z - (e_z . n) n) / |e_z - (e_z . n) n|      e_z = (0, 0, 1), the optical axis
//! left    = up x forward
//! ```
//!
//! and a pixel `(u, v)` of disparity `d` is the camera point
//! `Z = f B / d, X = (u - cx) Z / f, Y = (v - cy) Z / f`, whose ground coordinates are its
//! offsets from `origin` along `forward`, `left` and `up`.
//!
//! **Grid**: the `nav_msgs/OccupancyGrid` convention. Cell `(col, row)` covers
//! `x in [origin_x_m + col * resolution_m, origin_x_m + (col + 1) * resolution_m)` and
//! likewise `y` for `row`; `data[row * width + col]`, so `width` counts cells along x and
//! `height` along y. Values are int8: `-1` unknown (nothing observed), `0..=100` cost,
//! where `>= 50` means the classifier called the cell an obstacle and the cost grows with
//! its confidence. JSON carries `data` as an array of integers, CBOR as a byte string of
//! int8 (two's complement: `-1` is the byte `0xff`).

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::Camera;

pub mod placement;

/// Cost of a cell nothing was observed in.
pub const COST_UNKNOWN: i8 = -1;
/// Lowest cost of a cell the classifier called an obstacle.
pub const COST_OBSTACLE: i8 = 50;
/// Highest cost.
pub const COST_MAX: i8 = 100;

/// A metric cost grid in the vehicle's ground frame (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Costmap {
    /// The frame the grid is in, `<vehicle>/ground`.
    pub frame_id: String,
    /// Cell side, metres.
    pub resolution_m: f64,
    /// Cells along x (forward).
    pub width: u32,
    /// Cells along y (left).
    pub height: u32,
    /// Ground-frame x of the outer corner of cell (0, 0), metres.
    pub origin_x_m: f64,
    /// Ground-frame y of the outer corner of cell (0, 0), metres.
    pub origin_y_m: f64,
    /// `width * height` int8 cells, row-major: `-1` unknown, `0..=100` cost.
    #[serde(with = "int8_cells")]
    #[cfg_attr(
        feature = "schema",
        schemars(schema_with = "crate::schema::int8_cells")
    )]
    pub data: Vec<i8>,
}

impl Costmap {
    /// The cell `(col, row)` holding ground-frame point `(x_m, y_m)`, if it is on the grid.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let col = ((x_m - self.origin_x_m) / self.resolution_m).floor();
        let row = ((y_m - self.origin_y_m) / self.resolution_m).floor();
        let inside =
            (0.0..self.width as f64).contains(&col) && (0.0..self.height as f64).contains(&row);
        inside.then_some((col as usize, row as usize))
    }

    /// The value of cell `(col, row)`.
    pub fn get(&self, col: usize, row: usize) -> i8 {
        self.data[row * self.width as usize + col]
    }

    /// The grid as a picture a person reads like a map: `(width, height, RGB bytes)`,
    /// one pixel per cell, forward (x) up and left (y) to the left, so the vehicle sits at
    /// the bottom centre, where a red triangle marks it. Unknown cells are mid grey
    /// (128), free cells white shading to light grey as their cost rises (255 at 0, 206
    /// at 49), obstacle cells dark grey shading to black (127 at 50, 0 at 100).
    pub fn picture(&self) -> (usize, usize, Vec<u8>) {
        let (cols, rows) = (self.width as usize, self.height as usize);
        let (width, height) = (rows, cols);
        let mut rgb = vec![0u8; width * height * 3];
        for (i, pixel) in rgb.chunks_exact_mut(3).enumerate() {
            let (px, py) = (i % width, i / width);
            let cost = self.get(cols - 1 - py, rows - 1 - px);
            let grey = match cost {
                c if c < 0 => 128,
                c if c < COST_OBSTACLE => 255 - c as u8,
                c => (127 - (c.min(COST_MAX) - COST_OBSTACLE) as i32 * 127 / 50) as u8,
            };
            pixel.fill(grey);
        }
        // The vehicle: a red triangle pointing forward, its apex at the origin's pixel.
        let Some((col0, row0)) = self.cell_of(0.0, 0.0) else {
            return (width, height, rgb);
        };
        let (apex_x, apex_y) = (rows - 1 - row0, cols - 1 - col0);
        let size = (width.min(height) / 40).max(3);
        for dy in 0..size {
            for dx in 0..=dy / 2 {
                for x in [apex_x.saturating_sub(dx), (apex_x + dx).min(width - 1)] {
                    let y = (apex_y + dy).min(height - 1);
                    rgb[(y * width + x) * 3..(y * width + x) * 3 + 3]
                        .copy_from_slice(&[220, 30, 30]);
                }
            }
        }
        (width, height, rgb)
    }
}

/// A 3-vector, `[x, y, z]`.
type Vec3 = [f64; 3];

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn scale(a: Vec3, k: f64) -> Vec3 {
    [a[0] * k, a[1] * k, a[2] * k]
}

fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The vehicle's ground frame, fixed by a fitted ground plane and the camera (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundFrame {
    focal_px: f64,
    baseline_m: f64,
    cx_px: f64,
    cy_px: f64,
    origin: Vec3,
    forward: Vec3,
    left: Vec3,
    up: Vec3,
}

impl GroundFrame {
    /// The ground frame of the disparity plane `d = a u + b v + c` seen by `camera` in a
    /// `width x height` image, or `None` for a plane that gives none (not finite, or
    /// perpendicular to the optical axis).
    pub fn new(
        (a, b, c): (f64, f64, f64),
        camera: &Camera,
        width: usize,
        height: usize,
    ) -> Option<Self> {
        let (cx_px, cy_px) = camera.principal_point(width, height);
        let m = [a, b, (c + a * cx_px + b * cy_px) / camera.focal_px];
        let norm = dot(m, m).sqrt();
        if !norm.is_finite() || norm <= 0.0 {
            return None;
        }
        let n = scale(m, 1.0 / norm);
        let axis = [0.0, 0.0, 1.0];
        let forward = sub(axis, scale(n, dot(axis, n)));
        let forward_norm = dot(forward, forward).sqrt();
        if forward_norm.is_nan() || forward_norm <= 1e-9 {
            return None;
        }
        let forward = scale(forward, 1.0 / forward_norm);
        let up = scale(n, -1.0);
        Some(GroundFrame {
            focal_px: camera.focal_px,
            baseline_m: camera.baseline_m,
            cx_px,
            cy_px,
            origin: scale(n, camera.baseline_m / norm),
            forward,
            left: cross(up, forward),
            up,
        })
    }

    /// The camera's height above the plane, metres.
    pub fn camera_height_m(&self) -> f64 {
        dot(self.origin, self.origin).sqrt()
    }

    /// The frame's pose in camera coordinates (x right, y down, z forward): its origin
    /// and its unit axes `[forward, left, up]` (a right-handed orthonormal basis), so
    /// that a camera point is `origin + x forward + y left + z up` of its ground
    /// coordinates `[x, y, z]`.
    pub fn pose_in_camera(&self) -> ([f64; 3], [[f64; 3]; 3]) {
        (self.origin, [self.forward, self.left, self.up])
    }

    /// Ground-frame `[x, y, z]` of a camera-frame point (x right, y down, z forward).
    pub fn from_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let q = sub(p, self.origin);
        [dot(q, self.forward), dot(q, self.left), dot(q, self.up)]
    }

    /// Ground-frame `[x, y, z]` of pixel `(u, v)` with disparity `d > 0`.
    pub fn pixel_point(&self, u: f64, v: f64, d: f64) -> [f64; 3] {
        let z = self.focal_px * self.baseline_m / d;
        self.from_camera([
            (u - self.cx_px) * z / self.focal_px,
            (v - self.cy_px) * z / self.focal_px,
            z,
        ])
    }
}

/// The name of a vehicle's ground frame, every cost grid's `frame_id`:
/// `<vehicle>/ground`.
pub fn ground_frame_id(vehicle: &str) -> String {
    format!("{vehicle}/ground")
}

/// The cost of a classified patch from its SVM decision value `s` (positive = obstacle):
/// an obstacle costs `50 + round(50 tanh s)` (50 just past the decision boundary, 88 at
/// the margin `s = 1`, towards 100), traversable ground `round(49 (1 - tanh |s|))` (49
/// at the boundary, 12 at the margin, towards 0), so the cost grows with the classifier's
/// confidence in an obstacle.
pub fn cost_of(decision: f32) -> i8 {
    let s = decision as f64;
    if s > 0.0 {
        (COST_OBSTACLE as f64 + (50.0 * s.tanh()).round()).min(COST_MAX as f64) as i8
    } else {
        (49.0 * (1.0 - (-s).tanh())).round() as i8
    }
}

/// Serde for the cells: a byte string of int8 in binary formats (CBOR), an array of
/// integers in human-readable ones (JSON).
mod int8_cells {
    use super::*;

    pub fn serialize<S: Serializer>(cells: &[i8], serializer: S) -> Result<S::Ok, S::Error> {
        if serializer.is_human_readable() {
            cells.serialize(serializer)
        } else {
            let bytes: Vec<u8> = cells.iter().map(|&c| c as u8).collect();
            serde_bytes::Bytes::new(&bytes).serialize(serializer)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<i8>, D::Error> {
        if deserializer.is_human_readable() {
            Vec::<i8>::deserialize(deserializer)
        } else {
            let bytes = serde_bytes::ByteBuf::deserialize(deserializer)?;
            Ok(bytes.into_iter().map(|b| b as i8).collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Costmap {
        Costmap {
            frame_id: "ugv1/ground".into(),
            resolution_m: 0.5,
            width: 4,
            height: 2,
            origin_x_m: 0.0,
            origin_y_m: -0.5,
            data: vec![-1, 0, 50, 100, 7, -1, -1, 99],
        }
    }

    #[test]
    fn cells_are_an_integer_array_in_json_and_int8_bytes_in_cbor() {
        let g = grid();
        let json = serde_json::to_value(&g).unwrap();
        assert_eq!(
            json["data"],
            serde_json::json!([-1, 0, 50, 100, 7, -1, -1, 99])
        );
        assert_eq!(serde_json::from_value::<Costmap>(json).unwrap(), g);
        let mut cbor = Vec::new();
        ciborium::into_writer(&g, &mut cbor).unwrap();
        // A byte string of 8 bytes (major type 2), 0xff for -1.
        let at = cbor.windows(9).position(|w| w[0] == 0x48).unwrap();
        assert_eq!(&cbor[at + 1..at + 9], [0xff, 0, 50, 100, 7, 0xff, 0xff, 99]);
        assert_eq!(ciborium::from_reader::<Costmap, _>(&cbor[..]).unwrap(), g);
    }

    #[test]
    fn the_picture_puts_forward_up_and_left_left() {
        let mut g = grid();
        g.origin_x_m = 0.5; // the vehicle off the grid: no marker
        let (w, h, rgb) = g.picture();
        assert_eq!((w, h), (2, 4));
        let grey = |x: usize, y: usize| rgb[(y * w + x) * 3];
        // Bottom row = col 0 (nearest), right column = row 0 (y < 0, the right side).
        assert_eq!(grey(1, 3), 128); // data[0] = -1 unknown
        assert_eq!(grey(0, 3), 255 - 7); // data[4] = 7, free
        assert_eq!(grey(1, 1), 127); // data[2] = 50, obstacle
        assert_eq!(grey(1, 0), 0); // data[3] = 100
        assert_eq!(grey(0, 0), 3); // data[7] = 99
    }

    #[test]
    fn points_map_to_the_cell_that_covers_them() {
        let g = grid();
        assert_eq!(g.cell_of(0.0, -0.5), Some((0, 0)));
        assert_eq!(g.cell_of(1.99, 0.49), Some((3, 1)));
        assert_eq!(g.cell_of(2.0, 0.0), None);
        assert_eq!(g.cell_of(0.1, 0.5), None);
        assert_eq!(g.cell_of(-0.01, 0.0), None);
        assert_eq!(g.get(3, 1), 99);
    }
}
