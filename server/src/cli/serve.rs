//! `farsight-server serve` (also the default command): HTTP and Zenoh in one process.
//!
//! Every flag has a `FARSIGHT_*` environment twin and a TOML key of the same name in the
//! `--config` file; the table is in `farsight_server::service::config`.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use farsight_server::service::workers::pipeline_factory;
use farsight_server::service::{ConfigLayer, RunningService, ServiceConfig, shutdown_signal};
use farsight_zenoh_config::ZenohArgs;

use super::ParamArgs;

/// Flags of `farsight-server serve`.
#[derive(Debug, Clone, Default, Args)]
pub struct ServeArgs {
    /// TOML configuration file (same names as the flags, snake_case; `[params]` table).
    #[arg(long, env = "FARSIGHT_CONFIG", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// HTTP listen address [default: 127.0.0.1:8080].
    #[arg(long, env = "FARSIGHT_HTTP_ADDR", value_name = "ADDR")]
    pub http_addr: Option<SocketAddr>,
    /// Worker threads [default: number of cores].
    #[arg(long, env = "FARSIGHT_WORKERS", value_name = "N")]
    pub workers: Option<usize>,
    /// Frames that may wait for a worker; beyond, HTTP gets 503 [default: 4 x workers].
    #[arg(long, env = "FARSIGHT_QUEUE_CAPACITY", value_name = "N")]
    pub queue_capacity: Option<usize>,
    /// Largest request body in bytes [default: 33554432].
    #[arg(long, env = "FARSIGHT_MAX_BODY_BYTES", value_name = "BYTES")]
    pub max_body_bytes: Option<usize>,
    /// Largest image in pixels [default: 16777216].
    #[arg(long, env = "FARSIGHT_MAX_PIXELS", value_name = "PIXELS")]
    pub max_pixels: Option<u64>,
    /// Most working memory one frame may need, in MiB [default: 2048].
    #[arg(long, env = "FARSIGHT_FRAME_MEMORY_MIB", value_name = "MIB")]
    pub frame_memory_mib: Option<u64>,
    /// Time limit of one request in milliseconds [default: 30000].
    #[arg(long, env = "FARSIGHT_REQUEST_TIMEOUT_MS", value_name = "MS")]
    pub request_timeout_ms: Option<u64>,
    /// File of accepted bearer tokens, one a line; without it there is no authentication.
    #[arg(long, env = "FARSIGHT_API_TOKEN_FILE", value_name = "FILE")]
    pub api_token_file: Option<PathBuf>,
    /// Serve a non-loopback address without a token.
    #[arg(long, env = "FARSIGHT_ALLOW_UNAUTHENTICATED")]
    pub allow_unauthenticated: bool,
    /// Parameters a frame's overrides may set, comma-separated; `''` allows none
    /// [default: every parameter].
    #[arg(
        long,
        env = "FARSIGHT_CLIENT_OVERRIDES",
        value_name = "NAMES",
        value_delimiter = ','
    )]
    pub client_overrides: Option<Vec<String>>,
    /// Open the embedded Zenoh session [default: true].
    #[arg(long, env = "FARSIGHT_ZENOH_ENABLED", value_name = "BOOL")]
    pub zenoh_enabled: Option<bool>,
    /// Zenoh session flags.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Take only these vehicles over Zenoh: a key-expression chunk matched against the
    /// vehicle name, e.g. `ugv-north-*` [default: every vehicle].
    #[arg(long, env = "FARSIGHT_ZENOH_VEHICLES", value_name = "KEYEXPR")]
    pub zenoh_vehicles: Option<String>,
    /// Most bytes of past models one vehicle keeps (parameter `memory`) [default:
    /// 16777216].
    #[arg(long, env = "FARSIGHT_MEMORY_VEHICLE_BYTES", value_name = "BYTES")]
    pub memory_vehicle_bytes: Option<usize>,
    /// Most bytes of past models all vehicles keep [default: 536870912].
    #[arg(long, env = "FARSIGHT_MEMORY_TOTAL_BYTES", value_name = "BYTES")]
    pub memory_total_bytes: Option<usize>,
    /// Seconds a past model, or a quiet vehicle's bank, is kept [default: 300].
    #[arg(long, env = "FARSIGHT_MEMORY_TTL_S", value_name = "S")]
    pub memory_ttl_s: Option<u64>,
    /// Most live-page (`GET /`) streams open at once, at most 64 [default: 8].
    #[arg(long, env = "FARSIGHT_VIEWER_MAX", value_name = "N")]
    pub viewer_max: Option<usize>,
    /// JPEG quality of the live page's and recordings' overlays, 1..=100 [default: 75].
    #[arg(long, env = "FARSIGHT_VIEWER_JPEG_QUALITY", value_name = "Q")]
    pub viewer_jpeg_quality: Option<u8>,
    /// Record every processed frame (image, overlay, cost grid, figures) to this MCAP
    /// file, finished on SIGINT/SIGTERM.
    #[arg(long, env = "FARSIGHT_RECORD", value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Most HTTP connections open at once, at most 65536 [default: 512].
    #[arg(long, env = "FARSIGHT_MAX_CONNECTIONS", value_name = "N")]
    pub max_connections: Option<usize>,
    /// Longest wait for a request's head, and for an idle keep-alive connection's next
    /// request, in 100..=300000 [default: 10000].
    #[arg(long, env = "FARSIGHT_HEADER_TIMEOUT_MS", value_name = "MS")]
    pub header_timeout_ms: Option<u64>,
    /// After SIGTERM/SIGINT, how long `/readyz` answers 503 while serving goes on, so
    /// that load balancers see it, at most 60000 [default: 1000].
    #[arg(long, env = "FARSIGHT_SHUTDOWN_DRAIN_MS", value_name = "MS")]
    pub shutdown_drain_ms: Option<u64>,
    /// The longest a shutdown may take; then the process exits with status 1, frames
    /// unfinished, in 1..=600000 [default: 30000].
    #[arg(long, env = "FARSIGHT_SHUTDOWN_TIMEOUT_MS", value_name = "MS")]
    pub shutdown_timeout_ms: Option<u64>,
    /// Run farsight as a ROS 2 node over rmw_zenoh on the Zenoh session (README "ROS 2")
    /// [default: false].
    #[arg(long, env = "FARSIGHT_ROS2_ENABLED", value_name = "BOOL")]
    pub ros2_enabled: Option<bool>,
    /// ROS 2 domain id, at most 232 [default: 0].
    #[arg(long, env = "FARSIGHT_ROS2_DOMAIN_ID", value_name = "ID")]
    pub ros2_domain_id: Option<u32>,
    /// ROS 2 namespace in front of each vehicle's, e.g. `/fleet` [default: none].
    #[arg(long, env = "FARSIGHT_ROS2_NAMESPACE", value_name = "NS")]
    pub ros2_namespace: Option<String>,
    /// Largest header-stamp difference of a left and right image taken as one pair,
    /// at most 1000 [default: 0, stamps equal].
    #[arg(long, env = "FARSIGHT_ROS2_STAMP_TOLERANCE_MS", value_name = "MS")]
    pub ros2_stamp_tolerance_ms: Option<u64>,
    /// Pipeline parameters.
    #[command(flatten)]
    pub params: ParamArgs,
    /// Print the resolved configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
}

impl ServeArgs {
    /// Flags and environment over the file over the defaults.
    pub fn resolve(&self) -> anyhow::Result<ServiceConfig> {
        let file = match &self.config {
            Some(path) => ConfigLayer::from_file(path)?,
            None => ConfigLayer::default(),
        };
        let non_empty = |v: &Vec<String>| (!v.is_empty()).then(|| v.clone());
        let flags = ConfigLayer {
            http_addr: self.http_addr,
            workers: self.workers,
            queue_capacity: self.queue_capacity,
            max_body_bytes: self.max_body_bytes,
            max_pixels: self.max_pixels,
            frame_memory_mib: self.frame_memory_mib,
            request_timeout_ms: self.request_timeout_ms,
            api_token_file: self.api_token_file.clone(),
            allow_unauthenticated: self.allow_unauthenticated.then_some(true),
            zenoh_enabled: self.zenoh_enabled,
            zenoh_mode: self.zenoh.mode.map(|m| m.as_str().to_owned()),
            zenoh_connect: non_empty(&self.zenoh.connect),
            zenoh_listen: non_empty(&self.zenoh.listen),
            zenoh_config: self.zenoh.config_file.clone(),
            zenoh_scouting: self.zenoh.scouting.then_some(true),
            zenoh_set: non_empty(&self.zenoh.overrides),
            client_overrides: self.client_overrides.clone(),
            zenoh_vehicles: self.zenoh_vehicles.clone(),
            memory_vehicle_bytes: self.memory_vehicle_bytes,
            memory_total_bytes: self.memory_total_bytes,
            memory_ttl_s: self.memory_ttl_s,
            viewer_max: self.viewer_max,
            viewer_jpeg_quality: self.viewer_jpeg_quality,
            record: self.record.clone(),
            max_connections: self.max_connections,
            header_timeout_ms: self.header_timeout_ms,
            shutdown_drain_ms: self.shutdown_drain_ms,
            shutdown_timeout_ms: self.shutdown_timeout_ms,
            ros2_enabled: self.ros2_enabled,
            ros2_domain_id: self.ros2_domain_id,
            ros2_namespace: self.ros2_namespace.clone(),
            ros2_stamp_tolerance_ms: self.ros2_stamp_tolerance_ms,
            params: None,
        };
        let mut layer = flags.over(file);
        let params = match layer.params.take() {
            Some(mut from_file) => {
                from_file
                    .apply_assignments(self.params.set.iter().map(String::as_str))
                    .context("--set")?;
                from_file
            }
            None => self.params.params().context("--set")?,
        };
        layer.params = Some(params);
        Ok(layer.resolve()?)
    }
}

/// Runs the service until SIGINT or SIGTERM, then shuts down gracefully.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let config = args.resolve()?;
    if args.print_config {
        print!("{}", config.to_toml());
        return Ok(());
    }
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    tracing_subscriber::fmt().with_env_filter(filter).init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let (drain, deadline) = (config.shutdown_drain, config.shutdown_timeout);
    let factory = pipeline_factory(config.frame_limits());
    let outcome = runtime.block_on(async {
        let service = RunningService::start(config, factory).await?;
        println!(
            "farsight-server listening on http://{}",
            service.http_addr()
        );
        shutdown_signal().await;
        tracing::info!(
            drain_ms = drain.as_millis() as u64,
            "shutdown requested: /readyz answers 503, serving goes on for the drain"
        );
        service.begin_drain();
        tokio::time::sleep(drain).await;
        service.shutdown_within(deadline).await?;
        anyhow::Ok(())
    });
    // Past the deadline, workers may still be inside a frame: do not wait for them.
    runtime.shutdown_timeout(std::time::Duration::from_millis(100));
    outcome
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        serve: ServeArgs,
    }

    fn resolve(args: &[&str]) -> anyhow::Result<ServiceConfig> {
        let cli =
            Cli::try_parse_from(std::iter::once("farsight-server").chain(args.iter().copied()))?;
        cli.serve.resolve()
    }

    #[test]
    fn flags_reach_the_configuration() {
        let config = resolve(&[
            "--http-addr",
            "127.0.0.1:0",
            "--workers",
            "2",
            "--queue-capacity",
            "1",
            "--zenoh-connect",
            "tcp/127.0.0.1:17447",
            "--zenoh-vehicles",
            "ugv-north-*",
            "--set",
            "labeling=basic",
        ])
        .unwrap();
        assert_eq!(
            config.zenoh_vehicles.as_ref().map(|v| v.as_str()),
            Some("ugv-north-$*")
        );
        assert!(resolve(&["--zenoh-vehicles", "a/b"]).is_err());
        assert_eq!((config.workers, config.queue_capacity), (2, 1));
        assert_eq!(config.params.labeling, farsight_proto::Labeling::Basic);
        assert_eq!(config.zenoh.unwrap().connect, ["tcp/127.0.0.1:17447"]);
    }

    #[test]
    fn client_overrides_flag_lists_parameters_or_none() {
        let config = resolve(&["--client-overrides", "labeling,weighting"]).unwrap();
        assert_eq!(config.client_overrides, ["labeling", "weighting"]);
        let none = resolve(&["--client-overrides", ""]).unwrap();
        assert!(none.client_overrides.is_empty());
        assert!(resolve(&["--client-overrides", "svm_cost"]).is_err());
    }

    #[test]
    fn the_compose_file_server_command_resolves() {
        let compose = include_str!("../../../docker/compose.yaml");
        let line = compose
            .lines()
            .find_map(|l| l.trim().strip_prefix("command: [\"serve\""))
            .expect("the server command in docker/compose.yaml");
        let mut argv: Vec<String> = serde_json::from_str(&format!("[\"serve\"{line}")).unwrap();
        assert_eq!(argv.remove(0), "serve");
        // The secrets, at temporary paths (the zenoh client config as the compose
        // header's setup lines write it).
        let secret = |name: &str, text: &str| {
            let path = std::env::temp_dir()
                .join(format!("farsight-compose-{}-{name}", std::process::id()));
            std::fs::write(&path, text).unwrap();
            path
        };
        let tokens = secret("api_tokens", "token\n");
        let zenoh_client = secret(
            "zenoh_client.json5",
            r#"{ transport: { auth: { usrpwd: { user: "farsight", password: "0a1b" } } } }"#,
        );
        for (flag, path) in [
            ("--api-token-file", &tokens),
            ("--zenoh-config", &zenoh_client),
        ] {
            let at = argv.iter().position(|a| a == flag).expect(flag) + 1;
            argv[at] = path.display().to_string();
        }
        let argv: Vec<&str> = argv.iter().map(String::as_str).collect();
        let config = resolve(&argv);
        // Built while the file is there; checked once both files are removed.
        let built = config
            .as_ref()
            .ok()
            .and_then(|c| c.zenoh.as_ref())
            .map(|zenoh| {
                farsight_zenoh_config::build_config(
                    zenoh,
                    farsight_zenoh_config::ZenohMode::Peer,
                    &[],
                )
            });
        std::fs::remove_file(&tokens).unwrap();
        std::fs::remove_file(&zenoh_client).unwrap();
        let config = config.unwrap();
        assert_eq!(config.http_addr.to_string(), "0.0.0.0:8080");
        assert_eq!(config.zenoh.unwrap().connect, ["tcp/zenohd:7447"]);
        let built = built.unwrap().unwrap();
        assert_eq!(
            built.get_json("transport/auth/usrpwd/user").unwrap(),
            "\"farsight\""
        );
        assert_eq!(built.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            built.get_json("scouting/multicast/enabled").unwrap(),
            "false"
        );
    }

    #[test]
    fn public_bind_without_token_is_refused() {
        let refused = resolve(&["--http-addr", "0.0.0.0:8080"]).unwrap_err();
        assert!(
            refused.to_string().contains("--allow-unauthenticated"),
            "{refused}"
        );
        assert!(resolve(&["--http-addr", "0.0.0.0:8080", "--allow-unauthenticated"]).is_ok());
        assert!(resolve(&["--set", "svm_c=-1"]).is_err());
        let zenoh = ["--zenoh-listen", "tcp/0.0.0.0:7447"];
        let refused = resolve(&zenoh).unwrap_err();
        assert!(
            refused.to_string().contains("tcp/0.0.0.0:7447"),
            "{refused}"
        );
        assert!(resolve(&[zenoh[0], zenoh[1], "--allow-unauthenticated"]).is_ok());
    }
}
