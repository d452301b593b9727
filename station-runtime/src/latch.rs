//! A station's latched fault, persisted so that it survives a crash or a restart: a station
//! that was e-stopped or faulted comes up faulted, and only its operator's acknowledge clears it.
//!
//! The file is small JSON (`{"latched": "e_stop"}` or `{"latched": null}`), next to the
//! recordings (`<recording dir>/<role>.safety.json`). It is replaced atomically: written to a
//! temporary file beside it, `fsync`ed, renamed over it, and the directory `fsync`ed, so a
//! `kill -9` or a power loss leaves the old or the new latch, never a torn one. A file that
//! cannot be read or parsed is an error, not "no latch": the station refuses to start rather
//! than forget a stop.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::supervisor::FaultReason;

/// The persisted document.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Persisted {
    latched: Option<FaultReason>,
}

/// The latch file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum LatchError {
    /// Reading, writing or renaming failed.
    #[error("safety latch {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a latch document.
    #[error(
        "safety latch {path} is not a latch document ({reason}); remove it only if the station is known to be safe"
    )]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The parser's reason.
        reason: String,
    },
}

/// Where `role`'s latch lives in the recordings directory `dir`.
#[must_use]
pub fn path_in(dir: &Path, role: &str) -> PathBuf {
    dir.join(format!("{role}.safety.json"))
}

/// The latched fault persisted at `path`; `None` when there is no file or no latch.
///
/// # Errors
/// The file exists but cannot be read or parsed.
pub fn load(path: &Path) -> Result<Option<FaultReason>, LatchError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(LatchError::Io {
                path: path.to_owned(),
                source,
            });
        }
    };
    serde_json::from_str::<Persisted>(&text)
        .map(|p| p.latched)
        .map_err(|e| LatchError::Malformed {
            path: path.to_owned(),
            reason: e.to_string(),
        })
}

/// Persists `latched` at `path`, atomically and durably (module docs).
///
/// # Errors
/// Writing, syncing or renaming failed.
pub fn store(path: &Path, latched: Option<FaultReason>) -> Result<(), LatchError> {
    let io = |source| LatchError::Io {
        path: path.to_owned(),
        source,
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp = tempfile_in(dir, path).map_err(io)?;
    let body = serde_json::to_vec(&Persisted { latched }).map_err(|e| io(e.into()))?;
    tmp.1.write_all(&body).map_err(io)?;
    tmp.1.sync_all().map_err(io)?;
    std::fs::rename(&tmp.0, path).map_err(io)?;
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io)
}

/// A new temporary file beside `path`, created exclusively (never through a symlink).
fn tempfile_in(dir: &Path, path: &Path) -> std::io::Result<(PathBuf, std::fs::File)> {
    let name = path
        .file_name()
        .map_or_else(|| "latch".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    // A temporary file left by a killed earlier run with this pid is ours to replace.
    let _ = std::fs::remove_file(&tmp);
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)?;
    Ok((tmp, file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_latch_survives_a_reload_and_an_acknowledge_clears_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_in(dir.path(), "slave");
        assert_eq!(load(&path).unwrap(), None, "no file: no latch");
        store(&path, Some(FaultReason::EStop)).unwrap();
        assert_eq!(load(&path).unwrap(), Some(FaultReason::EStop));
        store(&path, Some(FaultReason::PeerFault)).unwrap();
        assert_eq!(load(&path).unwrap(), Some(FaultReason::PeerFault));
        store(&path, None).unwrap();
        assert_eq!(load(&path).unwrap(), None);
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file left: {left:?}");
    }

    #[test]
    fn a_torn_or_foreign_latch_file_is_an_error_not_a_cleared_latch() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_in(dir.path(), "master");
        std::fs::write(&path, b"{\"latched\": \"e_st").unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("not a latch document"), "{err}");
        std::fs::write(&path, b"{\"latched\": \"melted\"}").unwrap();
        assert!(load(&path).is_err());
    }
}
