//! # farsight-zenoh-config
//!
//! The one builder of every Zenoh [`Config`] in farsight: the server, the clients and
//! the tests open their sessions from it (zenoh examples' habit: one shared args struct,
//! one conversion).
//!
//! - [`ZenohArgs`]: the session flags every binary flattens into its own (`clap`), with
//!   [`ZenohMode`].
//! - [`build_config`]: those flags to a zenoh [`Config`]; it reads the config file when
//!   one is named. Its failures are [`ZenohConfigError`]s.
//! - [`exposure`]: the server's exposure rule as pure functions of a [`Config`] value:
//!   [`unauthenticated_listeners`], [`is_local_endpoint`], and [`dictionary_file`] with
//!   [`dictionary_users`] for the caller that reads the dictionary.
//!
//! This crate sits in `proto/` because, like `farsight-proto`, both ends use it: the
//! server must not depend on the client, nor the client on the server outside its
//! `embedded` feature. It is kept apart from `farsight-proto` so that the wire types stay
//! free of I/O and of command-line types.
//!
//! The steps follow the zenoh examples: a config file or zenoh's defaults, then the mode,
//! the connect and listen endpoints, scouting, and last the generic `KEY=VALUE` JSON5
//! overrides (so an override can undo anything above it).
//!
//! **Scouting is off unless asked for.** Zenoh's own defaults scout by UDP multicast and
//! gossip and listen on every interface; here both scouting mechanisms are switched off
//! (even when a config file enables them) unless [`ZenohArgs::scouting`] is set or an
//! override turns them back on, and each role names explicit endpoints.
//!
//! ```
//! use farsight_zenoh_config::{ZenohArgs, ZenohMode, build_config};
//!
//! let args = ZenohArgs {
//!     connect: vec!["tcp/127.0.0.1:7447".into()],
//!     ..ZenohArgs::default()
//! };
//! let config = build_config(&args, ZenohMode::Client, &[]).unwrap();
//! assert_eq!(config.get_json("scouting/multicast/enabled").unwrap(), "false");
//! assert_eq!(config.get_json("mode").unwrap(), "\"client\"");
//! ```
#![deny(missing_docs)]

pub mod exposure;

pub use exposure::{
    dictionary_file, dictionary_users, is_local_endpoint, unauthenticated_listeners,
};

use std::path::PathBuf;

use zenoh::Config;

/// The role of a Zenoh session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ZenohMode {
    /// Talks to peers and routers directly; the server's default.
    Peer,
    /// Talks only through the one router or peer it connects to.
    Client,
    /// Routes for others (tests and the docker example run one).
    Router,
}

impl ZenohMode {
    /// The mode's name in zenoh configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

impl std::str::FromStr for ZenohMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "peer" => Ok(ZenohMode::Peer),
            "client" => Ok(ZenohMode::Client),
            "router" => Ok(ZenohMode::Router),
            _ => Err(format!("unknown zenoh mode `{s}` (peer, client, router)")),
        }
    }
}

/// Zenoh session flags shared by every farsight binary (flattened into their arguments;
/// every argument id is prefixed `zenoh_`, so they cannot clash with a binary's own).
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct ZenohArgs {
    /// A zenoh configuration file (JSON5): any zenoh setting, e.g. TLS, user/password,
    /// access control. The flags below are applied on top of it.
    #[arg(
        id = "zenoh_config",
        long = "zenoh-config",
        env = "FARSIGHT_ZENOH_CONFIG",
        value_name = "FILE"
    )]
    pub config_file: Option<PathBuf>,
    /// Session mode: peer, client or router.
    #[arg(
        id = "zenoh_mode",
        long = "zenoh-mode",
        env = "FARSIGHT_ZENOH_MODE",
        value_name = "MODE"
    )]
    pub mode: Option<ZenohMode>,
    /// Endpoint to connect to, e.g. a router's `tcp/127.0.0.1:7447` (repeatable,
    /// comma-separated in the environment).
    #[arg(
        id = "zenoh_connect",
        long = "zenoh-connect",
        env = "FARSIGHT_ZENOH_CONNECT",
        value_name = "ENDPOINT",
        value_delimiter = ','
    )]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(
        id = "zenoh_listen",
        long = "zenoh-listen",
        env = "FARSIGHT_ZENOH_LISTEN",
        value_name = "ENDPOINT",
        value_delimiter = ','
    )]
    pub listen: Vec<String>,
    /// Turn on multicast and gossip scouting (off by default: no traffic beyond the
    /// named endpoints).
    #[arg(
        id = "zenoh_scouting",
        long = "zenoh-scouting",
        env = "FARSIGHT_ZENOH_SCOUTING"
    )]
    pub scouting: bool,
    /// Set any zenoh setting: `KEY=JSON5`, e.g. `transport/unicast/max_links=2`
    /// (repeatable; applied last).
    #[arg(id = "zenoh_set", long = "zenoh-set", value_name = "KEY=JSON5")]
    pub overrides: Vec<String>,
}

/// A zenoh configuration that could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ZenohConfigError {
    /// The config file could not be read or parsed.
    #[error("zenoh config file {path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Zenoh's message.
        reason: String,
    },
    /// A setting was refused by zenoh.
    #[error("zenoh setting `{key}` = `{value}`: {reason}")]
    Setting {
        /// The configuration key, e.g. `connect/endpoints`.
        key: String,
        /// The JSON5 value given.
        value: String,
        /// Zenoh's message.
        reason: String,
    },
    /// A `--zenoh-set` without `=`.
    #[error("expected KEY=JSON5, got `{0}`")]
    NotAnAssignment(String),
}

fn insert(config: &mut Config, key: &str, value: String) -> Result<(), ZenohConfigError> {
    config
        .insert_json5(key, &value)
        .map_err(|e| ZenohConfigError::Setting {
            key: key.to_owned(),
            value,
            reason: e.to_string(),
        })
}

fn json_strings(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

/// Builds the session configuration: the file (or zenoh's defaults), then the mode
/// (`args.mode`, else `default_mode` when no file is given), the endpoints
/// (`args.listen`, else `default_listen` when no file is given; `args.connect`),
/// scouting (off unless `args.scouting`), then `args.overrides` in order.
pub fn build_config(
    args: &ZenohArgs,
    default_mode: ZenohMode,
    default_listen: &[&str],
) -> Result<Config, ZenohConfigError> {
    let mut config = match &args.config_file {
        Some(path) => Config::from_file(path).map_err(|e| ZenohConfigError::File {
            path: path.clone(),
            reason: e.to_string(),
        })?,
        None => Config::default(),
    };
    let from_file = args.config_file.is_some();
    if let Some(mode) = args.mode.or((!from_file).then_some(default_mode)) {
        insert(&mut config, "mode", format!("\"{}\"", mode.as_str()))?;
    }
    if !args.connect.is_empty() {
        insert(
            &mut config,
            "connect/endpoints",
            json_strings(&args.connect),
        )?;
    }
    let listen: Vec<String> = if !args.listen.is_empty() {
        args.listen.clone()
    } else if !from_file {
        default_listen.iter().map(|s| s.to_string()).collect()
    } else {
        Vec::new()
    };
    if !listen.is_empty() || !from_file {
        insert(&mut config, "listen/endpoints", json_strings(&listen))?;
    }
    let scouting = if args.scouting { "true" } else { "false" };
    insert(&mut config, "scouting/multicast/enabled", scouting.into())?;
    insert(&mut config, "scouting/gossip/enabled", scouting.into())?;
    for assignment in &args.overrides {
        let (key, value) = assignment
            .split_once('=')
            .ok_or_else(|| ZenohConfigError::NotAnAssignment(assignment.clone()))?;
        insert(&mut config, key.trim(), value.trim().to_owned())?;
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json(config: &Config, key: &str) -> String {
        config.get_json(key).unwrap()
    }

    #[test]
    fn defaults_are_loopback_with_scouting_off() {
        let config = build_config(
            &ZenohArgs::default(),
            ZenohMode::Peer,
            &["tcp/127.0.0.1:7447"],
        )
        .unwrap();
        assert_eq!(json(&config, "mode"), "\"peer\"");
        assert_eq!(
            json(&config, "listen/endpoints"),
            "[\"tcp/127.0.0.1:7447\"]"
        );
        assert_eq!(json(&config, "scouting/multicast/enabled"), "false");
        assert_eq!(json(&config, "scouting/gossip/enabled"), "false");
    }

    #[test]
    fn flags_then_overrides_apply_in_order() {
        let args = ZenohArgs {
            mode: Some(ZenohMode::Client),
            connect: vec!["tcp/127.0.0.1:17447".into()],
            scouting: true,
            overrides: vec!["scouting/gossip/enabled=false".into()],
            ..ZenohArgs::default()
        };
        let config = build_config(&args, ZenohMode::Peer, &[]).unwrap();
        assert_eq!(json(&config, "mode"), "\"client\"");
        assert_eq!(
            json(&config, "connect/endpoints"),
            "[\"tcp/127.0.0.1:17447\"]"
        );
        assert_eq!(json(&config, "scouting/multicast/enabled"), "true");
        assert_eq!(json(&config, "scouting/gossip/enabled"), "false");
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let bad_key = ZenohArgs {
            overrides: vec!["no/such/key=1".into()],
            ..ZenohArgs::default()
        };
        assert!(matches!(
            build_config(&bad_key, ZenohMode::Peer, &[]),
            Err(ZenohConfigError::Setting { .. })
        ));
        let no_eq = ZenohArgs {
            overrides: vec!["mode".into()],
            ..ZenohArgs::default()
        };
        assert!(matches!(
            build_config(&no_eq, ZenohMode::Peer, &[]),
            Err(ZenohConfigError::NotAnAssignment(_))
        ));
        let missing = ZenohArgs {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..ZenohArgs::default()
        };
        assert!(matches!(
            build_config(&missing, ZenohMode::Peer, &[]),
            Err(ZenohConfigError::File { .. })
        ));
    }

    #[test]
    fn a_config_file_keeps_its_endpoints_but_not_its_scouting() {
        let path =
            std::env::temp_dir().join(format!("farsight-zenoh-{}.json5", std::process::id()));
        std::fs::write(
            &path,
            r#"{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:27447"] },
                 scouting: { multicast: { enabled: true } } }"#,
        )
        .unwrap();
        let args = ZenohArgs {
            config_file: Some(path.clone()),
            ..ZenohArgs::default()
        };
        let config = build_config(&args, ZenohMode::Peer, &["tcp/127.0.0.1:7447"]).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(json(&config, "mode"), "\"router\"");
        assert_eq!(
            json(&config, "listen/endpoints"),
            "[\"tcp/127.0.0.1:27447\"]"
        );
        assert_eq!(json(&config, "scouting/multicast/enabled"), "false");
    }
}
