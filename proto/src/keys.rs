//! The Zenoh key space of farsight, made here and nowhere else: both ends (the server's
//! front end and fleet, the client) and the tests build and parse their keys with it.
//! Plain strings, no Zenoh types, so it needs no feature (the ROS 2 names, which are
//! rmw_zenoh's, are [`crate::ros2::names`]'s).
//!
//! | key expression | what travels on it |
//! |---|---|
//! | `farsight/<vehicle>/frame` | a vehicle's frames, pub/sub ([`Channel::Frame`]) |
//! | `farsight/<vehicle>/process` | a vehicle's frames, request/reply ([`Channel::Process`]) |
//! | `farsight/<vehicle>/traversability` | its results ([`Channel::Traversability`]) |
//! | `farsight/<vehicle>/costmap` | its results' cost grids ([`Channel::Costmap`]) |
//! | `farsight/@servers/<id>/<workers>[/<vehicles as hex>]` | a server's liveliness token ([`server_token_key`]) |
//!
//! `<vehicle>` is one plain key chunk ([`validate_vehicle`]), and [`vehicle_of`] reads
//! it back out of a key. Where a server takes only some vehicles, the vehicle chunk of
//! its subscriptions is a one-chunk expression over vehicle names instead
//! ([`Channel::key`] takes either; `*` is every vehicle).
//!
//! # Vehicle names
//!
//! A vehicle's name becomes the `<vehicle>` chunk of `farsight/<vehicle>/...` key
//! expressions, so it must not be able to address other vehicles' keys: no wildcard or
//! special character (`*`, `$`, `?`, `#`), no chunk separator (`/`), not empty, no leading
//! `@` (Zenoh's verbatim chunks, such as `farsight/@servers`), no control character or
//! white space, and at most [`MAX_VEHICLE_LEN`] bytes.
//!
//! ```
//! use farsight_proto::keys::{self, Channel};
//!
//! assert_eq!(Channel::Frame.key("ugv1"), "farsight/ugv1/frame");
//! assert_eq!(Channel::Process.key("*"), "farsight/*/process");
//! assert_eq!(keys::vehicle_of("farsight/ugv1/traversability"), Some("ugv1"));
//! assert!(keys::validate_vehicle("ugv/*").is_err());
//! ```

use std::fmt::Write as _;

/// The first chunk of every farsight key.
pub const ROOT: &str = "farsight";

/// A per-vehicle channel of the key space: `farsight/<vehicle>/<suffix>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Frames in, published (latest wins per vehicle).
    Frame,
    /// Frames in, by query; the answer is the query's reply.
    Process,
    /// Results of published frames (CBOR `FrameResult`).
    Traversability,
    /// The cost grids of those results (CBOR `Costmap`).
    Costmap,
}

impl Channel {
    /// Every channel.
    pub const ALL: [Channel; 4] = [
        Channel::Frame,
        Channel::Process,
        Channel::Traversability,
        Channel::Costmap,
    ];

    /// The last chunk of the channel's keys.
    pub const fn suffix(self) -> &'static str {
        match self {
            Channel::Frame => "frame",
            Channel::Process => "process",
            Channel::Traversability => "traversability",
            Channel::Costmap => "costmap",
        }
    }

    /// `farsight/<vehicle>/<suffix>`. `vehicle` is a vehicle name, or one chunk of a key
    /// expression over vehicle names (`*` for every vehicle, a server's
    /// `zenoh_vehicles`); the caller checks a name that came from outside
    /// ([`validate_vehicle`]).
    pub fn key(self, vehicle: &str) -> String {
        format!("{ROOT}/{vehicle}/{}", self.suffix())
    }
}

/// The `<vehicle>` chunk of `farsight/<vehicle>/...`, or `None` for a key outside the
/// farsight space. The chunk is returned as it is (it may be empty or verbatim, like
/// the `@servers` of the servers' tokens): the caller validates it.
pub fn vehicle_of(key: &str) -> Option<&str> {
    key.strip_prefix(ROOT)?.strip_prefix('/')?.split('/').next()
}

/// The prefix of the servers' liveliness tokens.
pub const SERVERS_PREFIX: &str = "farsight/@servers";
/// Every server's liveliness token (a liveliness subscription and query).
pub const SERVERS_KEYS: &str = "farsight/@servers/**";

/// A server's liveliness token, as [`server_token_key`] writes it and
/// [`parse_server_token`] reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerToken {
    /// The server's id (its Zenoh session id), not empty.
    pub id: String,
    /// Its worker threads, more than zero.
    pub workers: u32,
    /// The vehicles it takes (its `zenoh_vehicles` expression, as text); `None` for every
    /// vehicle.
    pub vehicles: Option<String>,
}

/// The liveliness token key: `farsight/@servers/<id>/<workers>`, followed by
/// `/<vehicles as hex>` when the server takes only some vehicles (a key expression
/// with wildcards cannot be a chunk of a token's key, its hex digits can).
pub fn server_token_key(id: &str, workers: u32, vehicles: Option<&str>) -> String {
    let mut key = format!("{SERVERS_PREFIX}/{id}/{workers}");
    if let Some(vehicles) = vehicles {
        key.push('/');
        for byte in vehicles.bytes() {
            let _ = write!(key, "{byte:02x}");
        }
    }
    key
}

/// Every liveliness token of the server `id` (a liveliness query).
pub fn server_tokens_of(id: &str) -> String {
    format!("{SERVERS_PREFIX}/{id}/**")
}

/// The token a key describes, or `None` for a key of another shape (no id, workers not
/// a positive number, vehicles not hex of UTF-8, extra chunks).
pub fn parse_server_token(key: &str) -> Option<ServerToken> {
    let rest = key.strip_prefix(SERVERS_PREFIX)?.strip_prefix('/')?;
    let mut chunks = rest.split('/');
    let id = chunks.next().filter(|id| !id.is_empty())?.to_owned();
    let workers = chunks.next()?.parse().ok().filter(|&w| w > 0)?;
    let vehicles = match chunks.next() {
        None => None,
        Some(hex) => {
            let bytes = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(hex.get(i..i + 2)?, 16).ok())
                .collect::<Option<Vec<u8>>>()?;
            Some(String::from_utf8(bytes).ok()?)
        }
    };
    if chunks.next().is_some() {
        return None;
    }
    Some(ServerToken {
        id,
        workers,
        vehicles,
    })
}

/// Longest vehicle name, in bytes of UTF-8.
pub const MAX_VEHICLE_LEN: usize = 64;

/// Why a vehicle name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VehicleNameError {
    /// The name is empty.
    #[error("the vehicle name is empty")]
    Empty,
    /// The name is longer than [`MAX_VEHICLE_LEN`] bytes.
    #[error("the vehicle name is {0} bytes long, over the limit of {MAX_VEHICLE_LEN}")]
    TooLong(usize),
    /// The name holds a character a plain key chunk may not hold.
    #[error("the vehicle name `{name}` holds {what}, which a vehicle name may not")]
    BadChar {
        /// The name, cut to [`MAX_VEHICLE_LEN`] bytes.
        name: String,
        /// The character, described.
        what: String,
    },
}

/// Checks that `name` is one plain key chunk (see the module doc).
pub fn validate_vehicle(name: &str) -> Result<(), VehicleNameError> {
    if name.is_empty() {
        return Err(VehicleNameError::Empty);
    }
    if name.len() > MAX_VEHICLE_LEN {
        return Err(VehicleNameError::TooLong(name.len()));
    }
    let bad = |what: String| VehicleNameError::BadChar {
        name: name.to_owned(),
        what,
    };
    if name.starts_with('@') {
        return Err(bad("a leading `@`".into()));
    }
    match name
        .chars()
        .find(|c| matches!(c, '*' | '$' | '?' | '#' | '/') || c.is_control() || c.is_whitespace())
    {
        Some(c) if c.is_control() || c.is_whitespace() => {
            Err(bad(format!("the character U+{:04X}", u32::from(c))))
        }
        Some(c) => Err(bad(format!("`{c}`"))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_spell_the_wire_keys() {
        // Byte for byte what servers, clients and Python planners use.
        let keys: Vec<String> = Channel::ALL.iter().map(|c| c.key("ugv1")).collect();
        assert_eq!(
            keys,
            [
                "farsight/ugv1/frame",
                "farsight/ugv1/process",
                "farsight/ugv1/traversability",
                "farsight/ugv1/costmap",
            ]
        );
        assert_eq!(Channel::Frame.key("*"), "farsight/*/frame");
        assert_eq!(
            Channel::Process.key("ugv-north-$*"),
            "farsight/ugv-north-$*/process"
        );
    }

    #[test]
    fn vehicles_come_from_the_second_chunk() {
        for channel in Channel::ALL {
            assert_eq!(vehicle_of(&channel.key("ugv1")), Some("ugv1"));
        }
        assert_eq!(vehicle_of("farsight/ugv1"), Some("ugv1"));
        assert_eq!(vehicle_of("farsight/"), Some(""));
        assert_eq!(vehicle_of("farsight/@servers/x/2"), Some("@servers"));
        for outside in ["other/ugv1/frame", "farsight", "farsightx/ugv1/frame", ""] {
            assert_eq!(vehicle_of(outside), None, "{outside}");
        }
    }

    #[test]
    fn server_tokens_round_trip_and_odd_shapes_are_refused() {
        assert_eq!(SERVERS_KEYS, format!("{SERVERS_PREFIX}/**"));
        assert_eq!(
            server_token_key("0123abcd", 3, None),
            "farsight/@servers/0123abcd/3"
        );
        assert_eq!(
            server_token_key("n", 8, Some("ugv-north-$*")),
            "farsight/@servers/n/8/7567762d6e6f7274682d242a"
        );
        for token in [
            ServerToken {
                id: "0123abcd".into(),
                workers: 3,
                vehicles: None,
            },
            ServerToken {
                id: "n".into(),
                workers: 8,
                vehicles: Some("ugv-north-$*".into()),
            },
        ] {
            let key = server_token_key(&token.id, token.workers, token.vehicles.as_deref());
            assert_eq!(parse_server_token(&key), Some(token));
        }
        for bad in [
            "farsight/@servers",
            "farsight/@servers/",
            "farsight/@servers/x",
            "farsight/@servers/x/0",
            "farsight/@servers/x/many",
            "farsight/@servers/x/2/zz",
            "farsight/@servers/x/2/6",
            "farsight/@servers/x/2/ff",
            "farsight/@servers/x/2/61/extra",
            "farsight/other/x/2",
        ] {
            assert_eq!(parse_server_token(bad), None, "{bad}");
        }
    }

    #[test]
    fn plain_names_pass() {
        for name in [
            "ugv1",
            "http",
            "ugv-1_lane2",
            "véhicule.7",
            &"x".repeat(MAX_VEHICLE_LEN),
        ] {
            assert_eq!(validate_vehicle(name), Ok(()), "{name}");
        }
    }

    #[test]
    fn wildcards_separators_and_odd_names_are_refused() {
        for name in [
            "*", "**", "ugv$*", "a?b", "a#b", "a/b", "/", "@servers", "a b", "a\nb", "a\u{0}",
        ] {
            assert!(
                matches!(
                    validate_vehicle(name),
                    Err(VehicleNameError::BadChar { .. })
                ),
                "{name:?}"
            );
        }
        assert_eq!(validate_vehicle(""), Err(VehicleNameError::Empty));
        let long = "v".repeat(10_000);
        assert_eq!(
            validate_vehicle(&long),
            Err(VehicleNameError::TooLong(10_000))
        );
        assert!(
            !validate_vehicle(&long)
                .unwrap_err()
                .to_string()
                .contains(&long)
        );
    }
}
