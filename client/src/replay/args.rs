//! Command-line arguments of `farsight-replay`.
//!
//! Parsing only validates; [`super::cli`] does the work. `farsight-replay DATASET...`
//! replays datasets; `farsight-replay synth SCENARIO --out DIR` writes a synthetic dataset
//! in the `dir` format.

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};
use farsight_proto::{Camera, Labeling, Params, Weighting};
use farsight_zenoh_config::{ZenohArgs, ZenohMode};

use super::{ReplayConfig, Row};
use crate::datasets::Dataset;
use crate::datasets::dir::DirDataset;
use crate::datasets::lagr::{LAGR_DEFAULT_CAMERA, LagrDataset};
use crate::datasets::synth::{Scenario, SynthDataset, SynthFrameKind, SynthOptions};

/// `farsight-replay`: replays datasets through the farsight service and scores the
/// results against hand labels.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "farsight-replay",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct ReplayCli {
    /// A subcommand instead of a replay.
    #[command(subcommand)]
    pub command: Option<ReplayCommand>,
    /// The replay's arguments.
    #[command(flatten)]
    pub replay: ReplayArgs,
}

/// Subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum ReplayCommand {
    /// Write a synthetic dataset (synth:ds1 .. synth:ds4) as a dir dataset.
    Synth(SynthArgs),
}

/// Arguments of a replay.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// Datasets: a LAGR folder (frame*.mat), a dir dataset (with dataset.toml), or
    /// `synth:ds1` .. `synth:ds4`.
    #[arg(value_name = "DATASET", required = true)]
    pub datasets: Vec<String>,
    /// Auto-labelling: basic (eq. 1) or confidence (eq. 1-3). Default: the parameter's.
    #[arg(long)]
    pub labeling: Option<Labeling>,
    /// Feature weighting: none or saliency (eq. 4-5). Default: the parameter's.
    #[arg(long)]
    pub weighting: Option<Weighting>,
    /// Run the paper's rows on every frame: basic, confidence, confidence + saliency;
    /// then confidence + saliency with model memory `last` and `ensemble`.
    #[arg(long, conflicts_with_all = ["labeling", "weighting"])]
    pub ablation: bool,
    /// At most N frames per dataset (synthetic datasets are generated with N frames,
    /// default 100).
    #[arg(long, value_name = "N")]
    pub frames: Option<usize>,
    /// Write frames.csv, summary.json, report.html and overlays/ into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the JSON summary on stdout instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Override a pipeline parameter by its name (repeatable), e.g. `--set eps_px=1.5`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Frames per dataset drawn as overlay figures (with --out).
    #[arg(long, value_name = "N", default_value_t = 4)]
    pub overlays: usize,
    /// Focal length in pixels assumed for LAGR files (they do not record it).
    #[arg(long, value_name = "PX", default_value_t = LAGR_DEFAULT_CAMERA.focal_px)]
    pub lagr_focal_px: f64,
    /// Stereo baseline in metres assumed for LAGR files.
    #[arg(long, value_name = "M", default_value_t = LAGR_DEFAULT_CAMERA.baseline_m)]
    pub lagr_baseline_m: f64,
    /// Principal point column in pixels assumed for LAGR files (default: the image
    /// centre). Dir datasets give theirs in `dataset.toml` (`cx_px`, `cy_px`).
    #[arg(long, value_name = "PX", requires = "lagr_cy_px")]
    pub lagr_cx_px: Option<f64>,
    /// Principal point row in pixels assumed for LAGR files (default: the image centre).
    #[arg(long, value_name = "PX", requires = "lagr_cx_px")]
    pub lagr_cy_px: Option<f64>,
    /// What synthetic frames carry: `disparity` (image + noisy disparity, like LAGR) or
    /// `stereo` (a rendered pair for the server's matcher).
    #[arg(long, value_name = "KIND", default_value = "disparity", value_parser = parse_kind)]
    pub synth_kind: SynthFrameKind,
    /// Seed of synthetic datasets.
    #[arg(long, value_name = "SEED", default_value_t = 1)]
    pub synth_seed: u64,
    /// No progress bar (it is drawn only on a terminal anyway).
    #[arg(long)]
    pub no_progress: bool,
    /// Exit 0 even when frames failed (by default a replay with failed frames prints the
    /// first failure's causes and exits 1, after its tables and reports).
    #[arg(long)]
    pub allow_failures: bool,
    /// Stop once N frames in a row have failed (every row of each), as when the server is
    /// gone, instead of trying every remaining frame; exits 1 naming the last cause. 0:
    /// never stop early.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub stop_after_failures: usize,
    /// Send frames to the farsight HTTP service at URL (e.g. `http://127.0.0.1:8080`)
    /// instead of running the pipeline in-process.
    #[arg(long, value_name = "URL", conflicts_with = "zenoh")]
    pub server: Option<String>,
    /// Send frames over Zenoh, connecting to ENDPOINT (e.g. `tcp/127.0.0.1:7447`, the
    /// server's own listener or a router).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
    /// With `--zenoh`: the session's other settings, the `--zenoh-*` flags
    /// `farsight-server` takes too: `--zenoh-config FILE` (e.g. the user and password a
    /// router asks for), `--zenoh-set KEY=JSON5`, `--zenoh-mode`, more `--zenoh-connect`
    /// endpoints. Read only with `--zenoh` (see [`ReplayArgs::zenoh_session`]).
    #[command(flatten)]
    pub zenoh_args: ZenohArgs,
    /// With `--zenoh`: `query` (request/reply) or `pubsub` (publish the frame, read the
    /// published result).
    #[arg(long, value_name = "MODE", default_value = "query", value_parser = ["query", "pubsub"])]
    pub mode: String,
    /// With `--zenoh`: send frames as ROS 2 topics to the server's ROS 2 node (its
    /// `ros2_enabled`), the way a robot on rmw_zenoh does, in place of `--mode`. ROS 2
    /// topics carry no parameter overrides: the server's parameters apply (so not with
    /// `--ablation` or parameter flags).
    #[arg(long, requires = "zenoh", conflicts_with = "ablation")]
    pub ros2: bool,
    /// With `--ros2`: the node's ROS 2 domain.
    #[arg(long, value_name = "ID", default_value_t = 0, requires = "ros2")]
    pub ros2_domain_id: u32,
    /// With `--ros2`: the node's namespace (`ros2_namespace` of the server).
    #[arg(long, value_name = "NS", default_value = "", requires = "ros2")]
    pub ros2_namespace: String,
    /// Send at most HZ frames per second to the service.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Frames in flight at once: N lanes, each with its own pipeline (in-process) or its
    /// own outstanding request (with `--server` or `--zenoh`). Results and scores are
    /// the same as with 1; only the throughput changes.
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u16).range(1..=256))]
    pub concurrency: u16,
    /// Record every frame's image, mask overlay, cost grid and figures to this MCAP file
    /// (Foxglove opens it); one row per frame, so not with `--ablation`.
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "ablation")]
    pub record: Option<PathBuf>,
    /// Bearer token file for `--server`.
    #[arg(long, value_name = "FILE", requires = "server")]
    pub api_token_file: Option<PathBuf>,
}

/// Arguments of `farsight-replay synth`.
#[derive(Debug, Clone, Args)]
pub struct SynthArgs {
    /// Scenario: ds1, ds2, ds3 or ds4.
    #[arg(value_name = "SCENARIO", value_parser = parse_scenario)]
    pub scenario: Scenario,
    /// Directory to write the dataset into (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Frames to generate.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub frames: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// `disparity` or `stereo` (a stereo dataset also gets the exact disparity as disp.png).
    #[arg(long, value_name = "KIND", default_value = "disparity", value_parser = parse_kind)]
    pub kind: SynthFrameKind,
    /// Image width.
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    /// Image height.
    #[arg(long, default_value_t = 480)]
    pub height: usize,
}

impl SynthArgs {
    /// The generator options.
    pub fn options(&self) -> SynthOptions {
        SynthOptions {
            frames: self.frames,
            seed: self.seed,
            kind: self.kind,
            width: self.width,
            height: self.height,
        }
    }
}

/// Parses `ds1` .. `ds4` (any case).
pub fn parse_scenario(text: &str) -> Result<Scenario, String> {
    match text.to_ascii_lowercase().as_str() {
        "ds1" => Ok(Scenario::Ds1),
        "ds2" => Ok(Scenario::Ds2),
        "ds3" => Ok(Scenario::Ds3),
        "ds4" => Ok(Scenario::Ds4),
        _ => Err(format!(
            "unknown scenario `{text}`, expected ds1, ds2, ds3 or ds4"
        )),
    }
}

/// Parses `stereo` or `disparity`.
pub fn parse_kind(text: &str) -> Result<SynthFrameKind, String> {
    match text {
        "stereo" => Ok(SynthFrameKind::Stereo),
        "disparity" => Ok(SynthFrameKind::Disparity),
        _ => Err(format!(
            "unknown frame kind `{text}`, expected stereo or disparity"
        )),
    }
}

/// Why a dataset argument could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// `synth:` with an unknown scenario.
    #[error("{0}")]
    Scenario(String),
    /// `--lagr-focal-px` or `--lagr-baseline-m` not positive.
    #[error(
        "LAGR camera: focal length {focal_px} px and baseline {baseline_m} m must be finite \
         and > 0, and the principal point finite"
    )]
    Camera {
        /// The focal length given.
        focal_px: f64,
        /// The baseline given.
        baseline_m: f64,
    },
    /// A path that is neither a dir dataset nor a LAGR folder.
    #[error("{0}: not a dataset (no dataset.toml, no .mat files)")]
    NotADataset(PathBuf),
    /// The dataset's files could not be read.
    #[error(transparent)]
    Dataset(#[from] crate::datasets::DatasetError),
}

impl ReplayArgs {
    /// The replay configuration: defaults, then `--set`, then the rows.
    pub fn config(&self) -> Result<ReplayConfig, farsight_proto::ParamError> {
        let mut params = Params::default();
        params.apply_assignments(self.set.iter().map(String::as_str))?;
        if let Some(l) = self.labeling {
            params.labeling = l;
        }
        if let Some(w) = self.weighting {
            params.weighting = w;
        }
        let rows = if self.ablation {
            Row::ablation()
        } else {
            vec![Row::new(params.labeling, params.weighting).with_memory(params.memory)]
        };
        // The rows always decide labeling, weighting and memory; `--set` keys beat a
        // dataset's own.
        let mut explicit_keys: Vec<String> =
            vec!["labeling".into(), "weighting".into(), "memory".into()];
        if self.ablation {
            explicit_keys.push("profile".into());
        }
        explicit_keys.extend(
            self.set
                .iter()
                .filter_map(|a| a.split_once('=').map(|(k, _)| k.trim().to_owned())),
        );
        Ok(ReplayConfig {
            params,
            explicit_keys,
            rows,
            max_frames: self.frames,
            overlays: self.overlays,
            overlay_dir: self.out.clone(),
            concurrency: usize::from(self.concurrency),
            stop_after_failures: self.stop_after_failures,
        })
    }

    /// The Zenoh session of `--zenoh ENDPOINT`, if given: [`ReplayArgs::zenoh_args`] with
    /// `ENDPOINT` first among the endpoints to connect to, in client mode unless
    /// `--zenoh-mode` names another (even when a `--zenoh-config` file names one: the
    /// replay talks through the endpoint it is given).
    pub fn zenoh_session(&self) -> Option<ZenohArgs> {
        let endpoint = self.zenoh.as_ref()?;
        let mut args = self.zenoh_args.clone();
        args.connect.insert(0, endpoint.clone());
        args.mode = args.mode.or(Some(ZenohMode::Client));
        Some(args)
    }

    /// The camera assumed for LAGR folders.
    pub fn lagr_camera(&self) -> Camera {
        Camera {
            cx_px: self.lagr_cx_px,
            cy_px: self.lagr_cy_px,
            ..Camera::new(self.lagr_focal_px, self.lagr_baseline_m)
        }
    }

    /// Opens one dataset argument.
    pub fn open_dataset(&self, spec: &str) -> Result<Box<dyn Dataset>, OpenError> {
        if let Some(scenario) = spec.strip_prefix("synth:") {
            let scenario = parse_scenario(scenario).map_err(OpenError::Scenario)?;
            let options = SynthOptions {
                frames: self.frames.unwrap_or(100),
                seed: self.synth_seed,
                kind: self.synth_kind,
                width: 640,
                height: 480,
            };
            return Ok(Box::new(SynthDataset::new(scenario, options)));
        }
        let path = Path::new(spec);
        if DirDataset::detect(path) {
            Ok(Box::new(DirDataset::open(path)?))
        } else if LagrDataset::detect(path) {
            let camera = self.lagr_camera();
            let positive = |x: f64| x > 0.0 && x.is_finite();
            let finite = camera
                .cx_px
                .into_iter()
                .chain(camera.cy_px)
                .all(f64::is_finite);
            if !(positive(camera.focal_px) && positive(camera.baseline_m) && finite) {
                return Err(OpenError::Camera {
                    focal_px: camera.focal_px,
                    baseline_m: camera.baseline_m,
                });
            }
            Ok(Box::new(LagrDataset::open(path, camera)?))
        } else {
            Err(OpenError::NotADataset(path.to_owned()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<ReplayCli, clap::Error> {
        ReplayCli::try_parse_from(std::iter::once("farsight-replay").chain(args.iter().copied()))
    }

    #[test]
    fn replay_flags_parse_into_rows_and_params() {
        let cli = parse(&[
            "synth:ds1",
            "dir",
            "--ablation",
            "--frames",
            "3",
            "--set",
            "eps_px=2",
            "--concurrency",
            "3",
        ])
        .unwrap();
        assert!(cli.command.is_none());
        let config = cli.replay.config().unwrap();
        assert_eq!(cli.replay.datasets, ["synth:ds1", "dir"]);
        assert_eq!(
            config
                .rows
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>(),
            [
                "basic",
                "confidence",
                "confidence+saliency",
                "confidence+saliency+last",
                "confidence+saliency+ensemble",
                "robust"
            ]
        );
        assert_eq!(config.params.eps_px, 2.0);
        assert_eq!(config.max_frames, Some(3));
        assert_eq!(config.concurrency, 3);
        assert!(config.explicit_keys.contains(&"eps_px".to_string()));

        let cli = parse(&["x", "--labeling", "basic", "--weighting", "none"]).unwrap();
        let rows = cli.replay.config().unwrap().rows;
        assert_eq!(rows, vec![Row::new(Labeling::Basic, Weighting::None)]);
        assert_eq!(rows[0].name, "basic");
    }

    #[test]
    fn bad_flags_are_rejected() {
        assert!(parse(&[]).is_err());
        assert!(parse(&["x", "--ablation", "--labeling", "basic"]).is_err());
        assert!(parse(&["x", "--labeling", "fancy"]).is_err());
        assert!(parse(&["x", "--concurrency", "0"]).is_err());
        let cli = parse(&["x", "--set", "svm_c=-1"]).unwrap();
        assert!(cli.replay.config().is_err());
    }

    #[test]
    fn zenoh_flags_shape_the_session_of_the_endpoint() {
        let cli = parse(&["x"]).unwrap();
        assert_eq!(cli.replay.zenoh_session(), None);
        let cli = parse(&["x", "--zenoh", "tcp/127.0.0.1:7447"]).unwrap();
        let session = cli.replay.zenoh_session().unwrap();
        assert_eq!(session.connect, ["tcp/127.0.0.1:7447"]);
        assert_eq!(session.mode, Some(ZenohMode::Client));
        let cli = parse(&[
            "x",
            "--zenoh",
            "tcp/127.0.0.1:7447",
            "--zenoh-connect",
            "tcp/127.0.0.1:7448",
            "--zenoh-config",
            "/run/secrets/zenoh_client",
            "--zenoh-mode",
            "peer",
            "--zenoh-set",
            "id=\"a1\"",
        ])
        .unwrap();
        let session = cli.replay.zenoh_session().unwrap();
        assert_eq!(
            session.connect,
            ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
        );
        assert_eq!(
            session.config_file.as_deref(),
            Some(Path::new("/run/secrets/zenoh_client"))
        );
        assert_eq!(session.mode, Some(ZenohMode::Peer));
        assert_eq!(session.overrides, ["id=\"a1\""]);
    }

    #[test]
    fn datasets_open_by_kind_and_bad_ones_are_named() {
        let lagr = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/lagr/labeled_lagr_data_640x480_DS1A"
        );
        let cli = parse(&[lagr, "--lagr-focal-px", "500"]).unwrap();
        let dataset = cli.replay.open_dataset(lagr).unwrap();
        assert_eq!((dataset.name(), dataset.camera().focal_px), ("DS1A", 500.0));
        let cli = parse(&[lagr, "--lagr-baseline-m", "0"]).unwrap();
        assert!(matches!(
            cli.replay.open_dataset(lagr),
            Err(OpenError::Camera { .. })
        ));
        assert!(matches!(
            cli.replay.open_dataset("synth:ds7"),
            Err(OpenError::Scenario(_))
        ));
        let missing = cli.replay.open_dataset("/nonexistent/dataset");
        assert!(matches!(missing, Err(OpenError::NotADataset(_))));
    }

    #[test]
    fn synth_subcommand_parses() {
        let cli = parse(&[
            "synth", "DS3", "--out", "/tmp/x", "--frames", "5", "--kind", "stereo",
        ])
        .unwrap();
        let Some(ReplayCommand::Synth(args)) = cli.command else {
            panic!("expected the synth subcommand");
        };
        assert_eq!(args.scenario, Scenario::Ds3);
        assert_eq!(args.options().frames, 5);
        assert_eq!(args.kind, SynthFrameKind::Stereo);
        assert!(parse(&["synth", "ds9", "--out", "/tmp/x"]).is_err());
    }
}
