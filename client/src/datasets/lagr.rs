//! The hand-labeled DARPA LAGR sets: one MATLAB v5 file per frame.
//!
//! A LAGR folder (e.g. `labeled_lagr_data_640x480_DS1A`) holds `frame001.mat` ...; each
//! file carries, among other fields,
//!
//! | variable | MATLAB dims | read as |
//! |---|---|---|
//! | `im_rgb` | `W x H x 3` | 8-bit RGB (see [`image_to_u8`] for non-`uint8` classes) |
//! | `im_disparity` | `W x H` | disparity in pixels |
//! | `stereo_disparity_valid` | `W x H` | optional; nonzero = valid |
//! | `manual_human_labeling_mask` | `W x H` | optional; 0 ground, 1 obstacle, else unknown |
//!
//! Arrays are stored transposed (x before y): pixel `(x, y)` of channel `c` is element
//! `x + W * (y + H * c)` of the column-major data. Any numeric class is accepted, in any
//! storage type ([`super::mat`]).
//!
//! A disparity is invalid (NaN in the frame) where `stereo_disparity_valid` is zero when
//! that array is present, else where it is non-finite or `<= 0`. Values `<= 0` flagged
//! valid are made invalid too, since the wire format cannot carry them (a disparity `<= 0`
//! is a point at or beyond infinity).
//!
//! The files do not record the camera. [`LAGR_DEFAULT_CAMERA`] is the LAGR robot's
//! Point Grey Bumblebee at 640x480: baseline 0.12 m (the Bumblebee's), focal length 430 px
//! (about 73 degrees of horizontal field of view). The fixture's ground disparity is
//! `d = 0.12 * (v - 200)`, which for a level camera (`d = baseline / height * (v - v0)`)
//! means a camera height of 1.0 m with that baseline — the LAGR robot's mast height;
//! the ground plane does not constrain the focal length. Override both with the replay
//! tool's `--lagr-focal-px` and `--lagr-baseline-m`.

use std::path::{Path, PathBuf};

use farsight_proto::{Camera, Frame, FrameImages, GROUND, ImageData, OBSTACLE, UNKNOWN, pixels};

use super::mat::{self, MatArray, MatClass, MatValues};
use super::{Dataset, DatasetError, LabeledFrame, vehicle_id};

/// The camera assumed for LAGR files: focal length 430 px, baseline 0.12 m.
pub const LAGR_DEFAULT_CAMERA: Camera = Camera {
    focal_px: 430.0,
    baseline_m: 0.12,
};

const IMAGE: &str = "im_rgb";
const DISPARITY: &str = "im_disparity";
const VALID: &str = "stereo_disparity_valid";
const LABELS: &str = "manual_human_labeling_mask";

/// One LAGR frame decoded into row-major buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct LagrFrame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 3` bytes, `R G B` per pixel.
    pub rgb: Vec<u8>,
    /// `width * height` disparities, NaN where invalid.
    pub disparity: Vec<f32>,
    /// Hand labels (0 ground, 1 obstacle, 2 unknown), when the file has them.
    pub labels: Option<Vec<u8>>,
}

/// Reads one LAGR MAT-file.
pub fn read_lagr_file(path: &Path) -> Result<LagrFrame, DatasetError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_lagr(&bytes).map_err(|message| DatasetError::Format {
        path: path.to_owned(),
        message,
    })
}

/// Decodes the bytes of one LAGR MAT-file; the error says what is wrong.
pub fn parse_lagr(bytes: &[u8]) -> Result<LagrFrame, String> {
    let wanted = |name: &str| [IMAGE, DISPARITY, VALID, LABELS].contains(&name);
    let arrays = mat::read_arrays(bytes, &wanted).map_err(|e| e.to_string())?;
    let find = |name: &str| arrays.iter().find(|a| a.name == name);
    let image = find(IMAGE).ok_or_else(|| format!("no `{IMAGE}` array"))?;
    let disparity = find(DISPARITY).ok_or_else(|| format!("no `{DISPARITY}` array"))?;
    if image.dims.len() != 3 || image.dims[2] != 3 {
        return Err(format!(
            "`{IMAGE}` has dims {:?}, expected W x H x 3",
            image.dims
        ));
    }
    if image.class == MatClass::Char {
        return Err(format!("`{IMAGE}` is a char array"));
    }
    let (width, height) = (image.dims[0], image.dims[1]);
    let plane = |array: &MatArray| -> Result<(), String> {
        if array.class == MatClass::Char {
            return Err(format!("`{}` is a char array", array.name));
        }
        // A trailing singleton dimension is allowed (`W x H x 1`).
        let dims: Vec<usize> = array.dims.iter().copied().chain([1, 1]).take(3).collect();
        if dims != [width, height, 1] || array.dims.len() > 3 {
            return Err(format!(
                "`{}` has dims {:?}, expected {width} x {height} like `{IMAGE}`",
                array.name, array.dims
            ));
        }
        Ok(())
    };
    plane(disparity)?;
    let valid = find(VALID);
    if let Some(v) = valid {
        plane(v)?;
    }
    let labels = find(LABELS);
    if let Some(l) = labels {
        plane(l)?;
    }

    let n = width * height;
    let to_u8 = image_to_u8(image);
    let mut rgb = vec![0u8; n * 3];
    for c in 0..3 {
        for y in 0..height {
            for x in 0..width {
                rgb[(y * width + x) * 3 + c] = to_u8(x + width * (y + height * c));
            }
        }
    }
    let mut disp = vec![f32::NAN; n];
    for y in 0..height {
        for x in 0..width {
            let i = x + width * y;
            let d = disparity.values.get_f64(i) as f32;
            let flagged = valid.is_none_or(|v| v.values.get_f64(i) != 0.0);
            if flagged && d.is_finite() && d > 0.0 {
                disp[y * width + x] = d;
            }
        }
    }
    let labels = labels.map(|l| {
        let mut out = vec![UNKNOWN; n];
        for y in 0..height {
            for x in 0..width {
                out[y * width + x] = label_code(l.values.get_f64(x + width * y));
            }
        }
        out
    });
    Ok(LagrFrame {
        width,
        height,
        rgb,
        disparity: disp,
        labels,
    })
}

/// A hand-label value as a label code: 0 ground, 1 obstacle, anything else unknown.
fn label_code(value: f64) -> u8 {
    if value == GROUND as f64 {
        GROUND
    } else if value == OBSTACLE as f64 {
        OBSTACLE
    } else {
        UNKNOWN
    }
}

/// How an image array's values become bytes, by class, following MATLAB's image
/// conventions: `uint8` as is; `uint16` scaled by 255/65535 (`im2uint8`); other integer
/// classes clamped to 0..=255; `single`/`double` scaled by 255 when every value lies in
/// [0, 1] (MATLAB's range for floating-point images), else rounded and clamped.
pub fn image_to_u8(array: &MatArray) -> Box<dyn Fn(usize) -> u8 + '_> {
    let values = &array.values;
    if let (MatClass::Uint8, MatValues::U8(v)) = (array.class, values) {
        return Box::new(move |i| v[i]);
    }
    let clamp = |x: f64| x.round().clamp(0.0, 255.0) as u8;
    match array.class {
        MatClass::Uint16 => Box::new(move |i| clamp(values.get_f64(i) * 255.0 / 65535.0)),
        c if c.is_float() => {
            let unit = (0..values.len()).all(|i| {
                let x = values.get_f64(i);
                (0.0..=1.0).contains(&x)
            });
            let scale = if unit { 255.0 } else { 1.0 };
            Box::new(move |i| clamp(values.get_f64(i) * scale))
        }
        _ => Box::new(move |i| clamp(values.get_f64(i))),
    }
}

/// A LAGR folder of `frame*.mat` files, read one file per frame.
#[derive(Debug, Clone)]
pub struct LagrDataset {
    name: String,
    vehicle: String,
    camera: Camera,
    files: Vec<PathBuf>,
}

impl LagrDataset {
    /// Opens a LAGR folder; frames are its `*.mat` files in the order of the number in
    /// their names (`frame2.mat` before `frame10.mat`). The dataset's name is the part of
    /// the folder name after its last `_` (`DS1A` for `labeled_lagr_data_640x480_DS1A`).
    pub fn open(dir: &Path, camera: Camera) -> Result<LagrDataset, DatasetError> {
        let io = |source| DatasetError::Io {
            path: dir.to_owned(),
            source,
        };
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .map(|entry| entry.map(|e| e.path()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(io)?
            .into_iter()
            .filter(|p| p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("mat")))
            .collect();
        if files.is_empty() {
            return Err(DatasetError::Format {
                path: dir.to_owned(),
                message: "no .mat files: not a LAGR folder".into(),
            });
        }
        files.sort_by_key(|p| {
            let stem = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let digits: String = stem.chars().filter(char::is_ascii_digit).collect();
            (digits.parse::<u64>().unwrap_or(u64::MAX), stem)
        });
        let folder = dir
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| dir.display().to_string());
        let name = folder.rsplit('_').next().unwrap_or(&folder).to_owned();
        Ok(LagrDataset {
            vehicle: vehicle_id(&name),
            name,
            camera,
            files,
        })
    }

    /// True when `dir` looks like a LAGR folder (holds at least one `.mat` file).
    pub fn detect(dir: &Path) -> bool {
        std::fs::read_dir(dir).is_ok_and(|entries| {
            entries.flatten().any(|e| {
                e.path()
                    .extension()
                    .is_some_and(|x| x.eq_ignore_ascii_case("mat"))
            })
        })
    }
}

impl Dataset for LagrDataset {
    fn name(&self) -> &str {
        &self.name
    }

    fn len(&self) -> usize {
        self.files.len()
    }

    fn camera(&self) -> Camera {
        self.camera
    }

    fn frame(&mut self, index: usize) -> Result<LabeledFrame, DatasetError> {
        let path = self.files.get(index).ok_or(DatasetError::OutOfRange {
            index,
            len: self.files.len(),
        })?;
        let lagr = read_lagr_file(path)?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| format!("{index:06}"));
        Ok(LabeledFrame {
            name,
            frame: Frame {
                vehicle: self.vehicle.clone(),
                seq: index as u64,
                timestamp_ns: 0,
                camera: self.camera,
                images: FrameImages::Disparity {
                    image: ImageData::Rgb8 {
                        width: lagr.width as u32,
                        height: lagr.height as u32,
                        data: lagr.rgb,
                    },
                    disparity: pixels::disparity_f32_le(lagr.width, lagr.height, &lagr.disparity),
                },
                overrides: Default::default(),
            },
            labels: lagr.labels,
        })
    }
}
