//! # farsight-server
#![deny(missing_docs)]

pub mod memory;
pub mod pipeline;
pub mod service;
pub mod stereo;
