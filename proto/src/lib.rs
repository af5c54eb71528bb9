//! # farsight-proto
//!
//! The wire types of farsight, shared by the server and its clients. No I/O, no async.
//!
//! - [`Frame`]: what a vehicle sends — vehicle id, sequence number, [`Camera`], the
//!   [`FrameImages`] (a stereo pair, or an image and its disparity) and per-frame
//!   parameter overrides.
//! - [`FrameResult`]: what comes back — status, the traversability mask, per-patch
//!   decision values, support-vector count, the 38 feature weights, the ground plane,
//!   label counts, per-stage [`Timings`] and the bird's-eye [`Costmap`] in the vehicle's
//!   ground frame ([`costmap`] documents the frame and the grid).
//! - [`Params`]: every parameter of the learning cycle with its documented default.
//! - Label codes [`GROUND`], [`OBSTACLE`], [`UNKNOWN`] and the [`FEATURE_NAMES`].
//! - [`score`]: confusion counts and G-means of a mask against hand labels (eq. 7-8).
//! - [`keys`]: the Zenoh key space (`farsight/<vehicle>/frame`, ..., the servers'
//!   liveliness tokens) and [`validate_vehicle`], the rule every vehicle name keeps (one
//!   plain key chunk).
//! - [`ErrorBody`]: the `{"error": {"code", "message"}}` body of every refused request.
//! - `ros2` (feature `ros2`): ROS 2 Jazzy messages, CDR and rmw_zenoh names.
//! - Feature `schema`: `schemars::JsonSchema` on every wire type, from which the server
//!   generates its OpenAPI document.
//! - [`pixels`]: decoding [`ImageData`] to buffers, and PNG (and JPEG) encodings of
//!   masks, disparity maps and pictures.
//! - [`overlay`]: a label mask tinted over its image (ground green, obstacle red).
//!
//! All types derive serde; the service speaks JSON and CBOR (see `proto/README.md` for
//! the encodings).
//!
//! ```
//! use farsight_proto::{Camera, Frame, FrameImages, ImageData, Params, pixels};
//!
//! let frame = Frame {
//!     vehicle: "ugv1".into(),
//!     seq: 7,
//!     timestamp_ns: 0,
//!     camera: Camera::new(500.0, 0.12),
//!     images: FrameImages::Disparity {
//!         image: ImageData::Gray8 { width: 2, height: 1, data: vec![10, 20] },
//!         disparity: pixels::disparity_f32_le(2, 1, &[8.0, f32::NAN]),
//!     },
//!     overrides: Default::default(),
//! };
//! let mut params = Params::default();
//! params.set("profile", "paper").unwrap();
//! assert_eq!(params.near_disparity(&frame.camera), (500.0 * 0.12 / 7.0) as f32);
//! ```
#![deny(missing_docs)]

mod api_error;
pub mod costmap;
mod frame;
pub mod keys;
mod labels;
pub mod overlay;
mod params;
pub mod pixels;
mod result;
#[cfg(feature = "ros2")]
pub mod ros2;
#[cfg(feature = "schema")]
mod schema;
pub mod score;

pub use api_error::{ErrorBody, ErrorDetail};
pub use costmap::Costmap;
pub use frame::{Camera, Frame, FrameImages, ImageData};
pub use keys::{MAX_VEHICLE_LEN, VehicleNameError, validate_vehicle};
pub use labels::{
    FEATURE_COUNT, FEATURE_NAMES, GABOR_ORIENTATIONS, GABOR_SCALES, GROUND, OBSTACLE, UNKNOWN,
};
pub use params::{
    COSTMAP_MAX_CELLS, Choice, Kernel, Labeling, MAX_TRAINING_PATCHES_LIMIT, MEMORY_MODELS_MAX,
    MIN_LABELLED_PIXELS, Memory, PAPER_NEAR_RANGE_M, ParamError, ParamValue, Params, PatchRule,
    Profile, SGM_P2_MAX, Weighting,
};
pub use result::{
    Degenerate, DegenerateReason, FrameResult, GroundPlane, LabelCounts, MemoryModel, ModelSource,
    Status, Timings,
};
