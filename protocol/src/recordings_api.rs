//! Recordings over Zenoh: the contract between a station that keeps its recordings on its own
//! disk and a status service on another host that lists and fetches them.
//!
//! A station answers queries on `telehaptic/<trial>/<role>/recordings/**`:
//!
//! | query key suffix | reply |
//! |---|---|
//! | `recordings/index` | JSON [`RecordingIndex`]: every recording in its directory |
//! | `recordings/<name>/info` | JSON [`RecordingInfo`]: size, chunking, finished or not, MCAP metadata |
//! | `recordings/<name>/chunk/<i>` | bytes `[i·CHUNK_BYTES, (i+1)·CHUNK_BYTES)` of the file, raw |
//!
//! Downloads go chunk by chunk so that neither side holds a whole file for one reply and a
//! large recording never becomes one huge Zenoh message. Names are validated on both sides
//! ([`RecordingName`]): a name is a file stem of `a–z 0–9 - _`, so no query can reach outside
//! the station's recordings directory.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Bytes per download chunk (256 KiB: a few hundred Zenoh fragments, a few ms on loopback).
pub const CHUNK_BYTES: u64 = 256 * 1024;
/// The most entries an index lists (the newest first).
pub const MAX_INDEX_ENTRIES: usize = 10_000;
/// The largest index or info document a reader accepts (bytes).
pub const MAX_DOCUMENT_BYTES: usize = 4 << 20;
/// Longest recording name.
pub const MAX_RECORDING_NAME: usize = 128;
/// The file extension of a recording.
pub const RECORDING_EXTENSION: &str = "mcap";

/// A validated recording name: the file's stem, 1–128 characters of `a–z 0–9 - _`, starting
/// with a letter or digit (stations name them `<trial>-<role>-<unix ms>`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct RecordingName(String);

/// Why a recording name or request was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RecordingKeyError {
    /// Empty or longer than [`MAX_RECORDING_NAME`].
    #[error("recording name must be 1 to {MAX_RECORDING_NAME} characters, got {len}")]
    Length {
        /// Its length.
        len: usize,
    },
    /// A character outside `a–z 0–9 - _`, or a leading `-`/`_`.
    #[error(
        "recording name {name:?} may hold only a-z, 0-9, '-' and '_', starting with a letter or digit"
    )]
    Character {
        /// The name as given.
        name: String,
    },
    /// Not one of the request shapes of the module docs.
    #[error("{suffix:?} is not index, <name>/info or <name>/chunk/<i>")]
    Shape {
        /// The key suffix.
        suffix: String,
    },
}

impl RecordingName {
    /// Validates `name`.
    ///
    /// # Errors
    /// [`RecordingKeyError::Length`] or [`RecordingKeyError::Character`].
    pub fn new(name: &str) -> Result<Self, RecordingKeyError> {
        if name.is_empty() || name.len() > MAX_RECORDING_NAME {
            return Err(RecordingKeyError::Length { len: name.len() });
        }
        let allowed =
            |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_';
        if !name.chars().all(allowed) || !name.starts_with(|c: char| c.is_ascii_alphanumeric()) {
            return Err(RecordingKeyError::Character {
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

    /// The file name in a station's directory: `<name>.mcap`.
    #[must_use]
    pub fn file_name(&self) -> String {
        format!("{}.{RECORDING_EXTENSION}", self.0)
    }
}

impl TryFrom<String> for RecordingName {
    type Error = RecordingKeyError;
    fn try_from(s: String) -> Result<Self, RecordingKeyError> {
        Self::new(&s)
    }
}

impl From<RecordingName> for String {
    fn from(n: RecordingName) -> String {
        n.0
    }
}

impl fmt::Display for RecordingName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// One query to a station's recordings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecordingRequest {
    /// Every recording.
    Index,
    /// One recording's description.
    Info(RecordingName),
    /// One chunk of one recording's bytes.
    Chunk(RecordingName, u64),
}

impl RecordingRequest {
    /// Parses the part of a key after `recordings/`.
    ///
    /// # Errors
    /// [`RecordingKeyError`] for a bad name or shape.
    pub fn parse(suffix: &str) -> Result<Self, RecordingKeyError> {
        let shape = || RecordingKeyError::Shape {
            suffix: suffix.to_owned(),
        };
        match suffix.split('/').collect::<Vec<_>>().as_slice() {
            ["index"] => Ok(Self::Index),
            [name, "info"] => Ok(Self::Info(RecordingName::new(name)?)),
            [name, "chunk", index] => {
                // Digits only: `parse` would take a leading `+`.
                if index.is_empty()
                    || index.len() > 12
                    || !index.bytes().all(|b| b.is_ascii_digit())
                {
                    return Err(shape());
                }
                Ok(Self::Chunk(
                    RecordingName::new(name)?,
                    index.parse().map_err(|_| shape())?,
                ))
            }
            _ => Err(shape()),
        }
    }

    /// The key suffix (the inverse of [`parse`](Self::parse)).
    #[must_use]
    pub fn key_suffix(&self) -> String {
        match self {
            Self::Index => "index".to_owned(),
            Self::Info(name) => format!("{name}/info"),
            Self::Chunk(name, i) => format!("{name}/chunk/{i}"),
        }
    }
}

/// A recording as a station's index lists it.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingEntry {
    /// The name (file stem).
    #[cfg_attr(feature = "openapi", schema(value_type = String))]
    pub name: RecordingName,
    /// Its size now (bytes); a recording being written grows.
    pub bytes: u64,
    /// Last modification, Unix time (ms).
    pub modified_unix_ms: u64,
}

/// A station's index of its recordings, the newest first.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingIndex {
    /// The recordings, at most [`MAX_INDEX_ENTRIES`].
    pub entries: Vec<RecordingEntry>,
    /// Recordings left out beyond [`MAX_INDEX_ENTRIES`].
    pub left_out: u64,
}

/// One recording described.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingInfo {
    /// Name, size, modification time.
    pub entry: RecordingEntry,
    /// Bytes per chunk ([`CHUNK_BYTES`]).
    pub chunk_bytes: u64,
    /// Chunks covering `entry.bytes`.
    pub chunks: u64,
    /// Whether the file ends with the MCAP footer (the station finished it).
    pub finished: bool,
    /// The MCAP metadata records (scenario, config, impairment, versions, clocks).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// A station's refusal of a recordings query, the JSON payload of a Zenoh error reply; `code`
/// is the HTTP status it corresponds to (400 malformed, 404 unknown, 416 chunk past the end,
/// 500 a read failure).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingFault {
    /// The HTTP-style status.
    pub code: u16,
    /// What went wrong.
    pub error: String,
}

/// Chunks needed for `bytes`.
#[must_use]
pub fn chunk_count(bytes: u64) -> u64 {
    bytes.div_ceil(CHUNK_BYTES)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_through_their_keys() {
        let name = RecordingName::new("default-master-1765000000000").unwrap();
        for r in [
            RecordingRequest::Index,
            RecordingRequest::Info(name.clone()),
            RecordingRequest::Chunk(name, 17),
        ] {
            assert_eq!(RecordingRequest::parse(&r.key_suffix()).unwrap(), r);
        }
    }

    #[test]
    fn hostile_names_and_shapes_are_refused() {
        for bad in [
            "",
            "..",
            "../etc/passwd",
            "a/b",
            "a.mcap",
            "A",
            "-x",
            "_x",
            "x*",
            "x y",
            "é",
            &"x".repeat(129),
        ] {
            assert!(RecordingName::new(bad).is_err(), "{bad:?}");
        }
        for bad in [
            "",
            "index/x",
            "x",
            "x/info/y",
            "x/chunk",
            "x/chunk/",
            "x/chunk/+1",
            "x/chunk/-1",
            "x/chunk/1e3",
            "x/chunk/9999999999999",
            "../x/info",
            "**/info",
            "x/meta",
        ] {
            assert!(RecordingRequest::parse(bad).is_err(), "{bad:?}");
        }
        assert_eq!(
            RecordingName::new("a").unwrap().file_name(),
            "a.mcap",
            "the file a name reaches"
        );
    }

    #[test]
    fn chunks_cover_the_file_exactly() {
        assert_eq!(chunk_count(0), 0);
        assert_eq!(chunk_count(1), 1);
        assert_eq!(chunk_count(CHUNK_BYTES), 1);
        assert_eq!(chunk_count(CHUNK_BYTES + 1), 2);
    }
}
