//! Service configuration: what the settings of `farsight-server serve` mean.
//!
//! The settings themselves — names, flags, `FARSIGHT_*` environment variables, TOML keys,
//! defaults, ranges — are one table, [`super::settings`] (the table of docs/SETTINGS.md is
//! generated from it). A [`ConfigLayer`] is one layer of them:
//! the `--config FILE` (`FARSIGHT_CONFIG`), or the flags with their environment
//! variables. Precedence: flag, then environment, then file, then default. List-valued
//! environment variables are comma-separated. [`ConfigLayer::resolve`] checks every
//! numeric setting against its range (naming the setting and where the value came from),
//! fills the defaults, and builds the [`ServiceConfig`] the service runs with.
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

use farsight_proto::Params;
use farsight_zenoh_config::{
    ZenohArgs, ZenohMode, build_config, dictionary_file, dictionary_users,
    unauthenticated_listeners,
};

use farsight_core::model_bank::MemoryLimits;
use farsight_proto::ros2::names::{self, Ros2Names};

use super::listener::ConnectionLimits;
pub use super::settings::ConfigError;
pub use super::settings::{ConfigLayer, Origin};

/// The server's default HTTP address.
pub const DEFAULT_HTTP_ADDR: &str = "127.0.0.1:8080";
/// The server's default Zenoh listen endpoint (when it connects nowhere).
pub const DEFAULT_ZENOH_LISTEN: &str = "tcp/127.0.0.1:7447";
/// Default body limit, bytes.
pub const DEFAULT_MAX_BODY_BYTES: usize = 32 << 20;
/// Default request time limit, milliseconds.
pub const DEFAULT_REQUEST_TIMEOUT_MS: u64 = 30_000;
/// Default `frame_memory_mib` ([`farsight_core::pipeline::budget::DEFAULT_MAX_FRAME_BYTES`]).
pub const DEFAULT_FRAME_MEMORY_MIB: u64 =
    farsight_core::pipeline::budget::DEFAULT_MAX_FRAME_BYTES >> 20;
/// Default `viewer_max`.
pub const DEFAULT_VIEWER_MAX: usize = 8;
/// Default `max_connections`.
pub const DEFAULT_MAX_CONNECTIONS: usize = 512;
/// Default `header_timeout_ms`.
pub const DEFAULT_HEADER_TIMEOUT_MS: u64 = 10_000;
/// Default `shutdown_drain_ms`.
pub const DEFAULT_SHUTDOWN_DRAIN_MS: u64 = 1000;
/// Default `shutdown_timeout_ms`.
pub const DEFAULT_SHUTDOWN_TIMEOUT_MS: u64 = 30_000;

/// The default `workers`: the machine's cores, within the setting's range (1..=256).
fn default_workers() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (lo, hi) = super::settings::setting("workers")
        .and_then(|s| s.range)
        .expect("workers has a range");
    cores.clamp(lo as usize, hi as usize)
}

impl ConfigLayer {
    /// Checks every setting's range, fills the defaults, reads the token file and checks
    /// the security rule.
    pub fn resolve(self) -> Result<ServiceConfig, ConfigError> {
        // Before any default is computed from them (`queue_capacity` is 4 x `workers`).
        self.check_ranges()?;
        let workers = self.workers.unwrap_or_else(default_workers);
        // In range: workers is at most 256, queue_capacity's ceiling 65536.
        let queue_capacity = self.queue_capacity.unwrap_or(4 * workers);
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
        let params = self.params.clone().unwrap_or_default();
        params.validate()?;
        let client_overrides = match &self.client_overrides {
            Some(names) => {
                let names: Vec<String> = names.iter().filter(|n| !n.is_empty()).cloned().collect();
                if let Some(unknown) = names.iter().find(|n| !Params::NAMES.contains(&n.as_str())) {
                    return Err(
                        self.invalid("client_overrides", format!("`{unknown}` is no parameter"))
                    );
                }
                names
            }
            None => Params::NAMES.iter().map(|n| (*n).to_owned()).collect(),
        };
        let max_pixels = self
            .max_pixels
            .unwrap_or(farsight_proto::pixels::DEFAULT_MAX_PIXELS);
        let frame_memory_mib = self.frame_memory_mib.unwrap_or(DEFAULT_FRAME_MEMORY_MIB);
        let defaults = MemoryLimits::default();
        let memory = MemoryLimits {
            vehicle_bytes: self.memory_vehicle_bytes.unwrap_or(defaults.vehicle_bytes),
            total_bytes: self.memory_total_bytes.unwrap_or(defaults.total_bytes),
            ttl: self.memory_ttl_s.map_or(defaults.ttl, Duration::from_secs),
        };
        let zenoh_vehicles = self
            .zenoh_vehicles
            .as_deref()
            .map(super::vehicles::vehicles_filter)
            .transpose()
            .map_err(|e| self.invalid("zenoh_vehicles", e))?;
        let zenoh = if self.zenoh_enabled.unwrap_or(true) {
            let mode = self
                .zenoh_mode
                .as_deref()
                .map(str::parse::<ZenohMode>)
                .transpose()
                .map_err(|e| self.invalid("zenoh_mode", e))?
                // A zenoh config file keeps its own mode unless one is named.
                .or((self.zenoh_config.is_none()).then_some(ZenohMode::Peer));
            let connect = self.zenoh_connect.clone().unwrap_or_default();
            let listen = match &self.zenoh_listen {
                Some(listen) => listen.clone(),
                None if connect.is_empty() && self.zenoh_config.is_none() => {
                    vec![DEFAULT_ZENOH_LISTEN.to_owned()]
                }
                None => Vec::new(),
            };
            let args = ZenohArgs {
                config_file: self.zenoh_config.clone(),
                mode,
                connect,
                listen,
                scouting: self.zenoh_scouting.unwrap_or(false),
                overrides: self.zenoh_set.clone().unwrap_or_default(),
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
        let ros2 = if self.ros2_enabled.unwrap_or(false) {
            if zenoh.is_none() {
                return Err(self.invalid(
                    "ros2_enabled",
                    "the ROS 2 node needs Zenoh (zenoh_enabled = true)",
                ));
            }
            // Unset, the domain is ROS 2's own: `ROS_DOMAIN_ID`, else 0.
            let domain_id = match self.ros2_domain_id {
                Some(id) => id,
                None => {
                    let env = std::env::var_os(names::DOMAIN_ID_VAR);
                    let env = env.as_ref().map(|v| v.to_string_lossy());
                    names::domain_id_of(env.as_deref())
                        .map_err(|e| self.invalid("ros2_domain_id", e.to_string()))?
                }
            };
            let tolerance_ms = self.ros2_stamp_tolerance_ms.unwrap_or(0);
            let names = Ros2Names::new(domain_id, self.ros2_namespace.as_deref().unwrap_or(""))
                .map_err(|e| self.invalid("ros2_namespace", e.to_string()))?;
            let tf_topic = self
                .ros2_tf_topic
                .clone()
                .unwrap_or_else(|| "/tf".to_owned());
            if !tf_topic.starts_with('/')
                || Ros2Names::new(domain_id, &tf_topic).is_err()
                || tf_topic.len() < 2
            {
                return Err(self.invalid(
                    "ros2_tf_topic",
                    format!("`{tf_topic}`: expected a full topic name such as `/tf`"),
                ));
            }
            Some(Ros2Config {
                names,
                stamp_tolerance: Duration::from_millis(tolerance_ms),
                tf_topic,
                trinary_costmap: self.ros2_trinary_costmap.unwrap_or(false),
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
            viewer_max: self.viewer_max.unwrap_or(DEFAULT_VIEWER_MAX),
            viewer_jpeg_quality: self
                .viewer_jpeg_quality
                .unwrap_or(farsight_core::render::DEFAULT_JPEG_QUALITY),
            record: self.record,
            connections: ConnectionLimits {
                max_connections: self.max_connections.unwrap_or(DEFAULT_MAX_CONNECTIONS),
                header_timeout: Duration::from_millis(
                    self.header_timeout_ms.unwrap_or(DEFAULT_HEADER_TIMEOUT_MS),
                ),
            },
            shutdown_drain: Duration::from_millis(
                self.shutdown_drain_ms.unwrap_or(DEFAULT_SHUTDOWN_DRAIN_MS),
            ),
            shutdown_timeout: Duration::from_millis(
                self.shutdown_timeout_ms
                    .unwrap_or(DEFAULT_SHUTDOWN_TIMEOUT_MS),
            ),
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
    /// The full name of the topic the ground plane's transforms go to (`/tf`).
    pub tf_topic: String,
    /// Whether the grid goes out trinary (0 free, 100 obstacle, -1 unknown).
    pub trinary_costmap: bool,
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
    /// printed, only their file. A path that is not UTF-8 cannot be written in TOML: it
    /// is refused, naming its setting.
    pub fn to_toml(&self) -> Result<String, ConfigError> {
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
            ros2_tf_topic: self.ros2.as_ref().map(|r| r.tf_topic.clone()),
            ros2_trinary_costmap: self.ros2.as_ref().map(|r| r.trinary_costmap),
            params: Some(self.params.clone()),
            origins: Default::default(),
        };
        for (setting, path) in [
            ("api_token_file", &layer.api_token_file),
            ("zenoh_config", &layer.zenoh_config),
            ("record", &layer.record),
        ] {
            if let Some(path) = path.as_ref().filter(|p| p.to_str().is_none()) {
                return Err(ConfigError::NotUtf8 {
                    setting,
                    path: path.clone(),
                });
            }
        }
        Ok(toml::to_string(&layer).expect("a configuration of UTF-8 paths serialises to TOML"))
    }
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
        let again = ConfigLayer::from_file(&temp_file("print.toml", &config.to_toml().unwrap()))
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
        assert!(matches!(zero.resolve(), Err(ConfigError::Setting { .. })));
    }

    /// The setting a resolution refused, or a panic naming what it did instead.
    fn refused(layer: ConfigLayer) -> &'static str {
        match layer.resolve() {
            Err(ConfigError::Setting { setting, .. }) => setting,
            other => panic!("expected a setting refused, got {other:?}"),
        }
    }

    #[test]
    fn max_body_bytes_and_request_timeout_ms_have_ranges() {
        for n in [0, 1023, (1 << 30) + 1, 1_000_000_000_000_000_000] {
            let layer = ConfigLayer {
                max_body_bytes: Some(n),
                ..ConfigLayer::default()
            };
            assert_eq!(refused(layer), "max_body_bytes", "{n}");
        }
        // 0 used to mean a timeout at once, every frame a 504.
        for n in [0, 99, 600_001, 1_000_000_000_000_000_000] {
            let layer = ConfigLayer {
                request_timeout_ms: Some(n),
                ..ConfigLayer::default()
            };
            assert_eq!(refused(layer), "request_timeout_ms", "{n}");
        }
        let edges = ConfigLayer {
            max_body_bytes: Some(1024),
            request_timeout_ms: Some(600_000),
            ..ConfigLayer::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(edges.max_body_bytes, 1024);
        assert_eq!(edges.request_timeout, Duration::from_secs(600));
    }

    #[test]
    fn workers_have_a_ceiling_checked_before_the_queue_default() {
        // 4 x 4611686018427387904 wraps to 0: once refused as a bad queue_capacity.
        for n in [0, 257, 20_000, 1 << 62, usize::MAX] {
            let layer = ConfigLayer {
                workers: Some(n),
                ..ConfigLayer::default()
            };
            assert_eq!(refused(layer), "workers", "{n}");
        }
        let most = ConfigLayer {
            workers: Some(256),
            ..ConfigLayer::default()
        }
        .resolve()
        .unwrap();
        assert_eq!((most.workers, most.queue_capacity), (256, 1024));
        assert!((1..=256).contains(&ConfigLayer::default().resolve().unwrap().workers));
        let queue = ConfigLayer {
            queue_capacity: Some(65_537),
            ..ConfigLayer::default()
        };
        assert_eq!(refused(queue), "queue_capacity");
    }

    #[test]
    fn ros2_ranges_are_checked_with_the_node_off_too() {
        let layer = ConfigLayer {
            ros2_domain_id: Some(233),
            ..ConfigLayer::default()
        };
        assert_eq!(refused(layer), "ros2_domain_id");
    }

    #[test]
    fn a_bad_file_value_names_the_file_and_its_key() {
        let file = temp_file("range.toml", "request_timeout_ms = 0\n");
        let layer = ConfigLayer::from_file(&file).unwrap();
        std::fs::remove_file(&file).unwrap();
        let message = layer.resolve().unwrap_err().to_string();
        assert_eq!(
            message,
            format!(
                "invalid request_timeout_ms (from key `request_timeout_ms` of {}): 0 is not \
                 in 100..=600000",
                file.display()
            )
        );
    }

    #[test]
    fn print_config_refuses_a_path_that_is_not_utf8_without_panicking() {
        use std::os::unix::ffi::OsStrExt as _;
        let record = PathBuf::from(std::ffi::OsStr::from_bytes(b"rec-\xff.mcap"));
        let config = ConfigLayer {
            record: Some(record.clone()),
            ..ConfigLayer::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(config.record.as_ref(), Some(&record), "served as given");
        match config.to_toml() {
            Err(
                e @ ConfigError::NotUtf8 {
                    setting: "record", ..
                },
            ) => assert!(e.to_string().contains("not UTF-8"), "{e}"),
            other => panic!("expected the record path refused, got {other:?}"),
        }
    }

    /// The defaults the table documents are the ones the resolver fills in.
    #[test]
    fn the_tables_defaults_are_the_resolved_defaults() {
        let layer = ConfigLayer {
            ros2_enabled: Some(true),
            ..ConfigLayer::default()
        };
        let printed: toml::Table =
            toml::from_str(&layer.resolve().unwrap().to_toml().unwrap()).unwrap();
        let mut compared = 0;
        for s in super::super::settings::SETTINGS {
            // The value, before any remark in parentheses.
            let documented = s.default.split(" (").next().unwrap();
            let matches = match printed.get(s.name) {
                Some(toml::Value::Integer(n)) => match documented.parse::<i64>() {
                    Ok(d) => d == *n,
                    // Computed: "number of cores", "4 x workers".
                    Err(_) => continue,
                },
                // Turned on above, to print the other ros2_* settings.
                Some(toml::Value::Boolean(_)) if s.name == "ros2_enabled" => continue,
                Some(toml::Value::Boolean(b)) => documented == b.to_string(),
                Some(toml::Value::String(text)) if s.name != "ros2_namespace" => documented == text,
                _ => continue,
            };
            assert!(
                matches,
                "{}: documented {:?}, resolved {:?}",
                s.name, s.default, printed[s.name]
            );
            compared += 1;
        }
        assert!(compared >= 20, "{compared} defaults compared");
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
        assert!(matches!(bogus.resolve(), Err(ConfigError::Setting { .. })));
    }

    #[test]
    fn max_pixels_has_a_ceiling() {
        let layer = |n| ConfigLayer {
            max_pixels: Some(n),
            ..ConfigLayer::default()
        };
        assert!(layer(1 << 26).resolve().is_ok());
        assert!(matches!(
            layer((1 << 26) + 1).resolve(),
            Err(ConfigError::Setting { .. })
        ));
        assert!(matches!(
            layer(0).resolve(),
            Err(ConfigError::Setting { .. })
        ));
    }

    #[test]
    fn frame_memory_has_a_floor_and_a_ceiling() {
        let layer = |n| ConfigLayer {
            frame_memory_mib: Some(n),
            ..ConfigLayer::default()
        };
        let config = layer(65_536).resolve().unwrap();
        assert_eq!(config.frame_limits().max_frame_bytes, 1 << 36);
        for bad in [15, 65_537] {
            assert!(matches!(
                layer(bad).resolve(),
                Err(ConfigError::Setting { .. })
            ));
        }
    }

    #[test]
    fn viewer_limits_have_ceilings() {
        let viewers = |n| ConfigLayer {
            viewer_max: Some(n),
            ..ConfigLayer::default()
        };
        assert_eq!(viewers(64).resolve().unwrap().viewer_max, 64);
        assert!(matches!(
            viewers(65).resolve(),
            Err(ConfigError::Setting { .. })
        ));
        let quality = |q| ConfigLayer {
            viewer_jpeg_quality: Some(q),
            ..ConfigLayer::default()
        };
        assert_eq!(quality(100).resolve().unwrap().viewer_jpeg_quality, 100);
        for bad in [0, 101, 255] {
            assert!(matches!(
                quality(bad).resolve(),
                Err(ConfigError::Setting { .. })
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
