//! Shared helpers for farsight's end-to-end tests and benchmarks.
