//! A Zenoh router for a Telehaptic site.
//!
//! Each site of a two-site deployment runs one router; the stations and web-status join it as
//! Zenoh *clients*, and the routers connect to each other (`deploy/zenoh/`). This is a
//! router-mode session of the workspace's own Zenoh (1.10, the stations' version, with the
//! TCP, UDP and TLS transports and access control) rather than `zenohd`: installing `zenohd`
//! from crates.io builds Zenoh a second time with its plugins (REST, storage manager) that a
//! site router does not use, and a version drift between router and stations would be one
//! more thing to check.
//!
//! Why clients behind routers rather than peers: a *peer* whose only endpoint is a router
//! expects to reach the other peers directly (Zenoh's peers form a full mesh, gossip tells
//! them where to connect, and a router does not forward between two peers of its own mesh),
//! so two peers that cannot reach each other exchange nothing through the router. Clients
//! send everything through their router, which is what a site boundary is for.

use std::path::Path;

/// A refused router configuration.
#[derive(Debug, thiserror::Error)]
pub enum RouterConfigError {
    /// The JSON5 file could not be read or parsed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// A `--cfg KEY:VALUE` override was malformed or refused.
    #[error("--cfg {setting:?}: {reason}")]
    Override {
        /// The override as given.
        setting: String,
        /// Why.
        reason: String,
    },
    /// The file asks for another mode than `router`.
    #[error("mode is {0}: a site router must run in router mode (or leave mode out)")]
    Mode(String),
    /// The router would run open: plaintext listeners or no access control.
    #[error(
        "refusing to run an open router: {}; give --config deploy/zenoh/router.json5 (TLS with mutual authentication and access control), or --insecure-loopback for a test router listening on loopback only",
        .0.join("; ")
    )]
    Open(Vec<String>),
}

/// Whether a router configured as `config` is closed: every listen endpoint TLS or QUIC with
/// mutual authentication, and access control enabled. With `insecure_loopback`, plaintext and
/// no access control are allowed, but only on loopback listen endpoints.
///
/// # Errors
/// [`RouterConfigError::Open`] naming each thing that leaves it open.
pub fn require_closed(
    config: &zenoh::Config,
    insecure_loopback: bool,
) -> Result<(), RouterConfigError> {
    let json = |key: &str| {
        config
            .get_json(key)
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .unwrap_or_default()
    };
    let listen: Vec<String> = match json("listen/endpoints") {
        serde_json::Value::Array(v) => v
            .iter()
            .filter_map(|e| e.as_str().map(str::to_owned))
            .collect(),
        // Zenoh's per-mode form, `{ router: [...], peer: [...] }`.
        serde_json::Value::Object(m) => m
            .get("router")
            .and_then(|v| v.as_array())
            .map(|v| {
                v.iter()
                    .filter_map(|e| e.as_str().map(str::to_owned))
                    .collect()
            })
            .unwrap_or_default(),
        _ => Vec::new(),
    };
    let mut open = Vec::new();
    if insecure_loopback {
        for endpoint in &listen {
            if !is_loopback_endpoint(endpoint) {
                open.push(format!(
                    "--insecure-loopback allows loopback listeners only, not {endpoint}"
                ));
            }
        }
        if listen.is_empty() {
            open.push("--insecure-loopback needs explicit loopback listen endpoints (Zenoh's default listens on every interface)".into());
        }
        return if open.is_empty() {
            Ok(())
        } else {
            Err(RouterConfigError::Open(open))
        };
    }
    if listen.is_empty() {
        open.push(
            "no listen endpoints configured (Zenoh's default is plaintext tcp/[::]:7447)".into(),
        );
    }
    let plaintext: Vec<&String> = listen
        .iter()
        .filter(|e| !(e.starts_with("tls/") || e.starts_with("quic/")))
        .collect();
    if !plaintext.is_empty() {
        open.push(format!(
            "plaintext listen endpoints {plaintext:?} (TLS missing)"
        ));
    }
    if json("transport/link/tls/enable_mtls") != serde_json::Value::Bool(true) {
        open.push("transport/link/tls/enable_mtls is not true (clients unauthenticated)".into());
    }
    if json("access_control/enabled") != serde_json::Value::Bool(true) {
        open.push("access_control/enabled is not true (ACL missing)".into());
    }
    if open.is_empty() {
        Ok(())
    } else {
        Err(RouterConfigError::Open(open))
    }
}

/// `tcp/127.0.0.1:7447`, `udp/[::1]:7447`, `tls/localhost:7447`: a listen endpoint bound to
/// loopback.
fn is_loopback_endpoint(endpoint: &str) -> bool {
    let Some((_, address)) = endpoint.split_once('/') else {
        return false;
    };
    // Endpoint metadata and configuration follow `?` and `#`.
    protocol::zenoh_link::is_loopback(address.split(['?', '#']).next().unwrap_or_default())
}

/// The router's Zenoh configuration: `file` (JSON5; Zenoh's defaults if none), then each
/// `KEY:VALUE` override in `overrides` (`VALUE` is JSON5, as `zenohd --cfg` takes it), in
/// router mode.
///
/// # Errors
/// [`RouterConfigError`] naming the file, the override or the mode that was refused.
pub fn router_config(
    file: Option<&Path>,
    overrides: &[String],
) -> Result<zenoh::Config, RouterConfigError> {
    let mut config = match file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| RouterConfigError::File {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    if file.is_some() {
        // A file written for a client would silently become a router: refuse instead. (A file
        // that leaves `mode` out reads as `null` or as Zenoh's default, `peer`.)
        let mode = config.get_json("mode").unwrap_or_default();
        let mode = mode.trim_matches('"');
        if !matches!(mode, "router" | "peer" | "null") {
            return Err(RouterConfigError::Mode(mode.to_owned()));
        }
    }
    config
        .insert_json5("mode", "\"router\"")
        .map_err(|e| RouterConfigError::Override {
            setting: "mode".into(),
            reason: e.to_string(),
        })?;
    for setting in overrides {
        let Some((key, value)) = setting.split_once(':') else {
            return Err(RouterConfigError::Override {
                setting: setting.clone(),
                reason: "expected KEY:VALUE, e.g. listen/endpoints:[\"tls/0.0.0.0:7447\"]".into(),
            });
        };
        if key == "mode" {
            return Err(RouterConfigError::Mode(value.to_owned()));
        }
        config
            .insert_json5(key, value)
            .map_err(|e| RouterConfigError::Override {
                setting: setting.clone(),
                reason: e.to_string(),
            })?;
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_and_overrides_make_a_router() {
        let dir = std::env::temp_dir().join(format!("router-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("site.json5");
        std::fs::write(
            &file,
            "{\n  // a comment, as JSON5 allows\n  listen: { endpoints: [\"tcp/127.0.0.1:0\"] },\n}\n",
        )
        .unwrap();
        let c = router_config(
            Some(&file),
            &["connect/endpoints:[\"tcp/127.0.0.1:7999\"]".into()],
        )
        .unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            "[\"tcp/127.0.0.1:7999\"]"
        );

        std::fs::write(&file, "{ mode: \"client\" }").unwrap();
        let err = router_config(Some(&file), &[]).unwrap_err().to_string();
        assert!(err.contains("mode is client"), "{err}");
        let err = router_config(None, &["listen/endpoints".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("KEY:VALUE"), "{err}");
        let err = router_config(None, &["no/such/key:1".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("no/such/key"), "{err}");
        std::fs::write(&file, "{ listen: ").unwrap();
        let err = router_config(Some(&file), &[]).unwrap_err().to_string();
        assert!(err.contains("site.json5"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn repo_router_json5() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh/router.json5")
    }

    #[test]
    fn only_a_closed_router_runs_unless_told_insecure_loopback() {
        // Zenoh's defaults: plaintext on every interface, no ACL.
        let bare = router_config(None, &[]).unwrap();
        let err = require_closed(&bare, false).unwrap_err().to_string();
        for named in ["listen endpoints", "enable_mtls", "access_control/enabled"] {
            assert!(err.contains(named), "{named}: {err}");
        }
        assert!(err.contains("TLS missing"), "{err}");
        let err = require_closed(&bare, true).unwrap_err().to_string();
        assert!(err.contains("not tcp/[::]:7447"), "{err}");
        let none = router_config(None, &["listen/endpoints:[]".into()]).unwrap();
        let err = require_closed(&none, true).unwrap_err().to_string();
        assert!(err.contains("explicit loopback"), "{err}");
        // The site file is closed; `--cfg` can open it only together with the flag.
        let site = repo_router_json5();
        assert!(require_closed(&router_config(Some(&site), &[]).unwrap(), false).is_ok());
        let no_acl = router_config(Some(&site), &["access_control/enabled:false".into()]).unwrap();
        let err = require_closed(&no_acl, false).unwrap_err().to_string();
        assert!(err.contains("ACL missing"), "{err}");
        let plain = router_config(
            Some(&site),
            &["listen/endpoints:[\"tcp/0.0.0.0:7447\"]".into()],
        )
        .unwrap();
        let err = require_closed(&plain, false).unwrap_err().to_string();
        assert!(err.contains("TLS missing"), "{err}");
        assert!(err.contains("--insecure-loopback"), "{err}");
        // The flag allows plaintext without ACL on loopback, never beyond it.
        let lo = router_config(
            None,
            &["listen/endpoints:[\"tcp/127.0.0.1:7447\",\"udp/[::1]:7447\"]".into()],
        )
        .unwrap();
        assert!(require_closed(&lo, true).is_ok());
        let wide =
            router_config(None, &["listen/endpoints:[\"tcp/0.0.0.0:7447\"]".into()]).unwrap();
        let err = require_closed(&wide, true).unwrap_err().to_string();
        assert!(err.contains("not tcp/0.0.0.0:7447"), "{err}");
        for (endpoint, loopback) in [
            ("tcp/127.0.0.1:7447", true),
            ("tcp/localhost:7447", true),
            ("tls/[::1]:7447#iface=lo", true),
            ("tcp/[::]:7447", false),
            ("tcp/10.0.0.1:7447", false),
            ("garbage", false),
        ] {
            assert_eq!(is_loopback_endpoint(endpoint), loopback, "{endpoint}");
        }
    }
}
