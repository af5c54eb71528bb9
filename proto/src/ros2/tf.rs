//! The transform that places farsight's cost grid: each frame's fitted ground plane as a
//! `geometry_msgs/TransformStamped` from the left camera's optical frame (REP 103: x
//! right, y down, z forward; the left image's `header.frame_id`) to a frame farsight
//! owns, [`ground_child_frame`] (`<vehicle>/farsight_ground`: x forward along the
//! ground, y left, z up, its origin on the plane below the camera; the axes of
//! [`GroundFrame`]). The grid's `OccupancyGrid` is published in that child frame with
//! an identity-orientation origin, so Nav2 (which reads the origin's x and y only) and
//! RViz (which applies the whole pose) place it alike.

use crate::costmap::GroundFrame;
use crate::ros2::msg::{Header, Quaternion, Transform, TransformStamped, Vector3};
use crate::{Camera, FrameResult};

/// The frame farsight's ROS 2 grid is in and the child of its transform:
/// `<vehicle>/farsight_ground`, a name no robot description owns.
pub fn ground_child_frame(vehicle: &str) -> String {
    format!("{vehicle}/farsight_ground")
}

/// The ground frame of `result` (its frame-wide plane, else the near-field one) seen by
/// `camera`, or `None` for a frame without a plane that gives one.
pub fn ground_frame(result: &FrameResult, camera: &Camera) -> Option<GroundFrame> {
    let plane = result
        .frame_plane
        .as_ref()
        .or(result.ground_plane.as_ref())?;
    GroundFrame::new(
        (plane.a, plane.b, plane.c),
        camera,
        result.width as usize,
        result.height as usize,
    )
}

/// The unit quaternion of the rotation whose matrix has `columns` (an orthonormal,
/// right-handed basis), by Shepperd's method (the largest of `w, x, y, z` first, so
/// no division by a small number), with `w >= 0`.
pub fn quaternion_of(columns: [[f64; 3]; 3]) -> Quaternion {
    // m[row][col]
    let m = |r: usize, c: usize| columns[c][r];
    let trace = m(0, 0) + m(1, 1) + m(2, 2);
    let (x, y, z, w) = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        (
            (m(2, 1) - m(1, 2)) / s,
            (m(0, 2) - m(2, 0)) / s,
            (m(1, 0) - m(0, 1)) / s,
            0.25 * s,
        )
    } else if m(0, 0) > m(1, 1) && m(0, 0) > m(2, 2) {
        let s = (1.0 + m(0, 0) - m(1, 1) - m(2, 2)).sqrt() * 2.0;
        (
            0.25 * s,
            (m(0, 1) + m(1, 0)) / s,
            (m(0, 2) + m(2, 0)) / s,
            (m(2, 1) - m(1, 2)) / s,
        )
    } else if m(1, 1) > m(2, 2) {
        let s = (1.0 + m(1, 1) - m(0, 0) - m(2, 2)).sqrt() * 2.0;
        (
            (m(0, 1) + m(1, 0)) / s,
            0.25 * s,
            (m(1, 2) + m(2, 1)) / s,
            (m(0, 2) - m(2, 0)) / s,
        )
    } else {
        let s = (1.0 + m(2, 2) - m(0, 0) - m(1, 1)).sqrt() * 2.0;
        (
            (m(0, 2) + m(2, 0)) / s,
            (m(1, 2) + m(2, 1)) / s,
            0.25 * s,
            (m(1, 0) - m(0, 1)) / s,
        )
    };
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    let sign = if w < 0.0 { -1.0 } else { 1.0 };
    let k = sign / norm;
    Quaternion {
        x: x * k,
        y: y * k,
        z: z * k,
        w: w * k,
    }
}

/// The ground frame's transform for the left image's `header` (its stamp; its
/// `frame_id`, the optical frame, as the parent) to `child`, or `None` when the frame
/// has no ground frame ([`ground_frame`]).
pub fn ground_transform(
    result: &FrameResult,
    camera: &Camera,
    header: &Header,
    child: &str,
) -> Option<TransformStamped> {
    let frame = ground_frame(result, camera)?;
    let (origin, axes) = frame.pose_in_camera();
    Some(TransformStamped {
        header: header.clone(),
        child_frame_id: child.to_owned(),
        transform: Transform {
            translation: Vector3 {
                x: origin[0],
                y: origin[1],
                z: origin[2],
            },
            rotation: quaternion_of(axes),
        },
    })
}

/// `p` (parent-frame coordinates) in the child frame of `transform`:
/// `R^T (p - t)`, as tf2 carries a point from the parent into the child frame.
pub fn to_child(transform: &Transform, p: [f64; 3]) -> [f64; 3] {
    let Quaternion { x, y, z, w } = transform.rotation;
    let t = transform.translation;
    let q = [p[0] - t.x, p[1] - t.y, p[2] - t.z];
    // R^T q = rotation of q by the conjugate quaternion.
    let (x, y, z) = (-x, -y, -z);
    // v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z).
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let uv = cross(u, q);
    let uuv = cross(u, uv);
    [
        q[0] + 2.0 * (w * uv[0] + uuv[0]),
        q[1] + 2.0 * (w * uv[1] + uuv[1]),
        q[2] + 2.0 * (w * uv[2] + uuv[2]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_camera_looks_along_the_ground() {
        // forward = optical z, left = -optical x, up = -optical y.
        let q = quaternion_of([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]);
        let want = [0.5, -0.5, 0.5, 0.5];
        for (got, want) in [q.x, q.y, q.z, q.w].into_iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{q:?}");
        }
        let transform = Transform {
            translation: Vector3 {
                x: 0.0,
                y: 1.65,
                z: 0.0,
            },
            rotation: q,
        };
        // 10 m ahead on the ground, 2 m to the right.
        let p = to_child(&transform, [2.0, 1.65, 10.0]);
        for (got, want) in p.into_iter().zip([10.0, -2.0, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn every_branch_of_shepperd_gives_the_rotation_back() {
        // Rotations by pi about x, y and z (trace -1) and a generic one.
        let cases = [
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
            [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],
        ];
        for columns in cases {
            let q = quaternion_of(columns);
            let transform = Transform {
                translation: Vector3::default(),
                rotation: q,
            };
            // R^T column_k = e_k.
            for (k, column) in columns.into_iter().enumerate() {
                let e = to_child(&transform, column);
                for (i, value) in e.into_iter().enumerate() {
                    let want = if i == k { 1.0 } else { 0.0 };
                    assert!((value - want).abs() < 1e-12, "{columns:?} {q:?}");
                }
            }
        }
    }
}
