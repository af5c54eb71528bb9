//! Service configuration: one set of names for flags, `FARSIGHT_*` environment variables
//! and the TOML file.
//!
//! | TOML key | flag | environment | default |
//! |---|---|---|---|
//! | `http_addr` | `--http-addr` | `FARSIGHT_HTTP_ADDR` | `127.0.0.1:8080` |
//! | `workers` | `--workers` | `FARSIGHT_WORKERS` | number of cores |
//! | `queue_capacity` | `--queue-capacity` | `FARSIGHT_QUEUE_CAPACITY` | `4 x workers` |
//! | `max_body_bytes` | `--max-body-bytes` | `FARSIGHT_MAX_BODY_BYTES` | `33554432` (32 MiB) |
//! | `max_pixels` | `--max-pixels` | `FARSIGHT_MAX_PIXELS` | `16777216` (4096 x 4096) per image; at most `67108864` |
//! | `frame_memory_mib` | `--frame-memory-mib` | `FARSIGHT_FRAME_MEMORY_MIB` | `2048`: working memory one frame may need (413 above, before decoding); in `16..=65536` |
//! | `request_timeout_ms` | `--request-timeout-ms` | `FARSIGHT_REQUEST_TIMEOUT_MS` | `30000` |
//! | `api_token_file` | `--api-token-file` | `FARSIGHT_API_TOKEN_FILE` | none (no auth) |
//! | `allow_unauthenticated` | `--allow-unauthenticated` | `FARSIGHT_ALLOW_UNAUTHENTICATED` | `false` |
//! | `zenoh_enabled` | `--zenoh-enabled` | `FARSIGHT_ZENOH_ENABLED` | `true` |
//! | `zenoh_mode` | `--zenoh-mode` | `FARSIGHT_ZENOH_MODE` | `peer` |
//! | `zenoh_connect` | `--zenoh-connect` | `FARSIGHT_ZENOH_CONNECT` | none |
//! | `zenoh_listen` | `--zenoh-listen` | `FARSIGHT_ZENOH_LISTEN` | `tcp/127.0.0.1:7447` without `zenoh_connect`, else none |
//! | `zenoh_config` | `--zenoh-config` | `FARSIGHT_ZENOH_CONFIG` | none |
//! | `zenoh_scouting` | `--zenoh-scouting` | `FARSIGHT_ZENOH_SCOUTING` | `false` |
//! | `zenoh_set` | `--zenoh-set` | — | none |
//! | `client_overrides` | `--client-overrides` | `FARSIGHT_CLIENT_OVERRIDES` | every parameter |
//! | `zenoh_vehicles` | `--zenoh-vehicles` | `FARSIGHT_ZENOH_VEHICLES` | none: every vehicle |
//! | `memory_vehicle_bytes` | `--memory-vehicle-bytes` | `FARSIGHT_MEMORY_VEHICLE_BYTES` | `16777216` (16 MiB); at most `1073741824` |
//! | `memory_total_bytes` | `--memory-total-bytes` | `FARSIGHT_MEMORY_TOTAL_BYTES` | `536870912` (512 MiB); at most `68719476736` |
//! | `memory_ttl_s` | `--memory-ttl-s` | `FARSIGHT_MEMORY_TTL_S` | `300`; in `1..=86400` |
//! | `viewer_max` | `--viewer-max` | `FARSIGHT_VIEWER_MAX` | `8` live-page streams at once; at most `64` |
//! | `viewer_jpeg_quality` | `--viewer-jpeg-quality` | `FARSIGHT_VIEWER_JPEG_QUALITY` | `75`, in `1..=100` (the page's and recordings' overlays) |
//! | `record` | `--record` | `FARSIGHT_RECORD` | none; an MCAP file to write every frame to |
//! | `max_connections` | `--max-connections` | `FARSIGHT_MAX_CONNECTIONS` | `512` HTTP connections open at once; at most `65536` |
//! | `header_timeout_ms` | `--header-timeout-ms` | `FARSIGHT_HEADER_TIMEOUT_MS` | `10000`: a request's head, and an idle keep-alive connection's next one, must come within it; in `100..=300000` |
//! | `shutdown_drain_ms` | `--shutdown-drain-ms` | `FARSIGHT_SHUTDOWN_DRAIN_MS` | `1000`: after SIGTERM, `/readyz` answers 503 while serving goes on; at most `60000` |
//! | `shutdown_timeout_ms` | `--shutdown-timeout-ms` | `FARSIGHT_SHUTDOWN_TIMEOUT_MS` | `30000`: then the process exits (status 1) with frames unfinished; in `1..=600000` |
//! | `ros2_enabled` | `--ros2-enabled` | `FARSIGHT_ROS2_ENABLED` | `false`; the ROS 2 node (needs Zenoh) |
//! | `ros2_domain_id` | `--ros2-domain-id` | `FARSIGHT_ROS2_DOMAIN_ID` | `0`; at most `232` |
//! | `ros2_namespace` | `--ros2-namespace` | `FARSIGHT_ROS2_NAMESPACE` | none: vehicles at the root, `/<vehicle>/...` |
//! | `ros2_stamp_tolerance_ms` | `--ros2-stamp-tolerance-ms` | `FARSIGHT_ROS2_STAMP_TOLERANCE_MS` | `0` (stamps equal); at most `1000` |
//! | `[params]` table | `--set KEY=VALUE` | — | `Params` defaults |
//!
//! The file is named by `--config FILE` (`FARSIGHT_CONFIG`). Precedence: flag, then
//! environment, then file, then default. List-valued environment variables are
//! comma-separated.
//!
//! **Client overrides:** `client_overrides` lists the parameters a frame's `overrides` may
//! set (by name, as in `[params]`); a frame overriding any other is refused with 422
//! `unprocessable` before it is queued, on HTTP and Zenoh alike. The default allows every
//! parameter, each within the documented range of `farsight_proto::Params` (whose ceilings
//! bound a frame's work); a fleet server would rather allow only the ablation switches,
//! `client_overrides = ["labeling", "weighting"]`, or none, `client_overrides = []` (on the
//! command line `--client-overrides ''`). The `[params]` table and `--set` are the
//! operator's and are not restricted.
//! `zenoh_vehicles` is fixed sharding for operators: a key-expression chunk matched
//! against vehicle names (`ugv-north-*`; see [`super::vehicles::vehicles_filter`]). The server
//! subscribes to those vehicles only, and shares them by rendezvous hashing with the
//! other servers that take them (`super::fleet`).
//!
//! The `memory_*` keys bound the model memory (parameter `memory`; `farsight_core::model_bank`): the
//! bytes of past models one vehicle and all vehicles keep, and how long a model, or a
//! quiet vehicle's bank, is kept.
//!
//! **Security rule:** an HTTP address outside the loopback range without an API token is
//! refused unless `allow_unauthenticated` is set; so is a Zenoh listener outside the
//! loopback range that does not authenticate who connects (no user/password dictionary,
//! and for TLS listeners no mutual TLS; see
//! [`farsight_zenoh_config::unauthenticated_listeners`]). The Zenoh configuration
//! is built here once to check it, so a bad zenoh file or setting fails at start-up.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use farsight_proto::{ParamError, Params};
use farsight_zenoh_config::{
    ZenohArgs, ZenohConfigError, ZenohMode, build_config, dictionary_file, dictionary_users,
    unauthenticated_listeners,
};
use serde::{Deserialize, Serialize};

use farsight_core::model_bank::MemoryLimits;
use farsight_proto::ros2::names::Ros2Names;

use super::listener::ConnectionLimits;

/// The server's default HTTP address.
pub const DEFAULT_HTTP_ADDR: &str = "127.0.0.1:8080";
/// The server's default Zenoh listen endpoint (when it connects nowhere).
pub const DEFAULT_ZENOH_LISTEN: &str = "tcp/127.0.0.1:7447";
/// Default body limit, bytes.
pub const DEFAULT_MAX_BODY_BYTES: usize = 32 << 20;
/// Default request time limit, milliseconds.
pub const DEFAULT_REQUEST_TIMEOUT_MS: u64 = 30_000;
/// Ceiling of `max_pixels` (8192 x 8192): per-pixel buffers of a frame this large already
/// take gigabytes.
pub const MAX_PIXELS_CEILING: u64 = 1 << 26;
/// Default `frame_memory_mib` ([`farsight_core::pipeline::budget::DEFAULT_MAX_FRAME_BYTES`]).
pub const DEFAULT_FRAME_MEMORY_MIB: u64 =
    farsight_core::pipeline::budget::DEFAULT_MAX_FRAME_BYTES >> 20;
/// Ceiling of `frame_memory_mib` (64 GiB): each worker may need this much at once.
pub const FRAME_MEMORY_MIB_CEILING: u64 = 65_536;
/// Default `viewer_max`.
pub const DEFAULT_VIEWER_MAX: usize = 8;
/// Ceiling of `viewer_max`: each stream costs a connection and, per watched vehicle, one
/// overlay encoding per frame on the viewer's render thread.
pub const VIEWER_MAX_CEILING: usize = 64;

/// Default `max_connections`.
pub const DEFAULT_MAX_CONNECTIONS: usize = 512;
/// Ceiling of `max_connections` (each costs a task, buffers and a file descriptor).
pub const MAX_CONNECTIONS_CEILING: usize = 65_536;
/// Default `header_timeout_ms`.
pub const DEFAULT_HEADER_TIMEOUT_MS: u64 = 10_000;
/// Ceiling of `header_timeout_ms` (five minutes).
pub const HEADER_TIMEOUT_MS_CEILING: u64 = 300_000;
/// Default `shutdown_drain_ms`.
pub const DEFAULT_SHUTDOWN_DRAIN_MS: u64 = 1000;
/// Ceiling of `shutdown_drain_ms` (a minute).
pub const SHUTDOWN_DRAIN_MS_CEILING: u64 = 60_000;
/// Default `shutdown_timeout_ms`.
pub const DEFAULT_SHUTDOWN_TIMEOUT_MS: u64 = 30_000;
/// Ceiling of `shutdown_timeout_ms` (ten minutes).
pub const SHUTDOWN_TIMEOUT_MS_CEILING: u64 = 600_000;
/// Ceiling of `ros2_domain_id` (ROS 2's largest domain id).
pub const ROS2_DOMAIN_ID_CEILING: u32 = 232;
/// Ceiling of `ros2_stamp_tolerance_ms`: pairs further apart are not one exposure.
pub const ROS2_STAMP_TOLERANCE_MS_CEILING: u64 = 1000;

/// Ceiling of `memory_vehicle_bytes` (1 GiB).
pub const MEMORY_VEHICLE_BYTES_CEILING: usize = 1 << 30;
/// Ceiling of `memory_total_bytes` (64 GiB).
pub const MEMORY_TOTAL_BYTES_CEILING: usize = 1 << 36;
/// Ceiling of `memory_ttl_s` (a day).
pub const MEMORY_TTL_S_CEILING: u64 = 86_400;

/// One layer of configuration (file, or flags and environment); every field optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConfigLayer {
    /// HTTP listen address.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub http_addr: Option<SocketAddr>,
    /// Worker threads.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workers: Option<usize>,
    /// Frames that may wait for a worker.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue_capacity: Option<usize>,
    /// Largest request body, bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_body_bytes: Option<usize>,
    /// Largest image, pixels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_pixels: Option<u64>,
    /// Most working memory of one frame, MiB.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_memory_mib: Option<u64>,
    /// Request time limit, milliseconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request_timeout_ms: Option<u64>,
    /// File of bearer tokens, one a line (`#` comments).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub api_token_file: Option<PathBuf>,
    /// Allow a non-loopback HTTP address without tokens.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub allow_unauthenticated: Option<bool>,
    /// Open the Zenoh session.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_enabled: Option<bool>,
    /// Zenoh session mode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_mode: Option<String>,
    /// Zenoh endpoints to connect to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_connect: Option<Vec<String>>,
    /// Zenoh endpoints to listen on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_listen: Option<Vec<String>>,
    /// Zenoh configuration file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<PathBuf>,
    /// Multicast and gossip scouting.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_scouting: Option<bool>,
    /// Zenoh `KEY=JSON5` settings.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_set: Option<Vec<String>>,
    /// Parameters a frame's overrides may set (default: all).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client_overrides: Option<Vec<String>>,
    /// The vehicles this server takes (a key-expression chunk); all when unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_vehicles: Option<String>,
    /// Most bytes of past models one vehicle keeps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_vehicle_bytes: Option<usize>,
    /// Most bytes of past models all vehicles keep.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_total_bytes: Option<usize>,
    /// Seconds a past model, or a quiet vehicle's bank, is kept.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_ttl_s: Option<u64>,
    /// Most live-page streams at once.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub viewer_max: Option<usize>,
    /// JPEG quality of overlays (live page and recordings).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub viewer_jpeg_quality: Option<u8>,
    /// MCAP file every processed frame is recorded to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<PathBuf>,
    /// Most HTTP connections open at once.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_connections: Option<usize>,
    /// Longest wait for a request's head (and an idle connection's next), ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub header_timeout_ms: Option<u64>,
    /// After SIGTERM: how long `/readyz` answers 503 while serving goes on, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shutdown_drain_ms: Option<u64>,
    /// The longest a shutdown may take, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shutdown_timeout_ms: Option<u64>,
    /// Whether the ROS 2 node runs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2_enabled: Option<bool>,
    /// ROS 2 domain.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2_domain_id: Option<u32>,
    /// ROS 2 namespace in front of every vehicle's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2_namespace: Option<String>,
    /// Largest stamp difference of a left and right image taken as one pair, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2_stamp_tolerance_ms: Option<u64>,
    /// Pipeline parameters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<Params>,
}

macro_rules! merge_fields {
    ($high:ident, $low:ident; $($field:ident),*) => {
        ConfigLayer { $( $field: $high.$field.or($low.$field), )* }
    };
}

impl ConfigLayer {
    /// Reads a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::File {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        toml::from_str(&text).map_err(|e| ConfigError::File {
            path: path.to_owned(),
            reason: e.to_string(),
        })
    }

    /// This layer over `lower`: each field from `self` when set, else from `lower`.
    pub fn over(self, lower: ConfigLayer) -> ConfigLayer {
        let high = self;
        merge_fields!(high, lower; http_addr, workers, queue_capacity, max_body_bytes,
            max_pixels, frame_memory_mib, request_timeout_ms, api_token_file, allow_unauthenticated,
            zenoh_enabled, zenoh_mode, zenoh_connect, zenoh_listen, zenoh_config,
            zenoh_scouting, zenoh_set, client_overrides, zenoh_vehicles, memory_vehicle_bytes,
            memory_total_bytes, memory_ttl_s, viewer_max, viewer_jpeg_quality, record, max_connections,
            header_timeout_ms, shutdown_drain_ms,
            shutdown_timeout_ms, ros2_enabled, ros2_domain_id, ros2_namespace, ros2_stamp_tolerance_ms, params)
    }

    /// Fills the defaults, reads the token file and checks the security rule.
    pub fn resolve(self) -> Result<ServiceConfig, ConfigError> {
        let workers = self
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if workers == 0 {
            return Err(ConfigError::Invalid("workers must be at least 1".into()));
        }
        let queue_capacity = self.queue_capacity.unwrap_or(4 * workers);
        if queue_capacity == 0 {
            return Err(ConfigError::Invalid(
                "queue_capacity must be at least 1".into(),
            ));
        }
        let http_addr = match self.http_addr {
            Some(addr) => addr,
            None => DEFAULT_HTTP_ADDR.parse().expect("valid default address"),
        };
        let api_tokens = match &self.api_token_file {
            Some(path) => read_tokens(path)?,
            None => Vec::new(),
        };
        let allow_unauthenticated = self.allow_unauthenticated.unwrap_or(false);
        if !http_addr.ip().is_loopback() && api_tokens.is_empty() && !allow_unauthenticated {
            return Err(ConfigError::Unauthenticated(http_addr));
        }
        let params = self.params.unwrap_or_default();
        params.validate()?;
        let client_overrides = match self.client_overrides {
            Some(names) => {
                let names: Vec<String> = names.into_iter().filter(|n| !n.is_empty()).collect();
                if let Some(unknown) = names.iter().find(|n| !Params::NAMES.contains(&n.as_str())) {
                    return Err(ConfigError::Invalid(format!(
                        "client_overrides names `{unknown}`, which is no parameter"
                    )));
                }
                names
            }
            None => Params::NAMES.iter().map(|n| (*n).to_owned()).collect(),
        };
        let max_pixels = self
            .max_pixels
            .unwrap_or(farsight_proto::pixels::DEFAULT_MAX_PIXELS);
        if !(1..=MAX_PIXELS_CEILING).contains(&max_pixels) {
            return Err(ConfigError::Invalid(format!(
                "max_pixels {max_pixels} is not in 1..={MAX_PIXELS_CEILING}"
            )));
        }
        let frame_memory_mib = self.frame_memory_mib.unwrap_or(DEFAULT_FRAME_MEMORY_MIB);
        if !(16..=FRAME_MEMORY_MIB_CEILING).contains(&frame_memory_mib) {
            return Err(ConfigError::Invalid(format!(
                "frame_memory_mib {frame_memory_mib} is not in 16..={FRAME_MEMORY_MIB_CEILING}"
            )));
        }
        let memory = MemoryLimits {
            vehicle_bytes: self
                .memory_vehicle_bytes
                .unwrap_or(MemoryLimits::default().vehicle_bytes),
            total_bytes: self
                .memory_total_bytes
                .unwrap_or(MemoryLimits::default().total_bytes),
            ttl: self
                .memory_ttl_s
                .map_or(MemoryLimits::default().ttl, Duration::from_secs),
        };
        let ceiling = |key: &str, value: u64, hi: u64| {
            if (1..=hi).contains(&value) {
                Ok(())
            } else {
                Err(ConfigError::Invalid(format!(
                    "{key} {value} is not in 1..={hi}"
                )))
            }
        };
        ceiling(
            "memory_vehicle_bytes",
            memory.vehicle_bytes as u64,
            MEMORY_VEHICLE_BYTES_CEILING as u64,
        )?;
        ceiling(
            "memory_total_bytes",
            memory.total_bytes as u64,
            MEMORY_TOTAL_BYTES_CEILING as u64,
        )?;
        ceiling("memory_ttl_s", memory.ttl.as_secs(), MEMORY_TTL_S_CEILING)?;
        let viewer_max = self.viewer_max.unwrap_or(DEFAULT_VIEWER_MAX);
        if viewer_max > VIEWER_MAX_CEILING {
            return Err(ConfigError::Invalid(format!(
                "viewer_max {viewer_max} is over the ceiling of {VIEWER_MAX_CEILING}"
            )));
        }
        let viewer_jpeg_quality = self
            .viewer_jpeg_quality
            .unwrap_or(farsight_core::render::DEFAULT_JPEG_QUALITY);
        if !(1..=100).contains(&viewer_jpeg_quality) {
            return Err(ConfigError::Invalid(format!(
                "viewer_jpeg_quality {viewer_jpeg_quality} is not in 1..=100"
            )));
        }
        let zenoh_vehicles = self
            .zenoh_vehicles
            .as_deref()
            .map(super::vehicles::vehicles_filter)
            .transpose()
            .map_err(ConfigError::Invalid)?;
        let zenoh = if self.zenoh_enabled.unwrap_or(true) {
            let mode = self
                .zenoh_mode
                .as_deref()
                .map(str::parse::<ZenohMode>)
                .transpose()
                .map_err(ConfigError::Invalid)?
                // A zenoh config file keeps its own mode unless one is named.
                .or((self.zenoh_config.is_none()).then_some(ZenohMode::Peer));
            let connect = self.zenoh_connect.unwrap_or_default();
            let listen = match self.zenoh_listen {
                Some(listen) => listen,
                None if connect.is_empty() && self.zenoh_config.is_none() => {
                    vec![DEFAULT_ZENOH_LISTEN.to_owned()]
                }
                None => Vec::new(),
            };
            let args = ZenohArgs {
                config_file: self.zenoh_config,
                mode,
                connect,
                listen,
                scouting: self.zenoh_scouting.unwrap_or(false),
                overrides: self.zenoh_set.unwrap_or_default(),
            };
            let zenoh = build_config(&args, ZenohMode::Peer, &[])?;
            // Read here, as zenoh will: a dictionary without users turns its
            // authentication off.
            let dictionary = dictionary_file(&zenoh)
                .map(|path| match std::fs::read_to_string(&path) {
                    Ok(text) => Ok((path, dictionary_users(&text))),
                    Err(source) => Err(ConfigError::ZenohDictionary { path, source }),
                })
                .transpose()?;
            let has_users = dictionary.as_ref().is_some_and(|(_, users)| *users > 0);
            let exposed = unauthenticated_listeners(&zenoh, has_users);
            if !exposed.is_empty() && !allow_unauthenticated {
                return Err(ConfigError::ZenohUnauthenticated {
                    listeners: exposed,
                    empty_dictionary: dictionary
                        .filter(|(_, users)| *users == 0)
                        .map(|(path, _)| path),
                });
            }
            Some(args)
        } else {
            None
        };
        let max_connections = self.max_connections.unwrap_or(DEFAULT_MAX_CONNECTIONS);
        ceiling(
            "max_connections",
            max_connections as u64,
            MAX_CONNECTIONS_CEILING as u64,
        )?;
        let header_timeout_ms = self.header_timeout_ms.unwrap_or(DEFAULT_HEADER_TIMEOUT_MS);
        if !(100..=HEADER_TIMEOUT_MS_CEILING).contains(&header_timeout_ms) {
            return Err(ConfigError::Invalid(format!(
                "header_timeout_ms {header_timeout_ms} is not in 100..={HEADER_TIMEOUT_MS_CEILING}"
            )));
        }
        let shutdown_drain_ms = self.shutdown_drain_ms.unwrap_or(DEFAULT_SHUTDOWN_DRAIN_MS);
        if shutdown_drain_ms > SHUTDOWN_DRAIN_MS_CEILING {
            return Err(ConfigError::Invalid(format!(
                "shutdown_drain_ms {shutdown_drain_ms} is over the ceiling of \
                 {SHUTDOWN_DRAIN_MS_CEILING}"
            )));
        }
        let shutdown_timeout_ms = self
            .shutdown_timeout_ms
            .unwrap_or(DEFAULT_SHUTDOWN_TIMEOUT_MS);
        ceiling(
            "shutdown_timeout_ms",
            shutdown_timeout_ms,
            SHUTDOWN_TIMEOUT_MS_CEILING,
        )?;
        let ros2 = if self.ros2_enabled.unwrap_or(false) {
            if zenoh.is_none() {
                return Err(ConfigError::Invalid(
                    "ros2_enabled needs Zenoh (zenoh_enabled = true)".into(),
                ));
            }
            let domain_id = self.ros2_domain_id.unwrap_or(0);
            if domain_id > ROS2_DOMAIN_ID_CEILING {
                return Err(ConfigError::Invalid(format!(
                    "ros2_domain_id {domain_id} is over the ceiling of {ROS2_DOMAIN_ID_CEILING}"
                )));
            }
            let tolerance_ms = self.ros2_stamp_tolerance_ms.unwrap_or(0);
            if tolerance_ms > ROS2_STAMP_TOLERANCE_MS_CEILING {
                return Err(ConfigError::Invalid(format!(
                    "ros2_stamp_tolerance_ms {tolerance_ms} is over the ceiling of \
                     {ROS2_STAMP_TOLERANCE_MS_CEILING}"
                )));
            }
            let names = Ros2Names::new(domain_id, self.ros2_namespace.as_deref().unwrap_or(""))
                .map_err(|e| ConfigError::Invalid(e.to_string()))?;
            Some(Ros2Config {
                names,
                stamp_tolerance: Duration::from_millis(tolerance_ms),
            })
        } else {
            None
        };
        Ok(ServiceConfig {
            http_addr,
            workers,
            queue_capacity,
            max_body_bytes: self.max_body_bytes.unwrap_or(DEFAULT_MAX_BODY_BYTES),
            max_pixels,
            max_frame_bytes: frame_memory_mib << 20,
            request_timeout: Duration::from_millis(
                self.request_timeout_ms
                    .unwrap_or(DEFAULT_REQUEST_TIMEOUT_MS),
            ),
            api_token_file: self.api_token_file,
            api_tokens,
            allow_unauthenticated,
            zenoh,
            client_overrides,
            zenoh_vehicles,
            memory,
            viewer_max,
            viewer_jpeg_quality,
            record: self.record,
            connections: ConnectionLimits {
                max_connections,
                header_timeout: Duration::from_millis(header_timeout_ms),
            },
            shutdown_drain: Duration::from_millis(shutdown_drain_ms),
            shutdown_timeout: Duration::from_millis(shutdown_timeout_ms),
            ros2,
            params,
        })
    }
}

fn read_tokens(path: &Path) -> Result<Vec<String>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::File {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    let tokens: Vec<String> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_owned)
        .collect();
    if tokens.is_empty() {
        return Err(ConfigError::File {
            path: path.to_owned(),
            reason: "holds no token".into(),
        });
    }
    Ok(tokens)
}

/// The ROS 2 node's settings (`ros2_*`).
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Config {
    /// Domain and namespace, and so every topic's name and key.
    pub names: Ros2Names,
    /// Largest stamp difference of a left and right image taken as one pair.
    pub stamp_tolerance: Duration,
}

/// The resolved configuration the service runs with.
#[derive(Clone, PartialEq)]
pub struct ServiceConfig {
    /// HTTP listen address (port 0 picks a free port; see `RunningService::http_addr`).
    pub http_addr: SocketAddr,
    /// Worker threads.
    pub workers: usize,
    /// Frames that may wait for a worker.
    pub queue_capacity: usize,
    /// Largest request body, bytes (413 above).
    pub max_body_bytes: usize,
    /// Largest image, pixels (413 above).
    pub max_pixels: u64,
    /// Most working memory of one frame, bytes (413 above; `frame_memory_mib`).
    pub max_frame_bytes: u64,
    /// Time limit for one HTTP request or Zenoh query (504 above).
    pub request_timeout: Duration,
    /// Where the tokens came from.
    pub api_token_file: Option<PathBuf>,
    /// Accepted bearer tokens; empty means no authentication.
    pub api_tokens: Vec<String>,
    /// Whether a non-loopback address without tokens was allowed.
    pub allow_unauthenticated: bool,
    /// The Zenoh session, or `None` for HTTP only.
    pub zenoh: Option<ZenohArgs>,
    /// Parameters a frame's overrides may set (`client_overrides`).
    pub client_overrides: Vec<String>,
    /// The vehicles this server takes over Zenoh (canonical key-expression chunk);
    /// `None` for every vehicle.
    pub zenoh_vehicles: Option<zenoh::key_expr::OwnedKeyExpr>,
    /// The model memory's ceilings (`memory_*`).
    pub memory: MemoryLimits,
    /// Most live-page streams at once (`viewer_max`, 0 turns the page's data off).
    pub viewer_max: usize,
    /// JPEG quality of overlays, 1..=100.
    pub viewer_jpeg_quality: u8,
    /// The MCAP file every processed frame is recorded to, if any.
    pub record: Option<PathBuf>,
    /// The HTTP connections' limit and header timeout.
    pub connections: ConnectionLimits,
    /// After SIGTERM, how long `/readyz` answers 503 while serving goes on.
    pub shutdown_drain: Duration,
    /// The longest a shutdown may take before the process exits anyway.
    pub shutdown_timeout: Duration,
    /// The ROS 2 node, when it is on.
    pub ros2: Option<Ros2Config>,
    /// Base parameters of every frame (a frame's overrides go on top).
    pub params: Params,
}

impl std::fmt::Debug for ServiceConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Tokens are secrets: never in logs.
        f.debug_struct("ServiceConfig")
            .field("http_addr", &self.http_addr)
            .field("workers", &self.workers)
            .field("queue_capacity", &self.queue_capacity)
            .field("api_tokens", &self.api_tokens.len())
            .field("zenoh", &self.zenoh)
            .field("zenoh_vehicles", &self.zenoh_vehicles)
            .finish_non_exhaustive()
    }
}

impl ServiceConfig {
    /// A loopback configuration for tests and embedding: HTTP on `127.0.0.1:0`, Zenoh off,
    /// `workers` workers, the other settings at their defaults.
    pub fn loopback(workers: usize) -> Self {
        ConfigLayer {
            http_addr: Some("127.0.0.1:0".parse().expect("valid address")),
            workers: Some(workers),
            zenoh_enabled: Some(false),
            ..ConfigLayer::default()
        }
        .resolve()
        .expect("the loopback configuration is valid")
    }

    /// The pipeline's limits: `max_pixels` and `frame_memory_mib`.
    pub fn frame_limits(&self) -> farsight_core::pipeline::FrameLimits {
        farsight_core::pipeline::FrameLimits {
            max_pixels: self.max_pixels,
            max_frame_bytes: self.max_frame_bytes,
        }
    }

    /// The configuration as a complete TOML file (`--print-config`); tokens are not
    /// printed, only their file.
    pub fn to_toml(&self) -> String {
        let zenoh = self.zenoh.as_ref();
        let layer = ConfigLayer {
            http_addr: Some(self.http_addr),
            workers: Some(self.workers),
            queue_capacity: Some(self.queue_capacity),
            max_body_bytes: Some(self.max_body_bytes),
            max_pixels: Some(self.max_pixels),
            frame_memory_mib: Some(self.max_frame_bytes >> 20),
            request_timeout_ms: Some(self.request_timeout.as_millis() as u64),
            api_token_file: self.api_token_file.clone(),
            allow_unauthenticated: Some(self.allow_unauthenticated),
            zenoh_enabled: Some(zenoh.is_some()),
            zenoh_mode: zenoh.and_then(|z| z.mode.map(|m| m.as_str().to_owned())),
            zenoh_connect: zenoh.map(|z| z.connect.clone()),
            zenoh_listen: zenoh.map(|z| z.listen.clone()),
            zenoh_config: zenoh.and_then(|z| z.config_file.clone()),
            zenoh_scouting: zenoh.map(|z| z.scouting),
            zenoh_set: zenoh.map(|z| z.overrides.clone()),
            client_overrides: Some(self.client_overrides.clone()),
            zenoh_vehicles: self.zenoh_vehicles.as_ref().map(|v| v.to_string()),
            memory_vehicle_bytes: Some(self.memory.vehicle_bytes),
            memory_total_bytes: Some(self.memory.total_bytes),
            memory_ttl_s: Some(self.memory.ttl.as_secs()),
            viewer_max: Some(self.viewer_max),
            viewer_jpeg_quality: Some(self.viewer_jpeg_quality),
            record: self.record.clone(),
            max_connections: Some(self.connections.max_connections),
            header_timeout_ms: Some(self.connections.header_timeout.as_millis() as u64),
            shutdown_drain_ms: Some(self.shutdown_drain.as_millis() as u64),
            shutdown_timeout_ms: Some(self.shutdown_timeout.as_millis() as u64),
            ros2_enabled: Some(self.ros2.is_some()),
            ros2_domain_id: self.ros2.as_ref().map(|r| r.names.domain_id()),
            ros2_namespace: self
                .ros2
                .as_ref()
                .map(|r| r.names.node_namespace().to_owned()),
            ros2_stamp_tolerance_ms: self
                .ros2
                .as_ref()
                .map(|r| r.stamp_tolerance.as_millis() as u64),
            params: Some(self.params.clone()),
        };
        toml::to_string(&layer).expect("the configuration serialises to TOML")
    }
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
    /// A value out of its range.
    #[error("invalid configuration: {0}")]
    Invalid(String),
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
    use super::*;

    fn temp_file(name: &str, text: &str) -> PathBuf {
        let path = std::env::temp_dir().join(format!("farsight-{}-{name}", std::process::id()));
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn defaults_are_loopback_peer_on_7447() {
        let config = ConfigLayer::default().resolve().unwrap();
        assert_eq!(config.http_addr.to_string(), DEFAULT_HTTP_ADDR);
        assert!(config.workers >= 1);
        assert_eq!(config.queue_capacity, 4 * config.workers);
        let zenoh = config.zenoh.unwrap();
        assert_eq!(zenoh.listen, [DEFAULT_ZENOH_LISTEN]);
        assert!(!zenoh.scouting);
    }

    #[test]
    fn flags_override_the_file_and_the_file_overrides_defaults() {
        let file = temp_file(
            "layer.toml",
            "workers = 3\nqueue_capacity = 5\nzenoh_connect = [\"tcp/127.0.0.1:17000\"]\n\
             [params]\nlabeling = \"basic\"\n",
        );
        let from_file = ConfigLayer::from_file(&file).unwrap();
        std::fs::remove_file(&file).unwrap();
        let flags = ConfigLayer {
            workers: Some(2),
            ..ConfigLayer::default()
        };
        let config = flags.over(from_file).resolve().unwrap();
        assert_eq!((config.workers, config.queue_capacity), (2, 5));
        assert_eq!(config.params.labeling, farsight_proto::Labeling::Basic);
        let zenoh = config.zenoh.unwrap();
        assert_eq!(zenoh.connect, ["tcp/127.0.0.1:17000"]);
        assert!(
            zenoh.listen.is_empty(),
            "a connecting server listens only when told"
        );
    }

    #[test]
    fn print_config_round_trips() {
        let config = ConfigLayer::default().resolve().unwrap();
        let again = ConfigLayer::from_file(&temp_file("print.toml", &config.to_toml()))
            .unwrap()
            .resolve()
            .unwrap();
        assert_eq!(again, config);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused() {
        let file = temp_file("bad.toml", "wokers = 3\n");
        assert!(matches!(
            ConfigLayer::from_file(&file),
            Err(ConfigError::File { .. })
        ));
        std::fs::remove_file(&file).unwrap();
        let zero = ConfigLayer {
            workers: Some(0),
            ..ConfigLayer::default()
        };
        assert!(matches!(zero.resolve(), Err(ConfigError::Invalid(_))));
    }

    #[test]
    fn start_up_applies_the_matchers_parameter_ranges() {
        let file = temp_file("p2.toml", "[params]\nsgm_p2 = 300\n");
        let layer = ConfigLayer::from_file(&file).unwrap();
        std::fs::remove_file(&file).unwrap();
        match layer.resolve() {
            Err(e @ ConfigError::Params(_)) => assert!(e.to_string().contains("sgm_p2"), "{e}"),
            other => panic!("expected a parameter error, got {other:?}"),
        }
    }

    #[test]
    fn client_overrides_name_parameters_and_default_to_all() {
        let all = ConfigLayer::default().resolve().unwrap();
        assert_eq!(all.client_overrides.len(), Params::NAMES.len());
        let some = ConfigLayer {
            client_overrides: Some(vec!["labeling".into(), String::new()]),
            ..ConfigLayer::default()
        };
        assert_eq!(some.resolve().unwrap().client_overrides, ["labeling"]);
        let bogus = ConfigLayer {
            client_overrides: Some(vec!["svm_cost".into()]),
            ..ConfigLayer::default()
        };
        assert!(matches!(bogus.resolve(), Err(ConfigError::Invalid(_))));
    }

    #[test]
    fn max_pixels_has_a_ceiling() {
        let layer = |n| ConfigLayer {
            max_pixels: Some(n),
            ..ConfigLayer::default()
        };
        assert!(layer(MAX_PIXELS_CEILING).resolve().is_ok());
        assert!(matches!(
            layer(MAX_PIXELS_CEILING + 1).resolve(),
            Err(ConfigError::Invalid(_))
        ));
        assert!(matches!(layer(0).resolve(), Err(ConfigError::Invalid(_))));
    }

    #[test]
    fn frame_memory_has_a_floor_and_a_ceiling() {
        let layer = |n| ConfigLayer {
            frame_memory_mib: Some(n),
            ..ConfigLayer::default()
        };
        let config = layer(FRAME_MEMORY_MIB_CEILING).resolve().unwrap();
        assert_eq!(config.frame_limits().max_frame_bytes, 1 << 36);
        for bad in [15, FRAME_MEMORY_MIB_CEILING + 1] {
            assert!(matches!(layer(bad).resolve(), Err(ConfigError::Invalid(_))));
        }
    }

    #[test]
    fn viewer_limits_have_ceilings() {
        let viewers = |n| ConfigLayer {
            viewer_max: Some(n),
            ..ConfigLayer::default()
        };
        assert_eq!(
            viewers(VIEWER_MAX_CEILING).resolve().unwrap().viewer_max,
            64
        );
        assert!(matches!(
            viewers(VIEWER_MAX_CEILING + 1).resolve(),
            Err(ConfigError::Invalid(_))
        ));
        let quality = |q| ConfigLayer {
            viewer_jpeg_quality: Some(q),
            ..ConfigLayer::default()
        };
        assert_eq!(quality(100).resolve().unwrap().viewer_jpeg_quality, 100);
        for bad in [0, 101, 255] {
            assert!(matches!(
                quality(bad).resolve(),
                Err(ConfigError::Invalid(_))
            ));
        }
        let defaults = ConfigLayer::default().resolve().unwrap();
        assert_eq!((defaults.viewer_max, defaults.viewer_jpeg_quality), (8, 75));
        assert_eq!(defaults.record, None);
    }

    #[test]
    fn public_address_needs_a_token_or_an_explicit_opt_out() {
        let public = || ConfigLayer {
            http_addr: Some("0.0.0.0:8080".parse().unwrap()),
            ..ConfigLayer::default()
        };
        assert!(matches!(
            public().resolve(),
            Err(ConfigError::Unauthenticated(_))
        ));
        let opted_out = ConfigLayer {
            allow_unauthenticated: Some(true),
            ..public()
        };
        assert!(opted_out.resolve().is_ok());
        let tokens = temp_file("tokens", "# ops\nsecret-1\n\n");
        let with_token = ConfigLayer {
            api_token_file: Some(tokens.clone()),
            ..public()
        };
        let config = with_token.resolve().unwrap();
        std::fs::remove_file(&tokens).unwrap();
        assert_eq!(config.api_tokens, ["secret-1"]);
    }

    #[test]
    fn public_zenoh_listener_needs_authentication_or_an_explicit_opt_out() {
        let public = || ConfigLayer {
            zenoh_listen: Some(vec!["tcp/0.0.0.0:7447".into()]),
            ..ConfigLayer::default()
        };
        match public().resolve() {
            Err(e @ ConfigError::ZenohUnauthenticated { .. }) => {
                assert!(e.to_string().contains("tcp/0.0.0.0:7447"), "{e}");
            }
            other => panic!("expected the Zenoh refusal, got {other:?}"),
        }
        let opted_out = ConfigLayer {
            allow_unauthenticated: Some(true),
            ..public()
        };
        assert!(opted_out.resolve().is_ok());
        let with_dictionary = |users: &str| {
            let dictionary = temp_file("zenoh-users.txt", users);
            let config = temp_file(
                "zenoh-users.json5",
                &format!(
                    "{{ transport: {{ auth: {{ usrpwd: {{ dictionary_file: {:?} }} }} }} }}",
                    dictionary.display()
                ),
            );
            let resolved = ConfigLayer {
                zenoh_config: Some(config.clone()),
                ..public()
            }
            .resolve();
            std::fs::remove_file(&config).unwrap();
            std::fs::remove_file(&dictionary).unwrap();
            resolved
        };
        let resolved = with_dictionary("farsight:secret\n");
        assert!(resolved.is_ok(), "{resolved:?}");
        // Zenoh turns its authentication off for a dictionary without users.
        match with_dictionary("\n \n") {
            Err(e @ ConfigError::ZenohUnauthenticated { .. }) => {
                assert!(e.to_string().contains("holds no user"), "{e}");
            }
            other => panic!("expected the Zenoh refusal, got {other:?}"),
        }
        let missing = temp_file(
            "zenoh-missing-users.json5",
            r#"{ transport: { auth: { usrpwd: { dictionary_file: "/nonexistent/users.txt" } } } }"#,
        );
        let resolved = ConfigLayer {
            zenoh_config: Some(missing.clone()),
            ..public()
        }
        .resolve();
        std::fs::remove_file(&missing).unwrap();
        match resolved {
            Err(e @ ConfigError::ZenohDictionary { .. }) => {
                assert!(e.to_string().contains("/nonexistent/users.txt"), "{e}");
            }
            other => panic!("expected the dictionary error, got {other:?}"),
        }
        // A bad zenoh setting fails here, at start-up.
        let bad = ConfigLayer {
            zenoh_set: Some(vec!["no/such/key=1".into()]),
            ..ConfigLayer::default()
        };
        assert!(matches!(bad.resolve(), Err(ConfigError::Zenoh(_))));
    }
}
