//! # farsight-client
#![deny(missing_docs)]

pub mod datasets;
