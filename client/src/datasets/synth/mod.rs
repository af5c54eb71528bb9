//! Synthetic outdoor scenes with a rendered stereo pair, exact disparity and hand labels.
//!
//! A small ray caster (no external renderer) draws textured, gently rolling terrain — grass,
//! a dirt track along the driven path, gravel patches — with obstacles (round hay bales,
//! bushes, trees, rocks, posts) under sunny light with cast shadows or overcast light, and a
//! sky. Both cameras of a rectified stereo pair are rendered, so the pair is a real one:
//! a left pixel at exact disparity `d` shows the same surface point as the right pixel `d`
//! columns to its left.
//!
//! **Camera.** Pinhole, principal point at the image centre, focal length
//! [`FOCAL_PX_AT_640`] x `width / 640` px (so any size has the same ~65 degree field of
//! view), baseline [`BASELINE_M`] = 0.2 m, left camera 1.3 m above the ground and tilted 7
//! degrees down, pitched and rolled with the ground under the vehicle. At 640x480 the paper's
//! 7 m near-field limit is disparity `500 * 0.2 / 7 = 14.3` px, about image row 270 on flat
//! ground, so the near field fills the lower ~45% of the image; the nearest visible ground
//! (~2 m) has disparity ~46 px.
//!
//! **Ground truth.** [`SynthDataset::render`] returns a [`SynthFrame`] with everything: both
//! images, the exact disparity `f * B / Z` of the left image (NaN for sky), the disparity
//! the terrain alone would have (the ground "behind" each obstacle pixel), the LAGR-like
//! measured disparity, what each pixel sees and the hand labels.
//! [`SynthDataset::ground_truth_disparity`] gives just the exact disparity, which scoring
//! uses to split near field from far field.
//!
//! **Hand labels** are 0 ground (terrain), 1 obstacle, 2 unknown: sky, and a one-pixel band
//! either side of obstacle silhouettes.
//!
//! **Measured disparity** (frames of kind [`SynthFrameKind::Disparity`]) has the faults the
//! paper names: the lowest part of every obstacle is smeared to the ground's disparity (so
//! basic plane-threshold labels put foot-lines too high), foreground fattening, Gaussian
//! noise growing with range, and dropouts on weak texture, at long range and in blobs.
//!
//! **Scenarios.** Scene A (DS1 sunny, DS2 overcast) is an open, gently rolling field with a
//! clearly brown track and round hay bales: easy, except that overcast light lowers texture
//! and contrast. Scene B (DS3 sunny, DS4 overcast) is cluttered — bushes, trees, rocks,
//! posts, a few bales, a tree line — on rougher, steeper ground, with a grey-brown gravelly
//! track close in colour to rocks and dry foliage, more stereo noise, more foot smear and a
//! shorter stereo range: hard. DS3's hard shadows add dark regions that look like
//! obstacles. Each scenario is 100 frames (by default) along a path with gentle turns,
//! 0.4 m (A) or 0.35 m (B) apart; obstacles are placed from the seed along the path so each
//! is seen far away first, then in the near field. The scene depends on the seed and on A/B,
//! so DS1 and DS2 are the same place under two lightings, as are DS3 and DS4.
//!
//! Everything is a pure function of (scenario, seed, frame index, size): the same seed
//! gives byte-identical frames in any order.
//!
//! **Cost.** Rendering a 640x480 frame (both cameras, rayon over rows) takes about 0.6-0.8 s
//! of CPU in release, i.e. ~0.35 s on two idle cores. To look at frames, run
//! `cargo run --release -p farsight-client --example synth_preview -- ds3 40 /tmp/synth`
//! (writes the images, labels and both disparities as PNGs).
//!
//! ```no_run
//! use farsight_client::datasets::Dataset;
//! use farsight_client::datasets::synth::{Scenario, SynthDataset, SynthOptions};
//!
//! let mut ds = SynthDataset::new("ds3".parse().unwrap(), SynthOptions::default());
//! let frame = ds.frame(0).unwrap();
//! let truth = ds.ground_truth_disparity(0).unwrap();
//! assert_eq!(truth.len(), 640 * 480);
//! # let _ = (frame, Scenario::Ds1);
//! ```

mod disparity;
mod geometry;
mod labels;
mod noise;
mod path;
mod render;
mod scene;
mod shapes;
mod texture;

use std::str::FromStr;

use farsight_proto::{Camera, Frame, FrameImages, ImageData, pixels};

use super::{Dataset, DatasetError, LabeledFrame};
use noise::mix64;
use path::Pose;
use render::View;
use scene::Scene;

/// Focal length in pixels at 640 px image width (it scales with the width).
pub const FOCAL_PX_AT_640: f64 = 500.0;
/// Stereo baseline, m.
pub const BASELINE_M: f64 = 0.2;
/// Most frames a dataset can have (a path of 7-8 km): obstacles along the whole path are
/// placed, and indexed for shadow rays, when the dataset is made.
pub const MAX_FRAMES: usize = 20_000;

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

impl Scenario {
    /// All four, easiest scene first.
    pub const ALL: [Scenario; 4] = [Scenario::Ds1, Scenario::Ds2, Scenario::Ds3, Scenario::Ds4];

    /// Lower-case name: `ds1` .. `ds4`.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Ds1 => "ds1",
            Scenario::Ds2 => "ds2",
            Scenario::Ds3 => "ds3",
            Scenario::Ds4 => "ds4",
        }
    }
}

/// A scenario name that is not `ds1` .. `ds4`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown synth scenario {0:?} (expected ds1, ds2, ds3 or ds4)")]
pub struct UnknownScenario(pub String);

impl FromStr for Scenario {
    type Err = UnknownScenario;

    /// Parses `ds1` .. `ds4`, ignoring case.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Scenario::ALL
            .into_iter()
            .find(|sc| sc.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownScenario(s.to_string()))
    }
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

impl Default for SynthOptions {
    /// 100 stereo frames of 640x480, seed 1.
    fn default() -> Self {
        Self {
            frames: 100,
            seed: 1,
            kind: SynthFrameKind::Stereo,
            width: 640,
            height: 480,
        }
    }
}

/// Everything known about one generated frame. All per-pixel buffers are row-major,
/// `width * height` long (images `* 3`), top row first, and refer to the left camera unless
/// named otherwise.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthFrame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Left (reference) image, RGB.
    pub left: Vec<u8>,
    /// Right image, RGB.
    pub right: Vec<u8>,
    /// Exact disparity `f * B / Z`, px; NaN where the pixel sees the sky.
    pub disparity: Vec<f32>,
    /// Disparity of the terrain alone along each ray, as if there were no obstacles (equal to
    /// `disparity` on ground pixels; NaN where the ray misses the terrain).
    pub terrain_disparity: Vec<f32>,
    /// LAGR-like measured disparity (NaN = invalid): smeared at obstacle feet, fattened at
    /// silhouettes, noisy, with dropouts.
    pub measured_disparity: Vec<f32>,
    /// What each pixel sees: 0 terrain, 1 obstacle, 2 sky.
    pub surface: Vec<u8>,
    /// Hand labels: [`surface`](Self::surface) with a one-pixel unknown (2) band either side
    /// of obstacle silhouettes.
    pub labels: Vec<u8>,
    focal: f64,
    pose: Pose,
}

impl SynthFrame {
    /// World point (x forward along the path, y left, z up; m) seen by the left pixel at
    /// column `col`, row `row` with disparity `disparity`.
    pub fn unproject(&self, col: usize, row: usize, disparity: f32) -> [f64; 3] {
        let view = View {
            pose: self.pose,
            focal: self.focal,
            width: self.width,
            height: self.height,
        };
        let depth = self.focal * BASELINE_M / disparity as f64;
        (self.pose.origin + view.dir(col, row) * depth).to_array()
    }

    /// World position of the left camera's centre.
    pub fn camera_centre(&self) -> [f64; 3] {
        self.pose.origin.to_array()
    }
}

/// A generated dataset.
#[derive(Debug)]
pub struct SynthDataset {
    name: String,
    scenario: Scenario,
    options: SynthOptions,
    scene: Scene,
    /// The exact disparity of the frame last returned by `frame`, so that scoring it
    /// does not render it a second time.
    last_exact: Option<(usize, Vec<f32>)>,
}

impl SynthDataset {
    /// The dataset of `scenario` with `options`. Cheap: frames are rendered on demand.
    /// `options.frames` is capped at [`MAX_FRAMES`].
    pub fn new(scenario: Scenario, mut options: SynthOptions) -> Self {
        options.frames = options.frames.min(MAX_FRAMES);
        Self {
            name: format!("synth:{}", scenario.name()),
            scenario,
            options,
            scene: Scene::new(scenario, options.seed, options.frames),
            last_exact: None,
        }
    }

    /// The scenario.
    pub fn scenario(&self) -> Scenario {
        self.scenario
    }

    /// The options it was made with (frames capped at [`MAX_FRAMES`]).
    pub fn options(&self) -> SynthOptions {
        self.options
    }

    /// Height of the terrain at world `(x, y)`, m.
    pub fn terrain_height(&self, x: f64, y: f64) -> f64 {
        self.scene.terrain.height(x, y)
    }

    /// Renders frame `index` with all its ground truth.
    pub fn render(&self, index: usize) -> Result<SynthFrame, DatasetError> {
        self.render_frame(index, true)
    }

    /// The exact disparity of frame `index`'s left image (NaN for sky): what scoring uses to
    /// split near field (`>= camera.disparity_at(7.0)`) from far field.
    pub fn ground_truth_disparity(&self, index: usize) -> Result<Vec<f32>, DatasetError> {
        Ok(self.render_frame(index, false)?.disparity)
    }

    fn check(&self, index: usize) -> Result<(), DatasetError> {
        if index >= self.options.frames {
            return Err(DatasetError::OutOfRange {
                index,
                len: self.options.frames,
            });
        }
        let (w, h) = (self.options.width as u64, self.options.height as u64);
        if w == 0 || h == 0 || w * h > pixels::DEFAULT_MAX_PIXELS {
            return Err(DatasetError::Format {
                path: self.name.clone().into(),
                message: format!(
                    "image size {w}x{h} must be non-empty and at most {} pixels",
                    pixels::DEFAULT_MAX_PIXELS
                ),
            });
        }
        Ok(())
    }

    fn focal(&self) -> f64 {
        FOCAL_PX_AT_640 * self.options.width as f64 / 640.0
    }

    /// Renders frame `index`; the right camera only when `with_right` (else `right` is empty).
    fn render_frame(&self, index: usize, with_right: bool) -> Result<SynthFrame, DatasetError> {
        self.check(index)?;
        let (width, height) = (self.options.width, self.options.height);
        let focal = self.focal();
        let pose = path::left_pose(&self.scene.path, &self.scene.terrain, index);
        let left_view = View {
            pose,
            focal,
            width,
            height,
        };
        let frame_seed =
            mix64(self.options.seed ^ mix64(index as u64 ^ ((self.scenario as u64) << 56)));
        let left = render::render(&self.scene, &left_view, frame_seed);
        let right = if with_right {
            let right_view = View {
                pose: Pose {
                    origin: pose.origin + pose.right * BASELINE_M,
                    ..pose
                },
                ..left_view
            };
            render::render(&self.scene, &right_view, mix64(frame_seed)).rgb
        } else {
            Vec::new()
        };
        let fb = focal * BASELINE_M;
        let to_disparity = |z: &f32| {
            if z.is_finite() {
                (fb / *z as f64) as f32
            } else {
                f32::NAN
            }
        };
        let disparity: Vec<f32> = left.depth.iter().map(to_disparity).collect();
        let terrain_disparity: Vec<f32> = left.terrain_depth.iter().map(to_disparity).collect();
        let measured_disparity = disparity::measure(
            &self.scene.noise,
            &disparity::Exact {
                width,
                height,
                disparity: &disparity,
                terrain: &terrain_disparity,
                surface: &left.surface,
                rgb: &left.rgb,
                focal_baseline: fb,
                baseline: BASELINE_M,
            },
            mix64(frame_seed ^ 0xD15),
        );
        let labels = labels::hand_labels(&left.surface, width, height);
        Ok(SynthFrame {
            width,
            height,
            left: left.rgb,
            right,
            disparity,
            terrain_disparity,
            measured_disparity,
            surface: left.surface,
            labels,
            focal,
            pose,
        })
    }
}

impl Dataset for SynthDataset {
    fn name(&self) -> &str {
        &self.name
    }

    fn len(&self) -> usize {
        self.options.frames
    }

    fn camera(&self) -> Camera {
        Camera::new(self.focal(), BASELINE_M)
    }

    fn frame(&mut self, index: usize) -> Result<LabeledFrame, DatasetError> {
        let stereo = self.options.kind == SynthFrameKind::Stereo;
        let f = self.render_frame(index, stereo)?;
        self.last_exact = Some((index, f.disparity));
        let (w, h) = (f.width as u32, f.height as u32);
        let rgb = |data: Vec<u8>| ImageData::Rgb8 {
            width: w,
            height: h,
            data,
        };
        let images = if stereo {
            FrameImages::Stereo {
                left: rgb(f.left),
                right: rgb(f.right),
            }
        } else {
            FrameImages::Disparity {
                disparity: pixels::disparity_f32_le(f.width, f.height, &f.measured_disparity),
                image: rgb(f.left),
            }
        };
        Ok(LabeledFrame {
            name: format!("{index:06}"),
            frame: Frame {
                vehicle: "synth".into(),
                seq: index as u64,
                timestamp_ns: 0,
                camera: self.camera(),
                images,
                overrides: Default::default(),
            },
            labels: Some(f.labels),
        })
    }

    /// The exact disparity, from the frame just rendered when it is that frame.
    fn reference_disparity(&mut self, index: usize) -> Result<Option<Vec<f32>>, DatasetError> {
        match &self.last_exact {
            Some((i, exact)) if *i == index => Ok(Some(exact.clone())),
            _ => self.ground_truth_disparity(index).map(Some),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenario_names_parse_both_ways() {
        for sc in Scenario::ALL {
            assert_eq!(sc.name().parse::<Scenario>(), Ok(sc));
            assert_eq!(sc.name().to_uppercase().parse::<Scenario>(), Ok(sc));
        }
        assert_eq!(
            "ds5".parse::<Scenario>(),
            Err(UnknownScenario("ds5".into()))
        );
    }
}
