//! Datasets: sources of frames with optional hand labels, behind one interface.
//!
//! Three kinds of dataset implement [`Dataset`]:
//!
//! - [`lagr::LagrDataset`]: the hand-labeled DARPA LAGR sets (MATLAB v5 files, read by
//!   [`mat`]);
//! - [`dir::DirDataset`]: the directory format of DESIGN.md (PNG files and a
//!   `dataset.toml`), written by [`dir::DirWriter`];
//! - [`synth::SynthDataset`]: generated scenes mirroring the paper's DS1..DS4.
//!
//! `synth/` is the synth helper's; the trait below is the contract between them.

pub mod dir;
pub mod lagr;
pub mod mat;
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
    /// Ground-truth disparity of frame `index` (row-major, `width * height`, NaN where
    /// invalid) when the dataset knows one beyond what the frame itself carries: a dir
    /// dataset's `disp.png` beside a stereo pair, a synthetic scene's exact disparity.
    /// Scoring uses it to split the far field from the near field; without it, the
    /// frame's own disparity (image + disparity frames) is used. Default: `None`.
    fn reference_disparity(&mut self, index: usize) -> Result<Option<Vec<f32>>, DatasetError> {
        let _ = index;
        Ok(None)
    }
}

/// Longest [`vehicle_id`], in bytes: room is left under `farsight_proto::MAX_VEHICLE_LEN`
/// for the replay's `-lane<k>` suffix.
pub const MAX_VEHICLE_ID_LEN: usize = farsight_proto::MAX_VEHICLE_LEN - 16;

/// A vehicle id for a dataset's frames: its name in lower case, every character other
/// than ASCII letters, digits, `-` and `_` replaced by `-`, cut to [`MAX_VEHICLE_ID_LEN`]
/// characters (Zenoh key expressions carry it: it passes `farsight_proto::validate_vehicle`).
pub fn vehicle_id(dataset_name: &str) -> String {
    let id: String = dataset_name
        .chars()
        .take(MAX_VEHICLE_ID_LEN)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    if id.is_empty() { "replay".into() } else { id }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_ids_are_valid_vehicle_names_with_room_for_a_lane() {
        for name in [
            "DS1A",
            "synth:ds1",
            "a/b*c$d",
            "",
            &"long name ".repeat(100),
        ] {
            let id = vehicle_id(name);
            assert!(id.len() <= MAX_VEHICLE_ID_LEN, "{id}");
            farsight_proto::validate_vehicle(&format!("{id}-lane99")).unwrap();
        }
    }
}
