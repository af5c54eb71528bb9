//! # farsight-core
//!
//! The algorithm of farsight, a library of its own: one self-supervised near-to-far
//! learning cycle per frame, as in *Computationally Efficient Navigation System for
//! Unmanned Ground Vehicles*, over decoded buffers. No async runtime, no network and no
//! file access: a robot process or a batch job links it without the service.
//!
//! - [`pipeline`] — [`Pipeline::run`](pipeline::Pipeline::run): disparity (from
//!   [`stereo`] for a pair), RANSAC ground plane, confidence labels, 38 features per
//!   patch, saliency weights, the frame's SVM, the traversability mask and the cost grid.
//! - [`stereo`] — semi-global matching, rectified grey pair to disparity.
//! - [`model_bank`] — [`ModelBank`](model_bank::ModelBank): every vehicle's past models,
//!   bounded, for parameter `memory`.
//! - [`wire`] — a wire [`Frame`](farsight_proto::Frame) (PNG, JPEG or raw images) decoded
//!   and run, its result named for its vehicle: what the service and the replay call.
//! - [`render`] — what a person sees of a result: the tinted overlay, the grid's map.
//!
//! One frame, from two PNG files (a KITTI pair, 1242x375):
//!
//! ```
//! use farsight_core::pipeline::{Images, Input, Pipeline, Rgb8};
//! use farsight_proto::pixels::{self, DEFAULT_MAX_PIXELS};
//! use farsight_proto::{Camera, ImageData, Params};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/stereo/kitti2015");
//! let png = |path: String| -> Result<_, Box<dyn std::error::Error>> {
//!     let data = std::fs::read(path)?;
//!     Ok(pixels::decode_rgb(&ImageData::Png { data }, DEFAULT_MAX_PIXELS)?)
//! };
//! let left = png(format!("{dir}/image_2/000000_10.png"))?;
//! let right = png(format!("{dir}/image_3/000000_10.png"))?;
//! let input = Input {
//!     images: Images::Stereo {
//!         left: Rgb8::from_pixels(&left),
//!         right: Rgb8::from_pixels(&right),
//!     },
//!     camera: Camera::new(721.5377, 0.5327),
//! };
//! let result = Pipeline::new().run(&input, &Params::default())?;
//! println!("{} support vectors", result.support_vectors);
//! assert_eq!(result.mask.len(), left.width * left.height);
//! # Ok(())
//! # }
//! ```
//!
//! `examples/one_frame.rs` is the same as a program.
#![deny(missing_docs)]

#[cfg(test)]
mod isa_coverage;
pub mod model_bank;
pub mod pipeline;
pub mod render;
pub mod stereo;
pub mod wire;
