//! What can go wrong writing or reading a recording.

use std::path::PathBuf;

/// A recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// A file operation failed.
    #[error("{0}: {1}")]
    Io(PathBuf, #[source] std::io::Error),
    /// The MCAP writer or reader failed (the message names the I/O error under it, such as
    /// "No space left on device").
    #[error("{}: MCAP: {}{}", .0.display(), .1, io_cause(.1))]
    Mcap(PathBuf, #[source] mcap::McapError),
    /// A message could not be encoded.
    #[error("encoding a message: {0}")]
    Encode(String),
    /// The file is not a readable recording.
    #[error("{0}: {1}")]
    Malformed(PathBuf, String),
}

/// `: <the I/O error>` under an MCAP error, which its own message leaves out.
fn io_cause(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => format!(": {io}"),
        _ => String::new(),
    }
}
