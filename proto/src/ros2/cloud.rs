//! The point clouds Nav2's obstacle layers read: one point per classified patch, in the
//! left camera's optical frame (REP 103: x right, y down, z forward), stamped with the
//! left image's stamp.
//!
//! - **Obstacles** (`/<vehicle>/farsight/obstacles`): one point per obstacle patch, at
//!   its measured 3-D position where the patch has disparity, else at its foot on the
//!   fitted plane;
//! - **Ground** (`/<vehicle>/farsight/ground`): one point per traversable patch, for
//!   clearing; unknown patches are in neither.
//!
//! A patch's point is the middle of where the cost grid places it, by the same rules
//! ([`crate::costmap::placement`], which the grid uses too): an obstacle with measured
//! disparity at the median disparity of its
//! nearer half, at the centre of its width and of that half; a traversable patch with
//! measured disparity at its centre, its disparity interpolated between its two halves'
//! medians (or one half's); a patch without: a traversable one at its centre on the
//! plane, an obstacle where its column meets the ground (the bottom edge of the lowest
//! obstacle patch of its run). Each point's `intensity` is the patch's cost (0-100,
//! [`cost_of`] its decision value). The camera model: `u = cx + f x / z`, `v = cy + f y /
//! z`, disparity `d = f B / z`.
//!
//! The messages are `sensor_msgs/PointCloud2`, unorganised (height 1), fields `x`, `y`,
//! `z`, `intensity` float32 at offsets 0, 4, 8, 12, little-endian, dense.

use crate::costmap::cost_of;
use crate::costmap::placement::{foot_rows, measured_corners, measured_halves, middle};
use crate::ros2::msg::{Header, PointCloud2, PointField};
use crate::{Camera, FrameResult, GROUND, OBSTACLE};

/// One patch's point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchPoint {
    /// The patch's index, row-major in the patch grid.
    pub patch: usize,
    /// Its label code ([`GROUND`] or [`OBSTACLE`]).
    pub code: u8,
    /// Optical-frame `[x, y, z]`, metres.
    pub point: [f64; 3],
    /// Pixel `(u, v)` and disparity the point was made of.
    pub pixel: (f64, f64, f64),
    /// The patch's cost, 0-100.
    pub cost: i8,
}

/// Bytes a point: four float32.
pub const POINT_STEP: u32 = 16;

/// The points of every classified patch of `result` (module doc), seen by `camera`,
/// with `disparity` (`width * height`, NaN or `<= 0` invalid) when the frame's is known;
/// without it, every patch is placed by the flat-ground rule. Empty for a frame without
/// a ground plane or without decision values (degenerate).
pub fn patch_points(
    result: &FrameResult,
    camera: &Camera,
    disparity: Option<&[f32]>,
) -> Vec<PatchPoint> {
    let Some(plane) = result.frame_plane.as_ref().or(result.ground_plane.as_ref()) else {
        return Vec::new();
    };
    let (width, height) = (result.width as usize, result.height as usize);
    let (size, patches_x, patches_y) = (
        result.patch_size as usize,
        result.patches_x as usize,
        result.patches_y as usize,
    );
    let patches = patches_x * patches_y;
    if size == 0
        || result.mask.len() != width * height
        || result.decision_values.len() != patches
        || patches_x * size < width
        || patches_y * size < height
    {
        return Vec::new();
    }
    let disparity = disparity.filter(|d| d.len() == width * height);
    let rect = |px: usize, py: usize| {
        let (x0, y0) = (px * size, py * size);
        (x0, y0, size.min(width - x0), size.min(height - y0))
    };
    let code_of = |px: usize, py: usize| {
        let (x0, y0, _, _) = rect(px, py);
        result.mask[y0 * width + x0]
    };
    let on_plane = |u: f64, v: f64| plane.a * u + plane.b * v + plane.c;
    let (cx, cy) = camera.principal_point(width, height);
    let (f, baseline) = (camera.focal_px, camera.baseline_m);
    let codes: Vec<u8> = (0..patches)
        .map(|i| code_of(i % patches_x, i / patches_x))
        .collect();
    let mut foot = Vec::new();
    foot_rows(&codes, (patches_x, patches_y), rect, &mut foot);
    let mut values = Vec::new();
    let mut points = Vec::new();
    for py in 0..patches_y {
        for px in 0..patches_x {
            let code = code_of(px, py);
            if code != GROUND && code != OBSTACLE {
                continue;
            }
            let index = py * patches_x + px;
            let (x0, y0, w, h) = rect(px, py);
            let (u_left, u_right) = (x0 as f64 - 0.5, (x0 + w) as f64 - 0.5);
            let u = (u_left + u_right) / 2.0;
            let (v_top, v_bottom) = (y0 as f64 - 0.5, (y0 + h) as f64 - 0.5);
            let halves =
                disparity.and_then(|d| measured_halves(d, width, (x0, y0, w, h), &mut values));
            let (v, d) = match halves {
                Some(halves) => {
                    let Some(corners) =
                        measured_corners(code, halves, (u_left, u_right), (v_top, v_bottom))
                    else {
                        continue;
                    };
                    let (_, v, d) = middle(&corners);
                    (v, d)
                }
                None if code == OBSTACLE => (foot[index], on_plane(u, foot[index])),
                None => {
                    let centre = (v_top + v_bottom) / 2.0;
                    match on_plane(u, centre) {
                        d if d > 0.0 => (centre, d),
                        // The patch straddles the horizon: its bottom edge.
                        _ => (v_bottom, on_plane(u, v_bottom)),
                    }
                }
            };
            if !(d > 0.0 && d.is_finite()) {
                continue;
            }
            let z = f * baseline / d;
            points.push(PatchPoint {
                patch: index,
                code,
                point: [(u - cx) * z / f, (v - cy) * z / f, z],
                pixel: (u, v, d),
                cost: cost_of(result.decision_values[index]),
            });
        }
    }
    points
}

/// An unorganised cloud of `points` (`[x, y, z, intensity]`) with `header`.
pub fn point_cloud(points: &[[f32; 4]], header: &Header) -> PointCloud2 {
    let fields = ["x", "y", "z", "intensity"]
        .into_iter()
        .zip(0u32..)
        .map(|(name, i)| PointField {
            name: name.to_owned(),
            offset: 4 * i,
            datatype: PointField::FLOAT32,
            count: 1,
        })
        .collect();
    let data: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    PointCloud2 {
        header: header.clone(),
        height: 1,
        width: points.len() as u32,
        fields,
        is_bigendian: false,
        point_step: POINT_STEP,
        row_step: POINT_STEP * points.len() as u32,
        data,
        is_dense: points.iter().flatten().all(|v| v.is_finite()),
    }
}

/// The obstacle cloud and the ground cloud of `points`, with the left image's `header`.
pub fn clouds(points: &[PatchPoint], header: &Header) -> (PointCloud2, PointCloud2) {
    let of = |code: u8| -> Vec<[f32; 4]> {
        points
            .iter()
            .filter(|p| p.code == code)
            .map(|p| {
                let [x, y, z] = p.point;
                [x as f32, y as f32, z as f32, f32::from(p.cost)]
            })
            .collect()
    };
    (
        point_cloud(&of(OBSTACLE), header),
        point_cloud(&of(GROUND), header),
    )
}

/// The `[x, y, z, intensity]` points of a cloud laid out as [`point_cloud`] writes it,
/// or `None` for another layout.
pub fn read_points(cloud: &PointCloud2) -> Option<Vec<[f32; 4]>> {
    let expected = point_cloud(&[], &cloud.header).fields;
    let count = cloud.width as usize * cloud.height as usize;
    if cloud.fields != expected
        || cloud.is_bigendian
        || cloud.point_step != POINT_STEP
        || cloud.data.len() != count * POINT_STEP as usize
    {
        return None;
    }
    Some(
        cloud
            .data
            .chunks_exact(POINT_STEP as usize)
            .map(|p| {
                std::array::from_fn(|i| {
                    f32::from_le_bytes(p[4 * i..4 * i + 4].try_into().expect("4 bytes"))
                })
            })
            .collect(),
    )
}
