//! The paper's per-frame learning cycle, one module per stage.
//!
//! OWNED BY THE LEAD: `Pipeline::run` wires the stages.

pub mod buffers;
pub mod features;
pub mod saliency;
pub mod svm;

use farsight_proto::pixels::PixelError;
use farsight_proto::{Frame, FrameResult, ParamError, Params};

pub use buffers::{PatchGrid, Rgb8};

/// Why a frame could not be processed at all (a degenerate frame is not an error: it is
/// an `Ok` result with status `degenerate`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// An image part could not be decoded.
    #[error("image part `{part}`: {source}")]
    Image {
        /// `left`, `right`, `image` or `disparity`.
        part: &'static str,
        /// Decoder error (`PixelError::TooLarge` for size limits).
        source: PixelError,
    },
    /// Two image parts differ in size.
    #[error("image part `{part}` is {got_width}x{got_height}, the reference is {width}x{height}")]
    SizeMismatch {
        /// The part that differs.
        part: &'static str,
        /// Reference width.
        width: usize,
        /// Reference height.
        height: usize,
        /// The part's width.
        got_width: usize,
        /// The part's height.
        got_height: usize,
    },
    /// The frame's overrides or the camera are invalid.
    #[error("invalid parameters: {0}")]
    Params(#[from] ParamError),
    /// The camera geometry is unusable (non-positive focal length or baseline).
    #[error("invalid camera: {0}")]
    Camera(String),
}

/// One worker's pipeline: owns the scratch buffers reused across frames.
#[derive(Debug, Default)]
pub struct Pipeline {}

impl Pipeline {
    /// A pipeline with empty scratch buffers.
    pub fn new() -> Self {
        Pipeline::default()
    }

    /// Runs one full learning cycle on `frame` with `params` (the frame's own overrides
    /// applied on top).
    pub fn run(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, FrameError> {
        let _ = (frame, params);
        todo!("lead")
    }
}
