//! The farsight-server binary.
mod cli;

fn main() {
    let _ = cli::ParamArgs::default().params();
}
