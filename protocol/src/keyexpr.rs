//! Key expressions: `telehaptic/<trial>/<role>/<stream>` (DESIGN §6), as typed values, built
//! and parsed in one place so no station formats a key by hand.
//!
//! Trial names come from users, so they are validated: 1–64 characters of `a–z`, `0–9`, `-`
//! and `_`, starting with a letter or digit. That keeps them clear of Zenoh's key-expression
//! syntax (`/`, `*`, `$`, `?`, `#`) and of anything a shell or a file name would trip over.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::message::Role;

/// The first segment of every key.
pub const PREFIX: &str = "telehaptic";
/// Longest trial name.
pub const MAX_TRIAL_NAME: usize = 64;

/// A validated trial name.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct TrialName(String);

/// Why a trial name or key expression was rejected.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyError {
    /// Empty or longer than [`MAX_TRIAL_NAME`].
    #[error("trial name must be 1 to {MAX_TRIAL_NAME} characters, got {len}")]
    TrialNameLength {
        /// Its length.
        len: usize,
    },
    /// A character outside `a–z 0–9 - _`.
    #[error("trial name {name:?} has {bad:?} at position {at}; use a-z, 0-9, '-' and '_'")]
    TrialNameCharacter {
        /// The name.
        name: String,
        /// The character.
        bad: char,
        /// Its position.
        at: usize,
    },
    /// Must start with a letter or digit.
    #[error("trial name {name:?} must start with a letter or digit")]
    TrialNameStart {
        /// The name.
        name: String,
    },
    /// Not `telehaptic/<trial>/<role>/<stream>`.
    #[error("{key:?} is not a telehaptic/<trial>/<role>/<stream> key")]
    Shape {
        /// The key.
        key: String,
    },
    /// A role other than `master` or `slave`.
    #[error("unknown role {role:?} (master or slave)")]
    Role {
        /// The segment.
        role: String,
    },
    /// A stream name this protocol does not define.
    #[error("unknown stream {stream:?}")]
    Stream {
        /// The segment.
        stream: String,
    },
}

impl TrialName {
    /// Validates `name`.
    ///
    /// # Errors
    /// [`KeyError`] describing the first problem.
    pub fn new(name: &str) -> Result<Self, KeyError> {
        if name.is_empty() || name.len() > MAX_TRIAL_NAME {
            return Err(KeyError::TrialNameLength { len: name.len() });
        }
        if let Some((at, bad)) = name.char_indices().find(|(_, c)| {
            !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '-' || *c == '_')
        }) {
            return Err(KeyError::TrialNameCharacter {
                name: name.to_owned(),
                bad,
                at,
            });
        }
        if !name.starts_with(|c: char| c.is_ascii_alphanumeric()) {
            return Err(KeyError::TrialNameStart {
                name: name.to_owned(),
            });
        }
        Ok(Self(name.to_owned()))
    }

    /// The name.
    #[must_use]
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for TrialName {
    type Error = KeyError;
    fn try_from(s: String) -> Result<Self, KeyError> {
        Self::new(&s)
    }
}

impl From<TrialName> for String {
    fn from(t: TrialName) -> String {
        t.0
    }
}

impl fmt::Display for TrialName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The streams a station publishes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Stream {
    /// Control-period samples (best effort, express).
    State,
    /// JSON status at about 10 Hz.
    Status,
    /// Control messages to the peer station (reliable).
    Control,
    /// Operator commands to this station (e-stop, acknowledge) from a status service.
    Command,
    /// Clock-exchange messages.
    Clock,
    /// The sample-path offer a station answers (`sample_path`): queried, never published.
    Samples,
    /// Recordings, below `recordings/`; the rest of the key names the recording.
    Recordings(String),
}

impl Stream {
    fn parse(segments: &[&str]) -> Result<Self, KeyError> {
        match segments {
            ["state"] => Ok(Self::State),
            ["status"] => Ok(Self::Status),
            ["control"] => Ok(Self::Control),
            ["command"] => Ok(Self::Command),
            ["clock"] => Ok(Self::Clock),
            ["samples"] => Ok(Self::Samples),
            ["recordings", rest @ ..] if !rest.is_empty() && rest.iter().all(|s| !s.is_empty()) => {
                Ok(Self::Recordings(rest.join("/")))
            }
            _ => Err(KeyError::Stream {
                stream: segments.join("/"),
            }),
        }
    }
}

/// A station's key expression.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct StationKey {
    /// The trial.
    pub trial: TrialName,
    /// The station's role.
    pub role: Role,
    /// The stream.
    pub stream: Stream,
}

impl StationKey {
    /// A key.
    #[must_use]
    pub fn new(trial: TrialName, role: Role, stream: Stream) -> Self {
        Self {
            trial,
            role,
            stream,
        }
    }

    /// `telehaptic/**/status`: every station's status, for a status service or any client.
    #[must_use]
    pub fn all_status() -> &'static str {
        "telehaptic/**/status"
    }
}

impl fmt::Display for StationKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{PREFIX}/{}/{}/", self.trial, self.role.as_str())?;
        match &self.stream {
            Stream::State => f.write_str("state"),
            Stream::Status => f.write_str("status"),
            Stream::Control => f.write_str("control"),
            Stream::Command => f.write_str("command"),
            Stream::Clock => f.write_str("clock"),
            Stream::Samples => f.write_str("samples"),
            Stream::Recordings(rest) => write!(f, "recordings/{rest}"),
        }
    }
}

impl FromStr for StationKey {
    type Err = KeyError;
    fn from_str(key: &str) -> Result<Self, KeyError> {
        let segments: Vec<&str> = key.split('/').collect();
        let shape = || KeyError::Shape {
            key: key.to_owned(),
        };
        let [prefix, trial, role, stream @ ..] = segments.as_slice() else {
            return Err(shape());
        };
        if *prefix != PREFIX || stream.is_empty() {
            return Err(shape());
        }
        let role = match *role {
            "master" => Role::Master,
            "slave" => Role::Slave,
            other => {
                return Err(KeyError::Role {
                    role: other.to_owned(),
                });
            }
        };
        Ok(Self {
            trial: TrialName::new(trial)?,
            role,
            stream: Stream::parse(stream)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        let trial = TrialName::new("palpation-2026_12").unwrap();
        for stream in [
            Stream::State,
            Stream::Status,
            Stream::Control,
            Stream::Command,
            Stream::Clock,
            Stream::Samples,
            Stream::Recordings("2026-12-13/run-1.mcap".into()),
        ] {
            let key = StationKey::new(trial.clone(), Role::Slave, stream);
            let text = key.to_string();
            assert_eq!(text.parse::<StationKey>().unwrap(), key, "{text}");
        }
        assert_eq!(
            StationKey::new(trial, Role::Master, Stream::State).to_string(),
            "telehaptic/palpation-2026_12/master/state"
        );
    }

    #[test]
    fn hostile_trial_names_are_refused() {
        for bad in [
            "",
            "a/b",
            "*",
            "x**",
            "trial$1",
            "Trial",
            "-lead",
            "a b",
            "é",
            &"x".repeat(65),
        ] {
            assert!(TrialName::new(bad).is_err(), "{bad:?}");
        }
        assert!(matches!(
            TrialName::new("a?b"),
            Err(KeyError::TrialNameCharacter {
                bad: '?',
                at: 1,
                ..
            })
        ));
        assert!(TrialName::new(&"x".repeat(64)).is_ok());
        let err = toml::from_str::<std::collections::HashMap<String, TrialName>>("t = \"a/b\"")
            .unwrap_err();
        assert!(err.to_string().contains("a-z"), "{err}");
    }

    #[test]
    fn malformed_keys_are_refused() {
        for bad in [
            "telehaptic/t1/master",
            "other/t1/master/state",
            "telehaptic/t1/surgeon/state",
            "telehaptic/t1/master/video",
            "telehaptic/t1/master/recordings",
            "telehaptic/T1/master/state",
            "telehaptic/t1/master/recordings//x",
        ] {
            assert!(bad.parse::<StationKey>().is_err(), "{bad}");
        }
    }
}
