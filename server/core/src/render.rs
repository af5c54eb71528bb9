//! What a person sees of a frame's result: the mask tinted over the frame's left image
//! as a JPEG ([`overlay`]), the cost grid as a small PNG map ([`costmap_png`]), and the
//! small figures ([`Figures`]). The live viewer (`service::viewer`) and the MCAP
//! recordings (`farsight-record`) both draw with these, so they show the same thing.
//!
//! Nothing here runs in the pipeline: callers render off the workers' critical path
//! (the viewer's render thread, the recorder's writer thread).

use farsight_proto::overlay::{Unknown, tint_mask};
use farsight_proto::pixels::{self, PixelError};
use farsight_proto::{
    Costmap, Degenerate, Frame, FrameImages, FrameResult, ImageData, LabelCounts, Status, Timings,
};
use serde::Serialize;

/// Default JPEG quality of overlays.
pub const DEFAULT_JPEG_QUALITY: u8 = 75;

/// The left (reference) image of a frame.
pub fn left_image(frame: &Frame) -> &ImageData {
    match &frame.images {
        FrameImages::Stereo { left, .. } => left,
        FrameImages::Disparity { image, .. } => image,
    }
}

/// A frame's left image with its mask drawn over it.
#[derive(Debug, Clone, PartialEq)]
pub struct Overlay {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The decoded left image, RGB.
    pub image_rgb: Vec<u8>,
    /// The overlay as a JPEG: ground green, obstacle red, unknown as in the image.
    pub jpeg: Vec<u8>,
}

/// Decodes the left image of `frame` (at most `max_pixels`) and draws `mask` over it
/// (label codes, one per pixel; a mask of another size leaves the image as it is).
pub fn overlay(
    frame: &Frame,
    mask: &[u8],
    jpeg_quality: u8,
    max_pixels: u64,
) -> Result<Overlay, PixelError> {
    image_overlay(left_image(frame), mask, jpeg_quality, max_pixels)
}

/// [`overlay`] of one image (at most `max_pixels`).
pub fn image_overlay(
    image: &ImageData,
    mask: &[u8],
    jpeg_quality: u8,
    max_pixels: u64,
) -> Result<Overlay, PixelError> {
    let rgb = pixels::decode_rgb(image, max_pixels)?;
    let mut tinted = Vec::new();
    let mask = if mask.len() == rgb.width * rgb.height {
        mask
    } else {
        &[]
    };
    tint_mask(&rgb.data, mask, Unknown::Clear, &mut tinted);
    let jpeg = pixels::encode_rgb_jpeg(rgb.width, rgb.height, &tinted, jpeg_quality);
    Ok(Overlay {
        width: rgb.width,
        height: rgb.height,
        image_rgb: rgb.data,
        jpeg,
    })
}

/// The cost grid as a PNG map ([`Costmap::picture`]: forward up, the vehicle a red
/// triangle at the bottom centre, one pixel per cell).
pub fn costmap_png(costmap: &Costmap) -> Vec<u8> {
    let (width, height, rgb) = costmap.picture();
    pixels::encode_rgb_png(width, height, rgb)
}

/// The small figures of one result, as the viewer pushes them and recordings keep them
/// (JSON): never the mask, the decision values or the grid's cells.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Figures {
    /// Vehicle id.
    pub vehicle: String,
    /// Sequence number.
    pub seq: u64,
    /// Capture time of the frame, ns since the Unix epoch (0 if unknown).
    pub timestamp_ns: u64,
    /// `ok` or `degenerate`.
    pub status: Status,
    /// Why the frame was degenerate, when it was.
    pub degenerate: Option<Degenerate>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Support vectors of the frame's SVM.
    pub support_vectors: u32,
    /// Feature names, in the order of `feature_weights`.
    pub feature_names: Vec<String>,
    /// The feature weights.
    pub feature_weights: Vec<f32>,
    /// Per-stage timings, ms.
    pub timings_ms: Timings,
    /// Older frames of this vehicle dropped unprocessed just before this one.
    pub skipped_frames: u32,
    /// Label counts through the stages.
    pub label_counts: LabelCounts,
    /// Camera height above the frame-wide ground plane, metres, when there is one.
    pub camera_height_m: Option<f64>,
}

impl Figures {
    /// The figures of `result`, of a frame captured at `timestamp_ns`.
    pub fn of(result: &FrameResult, timestamp_ns: u64) -> Figures {
        Figures {
            vehicle: result.vehicle.clone(),
            seq: result.seq,
            timestamp_ns,
            status: result.status,
            degenerate: result.degenerate.clone(),
            width: result.width,
            height: result.height,
            support_vectors: result.support_vectors,
            feature_names: result.feature_names.clone(),
            feature_weights: result.feature_weights.clone(),
            timings_ms: result.timings_ms,
            skipped_frames: result.skipped_frames,
            label_counts: result.label_counts,
            camera_height_m: result.frame_plane.map(|p| p.camera_height_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use farsight_proto::{Camera, GROUND, OBSTACLE, UNKNOWN};

    use super::*;

    #[test]
    fn the_overlay_tints_ground_green_and_obstacles_red_and_leaves_unknown_clear() {
        let (w, h) = (16, 8);
        let rgb = vec![100u8; w * h * 3];
        let frame = Frame {
            vehicle: "ugv".into(),
            seq: 1,
            timestamp_ns: 0,
            camera: Camera::new(500.0, 0.1),
            images: FrameImages::Disparity {
                image: ImageData::Rgb8 {
                    width: w as u32,
                    height: h as u32,
                    data: rgb,
                },
                disparity: pixels::disparity_f32_le(w, h, &vec![1.0; w * h]),
            },
            overrides: Default::default(),
        };
        // Left half ground, right half obstacle, bottom rows unknown.
        let mask: Vec<u8> = (0..w * h)
            .map(|i| match (i % w < w / 2, i / w >= h - 2) {
                (_, true) => UNKNOWN,
                (true, _) => GROUND,
                (false, _) => OBSTACLE,
            })
            .collect();
        let drawn = overlay(&frame, &mask, 95, 1 << 20).unwrap();
        assert_eq!((drawn.width, drawn.height), (w, h));
        let decoded = pixels::decode_rgb(&ImageData::Jpeg { data: drawn.jpeg }, 1 << 20).unwrap();
        let px = |x: usize, y: usize| &decoded.data[(y * w + x) * 3..(y * w + x) * 3 + 3];
        let near = |a: &[u8], b: [u8; 3]| a.iter().zip(b).all(|(&a, b)| a.abs_diff(b) <= 12);
        assert!(near(px(2, 2), [50, 150, 50]), "{:?}", px(2, 2));
        assert!(near(px(13, 2), [165, 50, 50]), "{:?}", px(13, 2));
        assert!(near(px(2, 7), [100, 100, 100]), "{:?}", px(2, 7));
        // A mask of another size draws nothing over the image.
        let plain = overlay(&frame, &[GROUND], 95, 1 << 20).unwrap();
        let decoded = pixels::decode_rgb(&ImageData::Jpeg { data: plain.jpeg }, 1 << 20).unwrap();
        assert!(decoded.data.iter().all(|&v| v.abs_diff(100) <= 3));
    }
}
