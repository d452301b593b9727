//! # recording
//!
//! A station's trial recording: every control period into MCAP, the
//! format Foxglove and the `mcap` Python package read.
//!
//! - [`record`]: what is recorded — [`PeriodRecord`](record::PeriodRecord) per period,
//!   [`TransitionEvent`](record::TransitionEvent) per safety transition — and its JSON Schema;
//! - [`writer`]: [`RecordingWriter`](writer::RecordingWriter), chunked and zstd-compressed,
//!   flushed so a killed process leaves a readable file;
//! - [`read`]: reading back (finished or not) and CSV export, which `telehaptic-record` serves;
//! - `serve` (feature `zenoh`): answering other hosts' queries for a station's recordings.
//!
//! The writer is synchronous and allocates: it runs on the station's monitor thread, fed by
//! the control thread through a lock-free ring, never on the control thread itself.

pub mod error;
pub mod read;
pub mod record;
#[cfg(feature = "zenoh")]
pub mod serve;
#[cfg(test)]
mod tests;
pub mod writer;

pub use error::RecordingError;
