//! The frame a vehicle sends: camera, images, optional parameter overrides.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::params::ParamValue;

/// Rectified stereo camera geometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Camera {
    /// Focal length in pixels.
    pub focal_px: f64,
    /// Stereo baseline in metres.
    pub baseline_m: f64,
}

impl Camera {
    /// Disparity (px) of a point at `range_m` metres: `focal_px * baseline_m / range_m`.
    pub fn disparity_at(&self, range_m: f64) -> f64 {
        self.focal_px * self.baseline_m / range_m
    }
}

/// One image, encoded or raw. Raw buffers are row-major, top row first.
///
/// Tagged by `format`: `{"format": "png", "data": <bytes>}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "format", rename_all = "snake_case")]
pub enum ImageData {
    /// A PNG file: 8-bit RGB/grey/RGBA for colour images, 16-bit grey for disparity
    /// (value = disparity x 256, 0 = invalid).
    Png {
        /// The file's bytes.
        #[serde(with = "serde_bytes")]
        #[cfg_attr(feature = "schema", schemars(schema_with = "crate::schema::bytes"))]
        data: Vec<u8>,
    },
    /// A JPEG file (colour images only).
    Jpeg {
        /// The file's bytes.
        #[serde(with = "serde_bytes")]
        #[cfg_attr(feature = "schema", schemars(schema_with = "crate::schema::bytes"))]
        data: Vec<u8>,
    },
    /// Raw 8-bit RGB, `width * height * 3` bytes, `R G B` per pixel.
    Rgb8 {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// Pixel bytes.
        #[serde(with = "serde_bytes")]
        #[cfg_attr(feature = "schema", schemars(schema_with = "crate::schema::bytes"))]
        data: Vec<u8>,
    },
    /// Raw 8-bit grey, `width * height` bytes.
    Gray8 {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// Pixel bytes.
        #[serde(with = "serde_bytes")]
        #[cfg_attr(feature = "schema", schemars(schema_with = "crate::schema::bytes"))]
        data: Vec<u8>,
    },
    /// Raw disparity, `width * height` little-endian IEEE f32 (`numpy.frombuffer(data, "<f4")`);
    /// NaN, infinities and values `<= 0` are invalid.
    DisparityF32Le {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// `4 * width * height` bytes.
        #[serde(with = "serde_bytes")]
        #[cfg_attr(feature = "schema", schemars(schema_with = "crate::schema::bytes"))]
        data: Vec<u8>,
    },
}

/// The images of a frame.
///
/// Tagged by `kind`: `{"kind": "stereo", "left": ..., "right": ...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FrameImages {
    /// A rectified stereo pair; the left image is the reference.
    Stereo {
        /// Reference (left) colour image.
        left: ImageData,
        /// Right image.
        right: ImageData,
    },
    /// A colour image and its disparity map, as in the LAGR logs.
    Disparity {
        /// Reference colour image.
        image: ImageData,
        /// Disparity of the reference image, same size.
        disparity: ImageData,
    },
}

/// One frame from one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Frame {
    /// Vehicle id; also the `<vehicle>` of the Zenoh key expressions.
    pub vehicle: String,
    /// Sequence number, increasing per vehicle.
    pub seq: u64,
    /// Capture time, nanoseconds since the Unix epoch (0 if unknown).
    #[serde(default)]
    pub timestamp_ns: u64,
    /// Camera geometry.
    pub camera: Camera,
    /// The images.
    pub images: FrameImages,
    /// Parameter overrides for this frame only, by parameter name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, ParamValue>,
}
