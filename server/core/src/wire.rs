//! A wire [`Frame`] through the pipeline: its overrides applied, its size checked from
//! the image headers before anything is decoded, its images decoded
//! ([`farsight_proto::pixels`]), one cycle run, and the result named for its vehicle.
//!
//! This is the step between the encodings a client sends and the pipeline's decoded
//! buffers; the service's workers and the replay's in-process processor both take it
//! (through [`crate::model_bank::run_remembering`]).

use std::time::Instant;

use farsight_proto::costmap::ground_frame_id;
use farsight_proto::pixels::{self, DisparityMap, Pixels};
use farsight_proto::{Frame, FrameImages, FrameResult, ImageData, Params};

use crate::pipeline::budget::Input as Shape;
use crate::pipeline::recall::{Recalled, StoredModel};
use crate::pipeline::{
    DisparityView, FrameError, FrameLimits, Images, Input, Pipeline, Rgb8, check_camera, check_size,
};

/// `params` with `frame`'s own overrides applied (and validated).
pub fn effective_params(frame: &Frame, params: &Params) -> Result<Params, FrameError> {
    let mut effective = params.clone();
    effective.apply_overrides(&frame.overrides)?;
    Ok(effective)
}

/// Checks `frame` against `limits` from its reference image's header alone (its pixels,
/// then its memory bound with `params`, the overrides applied), before any decoding;
/// returns the bound in bytes.
pub fn check_limits(
    frame: &Frame,
    params: &Params,
    limits: FrameLimits,
) -> Result<u64, FrameError> {
    let (part, image, shape) = reference(frame);
    let (width, height) =
        pixels::dimensions(image).map_err(|source| FrameError::Image { part, source })?;
    check_size(width, height, shape, params, limits)
}

/// One learning cycle on `frame` (`params` with the frame's overrides on top) with the
/// vehicle's past models `bank` ([`Pipeline::run_with_memory`]); the result carries the
/// frame's vehicle and sequence number, its cost grid `<vehicle>/ground`, and the decode
/// time in its timings.
pub fn run(
    pipeline: &mut Pipeline,
    frame: &Frame,
    params: &Params,
    bank: &[Recalled],
    abandoned: &dyn Fn() -> bool,
) -> Result<(FrameResult, Option<StoredModel>), FrameError> {
    let effective = effective_params(frame, params)?;
    run_effective(pipeline, frame, &effective, bank, abandoned)
}

/// [`run`] with `params` that already carry the frame's overrides
/// ([`effective_params`]), for a caller that needs them too.
pub fn run_effective(
    pipeline: &mut Pipeline,
    frame: &Frame,
    params: &Params,
    bank: &[Recalled],
    abandoned: &dyn Fn() -> bool,
) -> Result<(FrameResult, Option<StoredModel>), FrameError> {
    check_camera(&frame.camera)?;
    let limits = pipeline.limits();
    check_limits(frame, params, limits)?;
    let start = Instant::now();
    let decoded = Decoded::of(frame, limits.max_pixels)?;
    let decode_ms = start.elapsed().as_secs_f64() * 1e3;
    let input = Input {
        images: decoded.images(),
        camera: frame.camera,
    };
    let (mut result, model) = pipeline.run_with_memory(&input, params, bank, abandoned)?;
    result.vehicle = frame.vehicle.clone();
    result.seq = frame.seq;
    result.timings_ms.decode = decode_ms;
    result.timings_ms.total += decode_ms;
    if let Some(costmap) = &mut result.costmap {
        costmap.frame_id = ground_frame_id(&frame.vehicle);
    }
    Ok((result, model))
}

/// The reference image of `frame`: its part name, its data and the frame's shape.
fn reference(frame: &Frame) -> (&'static str, &ImageData, Shape) {
    match &frame.images {
        FrameImages::Stereo { left, .. } => ("left", left, Shape::Stereo),
        FrameImages::Disparity { image, .. } => ("image", image, Shape::Disparity),
    }
}

/// A frame's images, decoded and owned.
enum Decoded {
    Stereo {
        left: Pixels,
        right: Pixels,
    },
    Disparity {
        image: Pixels,
        disparity: DisparityMap,
    },
}

impl Decoded {
    /// Decodes every image of `frame` (each at most `max_pixels`), the reference first.
    fn of(frame: &Frame, max_pixels: u64) -> Result<Decoded, FrameError> {
        let rgb = |part, data| {
            pixels::decode_rgb(data, max_pixels)
                .map_err(|source| FrameError::Image { part, source })
        };
        Ok(match &frame.images {
            FrameImages::Stereo { left, right } => Decoded::Stereo {
                left: rgb("left", left)?,
                right: rgb("right", right)?,
            },
            FrameImages::Disparity { image, disparity } => Decoded::Disparity {
                image: rgb("image", image)?,
                disparity: pixels::decode_disparity(disparity, max_pixels).map_err(|source| {
                    FrameError::Image {
                        part: "disparity",
                        source,
                    }
                })?,
            },
        })
    }

    /// The pipeline's view of the decoded images.
    fn images(&self) -> Images<'_> {
        match self {
            Decoded::Stereo { left, right } => Images::Stereo {
                left: Rgb8::from_pixels(left),
                right: Rgb8::from_pixels(right),
            },
            Decoded::Disparity { image, disparity } => Images::Disparity {
                image: Rgb8::from_pixels(image),
                disparity: DisparityView {
                    width: disparity.width,
                    height: disparity.height,
                    data: &disparity.data,
                },
            },
        }
    }
}

/// [`run`] without model memory and without a way to abandon the run: one frame, one
/// result (the `run-frame` command, tests, benchmarks).
pub fn run_frame(
    pipeline: &mut Pipeline,
    frame: &Frame,
    params: &Params,
) -> Result<FrameResult, FrameError> {
    run(pipeline, frame, params, &[], &|| false).map(|(result, _)| result)
}
