//! ROS 2 (Jazzy) over `rmw_zenoh`, as plain data and pure functions (feature `ros2`):
//!
//! - [`msg`]: the messages farsight reads (`sensor_msgs/Image`, `CameraInfo`,
//!   `stereo_msgs/DisparityImage`) and writes (`nav_msgs/OccupancyGrid`, `Image`,
//!   `CompressedImage`, `std_msgs/String`, `sensor_msgs/PointCloud2`,
//!   `tf2_msgs/TFMessage`), their CDR and their type hashes;
//! - [`names`]: topic names per vehicle, key expressions, liveliness tokens, QoS and
//!   the sample attachment of rmw_zenoh;
//! - [`convert`]: between those messages and [`Frame`](crate::Frame) /
//!   [`FrameResult`](crate::FrameResult);
//! - [`cloud`]: a result's obstacle and ground patches as point clouds for Nav2's
//!   obstacle layer;
//! - [`tf`]: a result's ground plane as the transform that places the grid.
//!
//! The server's ROS 2 front end and the replay's `--ros2` transport do the I/O.

pub mod cloud;
pub mod convert;
pub mod msg;
pub mod names;
pub mod tf;
