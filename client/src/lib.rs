//! # farsight-client
#![deny(missing_docs)]

pub mod datasets;
pub mod http;
pub mod zenoh;
