//! Between ROS 2 messages and farsight's wire types: camera images and calibration in,
//! the cost grid, the mask and the stats out (and back again, for clients that read
//! farsight's topics).

use crate::pixels::{self, PixelError};
use crate::ros2::msg::{
    CameraInfo, DisparityImage, Header, Image, MapMetaData, OccupancyGrid, Point, Pose, Quaternion,
    RegionOfInterest, StringMsg, Time,
};
use crate::{Camera, Costmap, Frame, FrameImages, FrameResult, ImageData};

/// Why a ROS 2 input cannot become part of a frame.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// An image encoding farsight does not read.
    #[error(
        "image encoding `{0}` is not supported (rgb8, bgr8 and mono8 are; 32FC1 for disparity)"
    )]
    Encoding(String),
    /// `step` or `data` too short for `width x height`.
    #[error("a {width}x{height} `{encoding}` image needs {needed} bytes (step {step}), got {got}")]
    Short {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Its encoding.
        encoding: String,
        /// Bytes per row given.
        step: u32,
        /// Bytes needed.
        needed: u64,
        /// Bytes given.
        got: usize,
    },
    /// More pixels than the server takes.
    #[error("a {width}x{height} image is over the limit of {max_pixels} pixels")]
    TooLarge {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// The limit.
        max_pixels: u64,
    },
    /// A projection matrix without a usable focal length or baseline.
    #[error("camera_info: {0}")]
    Calibration(String),
}

/// Bytes per pixel of an encoding farsight reads.
fn channels(encoding: &str) -> Option<usize> {
    match encoding {
        "rgb8" | "bgr8" => Some(3),
        "mono8" => Some(1),
        _ => None,
    }
}

/// Checks `image` is `width x height` of `bytes_per_pixel`, within `max_pixels`, and
/// returns its rows without the step's padding.
fn rows(image: &Image, bytes_per_pixel: usize, max_pixels: u64) -> Result<Vec<u8>, InputError> {
    let (width, height) = (image.width, image.height);
    if u64::from(width) * u64::from(height) > max_pixels {
        return Err(InputError::TooLarge {
            width,
            height,
            max_pixels,
        });
    }
    let row = width as usize * bytes_per_pixel;
    let step = image.step as usize;
    let needed = if height == 0 {
        0
    } else {
        step as u64 * (u64::from(height) - 1) + row as u64
    };
    if step < row || (image.data.len() as u64) < needed {
        return Err(InputError::Short {
            width,
            height,
            encoding: image.encoding.clone(),
            step: image.step,
            needed,
            got: image.data.len(),
        });
    }
    if step == row {
        return Ok(image.data[..row * height as usize].to_vec());
    }
    let mut out = Vec::with_capacity(row * height as usize);
    for r in 0..height as usize {
        out.extend_from_slice(&image.data[r * step..r * step + row]);
    }
    Ok(out)
}

/// A `rgb8`, `bgr8` or `mono8` image as raw [`ImageData`] (`Rgb8` or `Gray8`).
pub fn image_data(image: &Image, max_pixels: u64) -> Result<ImageData, InputError> {
    let encoding = image.encoding.as_str();
    let channels = channels(encoding).ok_or_else(|| InputError::Encoding(encoding.to_owned()))?;
    let mut data = rows(image, channels, max_pixels)?;
    let (width, height) = (image.width, image.height);
    Ok(match encoding {
        "mono8" => ImageData::Gray8 {
            width,
            height,
            data,
        },
        _ => {
            if encoding == "bgr8" {
                for pixel in data.chunks_exact_mut(3) {
                    pixel.swap(0, 2);
                }
            }
            ImageData::Rgb8 {
                width,
                height,
                data,
            }
        }
    })
}

/// The `32FC1` disparity of a `stereo_msgs/DisparityImage` as `DisparityF32Le`.
pub fn disparity_data(
    disparity: &DisparityImage,
    max_pixels: u64,
) -> Result<ImageData, InputError> {
    let image = &disparity.image;
    if image.encoding != "32FC1" {
        return Err(InputError::Encoding(image.encoding.clone()));
    }
    let mut data = rows(image, 4, max_pixels)?;
    if image.is_bigendian != 0 {
        for value in data.chunks_exact_mut(4) {
            value.reverse();
        }
    }
    Ok(ImageData::DisparityF32Le {
        width: image.width,
        height: image.height,
        data,
    })
}

fn positive(value: f64, what: &str) -> Result<f64, InputError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(InputError::Calibration(format!(
            "{what} is {value}, expected a positive number"
        )))
    }
}

/// The principal point of a rectified camera, from its `P`.
fn principal_point(info: &CameraInfo) -> Result<(f64, f64), InputError> {
    let (cx, cy) = (info.p[2], info.p[6]);
    if cx.is_finite() && cy.is_finite() {
        Ok((cx, cy))
    } else {
        Err(InputError::Calibration(format!(
            "principal point ({cx}, {cy}) is not finite"
        )))
    }
}

/// A stereo camera from the rectified left and right `camera_info`: focal length and
/// principal point from the left `P`, baseline from the right `P` (`Tx = -fx * B`).
pub fn stereo_camera(left: &CameraInfo, right: &CameraInfo) -> Result<Camera, InputError> {
    let focal = positive(left.p[0], "the left P's fx")?;
    let right_fx = positive(right.p[0], "the right P's fx")?;
    let baseline = positive(
        -right.p[3] / right_fx,
        "the baseline -Tx / fx of the right P",
    )?;
    let (cx, cy) = principal_point(left)?;
    Ok(Camera {
        cx_px: Some(cx),
        cy_px: Some(cy),
        ..Camera::new(focal, baseline)
    })
}

/// The camera of a disparity image: the stereo camera of the left and right
/// `camera_info` when both are known (their `P` are f64, the disparity image's `f` and
/// `t` only f32), else the disparity image's `f` and `t` with the principal point of the
/// left `camera_info` when there is one (else the image centre).
pub fn disparity_camera(
    disparity: &DisparityImage,
    left: Option<&CameraInfo>,
    right: Option<&CameraInfo>,
) -> Result<Camera, InputError> {
    if let (Some(left), Some(right)) = (left, right) {
        return stereo_camera(left, right);
    }
    let focal = positive(f64::from(disparity.f), "the disparity image's f")?;
    let baseline = positive(f64::from(disparity.t), "the disparity image's t")?;
    let (cx, cy) = match left {
        Some(info) => principal_point(info).map(|(x, y)| (Some(x), Some(y)))?,
        None => (None, None),
    };
    Ok(Camera {
        cx_px: cx,
        cy_px: cy,
        ..Camera::new(focal, baseline)
    })
}

/// The messages a stereo camera driver and `stereo_image_proc` publish for `frame`, at
/// `stamp`: the left image (`rgb8`), the right image (`rgb8`) or the disparity
/// (`32FC1`), and both cameras' rectified `camera_info` (`P` from the frame's focal
/// length, principal point and baseline).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMessages {
    /// `left/image_rect_color`.
    pub left: Image,
    /// `right/image_rect`, for a stereo frame.
    pub right: Option<Image>,
    /// `disparity`, for an image + disparity frame.
    pub disparity: Option<DisparityImage>,
    /// `left/camera_info`.
    pub left_info: CameraInfo,
    /// `right/camera_info`.
    pub right_info: CameraInfo,
}

fn rgb_image(image: &ImageData, header: &Header, max_pixels: u64) -> Result<Image, PixelError> {
    let rgb = pixels::decode_rgb(image, max_pixels)?;
    Ok(Image {
        header: header.clone(),
        height: rgb.height as u32,
        width: rgb.width as u32,
        encoding: "rgb8".to_owned(),
        is_bigendian: 0,
        step: (rgb.width * 3) as u32,
        data: rgb.data,
    })
}

fn camera_info(camera: &Camera, image: &Image, tx: f64) -> CameraInfo {
    let mut info = image_camera_info(camera, image.width, image.height, &image.header);
    info.p[3] = tx;
    info
}

/// The `camera_info` beside an image of `width x height` pixels that farsight draws on
/// the left camera's pixels (the overlay, the colour mask), with that image's `header`:
/// the frame's pinhole camera (`K` and `P` from its focal length and principal point,
/// `Tx = 0`), rectified (no distortion, `R` the identity). image_transport and RViz's
/// Camera display look for it at `<the image topic's namespace>/camera_info`.
pub fn image_camera_info(camera: &Camera, width: u32, height: u32, header: &Header) -> CameraInfo {
    let f = camera.focal_px;
    let (cx, cy) = camera.principal_point(width as usize, height as usize);
    CameraInfo {
        header: header.clone(),
        height,
        width,
        distortion_model: "plumb_bob".to_owned(),
        d: vec![0.0; 5],
        k: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    }
}

/// The ROS 2 messages of `frame` (images decoded, at most `max_pixels`), stamped
/// `stamp_ns`, in camera frame `frame_id`.
pub fn frame_messages(
    frame: &Frame,
    stamp_ns: u64,
    frame_id: &str,
    max_pixels: u64,
) -> Result<FrameMessages, PixelError> {
    let header = Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: frame_id.to_owned(),
    };
    let (left, right, disparity) = match &frame.images {
        FrameImages::Stereo { left, right } => (
            rgb_image(left, &header, max_pixels)?,
            Some(rgb_image(right, &header, max_pixels)?),
            None,
        ),
        FrameImages::Disparity { image, disparity } => {
            let map = pixels::decode_disparity(disparity, max_pixels)?;
            let camera = &frame.camera;
            let image = rgb_image(image, &header, max_pixels)?;
            let message = DisparityImage {
                header: header.clone(),
                image: Image {
                    header: header.clone(),
                    height: map.height as u32,
                    width: map.width as u32,
                    encoding: "32FC1".to_owned(),
                    is_bigendian: 0,
                    step: (map.width * 4) as u32,
                    data: map.data.iter().flat_map(|d| d.to_le_bytes()).collect(),
                },
                f: camera.focal_px as f32,
                t: camera.baseline_m as f32,
                valid_window: RegionOfInterest {
                    height: map.height as u32,
                    width: map.width as u32,
                    ..RegionOfInterest::default()
                },
                min_disparity: 0.0,
                max_disparity: map
                    .data
                    .iter()
                    .copied()
                    .filter(|d| d.is_finite())
                    .fold(0.0, f32::max),
                delta_d: 1.0 / 256.0,
            };
            (image, None, Some(message))
        }
    };
    let camera = &frame.camera;
    Ok(FrameMessages {
        left_info: camera_info(camera, &left, 0.0),
        right_info: camera_info(camera, &left, -camera.focal_px * camera.baseline_m),
        left,
        right,
        disparity,
    })
}

/// The cost grid as a `nav_msgs/OccupancyGrid` with `header`'s stamp (also its
/// `map_load_time`) and the grid's own ground frame.
pub fn occupancy_grid(costmap: &Costmap, header: &Header) -> OccupancyGrid {
    OccupancyGrid {
        header: Header {
            stamp: header.stamp,
            frame_id: costmap.frame_id.clone(),
        },
        info: MapMetaData {
            map_load_time: header.stamp,
            resolution: costmap.resolution_m as f32,
            width: costmap.width,
            height: costmap.height,
            origin: Pose {
                position: Point {
                    x: costmap.origin_x_m,
                    y: costmap.origin_y_m,
                    z: 0.0,
                },
                orientation: Quaternion::default(),
            },
        },
        data: costmap.data.clone(),
    }
}

/// `grid` as a trinary grid: `-1` unknown, `0` free (a cost below
/// [`COST_OBSTACLE`](crate::costmap::COST_OBSTACLE)), `100` obstacle; what Nav2's static
/// layer reads as meant with its defaults (`lethal_cost_threshold: 100`,
/// `trinary_costmap: true`).
pub fn trinary(grid: &mut OccupancyGrid) {
    use crate::costmap::{COST_MAX, COST_OBSTACLE, COST_UNKNOWN};
    for cell in &mut grid.data {
        *cell = match *cell {
            c if c < 0 => COST_UNKNOWN,
            c if c < COST_OBSTACLE => 0,
            _ => COST_MAX,
        };
    }
}

/// An `OccupancyGrid` back as a [`Costmap`].
pub fn costmap(grid: &OccupancyGrid) -> Costmap {
    Costmap {
        frame_id: grid.header.frame_id.clone(),
        resolution_m: f64::from(grid.info.resolution),
        width: grid.info.width,
        height: grid.info.height,
        origin_x_m: grid.info.origin.position.x,
        origin_y_m: grid.info.origin.position.y,
        data: grid.data.clone(),
    }
}

/// A result's mask as a `mono8` image of label codes (0 ground, 1 obstacle, 2 unknown).
pub fn mask_image(result: &FrameResult, header: &Header) -> Image {
    Image {
        header: header.clone(),
        height: result.height,
        width: result.width,
        encoding: "mono8".to_owned(),
        is_bigendian: 0,
        step: result.width,
        data: result.mask.clone(),
    }
}

/// The colours of the colour mask, by label code: ground green, obstacle red (the
/// overlay's tints, `crate::overlay`), unknown grey.
pub const MASK_COLOURS: [[u8; 3]; 3] = [
    crate::overlay::GROUND_TINT,
    crate::overlay::OBSTACLE_TINT,
    [128, 128, 128],
];

/// A mask of label codes ([`mask_image`]) as an `rgb8` image a person can read in any
/// image panel ([`MASK_COLOURS`]; a code past them drawn black), with its header and
/// size (its rows read `width` codes each, past any padding of `step`).
pub fn mask_colour(codes: &Image) -> Image {
    let (width, step) = (codes.width as usize, codes.step as usize);
    let data = codes
        .data
        .chunks(step.max(1))
        .take(codes.height as usize)
        .flat_map(|row| &row[..width.min(row.len())])
        .flat_map(|&code| {
            MASK_COLOURS
                .get(code as usize)
                .copied()
                .unwrap_or([0, 0, 0])
        })
        .collect();
    Image {
        header: codes.header.clone(),
        height: codes.height,
        width: codes.width,
        encoding: "rgb8".to_owned(),
        is_bigendian: 0,
        step: codes.width * 3,
        data,
    }
}

/// The JSON of the stats topic: the frame's stamp (a `std_msgs/String` has no header)
/// and every field of the result but the per-pixel and per-patch arrays (the mask and
/// decision values, left empty) and the grid (null), which have topics of their own.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Stats {
    /// The left image's stamp.
    pub stamp: Time,
    /// The result's summary.
    #[serde(flatten)]
    pub result: FrameResult,
}

/// A result's stats message, for the frame of the left image's `header`.
pub fn stats(result: &FrameResult, header: &Header) -> StringMsg {
    let summary = Stats {
        stamp: header.stamp,
        result: FrameResult {
            mask: Vec::new(),
            decision_values: Vec::new(),
            costmap: None,
            ..result.clone()
        },
    };
    StringMsg {
        data: serde_json::to_string(&summary).expect("results serialise to JSON"),
    }
}

/// The stats of a stats message.
pub fn read_stats(message: &StringMsg) -> Result<Stats, serde_json::Error> {
    serde_json::from_str(&message.data)
}

/// A result put back together from its stats, mask and (when it had one) grid.
pub fn result(stats: Stats, mask: &Image, grid: Option<&OccupancyGrid>) -> FrameResult {
    let mut result = stats.result;
    result.mask = mask.data.clone();
    result.costmap = grid.map(costmap);
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            encoding: encoding.into(),
            width,
            height,
            step,
            data,
            ..Image::default()
        }
    }

    #[test]
    fn images_lose_their_padding_and_bgr_turns_rgb() {
        let bgr = image("bgr8", 1, 2, 4, vec![1, 2, 3, 0, 4, 5, 6, 0]);
        assert_eq!(
            image_data(&bgr, 100).unwrap(),
            ImageData::Rgb8 {
                width: 1,
                height: 2,
                data: vec![3, 2, 1, 6, 5, 4]
            }
        );
        let mono = image("mono8", 2, 1, 2, vec![7, 8]);
        assert!(matches!(
            image_data(&mono, 100).unwrap(),
            ImageData::Gray8 { .. }
        ));
        let short = image("rgb8", 2, 2, 6, vec![0; 11]);
        assert!(matches!(
            image_data(&short, 100),
            Err(InputError::Short { .. })
        ));
        let narrow_step = image("rgb8", 2, 1, 5, vec![0; 10]);
        assert!(matches!(
            image_data(&narrow_step, 100),
            Err(InputError::Short { .. })
        ));
        assert!(matches!(
            image_data(&image("yuv422", 1, 1, 2, vec![0; 2]), 100),
            Err(InputError::Encoding(e)) if e == "yuv422"
        ));
        assert!(matches!(
            image_data(&image("mono8", 100, 100, 100, vec![]), 9999),
            Err(InputError::TooLarge { .. })
        ));
    }

    #[test]
    fn the_baseline_comes_from_the_right_projection() {
        let left = CameraInfo {
            p: [
                700.0, 0.0, 600.0, 0.0, 0.0, 700.0, 170.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            ..CameraInfo::default()
        };
        let mut right = left.clone();
        right.p[3] = -700.0 * 0.5;
        let camera = stereo_camera(&left, &right).unwrap();
        assert_eq!((camera.focal_px, camera.baseline_m), (700.0, 0.5));
        assert_eq!((camera.cx_px, camera.cy_px), (Some(600.0), Some(170.0)));
        assert!(stereo_camera(&left, &left).is_err(), "Tx = 0: no baseline");
        right.p[0] = f64::NAN;
        assert!(stereo_camera(&left, &right).is_err());
    }
}
