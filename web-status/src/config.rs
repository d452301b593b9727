//! The service's configuration (TOML, `--config`; unknown fields refused, bad values named).
//!
//! By default it listens on `127.0.0.1:8080` and joins Zenoh in peer mode connected to both
//! stations' default loopback endpoints (the slave's `tcp/127.0.0.1:7447`, the master's
//! `tcp/127.0.0.1:7448`), so it sees a default trial on this machine with no configuration.

use std::net::SocketAddr;
use std::path::Path;

use protocol::zenoh_link::{DEFAULT_MASTER_ENDPOINT, DEFAULT_SLAVE_ENDPOINT, ZenohConfig};
use serde::Deserialize;

/// The service's configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebStatusConfig {
    /// The HTTP listen address.
    #[serde(default = "default_listen")]
    pub listen: SocketAddr,
    /// The Zenoh session; connects to both stations' loopback defaults when absent.
    #[serde(default = "default_zenoh")]
    pub zenoh: ZenohConfig,
    /// A station whose last status is older than this is reported stale (s).
    #[serde(default = "default_stale_after_s")]
    pub stale_after_s: f64,
}

fn default_listen() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 8080))
}

/// Peer mode, connected to both stations' default endpoints, listening on none.
#[must_use]
pub fn default_zenoh() -> ZenohConfig {
    ZenohConfig {
        connect: vec![
            DEFAULT_SLAVE_ENDPOINT.into(),
            DEFAULT_MASTER_ENDPOINT.into(),
        ],
        ..ZenohConfig::default()
    }
}

fn default_stale_after_s() -> f64 {
    2.0
}

impl Default for WebStatusConfig {
    fn default() -> Self {
        Self {
            listen: default_listen(),
            zenoh: default_zenoh(),
            stale_after_s: default_stale_after_s(),
        }
    }
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed or names an unknown field (toml's message names it).
    #[error("{path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// Why.
        source: toml::de::Error,
    },
    /// A value is out of range.
    #[error("`{field}`: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
}

impl WebStatusConfig {
    /// Reads and validates a file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and the field.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| match e {
            ConfigError::Parse { source, .. } => ConfigError::Parse {
                path: path.display().to_string(),
                source,
            },
            other => other,
        })
    }

    /// Parses and validates TOML text.
    ///
    /// # Errors
    /// [`ConfigError`] naming the field.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: "config".into(),
            source,
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Checks the values serde cannot.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.stale_after_s.is_finite() && self.stale_after_s > 0.0) {
            return Err(ConfigError::Invalid {
                field: "stale_after_s",
                reason: format!("{} is not a positive number of seconds", self.stale_after_s),
            });
        }
        self.zenoh.to_zenoh().map_err(|e| ConfigError::Invalid {
            field: "zenoh",
            reason: e.to_string(),
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_connect_to_both_stations_on_loopback() {
        let c = WebStatusConfig::from_toml("").unwrap();
        assert_eq!(c, WebStatusConfig::default());
        assert_eq!(c.listen.to_string(), "127.0.0.1:8080");
        assert_eq!(
            c.zenoh.connect,
            [DEFAULT_SLAVE_ENDPOINT, DEFAULT_MASTER_ENDPOINT]
        );
        assert_eq!(c.zenoh.mode, "peer");
    }

    #[test]
    fn the_deployed_config_spells_out_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/configs/web-status.toml");
        assert_eq!(
            WebStatusConfig::from_file(&path).unwrap(),
            WebStatusConfig::default()
        );
    }

    #[test]
    fn bad_configs_name_the_field() {
        let unknown = WebStatusConfig::from_toml("lisen = \"127.0.0.1:1\"").unwrap_err();
        assert!(unknown.to_string().contains("lisen"), "{unknown}");
        let addr = WebStatusConfig::from_toml("listen = \"localhost\"").unwrap_err();
        assert!(addr.to_string().contains("listen"), "{addr}");
        let stale = WebStatusConfig::from_toml("stale_after_s = -1.0").unwrap_err();
        assert!(stale.to_string().contains("stale_after_s"), "{stale}");
        let mode = WebStatusConfig::from_toml("[zenoh]\nmode = \"router\"").unwrap_err();
        assert!(mode.to_string().contains("mode"), "{mode}");
    }
}
