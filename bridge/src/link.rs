//! The zenoh side of the bridge: its side, its endpoints and the session config.
//!
//! The hub (the host of replay server and learner) runs zenoh in router mode and listens on
//! explicit endpoints; remote bridges run in client mode and connect to it, retrying forever
//! (a client whose session closes reconnects by itself). Multicast scouting is off: peers are
//! found only through the endpoints given, so a run never joins a stranger's zenoh network.
//! Which endpoints are acceptable is `transport::endpoint`'s (shared with the launcher).

use std::path::Path;
use transport::endpoint::EndpointError;

#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    #[error(transparent)]
    Endpoint(#[from] EndpointError),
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

/// Checks one endpoint (`transport::endpoint`), with `tls/` as this build has it.
pub fn check_endpoint(endpoint: &str, listening: bool) -> Result<(), LinkError> {
    transport::endpoint::check_endpoint(endpoint, listening, cfg!(feature = "tls"))?;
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
    fn endpoints_are_checked_with_tls_as_this_build_has_it() {
        assert_eq!(
            check_endpoint("tls/0.0.0.0:7447", true).is_ok(),
            cfg!(feature = "tls")
        );
        assert!(matches!(
            check_endpoint("tcp/0.0.0.0:7447", true),
            Err(LinkError::Endpoint(EndpointError::Unencrypted(_)))
        ));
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
