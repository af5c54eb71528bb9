//! Synthetic outdoor scenes with a rendered stereo pair, exact disparity and hand labels.
//!
//! OWNED BY THE SYNTH HELPER: interface fixed, body to be written.

use farsight_proto::Camera;

use super::{Dataset, DatasetError, LabeledFrame};

/// The four scenarios mirroring the paper's data sets DS1..DS4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// Scene A, sunny.
    Ds1,
    /// Scene A, overcast.
    Ds2,
    /// Scene B, sunny.
    Ds3,
    /// Scene B, overcast.
    Ds4,
}

/// What each generated frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SynthFrameKind {
    /// A rendered stereo pair.
    Stereo,
    /// The left image and a noisy disparity map, as in the LAGR logs.
    Disparity,
}

/// Generator options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthOptions {
    /// Frames along the driven path (default 100).
    pub frames: usize,
    /// Seed; a given seed gives the same frames.
    pub seed: u64,
    /// Stereo pairs or image + disparity.
    pub kind: SynthFrameKind,
    /// Image width (default 640).
    pub width: usize,
    /// Image height (default 480).
    pub height: usize,
}

/// A generated dataset.
#[derive(Debug)]
pub struct SynthDataset {}

impl SynthDataset {
    /// The dataset of `scenario` with `options`.
    pub fn new(scenario: Scenario, options: SynthOptions) -> Self {
        let _ = (scenario, options);
        todo!("synth helper")
    }
}

impl Dataset for SynthDataset {
    fn name(&self) -> &str {
        todo!("synth helper")
    }
    fn len(&self) -> usize {
        todo!("synth helper")
    }
    fn camera(&self) -> Camera {
        todo!("synth helper")
    }
    fn frame(&mut self, index: usize) -> Result<LabeledFrame, DatasetError> {
        let _ = index;
        todo!("synth helper")
    }
}
