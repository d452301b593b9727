//! The service's configuration (TOML, `--config`; unknown fields refused, bad values named).
//!
//! By default it listens on `127.0.0.1:8080` and joins Zenoh in peer mode connected to both
//! stations' default loopback endpoints (the slave's `tcp/127.0.0.1:7447`, the master's
//! `tcp/127.0.0.1:7448`), so it sees a default trial on this machine with no configuration.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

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
    /// Who may do what.
    #[serde(default)]
    pub auth: AuthConfig,
    /// Request size, rate and work bounds.
    #[serde(default)]
    pub limits: LimitsConfig,
    /// Cross-origin access.
    #[serde(default)]
    pub cors: CorsConfig,
    /// Whose operator this service speaks for.
    #[serde(default)]
    pub operator: OperatorConfig,
}

/// `[operator]`: the operator key this service signs commands with
/// ([`protocol::operator`]); a station takes an acknowledge or a start only when it is signed
/// with its own site's key.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorConfig {
    /// The key file (created if missing); by default
    /// [`protocol::operator::default_key_path`], the stations' default too.
    #[serde(default)]
    pub key_file: Option<PathBuf>,
    /// The origin name the signed commands carry (recorded by the station).
    #[serde(default = "default_origin")]
    pub origin: String,
}

fn default_origin() -> String {
    "web-status".into()
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            key_file: None,
            origin: default_origin(),
        }
    }
}

/// The environment variable that carries the bearer token (it wins over `auth.token_file`).
pub const TOKEN_ENV: &str = "TELEHAPTIC_WEB_TOKEN";
/// The shortest token accepted.
pub const MIN_TOKEN_CHARS: usize = 16;

/// `[auth]`: a bearer token guards control (e-stop, acknowledge) and recording downloads;
/// without a token configured those routes refuse everyone.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuthConfig {
    /// A file holding the token (surrounding whitespace ignored); `TELEHAPTIC_WEB_TOKEN` wins.
    #[serde(default)]
    pub token_file: Option<PathBuf>,
    /// Require the token for the read-only status routes too (default: open).
    #[serde(default)]
    pub protect_status: bool,
    /// Open the read-only recordings routes (list, info, summary, plot) without the token,
    /// for a lab that wants it (default: closed; trial recordings are patient-trial data).
    /// Without the token, a recording's metadata leaves out its configuration and paths;
    /// download and CSV always need the token.
    #[serde(default)]
    pub open_recordings: bool,
}

impl AuthConfig {
    /// The token: from `TELEHAPTIC_WEB_TOKEN` (`env`), else the file, else none.
    ///
    /// # Errors
    /// An unreadable file, or a token shorter than [`MIN_TOKEN_CHARS`].
    pub fn token(&self, env: Option<String>) -> Result<Option<String>, ConfigError> {
        let from_env = env.is_some();
        let token = match (env, &self.token_file) {
            (Some(t), _) => t.trim().to_owned(),
            (None, Some(path)) => std::fs::read_to_string(path)
                .map_err(|source| ConfigError::Read {
                    path: path.display().to_string(),
                    source,
                })?
                .trim()
                .to_owned(),
            (None, None) => return Ok(None),
        };
        if token.chars().count() < MIN_TOKEN_CHARS {
            return Err(ConfigError::Invalid {
                field: if from_env {
                    TOKEN_ENV
                } else {
                    "auth.token_file"
                },
                reason: format!("the token must be at least {MIN_TOKEN_CHARS} characters"),
            });
        }
        Ok(Some(token))
    }
}

/// `[limits]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Largest request body (bytes); larger is refused with 413.
    #[serde(default = "default_body_bytes")]
    pub body_bytes: usize,
    /// Requests per second per client address on the status routes (429 beyond).
    #[serde(default = "default_status_per_s")]
    pub status_per_s: f64,
    /// Requests per second per client on control, download, export and summary routes.
    #[serde(default = "default_heavy_per_s")]
    pub heavy_per_s: f64,
    /// How long to wait for stations to answer a recordings query (s).
    #[serde(default = "default_query_timeout_s")]
    pub query_timeout_s: f64,
    /// Largest recording exported to CSV or summarised (those read it whole; bytes).
    #[serde(default = "default_export_bytes")]
    pub export_bytes: u64,
    /// The most a recording exported or summarised may decode to (bytes): its chunks'
    /// declared uncompressed sizes, checked before anything is decompressed.
    #[serde(default = "default_export_decoded_bytes")]
    pub export_decoded_bytes: u64,
    /// Requests per second per client on the recordings list and info routes (each one a
    /// query a station answers from its disk).
    #[serde(default = "default_recordings_per_s")]
    pub recordings_per_s: f64,
    /// Requests per second on the recordings reads (list, info, summary, plot) from all
    /// clients together: what the service asks the stations, however many clients there are.
    #[serde(default = "default_recordings_total_per_s")]
    pub recordings_total_per_s: f64,
    /// HTTP connections open at once; beyond it new ones are closed at once. The service
    /// raises its open-file limit to fit.
    #[serde(default = "default_max_connections")]
    pub max_connections: usize,
    /// How long a connection may take to send a request's headers, and may sit idle between
    /// requests (s).
    #[serde(default = "default_header_timeout_s")]
    pub header_timeout_s: f64,
    /// How long a request's body may take to arrive (s).
    #[serde(default = "default_request_timeout_s")]
    pub request_timeout_s: f64,
}

fn default_export_decoded_bytes() -> u64 {
    512 << 20
}
fn default_recordings_per_s() -> f64 {
    20.0
}
fn default_recordings_total_per_s() -> f64 {
    50.0
}
fn default_max_connections() -> usize {
    4096
}
fn default_header_timeout_s() -> f64 {
    10.0
}
fn default_request_timeout_s() -> f64 {
    30.0
}

fn default_body_bytes() -> usize {
    64 * 1024
}
fn default_status_per_s() -> f64 {
    5000.0
}
fn default_heavy_per_s() -> f64 {
    10.0
}
fn default_query_timeout_s() -> f64 {
    2.0
}
fn default_export_bytes() -> u64 {
    64 << 20
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            body_bytes: default_body_bytes(),
            status_per_s: default_status_per_s(),
            heavy_per_s: default_heavy_per_s(),
            query_timeout_s: default_query_timeout_s(),
            export_bytes: default_export_bytes(),
            export_decoded_bytes: default_export_decoded_bytes(),
            recordings_per_s: default_recordings_per_s(),
            recordings_total_per_s: default_recordings_total_per_s(),
            max_connections: default_max_connections(),
            header_timeout_s: default_header_timeout_s(),
            request_timeout_s: default_request_timeout_s(),
        }
    }
}

/// `[cors]`: origins other than the service's own that may call the API from a browser.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorsConfig {
    /// E.g. `["https://lab.example.org"]`; empty (the default) allows none.
    #[serde(default)]
    pub allowed_origins: Vec<String>,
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
            auth: AuthConfig::default(),
            limits: LimitsConfig::default(),
            cors: CorsConfig::default(),
            operator: OperatorConfig::default(),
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
        let positive = |field, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    field,
                    reason: format!("{v} is not a positive number"),
                })
            }
        };
        positive("limits.status_per_s", self.limits.status_per_s)?;
        positive("limits.heavy_per_s", self.limits.heavy_per_s)?;
        positive("limits.query_timeout_s", self.limits.query_timeout_s)?;
        positive("limits.recordings_per_s", self.limits.recordings_per_s)?;
        positive(
            "limits.recordings_total_per_s",
            self.limits.recordings_total_per_s,
        )?;
        positive("limits.header_timeout_s", self.limits.header_timeout_s)?;
        positive("limits.request_timeout_s", self.limits.request_timeout_s)?;
        if self.limits.max_connections == 0 {
            return Err(ConfigError::Invalid {
                field: "limits.max_connections",
                reason: "must be at least 1".into(),
            });
        }
        if self.limits.body_bytes == 0 {
            return Err(ConfigError::Invalid {
                field: "limits.body_bytes",
                reason: "must be at least 1".into(),
            });
        }
        for origin in &self.cors.allowed_origins {
            if !(origin.starts_with("http://") || origin.starts_with("https://"))
                || origin.ends_with('/')
                || origin.contains('*')
            {
                return Err(ConfigError::Invalid {
                    field: "cors.allowed_origins",
                    reason: format!("{origin:?} is not an origin like https://host[:port]"),
                });
            }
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
        let rate = WebStatusConfig::from_toml("[limits]\nheavy_per_s = 0").unwrap_err();
        assert!(rate.to_string().contains("limits.heavy_per_s"), "{rate}");
        let origin = WebStatusConfig::from_toml("[cors]\nallowed_origins = [\"*\"]").unwrap_err();
        assert!(
            origin.to_string().contains("cors.allowed_origins"),
            "{origin}"
        );
    }

    #[test]
    fn the_token_comes_from_the_environment_first_then_the_file_and_must_be_long() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("token");
        std::fs::write(&file, "  file-token-0123456789\n").unwrap();
        let auth = AuthConfig {
            token_file: Some(file),
            ..AuthConfig::default()
        };
        assert_eq!(
            auth.token(None).unwrap().as_deref(),
            Some("file-token-0123456789")
        );
        assert_eq!(
            auth.token(Some("env-token-0123456789".into()))
                .unwrap()
                .as_deref(),
            Some("env-token-0123456789")
        );
        let short = auth.token(Some("short".into())).unwrap_err();
        assert!(short.to_string().contains("at least 16"), "{short}");
        assert_eq!(AuthConfig::default().token(None).unwrap(), None);
        let missing = AuthConfig {
            token_file: Some(dir.path().join("absent")),
            ..AuthConfig::default()
        };
        assert!(
            missing
                .token(None)
                .unwrap_err()
                .to_string()
                .contains("absent")
        );
    }
}
