//! Command-line arguments of `farsight-server`, one file per subcommand.
//!
//! Parsing only validates; each subcommand's `run` does the work. OWNED BY THE LEAD
//! (subcommand files by their owners: `disparity.rs` stereo, `serve.rs` service).

pub mod disparity;
pub mod run_frame;
pub mod serve;

use clap::Args;
use farsight_proto::Params;

/// `--set KEY=VALUE` parameter overrides, shared by every subcommand.
#[derive(Debug, Clone, Default, Args)]
pub struct ParamArgs {
    /// Override a pipeline parameter by its name (repeatable), e.g. `--set labeling=basic`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl ParamArgs {
    /// The defaults with every `--set` applied, or the first bad assignment.
    pub fn params(&self) -> anyhow::Result<Params> {
        let mut params = Params::default();
        params.apply_assignments(self.set.iter().map(String::as_str))?;
        Ok(params)
    }
}

/// Writes `text` to stdout; a closed pipe (`run-frame --json | head`) is a clean end, not
/// a panic as with `println!`.
pub fn print_stdout(text: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}
