//! Reading a recording back, including one a killed station left without its summary and
//! footer: the messages of every chunk closed before the kill are read, and the result says
//! the file was not finished.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use mcap::read::Options;

use crate::error::RecordingError;
use crate::record::RecordingMetadata;
use crate::record::{
    COMMANDS_TOPIC, EVENTS_TOPIC, LINK_TOPIC, PALPATION_FIELDS, PALPATION_TOPIC, PERIOD_FIELDS,
    STATE_TOPIC,
};

/// A JSON message's fields.
pub type JsonObject = serde_json::Map<String, serde_json::Value>;

/// A recording's content.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    /// The metadata records, by name.
    pub metadata: RecordingMetadata,
    /// The state channel's messages, in file order.
    pub periods: Vec<JsonObject>,
    /// The events channel's messages.
    pub events: Vec<JsonObject>,
    /// The command channel's messages.
    pub commands: Vec<JsonObject>,
    /// The link channel's messages (the link counters every status interval).
    pub link: Vec<JsonObject>,
    /// The palpation channel's messages (a palpation trial's only).
    pub palpation: Vec<JsonObject>,
    /// Whether the file has its footer (the station finished it).
    pub finished: bool,
    /// Why reading stopped early, for an unfinished file.
    pub truncated: Option<String>,
}

/// Reads `path`.
///
/// # Errors
/// The file cannot be read, is not MCAP, or holds a message that is not JSON.
pub fn read_recording(path: &Path) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|e| RecordingError::Io(path.to_owned(), e))?;
    read_recording_bytes(&bytes).map_err(|why| RecordingError::Malformed(path.to_owned(), why))
}

/// Every MCAP file's first eight bytes.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The bytes reading `bytes` would decode: every chunk's declared uncompressed size plus
/// the file itself (records outside chunks). The MCAP reader stops decompressing a chunk at
/// its declared size, so this bounds what reading allocates, before anything is decompressed.
///
/// # Errors
/// Not MCAP.
pub fn decoded_bytes(bytes: &[u8]) -> Result<u64, String> {
    if !bytes.starts_with(MAGIC) {
        return Err("not an MCAP file (no MCAP magic at the start)".into());
    }
    let reader = mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| format!("not an MCAP file: {e}"))?;
    let mut total = bytes.len() as u64;
    for record in reader {
        match record {
            Ok(mcap::records::Record::Chunk { header, .. }) => {
                total = total.saturating_add(header.uncompressed_size);
            }
            Ok(_) => {}
            // An unfinished file ends in a partial record: what came before is what is read.
            Err(_) => break,
        }
    }
    Ok(total)
}

/// Reads a recording held in memory (one fetched from another host), refusing one that would
/// decode to more than `max_decoded_bytes` ([`decoded_bytes`]: a zstd bomb is refused before
/// it is decompressed).
///
/// # Errors
/// Not MCAP, too large decoded, or a message that is not JSON (the reason as text).
pub fn read_recording_bytes_bounded(
    bytes: &[u8],
    max_decoded_bytes: u64,
) -> Result<Recording, String> {
    let decoded = decoded_bytes(bytes)?;
    if decoded > max_decoded_bytes {
        return Err(format!(
            "it would decode to {decoded} bytes, over the limit of {max_decoded_bytes} (its chunks declare that much uncompressed data)"
        ));
    }
    read_recording_bytes(bytes)
}

/// Reads a recording held in memory (one fetched from another host; see
/// [`read_recording_bytes_bounded`] for one that is not trusted).
///
/// # Errors
/// Not MCAP, or a message that is not JSON (the reason as text).
pub fn read_recording_bytes(bytes: &[u8]) -> Result<Recording, String> {
    if !bytes.starts_with(MAGIC) {
        return Err("not an MCAP file (no MCAP magic at the start)".into());
    }
    let mut recording = Recording {
        finished: mcap::read::footer(bytes).is_ok(),
        ..Recording::default()
    };
    let stream = mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| format!("not an MCAP file: {e}"))?;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) if !recording.finished => {
                recording.truncated = Some(e.to_string());
                break;
            }
            Err(e) => return Err(e.to_string()),
        };
        let object: JsonObject = serde_json::from_slice(&message.data)
            .map_err(|e| format!("message on {} is not JSON: {e}", message.channel.topic))?;
        match message.channel.topic.as_str() {
            STATE_TOPIC => recording.periods.push(object),
            EVENTS_TOPIC => recording.events.push(object),
            COMMANDS_TOPIC => recording.commands.push(object),
            LINK_TOPIC => recording.link.push(object),
            PALPATION_TOPIC => recording.palpation.push(object),
            _ => {}
        }
    }
    recording.metadata = read_metadata_prefix(bytes);
    Ok(recording)
}

/// The metadata records in `bytes`, a whole recording or its first part (a station writes
/// them before any period): records are read until the end or the first unreadable one.
#[must_use]
pub fn read_metadata_prefix(bytes: &[u8]) -> RecordingMetadata {
    let mut metadata = RecordingMetadata::new();
    let Ok(reader) =
        mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())
    else {
        return metadata;
    };
    for record in reader {
        match record {
            Ok(mcap::records::Record::Metadata(m)) => {
                metadata.insert(m.name, m.metadata);
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    metadata
}

/// Writes the recording as CSV: one row per period of the state channel, the columns of
/// [`PERIOD_FIELDS`] in order, empty cells for nulls. A palpation
/// trial's recording has no state channel: its palpation channel is written instead, with the
/// columns of [`PALPATION_FIELDS`].
///
/// # Errors
/// A write failure.
pub fn write_periods_csv(recording: &Recording, out: impl Write) -> Result<(), csv::Error> {
    if recording.periods.is_empty() && !recording.palpation.is_empty() {
        write_csv(&recording.palpation, PALPATION_FIELDS, out)
    } else {
        write_csv(&recording.periods, PERIOD_FIELDS, out)
    }
}

fn write_csv(
    rows: &[JsonObject],
    fields: &[(&str, crate::record::FieldType)],
    out: impl Write,
) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_writer(out);
    w.write_record(fields.iter().map(|(name, _)| *name))?;
    for row in rows {
        w.write_record(fields.iter().map(|(name, _)| match row.get(*name) {
            None | Some(serde_json::Value::Null) => String::new(),
            Some(serde_json::Value::String(s)) => s.clone(),
            Some(v) => v.to_string(),
        }))?;
    }
    w.flush()?;
    Ok(())
}

/// A short human summary of a recording.
#[must_use]
pub fn describe(recording: &Recording) -> String {
    let span_s = match (recording.periods.first(), recording.periods.last()) {
        (Some(a), Some(b)) => {
            let t = |o: &JsonObject| o.get("time_ns").and_then(serde_json::Value::as_u64);
            match (t(a), t(b)) {
                (Some(a), Some(b)) => (b.saturating_sub(a)) as f64 * 1e-9,
                _ => 0.0,
            }
        }
        _ => 0.0,
    };
    let palpation = if recording.palpation.is_empty() {
        String::new()
    } else {
        format!(", {} palpation records", recording.palpation.len())
    };
    let mut text = format!(
        "{} periods over {span_s:.3} s, {} safety transitions{palpation}, {}\n",
        recording.periods.len(),
        recording.events.len(),
        if recording.finished {
            "finished".to_owned()
        } else {
            format!(
                "NOT finished (read up to the last flush: {})",
                recording.truncated.as_deref().unwrap_or("end of file")
            )
        }
    );
    let groups: BTreeMap<_, _> = recording.metadata.iter().collect();
    for (name, entries) in groups {
        text.push_str(&format!("[{name}]\n"));
        for (k, v) in entries {
            let v = v.lines().next().unwrap_or_default();
            text.push_str(&format!("  {k} = {v}\n"));
        }
    }
    text
}
