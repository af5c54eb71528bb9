//! The farsight-server binary.
fn main() {}
