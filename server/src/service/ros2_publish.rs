//! What the ROS 2 node makes of a result beyond its mask, overlay and stats, for Nav2:
//! the ground plane's transform (`/tf`, [`farsight_proto::ros2::tf`]), the cost grid in
//! that transform's child frame (optionally trinary), and the obstacle and ground
//! clouds ([`farsight_proto::ros2::cloud`]). Pure encoding, run off the runtime by
//! [`super::ros2`].

use farsight_proto::ros2::msg::{Header, TFMessage, to_cdr};
use farsight_proto::ros2::{cloud, convert, tf};
use farsight_proto::{Camera, Frame, FrameImages, FrameResult, pixels};

/// What of a frame its clouds and transform need besides the result: the camera, and
/// the disparity when the frame brought one (a stereo frame's is the worker's, not
/// kept: its patches are placed by the flat-ground rule).
#[derive(Debug, Clone)]
pub(super) struct Geometry {
    /// The frame's camera.
    pub(super) camera: Camera,
    disparity: Option<Vec<f32>>,
}

impl Geometry {
    /// The geometry of `frame`, its disparity decoded (at most `max_pixels`).
    pub(super) fn of(frame: &Frame, max_pixels: u64) -> Self {
        let disparity = match &frame.images {
            FrameImages::Disparity { disparity, .. } => {
                pixels::decode_disparity(disparity, max_pixels)
                    .ok()
                    .map(|map| map.data)
            }
            FrameImages::Stereo { .. } => None,
        };
        Geometry {
            camera: frame.camera,
            disparity,
        }
    }
}

/// A result's messages for Nav2, CDR-encoded.
#[derive(Debug)]
pub(super) struct NavMessages {
    /// The `TFMessage` of the ground frame, when the result has a plane.
    pub(super) tf: Option<Vec<u8>>,
    /// The grid, in the transform's child frame.
    pub(super) costmap: Option<Vec<u8>>,
    /// The obstacle cloud.
    pub(super) obstacles: Vec<u8>,
    /// The ground cloud.
    pub(super) ground: Vec<u8>,
}

/// The messages of `result` of `vehicle` with the left image's `header`.
pub(super) fn nav_messages(
    result: &FrameResult,
    geometry: &Geometry,
    header: &Header,
    vehicle: &str,
    trinary: bool,
) -> NavMessages {
    let child = tf::ground_child_frame(vehicle);
    let tf = tf::ground_transform(result, &geometry.camera, header, &child).map(|transform| {
        to_cdr(&TFMessage {
            transforms: vec![transform],
        })
    });
    let costmap = result.costmap.as_ref().map(|costmap| {
        let mut grid = convert::occupancy_grid(costmap, header);
        grid.header.frame_id = child;
        if trinary {
            convert::trinary(&mut grid);
        }
        to_cdr(&grid)
    });
    let points = cloud::patch_points(result, &geometry.camera, geometry.disparity.as_deref());
    let (obstacles, ground) = cloud::clouds(&points, header);
    NavMessages {
        tf,
        costmap,
        obstacles: to_cdr(&obstacles),
        ground: to_cdr(&ground),
    }
}
