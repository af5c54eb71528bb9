//! `farsight-server serve` (also the default command): HTTP and Zenoh in one process.
//!
//! Every setting has a flag, a `FARSIGHT_*` environment twin and a TOML key of the same
//! name in the `--config` file; all of them come from the one table,
//! `farsight_server::service::settings` (`--print-settings-table` prints it).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use farsight_server::service::settings::{SettingArgs, markdown_table};
use farsight_server::service::workers::pipeline_factory;
use farsight_server::service::{ConfigLayer, RunningService, ServiceConfig, shutdown_signal};

use super::ParamArgs;

/// Flags of `farsight-server serve`.
#[derive(Debug, Clone, Default, Args)]
pub struct ServeArgs {
    /// TOML configuration file (same names as the flags, snake_case; `[params]` table).
    #[arg(long, env = "FARSIGHT_CONFIG", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The settings (one flag each, from the settings table).
    #[command(flatten)]
    pub settings: SettingArgs,
    /// Pipeline parameters.
    #[command(flatten)]
    pub params: ParamArgs,
    /// Print the resolved configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Print the table of settings (Markdown, as in docs/SETTINGS.md) and exit.
    #[arg(long)]
    pub print_settings_table: bool,
}

impl ServeArgs {
    /// Flags and environment over the file over the defaults.
    pub fn resolve(&self) -> anyhow::Result<ServiceConfig> {
        let file = match &self.config {
            Some(path) => ConfigLayer::from_file(path)?,
            None => ConfigLayer::default(),
        };
        let mut layer = self.settings.0.clone().over(file);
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
    if args.print_settings_table {
        return Ok(super::print_stdout(&markdown_table())?);
    }
    let config = args.resolve()?;
    if args.print_config {
        return Ok(super::print_stdout(&config.to_toml()?)?);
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
    fn out_of_range_flags_are_refused_naming_the_flag() {
        for (args, named) in [
            (&["--workers", "20000"][..], "flag --workers"),
            (&["--workers", "18446744073709551615"], "flag --workers"),
            (&["--workers", "4611686018427387904"], "flag --workers"),
            (&["--max-body-bytes", "0"], "flag --max-body-bytes"),
            (&["--request-timeout-ms", "0"], "flag --request-timeout-ms"),
        ] {
            let e = resolve(args).unwrap_err().to_string();
            assert!(
                e.contains(named) && !e.contains("queue_capacity"),
                "{args:?}: {e}"
            );
        }
    }

    #[test]
    fn the_flags_keep_their_names() {
        let config = resolve(&[
            "--zenoh-mode",
            "client",
            "--zenoh-connect",
            "tcp/127.0.0.1:17447",
            "--zenoh-set",
            "transport/unicast/max_links=2",
            "--zenoh-scouting",
            "--max-body-bytes",
            "4096",
            "--request-timeout-ms",
            "1000",
            "--memory-ttl-s",
            "5",
            "--ros2-enabled",
            "true",
            "--ros2-domain-id",
            "7",
        ])
        .unwrap();
        let zenoh = config.zenoh.unwrap();
        assert_eq!(zenoh.mode, Some(farsight_zenoh_config::ZenohMode::Client));
        assert!(zenoh.scouting);
        assert_eq!(zenoh.overrides, ["transport/unicast/max_links=2"]);
        assert_eq!(config.max_body_bytes, 4096);
        assert_eq!(config.request_timeout.as_millis(), 1000);
        assert_eq!(config.memory.ttl.as_secs(), 5);
        assert_eq!(config.ros2.unwrap().names.domain_id(), 7);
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
