//! # farsight-server
//!
//! The traversability service on top of the algorithm crate (`farsight-core`): HTTP,
//! Zenoh and the ROS 2 node in front of a pool of workers, each running one
//! [`farsight_core::pipeline::Pipeline`]; recordings through `farsight-record`.
#![deny(missing_docs)]

pub mod service;
