//! # farsight-server
#![deny(missing_docs)]

pub mod memory;
pub mod pipeline;
pub mod record;
pub mod render;
pub mod service;
pub mod stereo;
