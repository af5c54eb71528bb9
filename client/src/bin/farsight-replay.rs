//! farsight-replay.
fn main() {}
