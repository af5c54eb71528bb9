//! # farsight-client
//!
//! The client side of farsight: datasets, scoring, reports and the replay tool.
//!
//! - [`datasets`]: the [`datasets::Dataset`] trait and its implementations — LAGR
//!   MATLAB files ([`datasets::lagr::LagrDataset`]), the `dir` format
//!   ([`datasets::dir::DirDataset`], written by [`datasets::dir::DirWriter`]) and
//!   synthetic scenes ([`datasets::synth::SynthDataset`]).
//! - [`metrics`]: confusion counts, sensitivity, specificity, G-means and coverage, over
//!   all labelled pixels and over the far field.
//! - [`replay`]: runs datasets through a [`replay::FrameProcessor`] (the pipeline
//!   in-process with the `embedded` feature) and scores every frame.
//! - [`ros2`]: frames to the server's ROS 2 node as a robot on rmw_zenoh sends them.
//! - [`report`]: per-frame CSV, JSON summary, overlay figures, HTML and the text tables
//!   laid out like the paper's Tables I and II.
//!
//! ```
//! use farsight_client::metrics::{Confusion, score_pixels};
//!
//! let score = score_pixels(&[1, 0, 0], &[1, 0, 1], &[false, false, true]);
//! assert_eq!(score.all, Confusion { tp: 1, fn_: 0, tn: 1, fp: 1, unscored: 0 });
//! assert_eq!(score.all.specificity(), Some(0.5));
//! ```
#![deny(missing_docs)]

pub mod datasets;
pub mod http;
pub mod metrics;
pub mod replay;
pub mod report;
pub mod ros2;
pub mod zenoh;
