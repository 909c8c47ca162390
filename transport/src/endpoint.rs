//! Which zenoh endpoints a bridge accepts, checked where they are given: by the bridge, and
//! by the launcher before it starts any role (a mistyped endpoint on the hub would otherwise
//! surface only as a bridge that fails and is given up on while the run goes on).
//!
//! `PROTOCOL/HOST:PORT`, with zenoh's own options after `#` or `?` passed through. Plain
//! `tcp/` may only listen on a specific address (loopback or one interface), never on every
//! interface; `tls/` (the bridge's cargo feature `tls`, certificates in `--zenoh-config`) may.

#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    #[error("endpoint `{0}` is not of the form PROTOCOL/HOST:PORT (e.g. tcp/10.0.0.1:7447)")]
    Syntax(String),
    #[error(
        "endpoint `{endpoint}`: protocol `{protocol}` is not supported ({})",
        supported(*.tls_built)
    )]
    Protocol {
        endpoint: String,
        protocol: String,
        tls_built: bool,
    },
    #[error(
        "endpoint `{0}` listens on every interface without encryption: listen on loopback or \
         on one interface's address, or use tls/ (cargo feature `tls`, see docs/DESIGN.md)"
    )]
    Unencrypted(String),
}

fn supported(tls_built: bool) -> &'static str {
    if tls_built {
        "tcp, tls"
    } else {
        "tcp; tls needs the bridge's cargo feature `tls`"
    }
}

/// Checks one endpoint; `listening` for the hub's, `tls_built` when `tls/` is available.
pub fn check_endpoint(
    endpoint: &str,
    listening: bool,
    tls_built: bool,
) -> Result<(), EndpointError> {
    let syntax = || EndpointError::Syntax(endpoint.to_string());
    let (protocol, rest) = endpoint.split_once('/').ok_or_else(syntax)?;
    let address = rest.split(['#', '?']).next().unwrap_or_default();
    let (host, port) = address.rsplit_once(':').ok_or_else(syntax)?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(syntax());
    }
    match protocol {
        "tcp" => {}
        "tls" if tls_built => {}
        _ => {
            return Err(EndpointError::Protocol {
                endpoint: endpoint.to_string(),
                protocol: protocol.to_string(),
                tls_built,
            })
        }
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let every_interface = matches!(host, "0.0.0.0" | "::" | "0:0:0:0:0:0:0:0");
    if listening && protocol == "tcp" && every_interface {
        return Err(EndpointError::Unencrypted(endpoint.to_string()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_tcp_may_not_listen_on_every_interface() {
        for ok in ["tcp/127.0.0.1:7447", "tcp/10.0.0.1:7447", "tcp/[::1]:7447"] {
            assert_eq!(check_endpoint(ok, true, false), Ok(()), "{ok}");
        }
        for bad in ["tcp/0.0.0.0:7447", "tcp/[::]:7447"] {
            assert!(
                matches!(
                    check_endpoint(bad, true, false),
                    Err(EndpointError::Unencrypted(_))
                ),
                "{bad}"
            );
            assert_eq!(
                check_endpoint(bad, false, false),
                Ok(()),
                "connecting is fine"
            );
        }
    }

    #[test]
    fn malformed_and_unknown_endpoints_are_named() {
        for bad in [
            "",
            "127.0.0.1:7447",
            "tcp/127.0.0.1",
            "tcp/:7447",
            "tcp/h:port",
        ] {
            assert_eq!(
                check_endpoint(bad, false, true),
                Err(EndpointError::Syntax(bad.into())),
                "{bad}"
            );
        }
        let udp = check_endpoint("udp/10.0.0.1:7447", false, true).unwrap_err();
        assert!(matches!(udp, EndpointError::Protocol { .. }), "{udp}");
        assert!(udp.to_string().contains("(tcp, tls)"), "{udp}");
        for tls_built in [false, true] {
            let tls = check_endpoint("tls/0.0.0.0:7447", true, tls_built);
            assert_eq!(tls.is_ok(), tls_built, "{tls:?}");
        }
        let without = check_endpoint("tls/10.0.0.1:7447", false, false).unwrap_err();
        assert!(
            without.to_string().contains("cargo feature `tls`"),
            "{without}"
        );
        assert_eq!(
            check_endpoint("tcp/10.0.0.1:7447#iface=eth0", false, false),
            Ok(())
        );
    }
}
