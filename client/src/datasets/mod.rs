//! Datasets: sources of frames with optional hand labels, behind one interface.
//!
//! OWNED BY THE DATA HELPER (this file, `mat.rs`, `lagr.rs`, `dir.rs`); `synth/` is the
//! synth helper's. The trait below is the contract between them.

pub mod synth;

use farsight_proto::{Camera, Frame};

/// One frame of a dataset with its hand labels.
#[derive(Debug, Clone)]
pub struct LabeledFrame {
    /// Frame name within the dataset, e.g. `frame001` or `000042`.
    pub name: String,
    /// The frame, ready to send.
    pub frame: Frame,
    /// Hand labels, `width * height` codes (0 ground, 1 obstacle, 2 unknown), when known.
    pub labels: Option<Vec<u8>>,
}

/// Why a dataset or one of its frames could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file's content is not what the format requires.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Frame index past the end.
    #[error("frame {index} out of range (dataset has {len})")]
    OutOfRange {
        /// Index asked for.
        index: usize,
        /// Frames in the dataset.
        len: usize,
    },
}

/// A sequence of frames with optional hand labels.
pub trait Dataset: Send {
    /// Dataset name, as shown in reports (e.g. `DS1A`, `synth:ds1`).
    fn name(&self) -> &str;
    /// Number of frames.
    fn len(&self) -> usize;
    /// True when the dataset has no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The camera of every frame.
    fn camera(&self) -> Camera;
    /// Frame `index` (0-based).
    fn frame(&mut self, index: usize) -> Result<LabeledFrame, DatasetError>;
}
