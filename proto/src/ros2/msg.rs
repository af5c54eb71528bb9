//! The ROS 2 messages farsight reads and writes, field for field as in ROS 2 Jazzy's
//! `.msg` files, and their CDR encoding (`cdr-encoding`, little-endian, behind the 4-byte
//! encapsulation header every ROS 2 middleware puts in front).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its name and its Jazzy type hash (REP 2011, `RIHS01_...`).
pub trait Message: Serialize + DeserializeOwned {
    /// `package/msg/Name`.
    const TYPE_NAME: &'static str;
    /// The type hash rmw_zenoh puts in key expressions and liveliness tokens.
    const TYPE_HASH: &'static str;
}

/// The encapsulation header of little-endian plain CDR (`CDR_LE`, options 0).
const CDR_LE: [u8; 4] = [0, 1, 0, 0];
/// The encapsulation identifier of big-endian plain CDR (`CDR_BE`).
const CDR_BE_ID: [u8; 2] = [0, 0];
/// Padding a writer may leave after the last field (the encapsulation options' low bits
/// count up to 3).
const MAX_TRAILING_PADDING: usize = 3;

/// Why bytes are not a message of the expected type.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Shorter than the 4-byte encapsulation header.
    #[error("a CDR message needs a 4-byte encapsulation header, got {0} bytes")]
    NoHeader(usize),
    /// An encapsulation other than plain CDR (XCDR2, parameter lists).
    #[error("unsupported CDR encapsulation {0:02x} {1:02x} (plain CDR, 00 00 or 00 01, only)")]
    Encapsulation(u8, u8),
    /// The body does not decode as the type.
    #[error("not a {type_name}: {source}")]
    Body {
        /// The expected type.
        type_name: &'static str,
        /// What the decoder found.
        source: cdr_encoding::Error,
    },
    /// Bytes left over after the message (more than alignment padding).
    #[error("{extra} bytes after the end of a {type_name}")]
    Trailing {
        /// The expected type.
        type_name: &'static str,
        /// Bytes left over.
        extra: usize,
    },
}

/// `message` as CDR, with its encapsulation header (little-endian).
pub fn to_cdr<M: Message>(message: &M) -> Vec<u8> {
    let body = cdr_encoding::to_vec::<M, byteorder::LittleEndian>(message)
        .expect("serialising plain structs to a Vec cannot fail");
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    out
}

/// A message of type `M` from CDR bytes with their encapsulation header (either byte
/// order). Sequence lengths are bounded by the bytes given, so a hostile length
/// allocates nothing.
pub fn from_cdr<M: Message>(bytes: &[u8]) -> Result<M, CdrError> {
    let (header, body) = bytes
        .split_first_chunk::<4>()
        .ok_or(CdrError::NoHeader(bytes.len()))?;
    let body_error = |source| CdrError::Body {
        type_name: M::TYPE_NAME,
        source,
    };
    let (message, used) = match [header[0], header[1]] {
        [0, 1] => cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body),
        id if id == CDR_BE_ID => cdr_encoding::from_bytes::<M, byteorder::BigEndian>(body),
        [a, b] => return Err(CdrError::Encapsulation(a, b)),
    }
    .map_err(body_error)?;
    let extra = body.len() - used;
    if extra > MAX_TRAILING_PADDING {
        return Err(CdrError::Trailing {
            type_name: M::TYPE_NAME,
            extra,
        });
    }
    Ok(message)
}

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds, `< 1e9`.
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the Unix epoch (saturating past 2038).
    pub fn from_nanos(ns: u64) -> Self {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the Unix epoch, or `None` for a time that is no valid stamp:
    /// before the epoch (`sec < 0`) or with `nanosec >= 1e9`. Stamps that should never
    /// pair (-5 s and -7 s, both read as 0 by [`Time::as_nanos`]) are told apart here.
    pub fn checked_nanos(&self) -> Option<u64> {
        let sec = u64::try_from(self.sec).ok()?;
        (self.nanosec < 1_000_000_000).then(|| sec * 1_000_000_000 + u64::from(self.nanosec))
    }

    /// Nanoseconds since the Unix epoch; 0 for a time before it.
    pub fn as_nanos(&self) -> u64 {
        u64::try_from(self.sec).map_or(0, |s| {
            s * 1_000_000_000 + u64::from(self.nanosec.min(999_999_999))
        })
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// The coordinate frame.
    pub frame_id: String,
}

/// `sensor_msgs/Image`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and camera frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, `mono8`, `32FC1`, ...).
    pub encoding: String,
    /// 1 when multi-byte values are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/CameraInfo`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and camera frame.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, ...
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major 3x3.
    pub k: [f64; 9],
    /// Rectification rotation, row-major 3x3.
    pub r: [f64; 9],
    /// Projection matrix of the rectified image, row-major 3x4: `fx 0 cx Tx / 0 fy cy Ty /
    /// 0 0 1 0` with `Tx = -fx * baseline` on the right camera of a stereo pair.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and camera frame.
    pub header: Header,
    /// `jpeg` or `png`.
    pub format: String,
    /// The compressed file.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `geometry_msgs/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// z, metres.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation.
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `nav_msgs/MapMetaData`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was made.
    pub map_load_time: Time,
    /// Cell side, metres.
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Pose of cell (0, 0)'s outer corner in the header's frame.
    pub origin: Pose,
}

/// `nav_msgs/OccupancyGrid`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Stamp and the grid's frame.
    pub header: Header,
    /// Geometry.
    pub info: MapMetaData,
    /// Row-major cells: `-1` unknown, `0..=100` occupancy.
    pub data: Vec<i8>,
}

/// `std_msgs/String`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `stereo_msgs/DisparityImage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DisparityImage {
    /// Stamp and camera frame.
    pub header: Header,
    /// The disparity, `32FC1`.
    pub image: Image,
    /// Focal length, pixels.
    pub f: f32,
    /// Baseline, metres.
    pub t: f32,
    /// Where disparities were computed.
    pub valid_window: RegionOfInterest,
    /// Smallest disparity searched.
    pub min_disparity: f32,
    /// Largest disparity searched.
    pub max_disparity: f32,
    /// Disparity resolution.
    pub delta_d: f32,
}

/// `sensor_msgs/PointField`: one field of a point in a [`PointCloud2`].
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PointField {
    /// The field's name (`x`, `y`, `z`, `intensity`, ...).
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// The element type ([`PointField::FLOAT32`], ...).
    pub datatype: u8,
    /// Elements in the field.
    pub count: u32,
}

impl PointField {
    /// `datatype` of a 32-bit float.
    pub const FLOAT32: u8 = 7;
}

/// `sensor_msgs/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PointCloud2 {
    /// Stamp and the points' frame.
    pub header: Header,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points a row.
    pub width: u32,
    /// The layout of a point.
    pub fields: Vec<PointField>,
    /// Whether multi-byte values are big-endian.
    pub is_bigendian: bool,
    /// Bytes a point.
    pub point_step: u32,
    /// Bytes a row.
    pub row_step: u32,
    /// `row_step * height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    /// True when no point is invalid (NaN or infinite).
    pub is_dense: bool,
}

/// `geometry_msgs/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Transform`: the child frame's pose in the parent frame
/// (`p_parent = rotation * p_child + translation`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// The child's origin in the parent frame, metres.
    pub translation: Vector3,
    /// The child's orientation in the parent frame.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`, what `/tf` carries.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

// The hashes are Jazzy's, as `rosbags` computes them (proto/tests/golden/ros2/
// type_hashes.json, checked by proto/tests/ros2_golden.rs).
impl Message for Image {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Image";
    const TYPE_HASH: &'static str =
        "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";
}

impl Message for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    const TYPE_HASH: &'static str =
        "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275";
}

impl Message for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    const TYPE_HASH: &'static str =
        "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a";
}

impl Message for OccupancyGrid {
    const TYPE_NAME: &'static str = "nav_msgs/msg/OccupancyGrid";
    const TYPE_HASH: &'static str =
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7";
}

impl Message for StringMsg {
    const TYPE_NAME: &'static str = "std_msgs/msg/String";
    const TYPE_HASH: &'static str =
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
}

impl Message for DisparityImage {
    const TYPE_NAME: &'static str = "stereo_msgs/msg/DisparityImage";
    const TYPE_HASH: &'static str =
        "RIHS01_1ec1ff6b5bace919e4544a37f2d96ead9f81783701b7b7a4d97a09325ecf2711";
}

impl Message for PointCloud2 {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/PointCloud2";
    const TYPE_HASH: &'static str =
        "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5";
}

impl Message for TFMessage {
    const TYPE_NAME: &'static str = "tf2_msgs/msg/TFMessage";
    const TYPE_HASH: &'static str =
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087";
}
