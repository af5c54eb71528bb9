//! The `dir` dataset format of DESIGN.md: PNG files per frame and a `dataset.toml`.
//!
//! ```text
//! DATASET/
//!   dataset.toml          name; [camera] focal_px, baseline_m (and optionally the principal
//!                         point cx_px, cy_px; default the image centre); optional [pipeline]
//!   NNNNNN.left.png       reference colour image (required)
//!   NNNNNN.right.png      right image (a stereo frame) ...
//!   NNNNNN.disp.png       ... or its disparity (16-bit, value = d x 256, 0 = invalid)
//!   NNNNNN.labels.png     8-bit hand labels: 0 ground, 1 obstacle, 2 unknown (optional)
//! ```
//!
//! ```toml
//! name = "synth-ds1"
//!
//! [camera]
//! focal_px = 500.0
//! baseline_m = 0.12
//! cx_px = 319.5         # optional, with cy_px: the principal point
//! cy_px = 239.5
//!
//! [pipeline]            # optional; any parameter name of `Params`
//! eps_px = 1.5
//! ```
//!
//! Reading: frames are the `*.left.png` files in the order of their numbers (any number of
//! digits). A frame with a right image is a stereo frame; one with only a disparity is an
//! image + disparity frame. When both exist the frame is a stereo pair and the disparity
//! is its ground truth, returned by [`Dataset::reference_disparity`] for scoring. The
//! `[pipeline]` table becomes every frame's parameter overrides. Image files are sent as
//! they are (PNG), only their sizes are checked.
//!
//! Writing: [`DirWriter`] stores a [`LabeledFrame`] in that layout, re-encoding raw
//! buffers as PNG; [`write_dataset`] copies a whole [`Dataset`].

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use farsight_proto::pixels::{self, DEFAULT_MAX_PIXELS};
use farsight_proto::{Camera, Frame, FrameImages, ImageData, ParamValue};
use serde::{Deserialize, Serialize};

use super::{Dataset, DatasetError, LabeledFrame, vehicle_id};

/// The manifest file's name.
pub const MANIFEST: &str = "dataset.toml";

/// The content of `dataset.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirManifest {
    /// Dataset name, as shown in reports.
    pub name: String,
    /// The camera of every frame.
    pub camera: Camera,
    /// Parameter overrides applied to every frame (parameter name to value).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub pipeline: BTreeMap<String, ParamValue>,
}

#[derive(Debug, Clone)]
struct DirFrameFiles {
    stem: String,
    left: PathBuf,
    right: Option<PathBuf>,
    disparity: Option<PathBuf>,
    labels: Option<PathBuf>,
}

/// A dataset in the `dir` format.
#[derive(Debug, Clone)]
pub struct DirDataset {
    manifest: DirManifest,
    vehicle: String,
    frames: Vec<DirFrameFiles>,
}

fn read_file(path: &Path) -> Result<Vec<u8>, DatasetError> {
    std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })
}

fn format_error(path: &Path, message: impl ToString) -> DatasetError {
    DatasetError::Format {
        path: path.to_owned(),
        message: message.to_string(),
    }
}

/// Width and height of a PNG file, from its header.
fn png_size(path: &Path, bytes: &[u8]) -> Result<(usize, usize), DatasetError> {
    let reader = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| format_error(path, pixels::decoder_message(&e)))?;
    Ok((w as usize, h as usize))
}

impl DirDataset {
    /// Opens a `dir` dataset: reads `dataset.toml` and lists the frames.
    pub fn open(dir: &Path) -> Result<DirDataset, DatasetError> {
        let manifest_path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&manifest_path).map_err(|source| DatasetError::Io {
            path: manifest_path.clone(),
            source,
        })?;
        let manifest: DirManifest =
            toml::from_str(&text).map_err(|e| format_error(&manifest_path, e.message()))?;
        let mut params = farsight_proto::Params::default();
        params
            .apply_overrides(&manifest.pipeline)
            .map_err(|e| format_error(&manifest_path, e))?;
        let camera = manifest.camera;
        let positive = |x: f64| x > 0.0 && x.is_finite();
        if !(positive(camera.focal_px) && positive(camera.baseline_m)) {
            return Err(format_error(
                &manifest_path,
                "camera focal_px and baseline_m must be > 0 and finite",
            ));
        }
        if !camera
            .cx_px
            .into_iter()
            .chain(camera.cy_px)
            .all(f64::is_finite)
        {
            return Err(format_error(
                &manifest_path,
                "camera cx_px and cy_px must be finite",
            ));
        }
        let io = |source| DatasetError::Io {
            path: dir.to_owned(),
            source,
        };
        let mut numbered = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let name = entry
                .map_err(io)?
                .file_name()
                .to_string_lossy()
                .into_owned();
            if let Some(stem) = name.strip_suffix(".left.png")
                && !stem.is_empty()
                && stem.bytes().all(|b| b.is_ascii_digit())
            {
                numbered.push((stem.parse::<u128>().unwrap_or(u128::MAX), stem.to_owned()));
            }
        }
        numbered.sort();
        let existing = |stem: &str, part: &str| {
            let p = dir.join(format!("{stem}.{part}.png"));
            p.is_file().then_some(p)
        };
        let frames = numbered
            .into_iter()
            .map(|(_, stem)| DirFrameFiles {
                left: dir.join(format!("{stem}.left.png")),
                right: existing(&stem, "right"),
                disparity: existing(&stem, "disp"),
                labels: existing(&stem, "labels"),
                stem,
            })
            .collect();
        Ok(DirDataset {
            vehicle: vehicle_id(&manifest.name),
            manifest,
            frames,
        })
    }

    /// True when `dir` holds a `dataset.toml`.
    pub fn detect(dir: &Path) -> bool {
        dir.join(MANIFEST).is_file()
    }

    /// The dataset's manifest.
    pub fn manifest(&self) -> &DirManifest {
        &self.manifest
    }

    fn files(&self, index: usize) -> Result<&DirFrameFiles, DatasetError> {
        self.frames.get(index).ok_or(DatasetError::OutOfRange {
            index,
            len: self.frames.len(),
        })
    }
}

/// Reads a 16-bit disparity PNG, checking its size.
fn read_disparity(path: &Path, size: (usize, usize)) -> Result<Vec<f32>, DatasetError> {
    let bytes = read_file(path)?;
    let map = pixels::decode_disparity(&ImageData::Png { data: bytes }, DEFAULT_MAX_PIXELS)
        .map_err(|e| format_error(path, e))?;
    if (map.width, map.height) != size {
        return Err(size_mismatch(path, (map.width, map.height), size));
    }
    Ok(map.data)
}

fn size_mismatch(path: &Path, got: (usize, usize), want: (usize, usize)) -> DatasetError {
    format_error(
        path,
        format!(
            "is {}x{}, the left image is {}x{}",
            got.0, got.1, want.0, want.1
        ),
    )
}

impl Dataset for DirDataset {
    fn name(&self) -> &str {
        &self.manifest.name
    }

    fn len(&self) -> usize {
        self.frames.len()
    }

    fn camera(&self) -> Camera {
        self.manifest.camera
    }

    fn frame(&mut self, index: usize) -> Result<LabeledFrame, DatasetError> {
        let files = self.files(index)?.clone();
        let left = read_file(&files.left)?;
        let size = png_size(&files.left, &left)?;
        let check = |path: &Path, bytes: &[u8]| -> Result<(), DatasetError> {
            let got = png_size(path, bytes)?;
            if got != size {
                return Err(size_mismatch(path, got, size));
            }
            Ok(())
        };
        let images = match (&files.right, &files.disparity) {
            (Some(right_path), _) => {
                let right = read_file(right_path)?;
                check(right_path, &right)?;
                FrameImages::Stereo {
                    left: ImageData::Png { data: left },
                    right: ImageData::Png { data: right },
                }
            }
            (None, Some(disp_path)) => {
                let disparity = read_file(disp_path)?;
                check(disp_path, &disparity)?;
                FrameImages::Disparity {
                    image: ImageData::Png { data: left },
                    disparity: ImageData::Png { data: disparity },
                }
            }
            (None, None) => {
                return Err(format_error(
                    &files.left,
                    format!(
                        "frame {} has neither {0}.right.png nor {0}.disp.png",
                        files.stem
                    ),
                ));
            }
        };
        let labels = match &files.labels {
            Some(path) => {
                let decoded = pixels::decode_labels(&read_file(path)?, DEFAULT_MAX_PIXELS)
                    .map_err(|e| format_error(path, e))?;
                if (decoded.width, decoded.height) != size {
                    return Err(size_mismatch(path, (decoded.width, decoded.height), size));
                }
                Some(decoded.data)
            }
            None => None,
        };
        Ok(LabeledFrame {
            name: files.stem.clone(),
            frame: Frame {
                vehicle: self.vehicle.clone(),
                seq: index as u64,
                timestamp_ns: 0,
                camera: self.manifest.camera,
                images,
                overrides: self.manifest.pipeline.clone(),
            },
            labels,
        })
    }

    fn reference_disparity(&mut self, index: usize) -> Result<Option<Vec<f32>>, DatasetError> {
        let files = self.files(index)?.clone();
        match (&files.right, &files.disparity) {
            (Some(_), Some(disp)) => {
                let size = png_size(&files.left, &read_file(&files.left)?)?;
                Ok(Some(read_disparity(disp, size)?))
            }
            _ => Ok(None),
        }
    }
}

/// Writes frames into a `dir` dataset.
#[derive(Debug)]
pub struct DirWriter {
    dir: PathBuf,
}

impl DirWriter {
    /// Creates `dir` (and its parents) if needed and writes `dataset.toml`.
    pub fn create(dir: &Path, manifest: &DirManifest) -> Result<DirWriter, DatasetError> {
        std::fs::create_dir_all(dir).map_err(|source| DatasetError::Io {
            path: dir.to_owned(),
            source,
        })?;
        let path = dir.join(MANIFEST);
        let text = toml::to_string(manifest).map_err(|e| format_error(&path, e))?;
        write_file(&path, text.as_bytes())?;
        Ok(DirWriter {
            dir: dir.to_owned(),
        })
    }

    /// Writes frame `index` as `NNNNNN.*.png`. For a stereo frame, `reference_disparity`
    /// (when given) is written as its `disp.png`; an image + disparity frame writes its own
    /// disparity and ignores it.
    pub fn write_frame(
        &mut self,
        index: usize,
        frame: &LabeledFrame,
        reference_disparity: Option<&[f32]>,
    ) -> Result<(), DatasetError> {
        let path = |part: &str| self.dir.join(format!("{index:06}.{part}.png"));
        let (left, second) = match &frame.frame.images {
            FrameImages::Stereo { left, right } => (left, right),
            FrameImages::Disparity { image, disparity } => (image, disparity),
        };
        let left_path = path("left");
        let (width, height) = write_colour(&left_path, left)?;
        match &frame.frame.images {
            FrameImages::Stereo { .. } => {
                write_colour(&path("right"), second)?;
                if let Some(d) = reference_disparity {
                    let disp_path = path("disp");
                    if d.len() != width * height {
                        return Err(format_error(
                            &disp_path,
                            format!(
                                "reference disparity has {} values, not {width}x{height}",
                                d.len()
                            ),
                        ));
                    }
                    write_file(&disp_path, &pixels::encode_disparity_png(width, height, d))?;
                }
            }
            FrameImages::Disparity { .. } => {
                let disp_path = path("disp");
                let map = pixels::decode_disparity(second, DEFAULT_MAX_PIXELS)
                    .map_err(|e| format_error(&disp_path, e))?;
                write_file(
                    &disp_path,
                    &pixels::encode_disparity_png(map.width, map.height, &map.data),
                )?;
            }
        }
        if let Some(labels) = &frame.labels {
            let labels_path = path("labels");
            if labels.len() != width * height {
                return Err(format_error(
                    &labels_path,
                    format!("{} labels for a {width}x{height} image", labels.len()),
                ));
            }
            write_file(
                &labels_path,
                &pixels::encode_mask_png(width, height, labels),
            )?;
        }
        Ok(())
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    std::fs::write(path, bytes).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Writes a colour image as PNG (PNG bytes as they are, anything else re-encoded);
/// returns its size.
fn write_colour(path: &Path, image: &ImageData) -> Result<(usize, usize), DatasetError> {
    if let ImageData::Png { data } = image {
        let size = png_size(path, data)?;
        write_file(path, data)?;
        return Ok(size);
    }
    let rgb = pixels::decode_rgb(image, DEFAULT_MAX_PIXELS).map_err(|e| format_error(path, e))?;
    let size = (rgb.width, rgb.height);
    write_file(
        path,
        &pixels::encode_rgb_png(rgb.width, rgb.height, rgb.data),
    )?;
    Ok(size)
}

/// Copies the first `frames` frames of `dataset` (all when `None`) into a new `dir`
/// dataset at `dir`, with its reference disparities; calls `progress` after each frame.
/// The first frame's parameter overrides become the manifest's `[pipeline]` table.
/// Returns the number of frames written.
pub fn write_dataset(
    dataset: &mut dyn Dataset,
    dir: &Path,
    frames: Option<usize>,
    progress: &mut dyn FnMut(usize),
) -> Result<usize, DatasetError> {
    let count = frames.map_or(dataset.len(), |n| n.min(dataset.len()));
    let mut first = if count > 0 {
        Some(dataset.frame(0)?)
    } else {
        None
    };
    let manifest = DirManifest {
        name: dataset.name().to_owned(),
        camera: dataset.camera(),
        pipeline: first
            .as_ref()
            .map(|f| f.frame.overrides.clone())
            .unwrap_or_default(),
    };
    let mut writer = DirWriter::create(dir, &manifest)?;
    for index in 0..count {
        let frame = match first.take() {
            Some(frame) => frame,
            None => dataset.frame(index)?,
        };
        let reference = dataset.reference_disparity(index)?;
        writer.write_frame(index, &frame, reference.as_deref())?;
        progress(index + 1);
    }
    Ok(count)
}
