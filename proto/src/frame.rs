//! The frame a vehicle sends: camera, images, optional parameter overrides.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::params::ParamValue;

/// Rectified pinhole stereo camera geometry.
///
/// Pixel coordinates put pixel centres on whole numbers: `(0, 0)` is the centre of the
/// top-left pixel, so the image centre of a `w x h` image is `((w - 1) / 2, (h - 1) / 2)`
/// (OpenCV's and ROS's `K` convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Camera {
    /// Focal length in pixels.
    #[serde(deserialize_with = "real::number")]
    pub focal_px: f64,
    /// Stereo baseline in metres.
    #[serde(deserialize_with = "real::number")]
    pub baseline_m: f64,
    /// Principal point, column in pixels (default: the image centre, `(width - 1) / 2`).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "real::optional"
    )]
    pub cx_px: Option<f64>,
    /// Principal point, row in pixels (default: the image centre, `(height - 1) / 2`).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "real::optional"
    )]
    pub cy_px: Option<f64>,
}

/// Real-number fields that take whole numbers too: CBOR keeps integers and floats apart
/// (a Python client writes `430` as an integer), and a camera of focal length 430 is not
/// an error. JSON readers already accept both.
mod real {
    use serde::{Deserialize, Deserializer};

    /// A number of either kind, as it arrives.
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Number {
        Float(f64),
        Unsigned(u64),
        Signed(i64),
    }

    impl From<Number> for f64 {
        fn from(n: Number) -> f64 {
            match n {
                Number::Float(x) => x,
                Number::Unsigned(u) => u as f64,
                Number::Signed(i) => i as f64,
            }
        }
    }

    /// A real number, written as a float or an integer.
    pub fn number<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Number::deserialize(d).map(f64::from)
    }

    /// An optional real number, written as a float or an integer.
    pub fn optional<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<Number>::deserialize(d).map(|n| n.map(f64::from))
    }
}

impl Camera {
    /// A camera with the principal point at the image centre.
    pub const fn new(focal_px: f64, baseline_m: f64) -> Self {
        Camera {
            focal_px,
            baseline_m,
            cx_px: None,
            cy_px: None,
        }
    }

    /// The same camera with its principal point at `(cx_px, cy_px)`.
    pub const fn with_principal_point(self, cx_px: f64, cy_px: f64) -> Self {
        Camera {
            cx_px: Some(cx_px),
            cy_px: Some(cy_px),
            ..self
        }
    }

    /// Disparity (px) of a point at `range_m` metres: `focal_px * baseline_m / range_m`.
    pub fn disparity_at(&self, range_m: f64) -> f64 {
        self.focal_px * self.baseline_m / range_m
    }

    /// The principal point `(cx, cy)` for an image of `width x height` pixels: the given
    /// one, or the image centre where it is not given.
    pub fn principal_point(&self, width: usize, height: usize) -> (f64, f64) {
        (
            self.cx_px.unwrap_or((width as f64 - 1.0) / 2.0),
            self.cy_px.unwrap_or((height as f64 - 1.0) / 2.0),
        )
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
