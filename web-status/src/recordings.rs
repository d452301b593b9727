//! Recordings from every reachable station, fetched over Zenoh (`protocol::recordings` has the
//! contract; stations answer it with `recording::serve`). The service keeps no recordings of
//! its own and needs no access to any station's disk.
//!
//! A recording's id in the API is `<trial>.<role>.<name>`: the station that holds it and the
//! file's stem, each validated (so `../` and friends are refused before anything is asked).

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use protocol::keyexpr::{PREFIX, StationKey, Stream};
use protocol::recordings::{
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
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Queries stations' recordings over a session.
#[derive(Clone)]
pub struct RecordingsClient {
    session: zenoh::Session,
    timeout: Duration,
}

impl fmt::Debug for RecordingsClient {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RecordingsClient")
            .field("timeout", &self.timeout)
            .finish_non_exhaustive()
    }
}

impl RecordingsClient {
    /// Queries over `session`, waiting up to `timeout` for answers.
    #[must_use]
    pub fn new(session: zenoh::Session, timeout: Duration) -> Self {
        Self { session, timeout }
    }

    /// Sends `key` and collects `(reply key, payload)` of every answer, or the first refusal
    /// when nothing succeeded.
    async fn query(&self, key: &str) -> Result<Vec<(String, Vec<u8>)>, FetchError> {
        let replies = self
            .session
            .get(key)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(self.timeout)
            .await
            .map_err(|e| FetchError::Zenoh(e.to_string()))?;
        let (mut ok, mut refused, mut timed_out) = (Vec::new(), None, false);
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => ok.push((
                    sample.key_expr().as_str().to_owned(),
                    sample.payload().to_bytes().into_owned(),
                )),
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
        let replies = match self.query(&key).await {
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
            if payload.len() > MAX_DOCUMENT_BYTES {
                continue;
            }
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
    ) -> Result<Vec<u8>, FetchError> {
        self.query(&Self::key(&id.station, request))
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
            .one(id, &RecordingRequest::Info(id.name.clone()))
            .await?;
        if payload.len() > MAX_DOCUMENT_BYTES {
            return Err(FetchError::Malformed("an info document too large".into()));
        }
        serde_json::from_slice(&payload).map_err(|e| FetchError::Malformed(e.to_string()))
    }

    /// Chunk `index` of the recording.
    ///
    /// # Errors
    /// [`FetchError`], or a chunk larger than the contract allows.
    pub async fn chunk(&self, id: &RecordingId, index: u64) -> Result<Vec<u8>, FetchError> {
        let bytes = self
            .one(id, &RecordingRequest::Chunk(id.name.clone(), index))
            .await?;
        if bytes.len() as u64 > protocol::recordings::CHUNK_BYTES {
            return Err(FetchError::Malformed(format!(
                "a chunk of {} bytes",
                bytes.len()
            )));
        }
        Ok(bytes)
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
        let client = RecordingsClient::new(session.clone(), Duration::from_millis(200));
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
