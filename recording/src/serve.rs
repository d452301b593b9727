//! Serving a station's recordings over Zenoh to other hosts (`protocol::recordings_api` has the
//! contract): a queryable on `telehaptic/<trial>/<role>/recordings/**` whose queries a thread
//! of its own answers, so file I/O never runs in Zenoh's callbacks (which also carry the
//! station's samples) and never near the control thread.
//!
//! Every query is bounded: the index lists at most `MAX_INDEX_ENTRIES`, an info reads the
//! first [`METADATA_PREFIX_BYTES`] of a file, a chunk reads `CHUNK_BYTES`. Names are validated
//! before any path is built, so nothing outside the directory can be reached.
//!
//! Queries never hold up the samples that share the session: Zenoh's callback only hands a
//! query to the answering thread through a queue of [`QUEUE_QUERIES`], and when that is full
//! it answers 503 at once instead of blocking (Zenoh's default FIFO handler blocks the
//! callback, and with it every sample behind it); beyond [`ServeLimits::queries_per_s`] a
//! query is dropped there unanswered. The thread reads at most
//! [`ServeLimits::bytes_per_s`] from disk a second, so no client, however fast, and no file,
//! however large, costs the station more. Every reply carries the site key's tag over its key,
//! the query's nonce and its payload (`protocol::recordings_api`), so that a client can tell this
//! station's answer from anyone else's.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, UNIX_EPOCH};

use protocol::Role;
use protocol::keyexpr::{PREFIX, TrialName};
use protocol::operator::{MAX_NONCE_CHARS, OperatorKey};
use protocol::recordings_api::{
    CHUNK_BYTES, MAX_INDEX_ENTRIES, RECORDING_EXTENSION, RecordingEntry, RecordingFault,
    RecordingIndex, RecordingInfo, RecordingName, RecordingRequest, chunk_count,
};
use zenoh::Wait;

use crate::read::read_metadata_prefix;

/// How much of a file an info request reads for its metadata records (they are written first).
pub const METADATA_PREFIX_BYTES: u64 = 1 << 20;
/// Queries waiting for the answering thread; beyond it they are answered 503 at once.
pub const QUEUE_QUERIES: usize = 8;

/// How much serving may cost the station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeLimits {
    /// File bytes read (and sent) a second at most, averaged over a second.
    pub bytes_per_s: f64,
    /// Queries taken a second at most (bursts of as many); beyond it a query is dropped in
    /// Zenoh's callback without an answer (the asker sees none), the cheapest thing to do
    /// with it on the thread that also carries the samples.
    pub queries_per_s: f64,
}

impl Default for ServeLimits {
    /// 8 MiB/s (a 100 MB recording downloads in 12 s) and 100 queries a second (a download
    /// at 8 MiB/s asks 32 chunks a second).
    fn default() -> Self {
        Self {
            bytes_per_s: 8.0 * 1024.0 * 1024.0,
            queries_per_s: 100.0,
        }
    }
}

/// A token bucket: `per_s` a second, bursts of `per_s`.
#[derive(Debug)]
struct TokenBucket {
    per_s: f64,
    tokens: f64,
    at: std::time::Instant,
}

impl TokenBucket {
    fn new(per_s: f64) -> Self {
        Self {
            per_s,
            tokens: per_s,
            at: std::time::Instant::now(),
        }
    }

    fn refill(&mut self) {
        let now = std::time::Instant::now();
        self.tokens =
            (self.tokens + now.duration_since(self.at).as_secs_f64() * self.per_s).min(self.per_s);
        self.at = now;
    }

    /// Takes `n` if they are there.
    fn try_take(&mut self, n: f64) -> bool {
        self.refill();
        let ok = self.tokens >= n;
        if ok {
            self.tokens -= n;
        }
        ok
    }

    /// Takes `n`, waiting (on the answering thread) until they are there.
    fn spend(&mut self, n: f64) {
        self.refill();
        self.tokens -= n;
        if self.tokens < 0.0 {
            std::thread::sleep(Duration::from_secs_f64(-self.tokens / self.per_s));
        }
    }
}

/// Every MCAP file's last eight bytes once its footer is written.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// A request could not be answered.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The request is malformed.
    #[error(transparent)]
    Request(#[from] protocol::recordings_api::RecordingKeyError),
    /// No such recording.
    #[error("no recording {0}")]
    NotFound(RecordingName),
    /// A chunk past the end.
    #[error("{name} has {chunks} chunks; chunk {index} does not exist")]
    ChunkRange {
        /// The recording.
        name: RecordingName,
        /// Its chunk count.
        chunks: u64,
        /// The chunk asked for.
        index: u64,
    },
    /// A file operation failed.
    #[error("{0}: {1}")]
    Io(PathBuf, #[source] std::io::Error),
    /// The query carried no nonce, or one that is not up to 64 hex digits.
    #[error("a recordings query carries a nonce, `n=<hex>` (up to 64 digits), for its reply's tag")]
    Nonce,
}

/// A reply: a JSON document or raw chunk bytes.
#[derive(Debug, PartialEq, Eq)]
pub enum Reply {
    /// A JSON document (index or info).
    Json(String),
    /// A chunk's bytes.
    Bytes(Vec<u8>),
}

/// A station's recordings directory, answering [`RecordingRequest`]s (pure file logic, tested
/// without Zenoh).
#[derive(Debug, Clone)]
pub struct RecordingsDir {
    dir: PathBuf,
}

impl RecordingsDir {
    /// The directory `dir`.
    #[must_use]
    pub fn new(dir: PathBuf) -> Self {
        Self { dir }
    }

    fn entry(&self, name: &RecordingName) -> Result<RecordingEntry, ServeError> {
        let path = self.dir.join(name.file_name());
        let meta = std::fs::metadata(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => ServeError::NotFound(name.clone()),
            _ => ServeError::Io(path.clone(), e),
        })?;
        if !meta.is_file() {
            return Err(ServeError::NotFound(name.clone()));
        }
        Ok(RecordingEntry {
            name: name.clone(),
            bytes: meta.len(),
            modified_unix_ms: modified_ms(&meta),
        })
    }

    /// Every `<name>.mcap` whose stem is a valid name, the newest first.
    ///
    /// # Errors
    /// The directory cannot be read.
    pub fn index(&self) -> Result<RecordingIndex, ServeError> {
        let io = |e| ServeError::Io(self.dir.clone(), e);
        let mut entries = Vec::new();
        for item in std::fs::read_dir(&self.dir).map_err(io)? {
            let path = item.map_err(io)?.path();
            if path.extension().and_then(|e| e.to_str()) != Some(RECORDING_EXTENSION) {
                continue;
            }
            let Some(name) = path
                .file_stem()
                .and_then(|s| s.to_str())
                .and_then(|s| RecordingName::new(s).ok())
            else {
                continue;
            };
            if let Ok(entry) = self.entry(&name) {
                entries.push(entry);
            }
        }
        entries.sort_by(|a, b| {
            b.modified_unix_ms
                .cmp(&a.modified_unix_ms)
                .then_with(|| a.name.cmp(&b.name))
        });
        let left_out = entries.len().saturating_sub(MAX_INDEX_ENTRIES) as u64;
        entries.truncate(MAX_INDEX_ENTRIES);
        Ok(RecordingIndex { entries, left_out })
    }

    /// One recording described: size, chunks, finished, metadata records.
    ///
    /// # Errors
    /// Unknown name or unreadable file.
    pub fn info(&self, name: &RecordingName) -> Result<RecordingInfo, ServeError> {
        let entry = self.entry(name)?;
        let path = self.dir.join(name.file_name());
        let io = |e| ServeError::Io(path.clone(), e);
        let mut file = File::open(&path).map_err(io)?;
        let mut head = Vec::new();
        (&mut file)
            .take(METADATA_PREFIX_BYTES)
            .read_to_end(&mut head)
            .map_err(io)?;
        let mut tail = [0_u8; 8];
        let finished = entry.bytes >= 16
            && file.seek(SeekFrom::Start(entry.bytes - 8)).is_ok()
            && file.read_exact(&mut tail).is_ok()
            && tail == MAGIC;
        Ok(RecordingInfo {
            chunk_bytes: CHUNK_BYTES,
            chunks: chunk_count(entry.bytes),
            finished,
            metadata: read_metadata_prefix(&head),
            entry,
        })
    }

    /// Chunk `index` of `name`.
    ///
    /// # Errors
    /// Unknown name, a chunk past the end, or a read failure.
    pub fn chunk(&self, name: &RecordingName, index: u64) -> Result<Vec<u8>, ServeError> {
        let entry = self.entry(name)?;
        let chunks = chunk_count(entry.bytes);
        if index >= chunks {
            return Err(ServeError::ChunkRange {
                name: name.clone(),
                chunks,
                index,
            });
        }
        let path = self.dir.join(name.file_name());
        let io = |e| ServeError::Io(path.clone(), e);
        let mut file = File::open(&path).map_err(io)?;
        file.seek(SeekFrom::Start(index * CHUNK_BYTES))
            .map_err(io)?;
        let mut bytes = Vec::with_capacity(CHUNK_BYTES as usize);
        file.take(CHUNK_BYTES).read_to_end(&mut bytes).map_err(io)?;
        Ok(bytes)
    }

    /// Answers `request`.
    ///
    /// # Errors
    /// See [`index`](Self::index), [`info`](Self::info), [`chunk`](Self::chunk).
    pub fn answer(&self, request: &RecordingRequest) -> Result<Reply, ServeError> {
        Ok(match request {
            RecordingRequest::Index => Reply::Json(to_json(&self.index()?)),
            RecordingRequest::Info(name) => Reply::Json(to_json(&self.info(name)?)),
            RecordingRequest::Chunk(name, i) => Reply::Bytes(self.chunk(name, *i)?),
        })
    }
}

/// JSON text of a document of plain strings and numbers, which always serialises.
fn to_json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
}

fn modified_ms(meta: &std::fs::Metadata) -> u64 {
    meta.modified()
        .ok()
        .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_millis() as u64)
}

/// The queryable and the thread answering it; dropping it stops both.
pub struct RecordingsServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for RecordingsServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingsServer").finish_non_exhaustive()
    }
}

impl RecordingsServer {
    /// Declares `telehaptic/<trial>/<role>/recordings/**` on `session` and answers it from
    /// `dir` on a thread named `<role>-recordings`, tagging every reply with `key` (the site's
    /// operator key), within `limits`.
    ///
    /// # Errors
    /// The queryable cannot be declared or the thread cannot start.
    pub fn start(
        session: &zenoh::Session,
        trial: &TrialName,
        role: Role,
        dir: &Path,
        key: OperatorKey,
        limits: ServeLimits,
    ) -> Result<Self, String> {
        let base = format!("{PREFIX}/{trial}/{}/recordings", role.as_str());
        let (tx, rx) = std::sync::mpsc::sync_channel::<zenoh::query::Query>(QUEUE_QUERIES);
        let admitted = std::sync::Mutex::new(TokenBucket::new(limits.queries_per_s));
        let queryable = session
            .declare_queryable(format!("{base}/**"))
            .callback(move |query| {
                let admit = admitted
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .try_take(1.0);
                if !admit {
                    // Over the rate: dropped unanswered (Zenoh closes the query).
                    return;
                }
                if let Err(std::sync::mpsc::TrySendError::Full(query)) = tx.try_send(query) {
                    // Answered here, not queued: the thread is behind.
                    let _ = query
                        .reply_err(to_json(&RecordingFault {
                            code: 503,
                            error: format!(
                                "the station is answering {QUEUE_QUERIES} recordings queries already; retry shortly"
                            ),
                        }))
                        .wait();
                }
            })
            .wait()
            .map_err(|e| format!("declaring the recordings queryable: {e}"))?;
        let files = RecordingsDir::new(dir.to_owned());
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = stop.clone();
        let thread = std::thread::Builder::new()
            .name(format!("{}-recordings", role.as_str()))
            .spawn(move || {
                let _queryable = queryable;
                let mut budget = TokenBucket::new(limits.bytes_per_s);
                while !stopping.load(Ordering::Relaxed) {
                    match rx.recv_timeout(Duration::from_millis(100)) {
                        Ok(query) => answer(&files, &base, &key, &mut budget, &query),
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
                    }
                }
            })
            .map_err(|e| format!("starting the recordings thread: {e}"))?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for RecordingsServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The error reply's payload for `e`.
fn fault(e: &ServeError) -> String {
    let code = match e {
        ServeError::Request(_) | ServeError::Nonce => 400,
        ServeError::NotFound(_) => 404,
        ServeError::ChunkRange { .. } => 416,
        ServeError::Io(..) => 500,
    };
    to_json(&RecordingFault {
        code,
        error: e.to_string(),
    })
}

/// The nonce a query carries (`n=<hex>`), validated.
fn nonce(query: &zenoh::query::Query) -> Option<String> {
    let n = query.parameters().get("n")?;
    (!n.is_empty() && n.len() <= MAX_NONCE_CHARS && n.bytes().all(|b| b.is_ascii_hexdigit()))
        .then(|| n.to_owned())
}

/// Answers one query on the key `<base>/<suffix>` (the reply's key is concrete: this
/// station's, whatever wildcards the query used), tagged with `key` over the reply key, the
/// query's nonce and the payload.
fn answer(
    files: &RecordingsDir,
    base: &str,
    key: &OperatorKey,
    budget: &mut TokenBucket,
    query: &zenoh::query::Query,
) {
    let key_expr = query.key_expr().as_str();
    let Some(suffix) = key_expr.split_once("/recordings/").map(|(_, s)| s) else {
        return;
    };
    let request = match RecordingRequest::parse(suffix) {
        Ok(r) => r,
        // A wildcard over several requests (`**`) or a hostile key: nothing to say.
        Err(e) => {
            if !suffix.contains('*') {
                let _ = query.reply_err(fault(&ServeError::Request(e))).wait();
            }
            return;
        }
    };
    let Some(nonce) = nonce(query) else {
        let _ = query.reply_err(fault(&ServeError::Nonce)).wait();
        return;
    };
    budget.spend(match &request {
        RecordingRequest::Chunk(..) => CHUNK_BYTES as f64,
        RecordingRequest::Info(_) => METADATA_PREFIX_BYTES as f64,
        RecordingRequest::Index => 4096.0,
    });
    let reply_key = format!("{base}/{}", request.key_suffix());
    let payload = match files.answer(&request) {
        Ok(Reply::Json(text)) => text.into_bytes(),
        Ok(Reply::Bytes(bytes)) => bytes,
        Err(e) => {
            let _ = query.reply_err(fault(&e)).wait();
            return;
        }
    };
    let tag = key.tag_reply(&reply_key, &nonce, &payload);
    let sent = query
        .reply(reply_key, payload)
        .attachment(tag.to_vec())
        .wait();
    if let Err(e) = sent {
        tracing::debug!(key = key_expr, error = %e, "recordings reply not sent");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::example_record;
    use crate::writer::RecordingWriter;
    use std::collections::BTreeMap;

    fn recording(dir: &Path, name: &str, periods: u64, finish: bool) -> PathBuf {
        let path = dir.join(format!("{name}.mcap"));
        let meta = BTreeMap::from([(
            "trial".to_owned(),
            BTreeMap::from([("name".to_owned(), "t1".to_owned())]),
        )]);
        let mut w = RecordingWriter::create(&path, &meta).unwrap();
        for p in 0..periods {
            w.write_period(&example_record(p)).unwrap();
        }
        if finish {
            w.finish().unwrap();
        } else {
            w.flush().unwrap();
            std::mem::forget(w);
        }
        path
    }

    #[test]
    fn the_query_bucket_admits_its_burst_then_refuses() {
        let mut b = TokenBucket::new(100.0);
        assert!((0..100).all(|_| b.try_take(1.0)), "a burst of 100");
        assert!(!b.try_take(1.0), "the 101st in the same instant");
        std::thread::sleep(Duration::from_millis(30));
        assert!(b.try_take(1.0), "refilled at 100/s");
    }

    #[test]
    fn chunks_reassemble_the_file_byte_for_byte_and_info_reads_the_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let path = recording(dir.path(), "t1-slave-1", 20_000, true);
        let files = RecordingsDir::new(dir.path().to_owned());
        let name = RecordingName::new("t1-slave-1").unwrap();
        let info = files.info(&name).unwrap();
        let on_disk = std::fs::read(&path).unwrap();
        assert_eq!(info.entry.bytes, on_disk.len() as u64);
        assert!(info.chunks >= 2, "{} bytes", info.entry.bytes);
        assert!(info.finished);
        assert_eq!(info.metadata["trial"]["name"], "t1");
        let mut joined = Vec::new();
        for i in 0..info.chunks {
            joined.extend(files.chunk(&name, i).unwrap());
        }
        assert_eq!(joined, on_disk);
        assert!(matches!(
            files.chunk(&name, info.chunks),
            Err(ServeError::ChunkRange { .. })
        ));
    }

    #[test]
    fn the_index_lists_valid_recordings_only_and_unknown_names_are_not_found() {
        let dir = tempfile::tempdir().unwrap();
        recording(dir.path(), "a-master-1", 10, true);
        recording(dir.path(), "b-slave-2", 10, false);
        std::fs::write(dir.path().join("Bad Name.mcap"), b"x").unwrap();
        std::fs::write(dir.path().join("notes.txt"), b"x").unwrap();
        std::fs::create_dir(dir.path().join("sub.mcap")).unwrap();
        let files = RecordingsDir::new(dir.path().to_owned());
        let index = files.index().unwrap();
        let mut names: Vec<_> = index.entries.iter().map(|e| e.name.as_str()).collect();
        names.sort_unstable();
        assert_eq!(names, ["a-master-1", "b-slave-2"]);
        assert_eq!(index.left_out, 0);
        let unfinished = files
            .info(&RecordingName::new("b-slave-2").unwrap())
            .unwrap();
        assert!(!unfinished.finished);
        let missing = RecordingName::new("sub").unwrap();
        assert!(matches!(files.info(&missing), Err(ServeError::NotFound(_))));
        let request = RecordingRequest::parse("zz/chunk/0").unwrap();
        assert!(matches!(
            files.answer(&request),
            Err(ServeError::NotFound(_))
        ));
    }
}
