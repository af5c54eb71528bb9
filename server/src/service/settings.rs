//! The one table of `farsight-server serve`'s settings.
//!
//! Each row of the `settings!` invocation below names a setting once: its TOML key
//! (also the field of [`ConfigLayer`]), type, command-line flag, `FARSIGHT_*` environment
//! variable, documented default, range and one-line doc. Everything else is derived from
//! it:
//!
//! - [`ConfigLayer`], one layer of configuration (the TOML file, or flags and environment)
//!   with every field optional, its serde form (the file; `--print-config`), and
//!   [`ConfigLayer::over`], the precedence flag > environment > file > default;
//! - [`SettingArgs`], the clap flags of `serve` (each with its environment twin), which
//!   also records where each value came from ([`Origin`]);
//! - [`ConfigLayer::check_ranges`], the start-up check of every numeric setting against
//!   its range, whose error names the setting and its origin (flag, variable, or file and
//!   key);
//! - [`SETTINGS`], the descriptors, and [`markdown_table`], the settings table of
//!   docs/SETTINGS.md (`farsight-server serve --print-settings-table`; a test keeps the
//!   document in step).
//!
//! What a setting *means* — defaults computed from other settings, the security rule,
//! the conversion to the running [`ServiceConfig`](super::ServiceConfig) — is
//! [`ConfigLayer::resolve`](super::config), in `config.rs`.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use clap::parser::ValueSource;
use clap::{Arg, ArgAction, ArgMatches, Command, FromArgMatches};
use farsight_proto::{ParamError, Params};
use farsight_zenoh_config::{ZenohConfigError, ZenohMode};
use serde::{Deserialize, Serialize};

/// Where a setting's value came from, for error messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// A command-line flag (`--workers`).
    Flag(&'static str),
    /// An environment variable (`FARSIGHT_WORKERS`).
    Env(&'static str),
    /// A key of the TOML file.
    File {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
    },
    /// The setting's default.
    Default,
    /// A value set in code (a [`ConfigLayer`] built by hand, as tests and embedders do).
    Given,
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Origin::Flag(flag) => write!(f, "flag {flag}"),
            Origin::Env(var) => write!(f, "environment variable {var}"),
            Origin::File { path, key } => write!(f, "key `{key}` of {}", path.display()),
            Origin::Default => f.write_str("its default"),
            Origin::Given => f.write_str("the configuration"),
        }
    }
}

/// Where each set value of a [`ConfigLayer`] came from, by setting name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Origins(BTreeMap<&'static str, Origin>);

impl Origins {
    /// The origin of `setting` ([`Origin::Given`] when none was recorded).
    pub fn of(&self, setting: &str) -> Origin {
        self.0.get(setting).cloned().unwrap_or(Origin::Given)
    }

    /// Records the origin of `setting`.
    pub fn set(&mut self, setting: &'static str, origin: Origin) {
        self.0.insert(setting, origin);
    }
}

/// How a setting is given on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `--flag VALUE`.
    Value,
    /// `--flag` without a value: sets `true` (its variable takes `true` or `false`).
    Switch,
    /// `--flag A,B` or `--flag A --flag B`; the variable is comma-separated.
    List,
    /// `--flag A --flag B`: repeatable, values may hold commas.
    Repeated,
}

/// One row of the settings table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Setting {
    /// The TOML key (and [`ConfigLayer`] field).
    pub name: &'static str,
    /// The flag, with its dashes (`--workers`).
    pub flag: &'static str,
    /// The environment variable, if it has one.
    pub env: Option<&'static str>,
    /// The flag's value name in `--help`.
    pub value_name: &'static str,
    /// How the flag takes its value.
    pub kind: Kind,
    /// The value's type, as a person reads it.
    pub ty: &'static str,
    /// The default, as documented.
    pub default: &'static str,
    /// The accepted values of a numeric setting, inclusive.
    pub range: Option<(u64, u64)>,
    /// One line on what it does.
    pub doc: &'static str,
}

impl Setting {
    /// The one-line doc, trimmed.
    pub fn doc(&self) -> &'static str {
        self.doc.trim()
    }

    /// The flag's `--help` text: the doc, the range and the default.
    fn help(&self) -> String {
        let range = self
            .range
            .map_or(String::new(), |(lo, hi)| format!(", in {lo}..={hi}"));
        format!("{}{range} [default: {}]", self.doc(), self.default)
    }

    /// The flag as a clap argument (its id is the setting's name).
    fn arg(&self) -> Arg {
        let long = self.flag.trim_start_matches("--");
        let mut arg = Arg::new(self.name).long(long).help(self.help());
        if let Some(env) = self.env {
            arg = arg.env(env);
        }
        match self.kind {
            // A derived `bool` flag's parser: the variable takes `true` or `false`.
            Kind::Switch => arg
                .action(ArgAction::SetTrue)
                .value_parser(clap::value_parser!(bool)),
            Kind::Value => arg.action(ArgAction::Set).value_name(self.value_name),
            Kind::List => arg
                .action(ArgAction::Append)
                .value_name(self.value_name)
                .value_delimiter(',')
                .value_parser(clap::value_parser!(String)),
            Kind::Repeated => arg
                .action(ArgAction::Append)
                .value_name(self.value_name)
                .value_parser(clap::value_parser!(String)),
        }
    }

    /// Where a value given on the command line or in the environment came from.
    fn origin(&self, matches: &ArgMatches) -> Origin {
        match (matches.value_source(self.name), self.env) {
            (Some(ValueSource::EnvVariable), Some(env)) => Origin::Env(env),
            _ => Origin::Flag(self.flag),
        }
    }
}

/// A value read by clap as `C` and kept in a [`ConfigLayer`] as `Self`.
trait FromClap<C> {
    fn from_clap(value: &C) -> Self;
}

impl<T: Clone> FromClap<T> for T {
    fn from_clap(value: &T) -> T {
        value.clone()
    }
}

/// `--zenoh-mode` is parsed as the enum (its possible values in `--help` and in clap's
/// error), and kept as its name, as the file spells it.
impl FromClap<ZenohMode> for String {
    fn from_clap(value: &ZenohMode) -> String {
        value.as_str().to_owned()
    }
}

/// The settings table: generates [`ConfigLayer`], [`SETTINGS`] and [`SettingArgs`].
///
/// A row: `/// doc` then `name: Type, Kind { flag, env, value, default, range }`, where
/// `Kind` is a [`Kind`] variant (`Value(ClapType)` when clap parses another type than the
/// file holds), `env` a string or `none`, `range` `[lo, hi]` (inclusive) or `none`.
macro_rules! settings {
    (@env none) => { None };
    (@env $env:literal) => { Some($env) };
    (@range none) => { None };
    (@range [$lo:expr, $hi:expr]) => { Some(($lo as u64, $hi as u64)) };
    (@arg $arg:expr, Value, $ty:ty) => { $arg.value_parser(clap::value_parser!($ty)) };
    (@arg $arg:expr, Value, $ty:ty, $clap:ty) => { $arg.value_parser(clap::value_parser!($clap)) };
    (@arg $arg:expr, $kind:ident, $ty:ty) => { $arg };
    (@get $m:ident, $id:expr, Value, $ty:ty) => { $m.get_one::<$ty>($id).cloned() };
    (@get $m:ident, $id:expr, Value, $ty:ty, $clap:ty) => {
        $m.get_one::<$clap>($id).map(<$ty as FromClap<$clap>>::from_clap)
    };
    (@get $m:ident, $id:expr, Switch, $ty:ty) => { $m.get_flag($id).then_some(true) };
    (@get $m:ident, $id:expr, $kind:ident, $ty:ty) => {
        $m.get_many::<String>($id).map(|values| values.cloned().collect())
    };
    (@check $layer:ident, $name:ident, none) => {};
    (@check $layer:ident, $name:ident, [$lo:expr, $hi:expr]) => {
        if let Some(value) = $layer.$name {
            let (lo, hi) = ($lo as u64, $hi as u64);
            if !(lo..=hi).contains(&(value as u64)) {
                return Err($layer.invalid(
                    stringify!($name),
                    format!("{value} is not in {lo}..={hi}"),
                ));
            }
        }
    };
    ($(
        #[doc = $doc:literal]
        $name:ident: $ty:ty, $kind:ident $(($clap:ty))? {
            flag: $flag:literal,
            env: $env:tt,
            value: $value_name:literal,
            default: $default:literal,
            range: $range:tt $(,)?
        }
    )*) => {
        /// One layer of configuration (the TOML file, or the flags and environment):
        /// every setting of [`SETTINGS`] optional, and the `[params]` table.
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct ConfigLayer {
            $(
                #[doc = $doc]
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $name: Option<$ty>,
            )*
            /// Pipeline parameters (`[params]`; `--set` on the command line).
            #[serde(skip_serializing_if = "Option::is_none")]
            pub params: Option<Params>,
            /// Where each set value came from (not part of the file).
            #[serde(skip)]
            pub origins: Origins,
        }

        /// Every setting of `serve`, in the order of docs/SETTINGS.md's table and of the file
        /// `--print-config` writes.
        pub const SETTINGS: &[Setting] = &[$(
            Setting {
                name: stringify!($name),
                flag: $flag,
                env: settings!(@env $env),
                value_name: $value_name,
                kind: Kind::$kind,
                ty: type_name(stringify!($ty)),
                default: $default,
                range: settings!(@range $range),
                doc: $doc,
            },
        )*];

        impl ConfigLayer {
            /// This layer over `lower`: each setting from `self` when set, else from
            /// `lower`, with its origin.
            pub fn over(self, lower: ConfigLayer) -> ConfigLayer {
                let mut origins = lower.origins;
                $(
                    if self.$name.is_some() {
                        origins.set(stringify!($name), self.origins.of(stringify!($name)));
                    }
                )*
                ConfigLayer {
                    $( $name: self.$name.or(lower.$name), )*
                    params: self.params.or(lower.params),
                    origins,
                }
            }

            /// Records `origin(key)` as the origin of every set value.
            fn mark(&mut self, origin: impl Fn(&'static str) -> Origin) {
                $(
                    if self.$name.is_some() {
                        self.origins.set(stringify!($name), origin(stringify!($name)));
                    }
                )*
            }

            /// Checks every set numeric setting against its range.
            pub fn check_ranges(&self) -> Result<(), ConfigError> {
                let layer = self;
                $( settings!(@check layer, $name, $range); )*
                Ok(())
            }
        }

        impl SettingArgs {
            fn read(matches: &ArgMatches) -> ConfigLayer {
                let mut layer = ConfigLayer::default();
                $(
                    layer.$name = settings!(@get matches, stringify!($name), $kind, $ty $(, $clap)?);
                )*
                for setting in SETTINGS {
                    if matches.value_source(setting.name).is_some_and(|s| s != ValueSource::DefaultValue) {
                        layer.origins.set(setting.name, setting.origin(matches));
                    }
                }
                layer
            }
        }

        impl clap::Args for SettingArgs {
            fn augment_args(cmd: Command) -> Command {
                let mut rows = SETTINGS.iter();
                let mut next = || rows.next().expect("a row of SETTINGS a setting").arg();
                // A switch keeps its `bool` parser; a value parses its type.
                cmd $( .arg(settings!(@arg next(), $kind, $ty $(, $clap)?)) )*
            }

            fn augment_args_for_update(cmd: Command) -> Command {
                Self::augment_args(cmd)
            }
        }
    };
}

/// A Rust type as the settings table names it.
const fn type_name(rust: &'static str) -> &'static str {
    match rust.as_bytes() {
        b"SocketAddr" => "address",
        b"usize" | b"u64" | b"u32" | b"u8" => "integer",
        b"bool" => "bool",
        b"PathBuf" => "path",
        b"String" => "string",
        _ => "list of strings",
    }
}

settings! {
    /// HTTP listen address (port 0 picks a free one).
    http_addr: SocketAddr, Value {
        flag: "--http-addr", env: "FARSIGHT_HTTP_ADDR", value: "ADDR",
        default: "127.0.0.1:8080", range: none,
    }
    /// Worker threads: frames processed at once.
    workers: usize, Value {
        flag: "--workers", env: "FARSIGHT_WORKERS", value: "N",
        default: "number of cores, at most 256", range: [1, 256],
    }
    /// Frames that may wait for a worker; a full queue answers 503 before reading the body.
    queue_capacity: usize, Value {
        flag: "--queue-capacity", env: "FARSIGHT_QUEUE_CAPACITY", value: "N",
        default: "4 x workers", range: [1, 65_536],
    }
    /// Largest request body (multipart included) or Zenoh payload, bytes (413 above).
    max_body_bytes: usize, Value {
        flag: "--max-body-bytes", env: "FARSIGHT_MAX_BODY_BYTES", value: "BYTES",
        default: "33554432 (32 MiB)", range: [1024, 1u64 << 30],
    }
    /// Largest image, pixels (413 above).
    max_pixels: u64, Value {
        flag: "--max-pixels", env: "FARSIGHT_MAX_PIXELS", value: "PIXELS",
        default: "16777216 (4096 x 4096)", range: [1, 1u64 << 26],
    }
    /// Most working memory one frame may need, MiB (413 above, known before decoding).
    frame_memory_mib: u64, Value {
        flag: "--frame-memory-mib", env: "FARSIGHT_FRAME_MEMORY_MIB", value: "MIB",
        default: "2048", range: [16, 65_536],
    }
    /// Time limit of one HTTP request or Zenoh query, ms (504 above).
    request_timeout_ms: u64, Value {
        flag: "--request-timeout-ms", env: "FARSIGHT_REQUEST_TIMEOUT_MS", value: "MS",
        default: "30000", range: [100, 600_000],
    }
    /// File of accepted bearer tokens, one a line (`#` comments); none: no authentication.
    api_token_file: PathBuf, Value {
        flag: "--api-token-file", env: "FARSIGHT_API_TOKEN_FILE", value: "FILE",
        default: "none", range: none,
    }
    /// Serve a non-loopback HTTP address or Zenoh listener without authentication.
    allow_unauthenticated: bool, Switch {
        flag: "--allow-unauthenticated", env: "FARSIGHT_ALLOW_UNAUTHENTICATED", value: "",
        default: "false", range: none,
    }
    /// Open the embedded Zenoh session.
    zenoh_enabled: bool, Value {
        flag: "--zenoh-enabled", env: "FARSIGHT_ZENOH_ENABLED", value: "BOOL",
        default: "true", range: none,
    }
    /// Zenoh session mode: peer, client or router.
    zenoh_mode: String, Value(ZenohMode) {
        flag: "--zenoh-mode", env: "FARSIGHT_ZENOH_MODE", value: "MODE",
        default: "peer (a zenoh_config file's own, if it names one)", range: none,
    }
    /// Zenoh endpoints to connect to, e.g. a router's `tcp/127.0.0.1:7447`.
    zenoh_connect: Vec<String>, List {
        flag: "--zenoh-connect", env: "FARSIGHT_ZENOH_CONNECT", value: "ENDPOINT",
        default: "none", range: none,
    }
    /// Zenoh endpoints to listen on.
    zenoh_listen: Vec<String>, List {
        flag: "--zenoh-listen", env: "FARSIGHT_ZENOH_LISTEN", value: "ENDPOINT",
        default: "tcp/127.0.0.1:7447 without zenoh_connect or zenoh_config, else none",
        range: none,
    }
    /// A zenoh configuration file (JSON5): any zenoh setting (TLS, user/password, ACL).
    zenoh_config: PathBuf, Value {
        flag: "--zenoh-config", env: "FARSIGHT_ZENOH_CONFIG", value: "FILE",
        default: "none", range: none,
    }
    /// Multicast and gossip scouting.
    zenoh_scouting: bool, Switch {
        flag: "--zenoh-scouting", env: "FARSIGHT_ZENOH_SCOUTING", value: "",
        default: "false", range: none,
    }
    /// Any zenoh setting, `KEY=JSON5` (repeatable; applied last).
    zenoh_set: Vec<String>, Repeated {
        flag: "--zenoh-set", env: none, value: "KEY=JSON5",
        default: "none", range: none,
    }
    /// Parameters a frame's overrides may set (`''` on the command line: none).
    client_overrides: Vec<String>, List {
        flag: "--client-overrides", env: "FARSIGHT_CLIENT_OVERRIDES", value: "NAMES",
        default: "every parameter", range: none,
    }
    /// The vehicles this server takes over Zenoh, a key-expression chunk (`ugv-north-*`).
    zenoh_vehicles: String, Value {
        flag: "--zenoh-vehicles", env: "FARSIGHT_ZENOH_VEHICLES", value: "KEYEXPR",
        default: "every vehicle", range: none,
    }
    /// Most bytes of past models one vehicle keeps (parameter `memory`).
    memory_vehicle_bytes: usize, Value {
        flag: "--memory-vehicle-bytes", env: "FARSIGHT_MEMORY_VEHICLE_BYTES", value: "BYTES",
        default: "16777216 (16 MiB)", range: [1, 1u64 << 30],
    }
    /// Most bytes of past models all vehicles keep.
    memory_total_bytes: usize, Value {
        flag: "--memory-total-bytes", env: "FARSIGHT_MEMORY_TOTAL_BYTES", value: "BYTES",
        default: "536870912 (512 MiB)", range: [1, 1u64 << 36],
    }
    /// Seconds a past model, or a quiet vehicle's bank, is kept.
    memory_ttl_s: u64, Value {
        flag: "--memory-ttl-s", env: "FARSIGHT_MEMORY_TTL_S", value: "S",
        default: "300", range: [1, 86_400],
    }
    /// Most live-page (`GET /`) streams at once; 0 turns the page's data off.
    viewer_max: usize, Value {
        flag: "--viewer-max", env: "FARSIGHT_VIEWER_MAX", value: "N",
        default: "8", range: [0, 64],
    }
    /// JPEG quality of the live page's and recordings' overlays.
    viewer_jpeg_quality: u8, Value {
        flag: "--viewer-jpeg-quality", env: "FARSIGHT_VIEWER_JPEG_QUALITY", value: "Q",
        default: "75", range: [1, 100],
    }
    /// An MCAP file every processed frame is recorded to, finished on SIGINT/SIGTERM.
    record: PathBuf, Value {
        flag: "--record", env: "FARSIGHT_RECORD", value: "FILE.mcap",
        default: "none", range: none,
    }
    /// Most HTTP connections open at once; past it new ones wait.
    max_connections: usize, Value {
        flag: "--max-connections", env: "FARSIGHT_MAX_CONNECTIONS", value: "N",
        default: "512", range: [1, 65_536],
    }
    /// A request's head, and an idle keep-alive connection's next one, must come within it, ms.
    header_timeout_ms: u64, Value {
        flag: "--header-timeout-ms", env: "FARSIGHT_HEADER_TIMEOUT_MS", value: "MS",
        default: "10000", range: [100, 300_000],
    }
    /// After SIGTERM/SIGINT, how long `/readyz` answers 503 while serving goes on, ms.
    shutdown_drain_ms: u64, Value {
        flag: "--shutdown-drain-ms", env: "FARSIGHT_SHUTDOWN_DRAIN_MS", value: "MS",
        default: "1000", range: [0, 60_000],
    }
    /// The longest a shutdown may take, ms; then the process exits 1, frames unfinished.
    shutdown_timeout_ms: u64, Value {
        flag: "--shutdown-timeout-ms", env: "FARSIGHT_SHUTDOWN_TIMEOUT_MS", value: "MS",
        default: "30000", range: [1, 600_000],
    }
    /// Run the ROS 2 node over rmw_zenoh on the Zenoh session (needs Zenoh).
    ros2_enabled: bool, Value {
        flag: "--ros2-enabled", env: "FARSIGHT_ROS2_ENABLED", value: "BOOL",
        default: "false", range: none,
    }
    /// ROS 2 domain id.
    ros2_domain_id: u32, Value {
        flag: "--ros2-domain-id", env: "FARSIGHT_ROS2_DOMAIN_ID", value: "ID",
        default: "0 (`ROS_DOMAIN_ID` when set)", range: [0, 232],
    }
    /// ROS 2 namespace in front of each vehicle's, e.g. `/fleet`.
    ros2_namespace: String, Value {
        flag: "--ros2-namespace", env: "FARSIGHT_ROS2_NAMESPACE", value: "NS",
        default: "none: vehicles at the root", range: none,
    }
    /// Largest stamp difference of a left and right image taken as one pair, ms.
    ros2_stamp_tolerance_ms: u64, Value {
        flag: "--ros2-stamp-tolerance-ms", env: "FARSIGHT_ROS2_STAMP_TOLERANCE_MS", value: "MS",
        default: "0 (stamps equal)", range: [0, 1000],
    }
    /// Topic of the ground plane's transform (`tf2_msgs/TFMessage`), a full name.
    ros2_tf_topic: String, Value {
        flag: "--ros2-tf-topic", env: "FARSIGHT_ROS2_TF_TOPIC", value: "TOPIC",
        default: "/tf", range: none,
    }
    /// Publish the ROS 2 grid trinary: 0 free, 100 obstacle, -1 unknown (Nav2's defaults).
    ros2_trinary_costmap: bool, Value {
        flag: "--ros2-trinary-costmap", env: "FARSIGHT_ROS2_TRINARY_COSTMAP", value: "BOOL",
        default: "false", range: none,
    }
}

/// The setting named `name`.
pub fn setting(name: &str) -> Option<&'static Setting> {
    SETTINGS.iter().find(|s| s.name == name)
}

impl ConfigLayer {
    /// Reads a TOML file; each value's origin is the file and its key.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::File {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        let mut layer: ConfigLayer = toml::from_str(&text).map_err(|e| ConfigError::File {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        layer.mark(|key| Origin::File {
            path: path.to_owned(),
            key,
        });
        Ok(layer)
    }

    /// The error of a bad value of `setting`, naming where it came from.
    pub fn invalid(&self, setting: &'static str, reason: impl Into<String>) -> ConfigError {
        ConfigError::Setting {
            setting,
            origin: self.origins.of(setting),
            reason: reason.into(),
        }
    }
}

/// The flags of every setting in [`SETTINGS`] (each with its environment variable), as
/// one layer of configuration.
#[derive(Debug, Clone, Default)]
pub struct SettingArgs(pub ConfigLayer);

impl FromArgMatches for SettingArgs {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        Ok(SettingArgs(Self::read(matches)))
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

/// The `[params]` row of docs/SETTINGS.md's table, which is no setting of [`SETTINGS`].
const PARAMS_ROW: &str = "| `[params]` table | `--set KEY=VALUE` | — | `Params` defaults | \
                          each parameter's | pipeline parameters (`GET /v1/params`) |";

/// docs/SETTINGS.md's settings table (Markdown), from [`SETTINGS`].
pub fn markdown_table() -> String {
    let mut out = String::from(
        "| setting (TOML key) | flag | environment | default | range | what |\n\
         |---|---|---|---|---|---|\n",
    );
    for s in SETTINGS {
        let flag = match s.kind {
            Kind::Switch => format!("`{}`", s.flag),
            _ => format!("`{} {}`", s.flag, s.value_name),
        };
        let env = s.env.map_or("—".to_owned(), |e| format!("`{e}`"));
        let range = s
            .range
            .map_or("—".to_owned(), |(lo, hi)| format!("{lo}..={hi}"));
        out.push_str(&format!(
            "| `{}` ({}) | {flag} | {env} | {} | {range} | {} |\n",
            s.name,
            s.ty,
            s.default,
            s.doc()
        ));
    }
    out.push_str(PARAMS_ROW);
    out.push('\n');
    out
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A file could not be read or parsed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A setting's value out of its range, or otherwise unusable.
    #[error("invalid {setting} (from {origin}): {reason}")]
    Setting {
        /// The setting's name (its TOML key).
        setting: &'static str,
        /// Where the value came from.
        origin: Origin,
        /// What is wrong with it.
        reason: String,
    },
    /// A path that TOML cannot hold (`--print-config`).
    #[error(
        "cannot print {setting} = {}: the path is not UTF-8, which a TOML file cannot hold",
        path.display()
    )]
    NotUtf8 {
        /// The setting's name.
        setting: &'static str,
        /// The path.
        path: PathBuf,
    },
    /// A bad pipeline parameter.
    #[error(transparent)]
    Params(#[from] ParamError),
    /// The security rule.
    #[error(
        "refusing to serve {0} without an API token: give --api-token-file, bind a loopback \
         address, or pass --allow-unauthenticated"
    )]
    Unauthenticated(SocketAddr),
    /// The zenoh configuration could not be built.
    #[error(transparent)]
    Zenoh(#[from] ZenohConfigError),
    /// The security rule, for Zenoh listeners.
    #[error(
        "refusing to listen on {} without Zenoh authentication{}: set a user/password \
         dictionary (transport/auth/usrpwd/dictionary_file) or mutual TLS in --zenoh-config, \
         listen on a loopback address, or pass --allow-unauthenticated",
        listeners.join(", "),
        empty_dictionary.as_ref().map_or(String::new(), |path| format!(
            " (the user/password dictionary {} holds no user, so zenoh checks nobody)",
            path.display()
        ))
    )]
    ZenohUnauthenticated {
        /// The listeners other hosts could reach unchecked.
        listeners: Vec<String>,
        /// The dictionary file named, when it holds no user.
        empty_dictionary: Option<PathBuf>,
    },
    /// The Zenoh user/password dictionary named cannot be read.
    #[error("the zenoh user/password dictionary {}: {source}", path.display())]
    ZenohDictionary {
        /// The file named.
        path: PathBuf,
        /// Why it cannot be read.
        source: std::io::Error,
    },
}

#[cfg(test)]
mod tests {
    use clap::Parser;
    use farsight_zenoh_config::ZenohArgs;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        settings: SettingArgs,
    }

    fn parse(args: &[&str]) -> Result<ConfigLayer, clap::Error> {
        let argv = std::iter::once("farsight-server").chain(args.iter().copied());
        Ok(Cli::try_parse_from(argv)?.settings.0)
    }

    #[test]
    fn every_numeric_setting_has_a_range() {
        for s in SETTINGS {
            assert_eq!(s.ty == "integer", s.range.is_some(), "{}", s.name);
            if let Some((lo, hi)) = s.range {
                assert!(lo <= hi, "{}", s.name);
            }
        }
    }

    #[test]
    fn every_setting_is_spelled_alike_as_key_flag_and_variable() {
        for s in SETTINGS {
            assert_eq!(s.flag, format!("--{}", s.name.replace('_', "-")));
            let env = format!("FARSIGHT_{}", s.name.to_ascii_uppercase());
            // `--zenoh-set` has no variable (zenoh settings hold commas).
            assert_eq!(s.env, (s.name != "zenoh_set").then_some(env.as_str()));
            assert!(!s.doc().is_empty() && !s.default.is_empty(), "{}", s.name);
        }
    }

    /// The replay flattens the shared `ZenohArgs`; the server's zenoh settings must keep
    /// their flags and variables.
    #[test]
    fn the_zenoh_settings_are_spelled_as_the_shared_zenoh_args() {
        let cmd = <ZenohArgs as clap::Args>::augment_args(Command::new("x"));
        let mut seen = 0;
        for arg in cmd.get_arguments() {
            let id = arg.get_id().as_str();
            let s = setting(id).unwrap_or_else(|| panic!("no setting {id}"));
            assert_eq!(arg.get_long(), Some(s.flag.trim_start_matches("--")));
            assert_eq!(arg.get_env().and_then(|e| e.to_str()), s.env, "{id}");
            seen += 1;
        }
        assert_eq!(seen, 6);
    }

    #[test]
    fn flags_fill_the_layer_and_record_their_origin() {
        let layer = parse(&[
            "--workers",
            "3",
            "--zenoh-mode",
            "client",
            "--zenoh-connect",
            "tcp/127.0.0.1:1,tcp/127.0.0.1:2",
            "--zenoh-set",
            "a/b=[1,2]",
            "--allow-unauthenticated",
            "--client-overrides",
            "",
        ])
        .unwrap();
        assert_eq!(layer.workers, Some(3));
        assert_eq!(layer.zenoh_mode.as_deref(), Some("client"));
        assert_eq!(
            layer.zenoh_connect.as_deref(),
            Some(&["tcp/127.0.0.1:1".to_owned(), "tcp/127.0.0.1:2".to_owned()][..])
        );
        assert_eq!(
            layer.zenoh_set.as_deref(),
            Some(&["a/b=[1,2]".to_owned()][..])
        );
        assert_eq!(layer.allow_unauthenticated, Some(true));
        assert_eq!(
            layer.zenoh_scouting, None,
            "an absent switch leaves the file's"
        );
        assert_eq!(layer.client_overrides, Some(vec![String::new()]));
        assert_eq!(layer.origins.of("workers"), Origin::Flag("--workers"));
        assert_eq!(layer.origins.of("http_addr"), Origin::Given);
        assert!(parse(&["--zenoh-mode", "bridge"]).is_err());
        assert!(parse(&["--workers", "x"]).is_err());
    }

    #[test]
    fn an_out_of_range_flag_is_named_with_its_flag() {
        let layer = parse(&["--workers", "20000"]).unwrap();
        let e = layer.check_ranges().unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid workers (from flag --workers): 20000 is not in 1..=256"
        );
    }

    #[test]
    fn the_file_layer_gives_way_to_flags_and_keeps_its_origins() {
        let path =
            std::env::temp_dir().join(format!("farsight-{}-origins.toml", std::process::id()));
        std::fs::write(&path, "workers = 3\nmax_body_bytes = 0\n").unwrap();
        let file = ConfigLayer::from_file(&path);
        std::fs::remove_file(&path).unwrap();
        let layer = parse(&["--workers", "2"]).unwrap().over(file.unwrap());
        assert_eq!(layer.workers, Some(2));
        assert_eq!(layer.origins.of("workers"), Origin::Flag("--workers"));
        let e = layer.check_ranges().unwrap_err().to_string();
        assert!(
            e.contains("max_body_bytes") && e.contains(&format!("of {}", path.display())),
            "{e}"
        );
    }

    /// docs/SETTINGS.md's table is [`markdown_table`]; on a change, regenerate it with
    /// `FARSIGHT_BLESS=1 cargo test -p farsight-server --lib settings` (or paste
    /// `farsight-server serve --print-settings-table` between the markers).
    #[test]
    fn settings_doc_holds_the_generated_settings_table() {
        const BEGIN: &str =
            "<!-- settings table: generated, see server/src/service/settings.rs -->\n";
        const END: &str = "<!-- end of settings table -->";
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/SETTINGS.md");
        let doc = std::fs::read_to_string(&path).unwrap();
        let start = doc
            .find(BEGIN)
            .expect("docs/SETTINGS.md's settings table begins")
            + BEGIN.len();
        let end = start
            + doc[start..]
                .find(END)
                .expect("docs/SETTINGS.md's settings table ends");
        let table = markdown_table();
        if doc[start..end] != table {
            if std::env::var_os("FARSIGHT_BLESS").is_some() {
                let updated = format!("{}{table}{}", &doc[..start], &doc[end..]);
                std::fs::write(&path, updated).unwrap();
            } else {
                panic!(
                    "docs/SETTINGS.md's settings table is not the table of settings.rs: run \
                     `FARSIGHT_BLESS=1 cargo test -p farsight-server --lib settings`"
                );
            }
        }
    }
}
