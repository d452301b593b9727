//! Writing a recording: MCAP, zstd-compressed chunks, one chunk per flush.
//!
//! [`RecordingWriter::flush`] closes the current chunk and flushes the file, so everything
//! written before a flush survives the process being killed: the file then lacks only its
//! summary and footer, which streaming readers (the `mcap` Python package's
//! `NonSeekingReader`, [`crate::read`]) do not need. The station calls it at least every
//! [`FLUSH_INTERVAL`].
//!
//! **Durability.** Each flush also `fsync`s the file's data (`fdatasync`), so what a flush
//! wrote survives a power loss too, not only a killed process: the loss bound is the flush
//! interval either way (plus, on power loss, whatever the disk's own cache does not honour).
//! **Creation.** A recording is created exclusively (`O_CREAT | O_EXCL`): an existing file is
//! never truncated, and a symlink planted at its name is not followed.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};
use serde::Serialize;

use crate::error::RecordingError;
use crate::record::{
    COMMAND_FIELDS, COMMANDS_TOPIC, CommandEvent, EVENT_FIELDS, EVENTS_TOPIC, LINK_FIELDS,
    LINK_TOPIC, LinkRecord, PALPATION_FIELDS, PALPATION_TOPIC, PERIOD_FIELDS, PalpationRecord,
    PeriodRecord, RecordingMetadata, STATE_TOPIC, TransitionEvent, json_schema,
};

/// The longest a record may wait in the writer before it is on disk in a closed chunk.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(100);

/// The MCAP profile string: plain JSON channels, no ROS.
const PROFILE: &str = "";

/// What a finished (or abandoned) writer wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriterCounts {
    /// State messages written.
    pub periods: u64,
    /// Events written.
    pub events: u64,
    /// Palpation records written.
    pub palpation: u64,
    /// Command events written.
    pub commands: u64,
    /// Link records written.
    pub link: u64,
    /// Flushes (closed chunks).
    pub flushes: u64,
}

/// The recording's file: buffered, and `fsync`ed (data only) whenever it is flushed (module
/// docs, "Durability").
struct DurableFile(BufWriter<File>);

impl Write for DurableFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()?;
        self.0.get_ref().sync_data()
    }
}

impl Seek for DurableFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.seek(pos)
    }
}

/// An open recording.
pub struct RecordingWriter {
    mcap: Writer<DurableFile>,
    path: PathBuf,
    state_channel: u16,
    events_channel: u16,
    commands_channel: u16,
    link_channel: u16,
    palpation_channel: u16,
    buf: Vec<u8>,
    counts: WriterCounts,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl RecordingWriter {
    /// Creates `path` (its directory must exist) with the schemas, channels and `metadata`.
    ///
    /// # Errors
    /// [`RecordingError`] when the file cannot be created or written.
    pub fn create(path: &Path, metadata: &RecordingMetadata) -> Result<Self, RecordingError> {
        let io = |e: std::io::Error| RecordingError::Io(path.to_owned(), e);
        let file = File::options()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io)?;
        let mut mcap = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // On the station's monitor thread, single-threaded: zstd's default worker pool (one
            // thread per core) competed with the control loops for the CPU.
            .compression_threads(0)
            .compression_level(1)
            .profile(PROFILE)
            .library(concat!("telehaptic-recording ", env!("CARGO_PKG_VERSION")))
            // Chunks close on flush; this only bounds a chunk between flushes.
            .chunk_size(Some(4 << 20))
            .create(DurableFile(BufWriter::new(file)))
            .map_err(|e| RecordingError::Mcap(path.to_owned(), e))?;
        let m = |e| RecordingError::Mcap(path.to_owned(), e);
        let state_schema = mcap
            .add_schema(
                "telehaptic.PeriodRecord",
                "jsonschema",
                json_schema("PeriodRecord", PERIOD_FIELDS).as_bytes(),
            )
            .map_err(m)?;
        let events_schema = mcap
            .add_schema(
                "telehaptic.TransitionEvent",
                "jsonschema",
                json_schema("TransitionEvent", EVENT_FIELDS).as_bytes(),
            )
            .map_err(m)?;
        let commands_schema = mcap
            .add_schema(
                "telehaptic.CommandEvent",
                "jsonschema",
                json_schema("CommandEvent", COMMAND_FIELDS).as_bytes(),
            )
            .map_err(m)?;
        let link_schema = mcap
            .add_schema(
                "telehaptic.LinkRecord",
                "jsonschema",
                json_schema("LinkRecord", LINK_FIELDS).as_bytes(),
            )
            .map_err(m)?;
        let palpation_schema = mcap
            .add_schema(
                "telehaptic.PalpationRecord",
                "jsonschema",
                json_schema("PalpationRecord", PALPATION_FIELDS).as_bytes(),
            )
            .map_err(m)?;
        let no_meta = BTreeMap::new();
        let state_channel = mcap
            .add_channel(state_schema, STATE_TOPIC, "json", &no_meta)
            .map_err(m)?;
        let events_channel = mcap
            .add_channel(events_schema, EVENTS_TOPIC, "json", &no_meta)
            .map_err(m)?;
        let commands_channel = mcap
            .add_channel(commands_schema, COMMANDS_TOPIC, "json", &no_meta)
            .map_err(m)?;
        let link_channel = mcap
            .add_channel(link_schema, LINK_TOPIC, "json", &no_meta)
            .map_err(m)?;
        // Every recording declares the palpation channel; only a palpation trial writes to it.
        let palpation_channel = mcap
            .add_channel(palpation_schema, PALPATION_TOPIC, "json", &no_meta)
            .map_err(m)?;
        for (name, entries) in metadata {
            mcap.write_metadata(&Metadata {
                name: name.clone(),
                metadata: entries.clone(),
            })
            .map_err(m)?;
        }
        let mut writer = Self {
            mcap,
            path: path.to_owned(),
            state_channel,
            events_channel,
            commands_channel,
            link_channel,
            palpation_channel,
            buf: Vec::with_capacity(1024),
            counts: WriterCounts::default(),
        };
        // The header, schemas, channels and metadata are on disk before the first period.
        writer.flush()?;
        Ok(writer)
    }

    /// The file being written.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What has been written so far.
    #[must_use]
    pub fn counts(&self) -> WriterCounts {
        self.counts
    }

    fn write_json<T: Serialize>(
        &mut self,
        channel_id: u16,
        sequence: u32,
        time_ns: u64,
        value: &T,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value)
            .map_err(|e| RecordingError::Encode(e.to_string()))?;
        self.mcap
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence,
                    log_time: time_ns,
                    publish_time: time_ns,
                },
                &self.buf,
            )
            .map_err(|e| RecordingError::Mcap(self.path.clone(), e))
    }

    /// Appends one period. (JSON has no NaN or infinity: serde_json writes a non-finite number
    /// as `null`, which the schema then flags.)
    ///
    /// # Errors
    /// A write failure.
    pub fn write_period(&mut self, record: &PeriodRecord) -> Result<(), RecordingError> {
        self.write_json(
            self.state_channel,
            record.period as u32,
            record.time_ns,
            record,
        )?;
        self.counts.periods += 1;
        Ok(())
    }

    /// Appends a safety transition.
    ///
    /// # Errors
    /// A write failure.
    pub fn write_event(&mut self, event: &TransitionEvent) -> Result<(), RecordingError> {
        self.write_json(
            self.events_channel,
            self.counts.events as u32,
            event.time_ns,
            event,
        )?;
        self.counts.events += 1;
        Ok(())
    }

    /// Appends one command event.
    ///
    /// # Errors
    /// A write failure.
    pub fn write_command(&mut self, event: &CommandEvent) -> Result<(), RecordingError> {
        self.write_json(
            self.commands_channel,
            self.counts.commands as u32,
            event.time_ns,
            event,
        )?;
        self.counts.commands += 1;
        Ok(())
    }

    /// Appends the link counters.
    ///
    /// # Errors
    /// A write failure.
    pub fn write_link(&mut self, record: &LinkRecord) -> Result<(), RecordingError> {
        self.write_json(
            self.link_channel,
            self.counts.link as u32,
            record.time_ns,
            record,
        )?;
        self.counts.link += 1;
        Ok(())
    }

    /// Appends one palpation record.
    ///
    /// # Errors
    /// A write failure.
    pub fn write_palpation(&mut self, record: &PalpationRecord) -> Result<(), RecordingError> {
        self.write_json(
            self.palpation_channel,
            self.counts.palpation as u32,
            record.time_ns,
            record,
        )?;
        self.counts.palpation += 1;
        Ok(())
    }

    /// Closes the current chunk and flushes the file (module docs).
    ///
    /// # Errors
    /// A write failure.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.mcap
            .flush()
            .map_err(|e| RecordingError::Mcap(self.path.clone(), e))?;
        self.counts.flushes += 1;
        Ok(())
    }

    /// Writes the summary and footer.
    ///
    /// # Errors
    /// A write failure.
    pub fn finish(mut self) -> Result<WriterCounts, RecordingError> {
        self.mcap
            .finish()
            .map_err(|e| RecordingError::Mcap(self.path.clone(), e))?;
        Ok(self.counts)
    }
}
