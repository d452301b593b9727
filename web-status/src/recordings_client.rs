//! Recordings from every reachable station, fetched over Zenoh (`protocol::recordings_api` has the
//! contract; stations answer it with `recording::serve`). The service keeps no recordings of
//! its own and needs no access to any station's disk.
//!
//! A recording's id in the API is `<trial>.<role>.<name>`: the station that holds it and the
//! file's stem, each validated (so `../` and friends are refused before anything is asked).

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use protocol::keyexpr::{PREFIX, StationKey, Stream};
use protocol::recordings_api::{
    MAX_DOCUMENT_BYTES, RecordingEntry, RecordingFault, RecordingIndex, RecordingInfo,
    RecordingName, RecordingRequest,
};
use serde::Serialize;
use zenoh::bytes::Encoding;
use zenoh::query::{ConsolidationMode, QueryTarget};

use crate::registry::StationId;

/// A recording's API id: its station and its name.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct RecordingId {
    /// The station holding it.
    pub station: StationId,
    /// The file's stem there.
    pub name: RecordingName,
}

/// Why a recording id was refused.
#[derive(Debug, thiserror::Error)]
#[error("a recording id is `<trial>.<role>.<name>` (names: a-z, 0-9, '-', '_'): {0}")]
pub struct RecordingIdError(String);

impl FromStr for RecordingId {
    type Err = RecordingIdError;
    fn from_str(s: &str) -> Result<Self, RecordingIdError> {
        let mut parts = s.splitn(3, '.');
        let (Some(trial), Some(role), Some(name)) = (parts.next(), parts.next(), parts.next())
        else {
            return Err(RecordingIdError("not three dot-separated parts".into()));
        };
        Ok(Self {
            station: format!("{trial}.{role}")
                .parse()
                .map_err(|e: crate::registry::StationIdError| RecordingIdError(e.to_string()))?,
            name: RecordingName::new(name).map_err(|e| RecordingIdError(e.to_string()))?,
        })
    }
}

impl fmt::Display for RecordingId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.station, self.name)
    }
}

/// A recording as the API lists it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RecordingView {
    /// `<trial>.<role>.<name>`.
    pub id: String,
    /// The station holding it, `<trial>.<role>`.
    pub station: String,
    /// Name, size and modification time, as the station reported them.
    pub entry: RecordingEntry,
    /// Where to get it.
    pub links: RecordingLinks,
}

/// A recording's routes.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RecordingLinks {
    /// Its description.
    pub info: String,
    /// The MCAP file (authenticated).
    pub download: String,
    /// The state channel as CSV (authenticated).
    pub csv: String,
    /// Metrics, with a plot.
    pub summary: String,
}

impl RecordingView {
    fn new(station: &StationId, entry: RecordingEntry) -> Self {
        let id = format!("{station}.{}", entry.name);
        let at = |tail: &str| format!("/api/recordings/{id}{tail}");
        Self {
            links: RecordingLinks {
                info: at(""),
                download: at("/download"),
                csv: at("/csv"),
                summary: at("/summary"),
            },
            station: station.to_string(),
            id,
            entry,
        }
    }
}

/// The metadata records (and, in `trial`, the entries) a reader without the token may see:
/// names, versions, clocks and the physics. Everything else (the resolved configuration with
/// its certificate and key paths, the scenario file's path and text) is left out.
const OPEN_METADATA: &[(&str, Option<&[&str]>)] = &[
    ("trial", Some(&["name", "role", "scenario_resolved"])),
    ("versions", None),
    ("clocks", None),
    ("impairment", None),
];

/// Leaves out of `info`'s metadata what `OPEN_METADATA` does not name, and says what was
/// left out in a `redacted` record.
pub fn redact(info: &mut RecordingInfo) {
    let mut left_out = Vec::new();
    info.metadata.retain(|record, entries| {
        let Some((_, keys)) = OPEN_METADATA.iter().find(|(r, _)| r == record) else {
            left_out.push(record.clone());
            return false;
        };
        if let Some(keys) = keys {
            entries.retain(|k, _| {
                let open = keys.contains(&k.as_str());
                if !open {
                    left_out.push(format!("{record}.{k}"));
                }
                open
            });
        }
        true
    });
    if !left_out.is_empty() {
        info.metadata.insert(
            "redacted".into(),
            std::collections::BTreeMap::from([(
                "left_out".to_owned(),
                format!("{} (the bearer token shows them)", left_out.join(", ")),
            )]),
        );
    }
}

/// A recordings query failed.
#[derive(Debug, thiserror::Error)]
pub enum FetchError {
    /// The Zenoh session is not up yet.
    #[error("the Zenoh session is not open yet")]
    NoSession,
    /// No station answered in time.
    #[error("no answer from station {0} (not running, or unreachable)")]
    NoAnswer(String),
    /// A station holds the key but did not answer within the query timeout.
    #[error("no answer to {key} within {after_s} s (the station is busy or unreachable)")]
    TimedOut {
        /// The key queried.
        key: String,
        /// The timeout (s).
        after_s: f64,
    },
    /// The station refused (its code and reason).
    #[error("station refused: {}", .0.error)]
    Refused(RecordingFault),
    /// The answer was not what the contract says.
    #[error("station answered malformed data: {0}")]
    Malformed(String),
    /// Answers came, but none with this site's tag: not the station (a rogue queryable, or a
    /// station of another site's key).
    #[error("{0} answers were not tagged with this site's key (not the station); refused")]
    Unauthenticated(u64),
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Queries stations' recordings over a session, taking only answers tagged with the site's
/// operator key (`recording::serve`).
#[derive(Clone)]
pub struct RecordingsClient {
    session: zenoh::Session,
    timeout: Duration,
    key: protocol::operator::OperatorKey,
    refused: Arc<AtomicU64>,
}

impl fmt::Debug for RecordingsClient {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RecordingsClient")
            .field("timeout", &self.timeout)
            .finish_non_exhaustive()
    }
}

impl RecordingsClient {
    /// Queries over `session`, waiting up to `timeout` for answers, taking only those tagged
    /// with `key` and counting the others in `refused`.
    #[must_use]
    pub fn new(
        session: zenoh::Session,
        timeout: Duration,
        key: protocol::operator::OperatorKey,
        refused: Arc<AtomicU64>,
    ) -> Self {
        Self {
            session,
            timeout,
            key,
            refused,
        }
    }

    /// Sends `key` with a fresh nonce and collects `(reply key, payload)` of every answer
    /// tagged with the site's key and no larger than `max_bytes` (checked before it is
    /// copied), or the first refusal when nothing succeeded.
    async fn query(
        &self,
        key: &str,
        max_bytes: usize,
    ) -> Result<Vec<(String, Vec<u8>)>, FetchError> {
        let nonce =
            protocol::operator::reply_nonce().map_err(|e| FetchError::Zenoh(e.to_string()))?;
        // Background priority: the replies travel at the query's priority, below the
        // stations' samples in every Zenoh queue they share.
        let replies = self
            .session
            .get(format!("{key}?n={nonce}"))
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .priority(zenoh::qos::Priority::Background)
            .timeout(self.timeout)
            .await
            .map_err(|e| FetchError::Zenoh(e.to_string()))?;
        let (mut ok, mut refused, mut timed_out, mut untagged) = (Vec::new(), None, false, 0);
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    let reply_key = sample.key_expr().as_str();
                    if sample.payload().len() > max_bytes {
                        refused = Some(FetchError::Malformed(format!(
                            "an answer of {} bytes, over {max_bytes}",
                            sample.payload().len()
                        )));
                        continue;
                    }
                    let payload = sample.payload().to_bytes();
                    let tag = sample.attachment().map(zenoh::bytes::ZBytes::to_bytes);
                    let genuine =
                        tag.is_some_and(|t| self.key.verify_reply(reply_key, &nonce, &payload, &t));
                    if !genuine {
                        untagged += 1;
                        self.refused.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(
                            key = reply_key,
                            "a recordings answer without this site's tag refused"
                        );
                        continue;
                    }
                    ok.push((reply_key.to_owned(), payload.into_owned()));
                }
                // Zenoh's own reply once the timeout passes with a queryable still silent
                // (zenoh 1.10 `session.rs`): no answer, not a station's refusal.
                Err(e)
                    if *e.encoding() == Encoding::ZENOH_STRING
                        && e.payload().to_bytes().as_ref() == b"Timeout" =>
                {
                    timed_out = true;
                }
                Err(e) => {
                    let bytes = e.payload().to_bytes();
                    refused = Some(match serde_json::from_slice::<RecordingFault>(&bytes) {
                        Ok(f) => FetchError::Refused(f),
                        Err(_) => {
                            FetchError::Malformed("an error reply that is not a fault".into())
                        }
                    });
                }
            }
        }
        match (ok.is_empty(), refused) {
            (true, _) if untagged > 0 => Err(FetchError::Unauthenticated(untagged)),
            (true, Some(refusal)) => Err(refusal),
            (true, None) if timed_out => Err(FetchError::TimedOut {
                key: key.to_owned(),
                after_s: self.timeout.as_secs_f64(),
            }),
            _ => Ok(ok),
        }
    }

    fn key(station: &StationId, request: &RecordingRequest) -> String {
        format!(
            "{PREFIX}/{}/{}/recordings/{}",
            station.trial,
            station.role.as_str(),
            request.key_suffix()
        )
    }

    /// Every recording of every station that answers, newest first.
    ///
    /// # Errors
    /// [`FetchError`] when the query itself fails (stations that do not answer are skipped).
    pub async fn list(&self) -> Result<Vec<RecordingView>, FetchError> {
        let key = format!("{PREFIX}/*/*/recordings/index");
        let mut views = Vec::new();
        let replies = match self.query(&key, MAX_DOCUMENT_BYTES).await {
            // Only silent stations: none to list.
            Err(FetchError::TimedOut { .. }) => Vec::new(),
            other => other?,
        };
        for (reply_key, payload) in replies {
            let Ok(StationKey {
                trial,
                role,
                stream: Stream::Recordings(_),
            }) = reply_key.parse::<StationKey>()
            else {
                continue;
            };
            let Ok(station) = StationId::new(trial.as_str(), role) else {
                continue;
            };
            let Ok(index) = serde_json::from_slice::<RecordingIndex>(&payload) else {
                continue;
            };
            views.extend(
                index
                    .entries
                    .into_iter()
                    .map(|e| RecordingView::new(&station, e)),
            );
        }
        views.sort_by(|a, b| {
            b.entry
                .modified_unix_ms
                .cmp(&a.entry.modified_unix_ms)
                .then_with(|| a.id.cmp(&b.id))
        });
        Ok(views)
    }

    async fn one(
        &self,
        id: &RecordingId,
        request: &RecordingRequest,
        max_bytes: usize,
    ) -> Result<Vec<u8>, FetchError> {
        self.query(&Self::key(&id.station, request), max_bytes)
            .await?
            .into_iter()
            .next()
            .map(|(_, payload)| payload)
            .ok_or_else(|| FetchError::NoAnswer(id.station.to_string()))
    }

    /// One recording's description.
    ///
    /// # Errors
    /// [`FetchError`]: no answer, a refusal (404 for an unknown name), or malformed data.
    pub async fn info(&self, id: &RecordingId) -> Result<RecordingInfo, FetchError> {
        let payload = self
            .one(
                id,
                &RecordingRequest::Info(id.name.clone()),
                MAX_DOCUMENT_BYTES,
            )
            .await?;
        serde_json::from_slice(&payload).map_err(|e| FetchError::Malformed(e.to_string()))
    }

    /// Chunk `index` of the recording.
    ///
    /// # Errors
    /// [`FetchError`], or a chunk larger than the contract allows.
    pub async fn chunk(&self, id: &RecordingId, index: u64) -> Result<Vec<u8>, FetchError> {
        self.one(
            id,
            &RecordingRequest::Chunk(id.name.clone(), index),
            protocol::recordings_api::CHUNK_BYTES as usize,
        )
        .await
    }

    /// The whole recording as `info` described it (its first `info.entry.bytes` bytes).
    ///
    /// # Errors
    /// [`FetchError`] from any chunk, or a file shorter than described.
    pub async fn fetch(
        &self,
        id: &RecordingId,
        info: &RecordingInfo,
    ) -> Result<Vec<u8>, FetchError> {
        let mut bytes = Vec::with_capacity(info.entry.bytes as usize);
        for i in 0..info.chunks {
            bytes.extend(self.chunk(id, i).await?);
        }
        if (bytes.len() as u64) < info.entry.bytes {
            return Err(FetchError::Malformed(format!(
                "{} bytes received of {}",
                bytes.len(),
                info.entry.bytes
            )));
        }
        bytes.truncate(info.entry.bytes as usize);
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_hostile_ones_are_refused() {
        let id: RecordingId = "default.slave.default-slave-1765000000000".parse().unwrap();
        assert_eq!(id.station.trial, "default");
        assert_eq!(id.to_string(), "default.slave.default-slave-1765000000000");
        for bad in [
            "../etc/passwd",
            "default.slave.../x",
            "default.slave.a/b",
            "default.slave.",
            "default.surgeon.x",
            "default.slave",
            "Default.slave.x",
            "default.slave.x.mcap",
            "%2e%2e.slave.x",
        ] {
            assert!(bad.parse::<RecordingId>().is_err(), "{bad}");
        }
    }

    #[test]
    fn an_unauthenticated_reader_sees_no_configuration_paths_or_files() {
        use std::collections::BTreeMap;
        let entries = |pairs: &[(&str, &str)]| -> BTreeMap<String, String> {
            pairs
                .iter()
                .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
                .collect()
        };
        let mut info = RecordingInfo {
            entry: RecordingEntry {
                name: RecordingName::new("t1-slave-1").unwrap(),
                bytes: 10,
                modified_unix_ms: 1,
            },
            chunk_bytes: 1,
            chunks: 10,
            finished: true,
            metadata: BTreeMap::from([
                (
                    "trial".into(),
                    entries(&[
                        ("name", "t1"),
                        ("role", "slave"),
                        ("scenario_path", "/home/lab/s.toml"),
                        ("scenario_file", "x = 1"),
                    ]),
                ),
                (
                    "config".into(),
                    entries(&[("resolved", "key_file: \"/etc/telehaptic/operator.key\"")]),
                ),
                ("versions".into(), entries(&[("telehaptic", "0.1.0")])),
            ]),
        };
        redact(&mut info);
        let text = serde_json::to_string(&info.metadata).unwrap();
        assert!(
            !text.contains("/etc/") && !text.contains("/home/") && !text.contains("x = 1"),
            "{text}"
        );
        assert_eq!(info.metadata["trial"]["name"], "t1");
        assert_eq!(info.metadata["versions"]["telehaptic"], "0.1.0");
        assert!(
            info.metadata["redacted"]["left_out"].contains("config"),
            "{text}"
        );
    }

    /// A station that holds its recordings key but does not answer in time is a timeout
    /// (502 naming the key and the wait), not "malformed data", and the index skips it.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_silent_station_times_out_and_the_index_skips_it() {
        let mut config = zenoh::Config::default();
        for (key, value) in [
            ("mode", "\"peer\""),
            ("listen/endpoints", "[]"),
            ("scouting/multicast/enabled", "false"),
        ] {
            config.insert_json5(key, value).unwrap();
        }
        let session = zenoh::open(config).await.unwrap();
        // Holds every query without answering until the test ends.
        let held = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = held.clone();
        let _queryable = session
            .declare_queryable("telehaptic/t/slave/recordings/**")
            .callback(move |q| sink.lock().unwrap().push(q))
            .await
            .unwrap();
        let client = RecordingsClient::new(
            session.clone(),
            Duration::from_millis(200),
            protocol::operator::OperatorKey::from_bytes(&[1; 32]),
            Arc::default(),
        );
        let id: RecordingId = "t.slave.t-slave-1765000000000".parse().unwrap();
        match client.info(&id).await {
            Err(FetchError::TimedOut { key, after_s }) => {
                assert_eq!(
                    key,
                    "telehaptic/t/slave/recordings/t-slave-1765000000000/info"
                );
                assert!((after_s - 0.2).abs() < 1e-9);
            }
            other => panic!("expected a timeout, got {other:?}"),
        }
        assert!(
            !held.lock().unwrap().is_empty(),
            "the query reached the station"
        );
        assert_eq!(client.list().await.unwrap(), Vec::new());
    }
}
