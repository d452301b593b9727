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
}
