//! The exposure rule: which listen endpoints of a Zenoh configuration other hosts can
//! reach without being asked who they are. Pure functions of a [`Config`] value (no
//! file, no network), so the server's start-up check and the tests agree on one rule.

use zenoh::Config;

/// Whether `endpoint` (`proto/address[?metadata][#config]`) is reachable from this host
/// only: a loopback address, `localhost`, or a Unix socket or pipe.
pub fn is_local_endpoint(endpoint: &str) -> bool {
    let Some((protocol, rest)) = endpoint.split_once('/') else {
        return false;
    };
    if protocol.starts_with("unixsock") || protocol == "unixpipe" {
        return true;
    }
    let address = rest.split(['?', '#']).next().unwrap_or_default();
    let host = match address.strip_prefix('[') {
        Some(bracketed) => bracketed.split(']').next().unwrap_or_default(),
        None => address.rsplit_once(':').map_or(address, |(host, _)| host),
    };
    host.eq_ignore_ascii_case("localhost")
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Every string inside a JSON value.
fn strings_in(value: &serde_json::Value, out: &mut Vec<String>) {
    match value {
        serde_json::Value::String(s) => out.push(s.clone()),
        serde_json::Value::Array(items) => items.iter().for_each(|v| strings_in(v, out)),
        serde_json::Value::Object(map) => map.values().for_each(|v| strings_in(v, out)),
        _ => {}
    }
}

fn json_value(config: &Config, key: &str) -> serde_json::Value {
    config
        .get_json(key)
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// The user/password dictionary file `config` names
/// (`transport/auth/usrpwd/dictionary_file`), if any.
pub fn dictionary_file(config: &Config) -> Option<std::path::PathBuf> {
    match json_value(config, "transport/auth/usrpwd/dictionary_file") {
        serde_json::Value::String(path) => Some(path.into()),
        _ => None,
    }
}

/// The users of a dictionary file's `text` as zenoh reads it: its lines that are not
/// blank (`user:password` each; zenoh refuses the file at open if one is not). A
/// dictionary with none turns zenoh's user/password authentication off.
pub fn dictionary_users(text: &str) -> usize {
    text.lines().filter(|line| !line.trim().is_empty()).count()
}

/// The listen endpoints of `config` that other hosts can reach and that do not check
/// who connects. A listener checks its peers when zenoh's user/password authentication
/// has a dictionary of accepted users (`transport/auth/usrpwd/dictionary_file`, and
/// `dictionary_has_users`: the caller read the file, see [`dictionary_file`] and
/// [`dictionary_users`]), or, for `tls/` and `quic/` listeners, when mutual TLS is on
/// (`transport/link/tls/enable_mtls`).
///
/// A per-mode endpoint map (`{ router: [...], peer: [...] }`) counts the endpoints of the
/// config's own mode, the only ones zenoh opens (zenoh's default mode, `peer`, when none
/// is set). So zenoh's own defaults, which a config file without `listen` keeps, count
/// too: a peer listens on `tcp/[::]:0` and a router on `tcp/[::]:7447`, both exposed; a
/// client listens nowhere.
pub fn unauthenticated_listeners(config: &Config, dictionary_has_users: bool) -> Vec<String> {
    let mode = match json_value(config, "mode") {
        serde_json::Value::String(mode) => mode,
        _ => "peer".to_owned(),
    };
    let endpoints = match json_value(config, "listen/endpoints") {
        serde_json::Value::Object(mut per_mode) => {
            per_mode.remove(&mode).unwrap_or(serde_json::Value::Null)
        }
        endpoints => endpoints,
    };
    let mut listen = Vec::new();
    strings_in(&endpoints, &mut listen);
    let dictionary = dictionary_has_users && dictionary_file(config).is_some();
    let mtls = json_value(config, "transport/link/tls/enable_mtls") == serde_json::json!(true);
    listen
        .into_iter()
        .filter(|endpoint| !is_local_endpoint(endpoint))
        .filter(|endpoint| {
            let tls = endpoint.starts_with("tls/") || endpoint.starts_with("quic/");
            !(dictionary || (tls && mtls))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ZenohArgs, ZenohMode, build_config};

    #[test]
    fn endpoints_are_local_only_on_loopback() {
        for local in [
            "tcp/127.0.0.1:7447",
            "tcp/127.3.2.1:0",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tls/localhost:7447?prio=1#iface=lo",
            "unixsock-stream//tmp/zenoh.sock",
        ] {
            assert!(is_local_endpoint(local), "{local}");
        }
        for public in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/192.168.1.20:7447",
            "tls/zenohd:7447",
            "tcp/127.0.0.1.example.com:7447",
            "nonsense",
        ] {
            assert!(!is_local_endpoint(public), "{public}");
        }
    }

    #[test]
    fn public_listeners_need_a_user_dictionary_or_mutual_tls() {
        let public = ZenohArgs {
            listen: vec!["tcp/0.0.0.0:7447".into(), "tcp/127.0.0.1:7448".into()],
            ..ZenohArgs::default()
        };
        let config = build_config(&public, ZenohMode::Peer, &[]).unwrap();
        assert_eq!(
            unauthenticated_listeners(&config, true),
            ["tcp/0.0.0.0:7447"]
        );
        let with_users = ZenohArgs {
            overrides: vec![
                r#"transport/auth/usrpwd/dictionary_file="/etc/zenoh/users.txt""#.into(),
            ],
            ..public.clone()
        };
        let config = build_config(&with_users, ZenohMode::Peer, &[]).unwrap();
        assert_eq!(
            dictionary_file(&config).as_deref(),
            Some(std::path::Path::new("/etc/zenoh/users.txt"))
        );
        assert!(unauthenticated_listeners(&config, true).is_empty());
        // A dictionary without users: zenoh authenticates nobody.
        assert_eq!(
            unauthenticated_listeners(&config, false),
            ["tcp/0.0.0.0:7447"]
        );
        // Mutual TLS protects TLS listeners only.
        let mtls = ZenohArgs {
            listen: vec!["tls/0.0.0.0:7447".into(), "tcp/0.0.0.0:7448".into()],
            overrides: vec!["transport/link/tls/enable_mtls=true".into()],
            ..ZenohArgs::default()
        };
        let config = build_config(&mtls, ZenohMode::Peer, &[]).unwrap();
        assert_eq!(
            unauthenticated_listeners(&config, true),
            ["tcp/0.0.0.0:7448"]
        );
        let loopback = build_config(
            &ZenohArgs::default(),
            ZenohMode::Peer,
            &["tcp/127.0.0.1:7447"],
        )
        .unwrap();
        assert!(unauthenticated_listeners(&loopback, true).is_empty());
    }

    #[test]
    fn a_dictionary_counts_the_lines_zenoh_reads_as_users() {
        assert_eq!(dictionary_users(""), 0);
        assert_eq!(dictionary_users("\n  \n\t\n"), 0);
        assert_eq!(dictionary_users("farsight:secret\n\nother:pw"), 2);
    }

    #[test]
    fn per_mode_endpoints_count_for_the_config_mode_only() {
        let per_mode = |mode: &str| {
            let mut config = Config::default();
            config.insert_json5("mode", &format!("\"{mode}\"")).unwrap();
            unauthenticated_listeners(&config, true)
        };
        // zenoh's defaults, kept by a config file that names no listener (e.g. one that
        // only carries a client's user and password).
        assert_eq!(per_mode("peer"), ["tcp/[::]:0"]);
        assert_eq!(per_mode("router"), ["tcp/[::]:7447"]);
        assert!(per_mode("client").is_empty());
        assert_eq!(
            unauthenticated_listeners(&Config::default(), true),
            ["tcp/[::]:0"]
        );
        let mut explicit = Config::default();
        explicit
            .insert_json5(
                "listen/endpoints",
                r#"{ client: ["tcp/0.0.0.0:7447"], peer: ["tcp/127.0.0.1:7447"] }"#,
            )
            .unwrap();
        assert!(unauthenticated_listeners(&explicit, true).is_empty());
        explicit.insert_json5("mode", r#""client""#).unwrap();
        assert_eq!(
            unauthenticated_listeners(&explicit, true),
            ["tcp/0.0.0.0:7447"]
        );
    }
}
