#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

pub mod datasets;
pub mod http;
pub mod metrics;
pub mod replay;
pub mod report;
pub mod ros2;
pub mod zenoh;
