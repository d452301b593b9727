//! What the handlers share: the registry, readiness, HTTP counters, limits and the Zenoh
//! session.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

use crate::error::ApiError;
use crate::recordings_client::RecordingsClient;
use crate::registry::Registry;
use crate::security::Security;

/// Downloads streamed at once; a further one is told to retry (503 with `Retry-After`).
pub const DOWNLOADS_AT_ONCE: usize = 2;

/// What `/readyz` checks.
#[derive(Debug, Default)]
pub struct Readiness {
    /// The Zenoh session is open.
    pub zenoh_session: AtomicBool,
    /// The status subscriber is declared.
    pub status_subscriber: AtomicBool,
    /// The liveliness subscriber is declared.
    pub liveliness_subscriber: AtomicBool,
}

impl Readiness {
    /// What is missing, by name; empty when ready.
    #[must_use]
    pub fn missing(&self) -> Vec<&'static str> {
        [
            ("zenoh session", &self.zenoh_session),
            ("status subscriber", &self.status_subscriber),
            ("liveliness subscriber", &self.liveliness_subscriber),
        ]
        .into_iter()
        .filter(|(_, up)| !up.load(Ordering::Acquire))
        .map(|(name, _)| name)
        .collect()
    }
}

/// Upper bounds of the request-duration histogram (s).
pub const DURATION_BUCKETS_S: [f64; 10] = [
    0.000_1, 0.000_25, 0.000_5, 0.001, 0.002_5, 0.005, 0.01, 0.025, 0.1, 1.0,
];

/// The service's own HTTP counters and request-duration histogram.
#[derive(Debug, Default)]
pub struct HttpMetrics {
    pub(crate) requests: Mutex<BTreeMap<(String, u16), u64>>,
    pub(crate) buckets: [AtomicU64; DURATION_BUCKETS_S.len()],
    pub(crate) sum_ns: AtomicU64,
    pub(crate) total: AtomicU64,
}

/// [`HttpMetrics`] at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct HttpSnapshot {
    /// `(route, status, count)`.
    pub requests: Vec<(String, u16, u64)>,
    /// Requests per duration bucket (not cumulative).
    pub bucket_counts: Vec<u64>,
    /// Sum of the durations (s).
    pub sum_s: f64,
    /// Requests.
    pub total: u64,
}

impl HttpMetrics {
    pub(crate) fn record(&self, route: &str, status: u16, seconds: f64) {
        *self
            .requests
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry((route.to_owned(), status))
            .or_default() += 1;
        if let Some(i) = DURATION_BUCKETS_S.iter().position(|le| seconds <= *le) {
            self.buckets[i].fetch_add(1, Ordering::Relaxed);
        }
        self.sum_ns
            .fetch_add((seconds * 1e9) as u64, Ordering::Relaxed);
        self.total.fetch_add(1, Ordering::Relaxed);
    }

    /// The counters now: `(route, status, count)` per pair, the duration histogram's
    /// bucket counts (upper bounds [`DURATION_BUCKETS_S`]), the durations' sum (s) and the
    /// request count.
    pub fn snapshot(&self) -> HttpSnapshot {
        HttpSnapshot {
            requests: self
                .requests
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .iter()
                .map(|((route, status), n)| (route.clone(), *status, *n))
                .collect(),
            bucket_counts: self
                .buckets
                .iter()
                .map(|b| b.load(Ordering::Relaxed))
                .collect(),
            sum_s: self.sum_ns.load(Ordering::Relaxed) as f64 * 1e-9,
            total: self.total.load(Ordering::Relaxed),
        }
    }
}

/// What the handlers share.
#[derive(Debug, Clone)]
pub struct AppState {
    /// Stations and trials heard of.
    pub registry: Arc<Mutex<Registry>>,
    /// Readiness flags, set by discovery.
    pub readiness: Arc<Readiness>,
    /// HTTP counters.
    pub http: Arc<HttpMetrics>,
    /// Token and rate limits.
    pub security: Arc<Security>,
    /// The Zenoh session, once discovery has opened it (recordings and commands use it).
    pub zenoh: Arc<OnceLock<zenoh::Session>>,
    /// How long recordings queries wait.
    pub query_timeout: Duration,
    /// Largest recording read whole (CSV, summary; bytes).
    pub export_bytes: u64,
    /// One export (CSV, summary, plot) at a time: each decodes a whole recording in memory,
    /// and a client following every listed recording's links (schemathesis did) otherwise
    /// grew the service to 10 GB.
    pub(crate) exports: Arc<tokio::sync::Semaphore>,
    /// Downloads streaming at once ([`DOWNLOADS_AT_ONCE`]): each asks its station for a chunk
    /// after chunk.
    pub(crate) downloads: Arc<tokio::sync::Semaphore>,
    pub(crate) command_seq: Arc<AtomicU32>,
    /// The operator key commands are signed with, and the origin they name.
    pub(crate) operator: Option<Arc<(protocol::operator::OperatorKey, String)>>,
    /// Refuse a `Host` that is not loopback (set while listening on loopback only).
    pub loopback_hosts_only: bool,
    /// Recordings answers refused for want of this site's tag.
    pub recording_replies_refused: Arc<AtomicU64>,
    /// The most a recording fetched for an export may decode to (bytes; a zstd bomb is
    /// refused before it is decompressed).
    pub export_decoded_bytes: u64,
    /// Event streams open per client.
    pub(crate) live_clients: Arc<Mutex<std::collections::HashMap<std::net::IpAddr, usize>>>,
}

impl AppState {
    /// Fresh state around `registry` with `security`; queries wait 2 s, exports read up to
    /// 64 MiB (see [`with_limits`](Self::with_limits)).
    #[must_use]
    pub fn new(registry: Registry, security: Security) -> Self {
        Self {
            registry: Arc::new(Mutex::new(registry)),
            readiness: Arc::new(Readiness::default()),
            http: Arc::new(HttpMetrics::default()),
            security: Arc::new(security),
            zenoh: Arc::new(OnceLock::new()),
            query_timeout: Duration::from_secs(2),
            export_bytes: 64 << 20,
            exports: Arc::new(tokio::sync::Semaphore::new(1)),
            downloads: Arc::new(tokio::sync::Semaphore::new(DOWNLOADS_AT_ONCE)),
            command_seq: Arc::new(AtomicU32::new(0)),
            operator: None,
            loopback_hosts_only: false,
            recording_replies_refused: Arc::new(AtomicU64::new(0)),
            export_decoded_bytes: 512 << 20,
            live_clients: Arc::new(Mutex::new(std::collections::HashMap::new())),
        }
    }

    /// The same, refusing requests whose `Host` is not this machine's loopback (for a
    /// service listening on loopback only: DNS rebinding).
    #[must_use]
    pub fn with_loopback_hosts_only(mut self, only: bool) -> Self {
        self.loopback_hosts_only = only;
        self
    }

    /// The same, signing operator commands with `key` as `origin` ([`protocol::operator`]);
    /// without it, commands go unsigned and stations take only their e-stops.
    #[must_use]
    pub fn with_operator(mut self, key: protocol::operator::OperatorKey, origin: String) -> Self {
        self.operator = Some(Arc::new((key, origin)));
        self
    }

    /// The same with the query timeout and the export bounds (file bytes, decoded bytes).
    #[must_use]
    pub fn with_limits(
        mut self,
        query_timeout: Duration,
        export_bytes: u64,
        export_decoded_bytes: u64,
    ) -> Self {
        self.query_timeout = query_timeout;
        self.export_bytes = export_bytes;
        self.export_decoded_bytes = export_decoded_bytes;
        self
    }

    pub(crate) fn snapshot<T>(&self, f: impl FnOnce(&Registry, Instant) -> T) -> T {
        let r = self.registry.lock().unwrap_or_else(PoisonError::into_inner);
        f(&r, Instant::now())
    }

    /// Every station as the live page shows it.
    pub(crate) fn snapshot_live(&self) -> Vec<crate::registry::LiveStation> {
        self.snapshot(|r, now| r.live(now))
    }

    pub(crate) fn session(&self) -> Result<&zenoh::Session, ApiError> {
        self.zenoh
            .get()
            .ok_or_else(|| ApiError::Unavailable("the Zenoh session is not open yet".into()))
    }

    /// A client for the stations' recordings, taking only answers tagged with this site's
    /// operator key (without the key no answer can be trusted, so none is asked for).
    pub(crate) fn recordings(&self) -> Result<RecordingsClient, ApiError> {
        let key = self
            .operator
            .as_ref()
            .map(|op| op.0.clone())
            .ok_or_else(|| {
                ApiError::Unavailable(
                "no operator key ([operator] key_file): station answers cannot be authenticated"
                    .into(),
            )
            })?;
        Ok(RecordingsClient::new(
            self.session()?.clone(),
            self.query_timeout,
            key,
            self.recording_replies_refused.clone(),
        ))
    }
}
