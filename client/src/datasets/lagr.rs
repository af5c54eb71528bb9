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
pub const LAGR_DEFAULT_CAMERA: Camera = Camera::new(430.0, 0.12);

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
    if width == 0 || height == 0 {
        return Err(format!("`{IMAGE}` has dims {:?}: no pixels", image.dims));
    }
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

    // Column-major (x fastest, then y, then channel) to row-major interleaved RGB.
    let n = width * height;
    let bytes = image_to_u8(image);
    let mut rgb = vec![0u8; n * 3];
    for (c, plane) in bytes.chunks_exact(n).enumerate() {
        for (dst, &v) in rgb[c..].iter_mut().step_by(3).zip(plane) {
            *dst = v;
        }
    }
    // `W x H` arrays stored x-fastest are already row-major.
    let values = disparity.values.to_f64();
    let flags = valid.map(|v| v.values.to_f64());
    let disp = values
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let flagged = flags.as_ref().is_none_or(|f| f[i] != 0.0);
            let d = d as f32;
            if flagged && d.is_finite() && d > 0.0 {
                d
            } else {
                f32::NAN
            }
        })
        .collect();
    let labels = labels.map(|l| l.values.to_f64().into_iter().map(label_code).collect());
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

/// An image array's values as bytes, in its own (column-major) order, following MATLAB's
/// image conventions: `uint8` as is; `uint16` scaled by 255/65535 (`im2uint8`); other
/// integer classes clamped to 0..=255; `single`/`double` scaled by 255 when every value
/// lies in [0, 1] (MATLAB's range for floating-point images), else rounded and clamped.
pub fn image_to_u8(array: &MatArray) -> Vec<u8> {
    if let (MatClass::Uint8, MatValues::U8(v)) = (array.class, &array.values) {
        return v.clone();
    }
    let values = array.values.to_f64();
    let scale = match array.class {
        MatClass::Uint16 => 255.0 / 65535.0,
        c if c.is_float() && values.iter().all(|x| (0.0..=1.0).contains(x)) => 255.0,
        _ => 1.0,
    };
    values
        .iter()
        .map(|&x| (x * scale).round().clamp(0.0, 255.0) as u8)
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `(class code, name, dims, miTYPE, data)` of one array.
    type Spec<'a> = (u32, &'a str, &'a [i32], u32, Vec<u8>);

    /// A little-endian MAT-file of the given arrays.
    fn mat_file(arrays: &[Spec<'_>]) -> Vec<u8> {
        let element = |kind: u32, data: &[u8]| {
            let mut e = kind.to_le_bytes().to_vec();
            e.extend_from_slice(&(data.len() as u32).to_le_bytes());
            e.extend_from_slice(data);
            e.resize(e.len().div_ceil(8) * 8, 0);
            e
        };
        let mut out = vec![b' '; 116];
        out.extend_from_slice(&[0; 8]);
        out.extend_from_slice(&[0, 1]);
        out.extend_from_slice(b"IM");
        for (class, name, dims, kind, data) in arrays {
            let mut m = element(6, &[*class as u8, 0, 0, 0, 0, 0, 0, 0]);
            let dims: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
            m.extend(element(5, &dims));
            m.extend(element(1, name.as_bytes()));
            m.extend(element(*kind, data));
            out.extend(element(14, &m));
        }
        out
    }

    #[test]
    fn other_classes_and_no_validity_array() {
        // A 2x1 image: double in [0, 1] (class 6, miDOUBLE 9), column-major R R G G B B.
        let rgb: Vec<u8> = [1.0f64, 0.0, 0.5, 0.0, 0.0, 1.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        // int16 disparity (class 10, miINT16 3): 5 and -1; labels int8 (class 8, miINT8 1).
        let disparity: Vec<u8> = [5i16, -1].iter().flat_map(|v| v.to_le_bytes()).collect();
        let file = mat_file(&[
            (6, IMAGE, &[2, 1, 3], 9, rgb),
            (10, DISPARITY, &[2, 1], 3, disparity),
            (8, LABELS, &[2, 1], 1, vec![1, 7]),
        ]);
        let frame = parse_lagr(&file).unwrap();
        assert_eq!((frame.width, frame.height), (2, 1));
        assert_eq!(frame.rgb, vec![255, 128, 0, 0, 0, 255]);
        assert_eq!(frame.disparity[0], 5.0);
        assert!(
            frame.disparity[1].is_nan(),
            "<= 0 is invalid without a validity array"
        );
        assert_eq!(frame.labels, Some(vec![OBSTACLE, UNKNOWN]));
    }

    #[test]
    fn integer_images_follow_matlab_conventions() {
        let array = |class, values| MatArray {
            name: IMAGE.into(),
            class,
            logical: false,
            dims: vec![3, 1, 1],
            values,
        };
        let u16s = array(MatClass::Uint16, MatValues::U16(vec![0, 65535, 32896]));
        assert_eq!(image_to_u8(&u16s), vec![0, 255, 128]);
        let doubles = array(MatClass::Double, MatValues::F64(vec![0.0, 254.6, 300.0]));
        assert_eq!(image_to_u8(&doubles), vec![0, 255, 255]);
        let ints = array(MatClass::Int32, MatValues::I32(vec![-5, 17, 999]));
        assert_eq!(image_to_u8(&ints), vec![0, 17, 255]);
    }

    #[test]
    fn an_empty_image_is_an_error_not_a_panic() {
        // Found by the fuzzer (`cargo bench -p farsight-tests --bench fuzz`, target
        // `lagr_mat`): a 0 x 3 x 3 image with a 0 x 3 disparity used to panic on
        // `chunks_exact(0)`.
        for dims in [[0, 3, 3], [2, 0, 3]] {
            let file = mat_file(&[
                (9, IMAGE, &dims[..], 2, Vec::new()),
                (9, DISPARITY, &dims[..2], 2, Vec::new()),
            ]);
            let error = parse_lagr(&file).unwrap_err();
            assert!(error.contains("no pixels"), "{error}");
        }
    }

    #[test]
    fn mismatched_or_missing_arrays_are_errors() {
        let image = (9, IMAGE, &[2, 1, 3][..], 2, vec![0u8; 6]);
        let missing = mat_file(std::slice::from_ref(&image));
        assert!(parse_lagr(&missing).unwrap_err().contains(DISPARITY));
        let wrong = mat_file(&[image, (9, DISPARITY, &[1, 2], 2, vec![1, 1])]);
        assert!(parse_lagr(&wrong).unwrap_err().contains("expected 2 x 1"));
    }
}
