//! The zenoh side of the bridge: which endpoints are acceptable and the session config.
//!
//! The hub (the host of replay server and learner) runs zenoh in router mode and listens on
//! explicit endpoints; remote bridges run in client mode and connect to it, retrying forever
//! (a client whose session closes reconnects by itself). Multicast scouting is off: peers are
//! found only through the endpoints given, so a run never joins a stranger's zenoh network.
//! Plain `tcp/` may only listen on a specific address (loopback or one interface), never on
//! all interfaces; `tls/` endpoints (cargo feature `tls`, certificates in `--zenoh-config`)
//! may.

use std::path::Path;

#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    #[error("endpoint `{0}` is not of the form PROTOCOL/HOST:PORT (e.g. tcp/10.0.0.1:7447)")]
    Syntax(String),
    #[error("endpoint `{endpoint}`: protocol `{protocol}` is not supported (tcp{tls})")]
    Protocol {
        endpoint: String,
        protocol: String,
        tls: &'static str,
    },
    #[error(
        "endpoint `{0}` listens on every interface without encryption: listen on loopback or \
         on one interface's address, or use tls/ (cargo feature `tls`, see docs/DESIGN.md)"
    )]
    Unencrypted(String),
    #[error("give either --listen (the hub) or --connect (a remote host), not both")]
    Side,
    #[error("zenoh config: {0}")]
    Config(String),
}

/// Which end of the link this bridge is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Side {
    /// Beside the replay server and learner: listens.
    Hub { listen: Vec<String> },
    /// Beside actors on another host: connects to the hub.
    Remote { connect: Vec<String> },
}

impl Side {
    pub fn from_args(listen: &[String], connect: &[String]) -> Result<Self, LinkError> {
        let side = match (listen.is_empty(), connect.is_empty()) {
            (false, true) => Self::Hub {
                listen: listen.to_vec(),
            },
            (true, false) => Self::Remote {
                connect: connect.to_vec(),
            },
            _ => return Err(LinkError::Side),
        };
        for endpoint in side.endpoints() {
            check_endpoint(endpoint, matches!(side, Self::Hub { .. }))?;
        }
        Ok(side)
    }

    pub fn endpoints(&self) -> &[String] {
        match self {
            Self::Hub { listen } => listen,
            Self::Remote { connect } => connect,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::Hub { .. } => "hub",
            Self::Remote { .. } => "remote",
        }
    }
}

const TLS: &str = if cfg!(feature = "tls") {
    ", tls"
} else {
    "; tls needs the cargo feature `tls`"
};

/// Checks one endpoint: known protocol, `HOST:PORT` address, and for listening plain tcp a
/// specific host. Zenoh's own options after `#` or `?` are passed through.
pub fn check_endpoint(endpoint: &str, listening: bool) -> Result<(), LinkError> {
    let syntax = || LinkError::Syntax(endpoint.to_string());
    let (protocol, rest) = endpoint.split_once('/').ok_or_else(syntax)?;
    let address = rest.split(['#', '?']).next().unwrap_or_default();
    let (host, port) = address.rsplit_once(':').ok_or_else(syntax)?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(syntax());
    }
    let tls_built = cfg!(feature = "tls");
    match protocol {
        "tcp" => {}
        "tls" if tls_built => {}
        _ => {
            return Err(LinkError::Protocol {
                endpoint: endpoint.to_string(),
                protocol: protocol.to_string(),
                tls: TLS,
            })
        }
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let every_interface = matches!(host, "0.0.0.0" | "::" | "0:0:0:0:0:0:0:0");
    if listening && protocol == "tcp" && every_interface {
        return Err(LinkError::Unencrypted(endpoint.to_string()));
    }
    Ok(())
}

/// The zenoh config of one side, on top of `base` (a JSON5 zenoh config file: TLS
/// certificates, user/password authentication, lease...) when given.
pub fn zenoh_config(side: &Side, base: Option<&Path>) -> Result<zenoh::Config, LinkError> {
    let mut config = match base {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| LinkError::Config(format!("{}: {e}", path.display())))?,
        None => zenoh::Config::default(),
    };
    let endpoints = format!(
        "[{}]",
        side.endpoints()
            .iter()
            .map(|e| format!("{e:?}"))
            .collect::<Vec<_>>()
            .join(",")
    );
    let mut settings = vec![
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
        // A blocked lossless message would otherwise close the session after 5 s; let the
        // lease (10 s by default) decide when the other side is gone instead, so that a
        // short network cut loses nothing.
        (
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            "60000000".to_string(),
        ),
    ];
    match side {
        Side::Hub { .. } => {
            settings.push(("mode", "\"router\"".into()));
            settings.push(("listen/endpoints", endpoints));
        }
        Side::Remote { .. } => {
            settings.push(("mode", "\"client\"".into()));
            settings.push(("listen/endpoints", "[]".into()));
            settings.push(("connect/endpoints", endpoints));
            // Wait for the hub however long it takes to come up, and retry after a loss.
            settings.push(("connect/timeout_ms", "-1".into()));
            settings.push(("connect/exit_on_failure", "false".into()));
            settings.push((
                "connect/retry",
                "{ period_init_ms: 500, period_max_ms: 2000, period_increase_factor: 2 }".into(),
            ));
        }
    }
    for (key, value) in settings {
        config
            .insert_json5(key, &value)
            .map_err(|e| LinkError::Config(format!("{key} = {value}: {e}")))?;
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_tcp_may_not_listen_on_every_interface() {
        for ok in ["tcp/127.0.0.1:7447", "tcp/10.0.0.1:7447", "tcp/[::1]:7447"] {
            assert_eq!(check_endpoint(ok, true), Ok(()), "{ok}");
        }
        for bad in ["tcp/0.0.0.0:7447", "tcp/[::]:7447"] {
            assert!(
                matches!(check_endpoint(bad, true), Err(LinkError::Unencrypted(_))),
                "{bad}"
            );
            assert_eq!(check_endpoint(bad, false), Ok(()), "connecting is fine");
        }
    }

    #[test]
    fn malformed_and_unknown_endpoints_are_named() {
        for bad in ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/:7447", "tcp/h:port"] {
            assert_eq!(
                check_endpoint(bad, false),
                Err(LinkError::Syntax(bad.into())),
                "{bad}"
            );
        }
        assert!(matches!(
            check_endpoint("udp/10.0.0.1:7447", false),
            Err(LinkError::Protocol { .. })
        ));
        assert_eq!(
            check_endpoint("tls/0.0.0.0:7447", true).is_ok(),
            cfg!(feature = "tls")
        );
        assert_eq!(
            check_endpoint("tcp/10.0.0.1:7447#iface=eth0", false),
            Ok(())
        );
    }

    #[test]
    fn a_bridge_is_either_hub_or_remote() {
        let e = |s: &str| vec![s.to_string()];
        assert_eq!(Side::from_args(&[], &[]), Err(LinkError::Side));
        assert_eq!(
            Side::from_args(&e("tcp/10.0.0.1:1"), &e("tcp/10.0.0.1:1")),
            Err(LinkError::Side)
        );
        assert!(matches!(
            Side::from_args(&e("tcp/10.0.0.1:1"), &[]),
            Ok(Side::Hub { .. })
        ));
        assert!(Side::from_args(&e("tcp/0.0.0.0:1"), &[]).is_err());
    }

    #[test]
    fn configs_build_for_both_sides_and_bad_files_are_refused() {
        let hub = Side::from_args(&["tcp/127.0.0.1:7447".into()], &[]).unwrap();
        let remote = Side::from_args(&[], &["tcp/127.0.0.1:7447".into()]).unwrap();
        for side in [hub, remote] {
            let config = zenoh_config(&side, None).unwrap();
            assert_eq!(
                config.get_json("scouting/multicast/enabled").unwrap(),
                "false"
            );
        }
        let dir = std::env::temp_dir().join(format!("bridge-link-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.json5");
        std::fs::write(&bad, "{ mode: 12 }").unwrap();
        let side = Side::from_args(&[], &["tcp/127.0.0.1:7447".into()]).unwrap();
        assert!(matches!(
            zenoh_config(&side, Some(&bad)),
            Err(LinkError::Config(_))
        ));
        std::fs::remove_dir_all(dir).unwrap();
    }
}
