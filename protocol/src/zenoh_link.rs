//! The Zenoh link (zenoh 1.10): peer mode by default with explicit endpoints, optional
//! multicast scouting, client mode to routers, or a full Zenoh JSON5 configuration file.
//!
//! Samples go on their own path once the stations have agreed on it at pairing: a
//! shared-memory ring on one host, sealed UDP datagrams between hosts
//! ([`crate::sample_path`], `docs/transport.md`; [`ZenohLink::establish_samples`]). Until then,
//! or when neither is possible, they go on `telehaptic/<trial>/<role>/state` at real-time
//! priority with congestion control *drop*: a late sample is worth nothing to a control loop.
//! Control frames go on `…/control` at interactive-high priority with congestion control
//! *block*, so they are not dropped. A station also takes operator commands (e-stop,
//! acknowledge) on its own `…/command` key, from a status service. Each station holds a liveliness token on
//! `telehaptic/<trial>/<role>` for presence; the millisecond watchdog stays the station's own.
//!
//! Received frames are copied by Zenoh's callback into bounded queues that `try_recv_*` drain
//! (oldest samples dropped first when the consumer lags, counted). Sending hands Zenoh a
//! `ZBytes`, which owns a copy of the frame: one allocation per put, inside Zenoh's API.
//!
//! ## Where the latency goes, and the runtime layout
//! Zenoh 1.10 runs six tokio worker threads per process by default (app 1, acc 1, tx 1, rx 2,
//! net 1). On a two-core machine every sample then crosses several thread hand-offs and the
//! waiting threads fight for the cores: `link-latency` measured a 1 kHz round trip over TCP at
//! p50 148 µs / p99 829 µs with spinning ends, and 2–5 ms p99 at 10 kHz with drops. Handing
//! every Zenoh runtime over to the one `app` runtime ([`STATION_RUNTIME`]) and letting the
//! receiving thread sleep on the queue ([`ZenohLink::samples`]) instead of spinning brought the
//! low-latency transport to p50 91–131 µs and p99 166–208 µs at 1 kHz, p50 102–157 µs and
//! p99 179–370 µs at 10 kHz, without drops (run-to-run spread on this VM; docs/guide.md has the
//! table). Stations call [`use_station_runtime`] first thing in `main`.
//!
//! ## Samples are batched under back-pressure (not express)
//! Zenoh sends a message at once when the link is free and batches only when it is not
//! (adaptive batching, `transport/link/tx/batching`, held at most 1 ms). An *express* message
//! is never batched: it takes a whole batch of its priority's queue (two batches deep). Over
//! TLS at 10 kHz the link was busy often enough that the real-time queue was never empty, and
//! the transmit task, which serves priorities strictly in order, never reached the status
//! messages below it: web-status, in the master's namespace, received no status from either
//! station for a 25 s trial (fault drills, `tests/tests/fault_drills.rs`), and the pair was
//! engaged 73 % of the time with 112 safety transitions. With the samples batched it received
//! about ten a second, and the same pair was engaged 95 % of the time with 17 transitions.
//! On plain TCP loopback (`link_latency --only zenoh-tcp`, one run each, same machine) the
//! round trip barely moves: at 1 kHz p50 200 → 191 µs and p99 602 → 566 µs; at 10 kHz p50
//! 165 → 170 µs and p99 833 → 1 606 µs, with 31 samples lost before and none after.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

use crate::batch::{MAX_BATCH_BYTES, MAX_BATCH_FRAMES, encode_batch};
use crate::keyexpr::{PREFIX, StationKey, Stream, TrialName};
use crate::link::{Frame, FrameQueue, FrameReceiver, Link, LinkError};
use crate::message::Role;
use crate::sample_path::{
    ActivePath, Agreement, Offer, SampleEndpoint, SamplePathConfig, endpoint_address,
};
use crate::sealed::KeyExchange;
use crate::status::StationStatus;
use crate::supervision::Supervision;

/// The `ZENOH_RUNTIME` layout for stations (and the site router): every Zenoh runtime handed
/// over to `app`, so one worker thread does Zenoh's I/O (see the module docs for the
/// measurements). It also keeps Zenoh 1.10's TLS link sound: that link reads and writes one
/// rustls stream from two tasks without a lock between them (eclipse-zenoh/zenoh#2557), a
/// data race only when the tasks run on different threads.
pub const STATION_RUNTIME: &str =
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app))";

/// Sets `ZENOH_RUNTIME` to [`STATION_RUNTIME`] unless the user has set it (an explicit setting
/// always wins). Zenoh reads the variable once, when its first runtime starts.
///
/// # Safety
/// It writes the process environment: call it before any other thread exists (first thing in
/// `main`), as [`std::env::set_var`] requires.
#[allow(unsafe_code)]
pub unsafe fn use_station_runtime() {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        // SAFETY: the caller guarantees no other thread reads or writes the environment.
        unsafe { std::env::set_var("ZENOH_RUNTIME", STATION_RUNTIME) };
    }
}

/// Where the slave station listens by default (loopback).
pub const DEFAULT_SLAVE_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// Where the master station listens by default (loopback); it connects to the slave's.
pub const DEFAULT_MASTER_ENDPOINT: &str = "tcp/127.0.0.1:7448";

/// How a station joins Zenoh.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    /// `peer` (default: no router needed) or `client` (through `connect` routers).
    #[serde(default = "default_mode")]
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    #[serde(default)]
    pub connect: Vec<String>,
    /// Discover peers by UDP multicast.
    #[serde(default)]
    pub multicast_scouting: bool,
    /// A Zenoh JSON5 configuration file; when given, the fields above are applied on top.
    #[serde(default)]
    pub config_file: Option<PathBuf>,
    /// Zenoh's low-latency unicast transport (both sides must agree).
    #[serde(default)]
    pub low_latency: bool,
    /// TLS with mutual authentication on every `tls/` endpoint: the lab CA and this
    /// process's certificate (see `deploy/zenoh/gen-certs.sh`).
    #[serde(default)]
    pub tls: Option<ZenohTls>,
    /// Allow plaintext (`tcp/`, `udp/`) endpoints beyond loopback. Off by default: a
    /// station's samples and commands leave the machine only over TLS unless the network
    /// is declared isolated (namespaces on one host, a lab-only cable).
    #[serde(default)]
    pub insecure_plaintext: bool,
    /// `[zenoh.samples]`: the path samples take (shared memory, sealed datagrams or Zenoh;
    /// [`crate::sample_path`]).
    #[serde(default)]
    pub samples: SamplePathConfig,
}

/// The certificates of a TLS (mutual TLS) Zenoh link, PEM files.
///
/// The certificate is presented both when connecting and when listening, and peers must
/// present one signed by `ca` too (`enable_mtls`); its common name is the subject Zenoh's
/// access control matches (`master`, `slave`, `web-status`, `router-<site>`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohTls {
    /// The lab CA certificate every peer's certificate must chain to.
    pub ca: PathBuf,
    /// This process's certificate.
    pub certificate: PathBuf,
    /// Its private key (PKCS#8).
    pub key: PathBuf,
}

fn default_mode() -> String {
    "peer".to_owned()
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            mode: default_mode(),
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            config_file: None,
            low_latency: false,
            tls: None,
            insecure_plaintext: false,
            samples: SamplePathConfig::default(),
        }
    }
}

/// A failed put: the link's error type is `Copy` and allocation-free, so Zenoh's message is
/// not carried; the session's own logging has it.
fn transport(_e: zenoh::Error) -> LinkError {
    LinkError::Transport("zenoh put failed")
}

impl ZenohConfig {
    /// The Zenoh configuration.
    ///
    /// # Errors
    /// [`ZenohError`] naming the setting that was refused.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, ZenohError> {
        let mut c = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| ZenohError::Config {
                setting: "config_file",
                reason: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        if !matches!(self.mode.as_str(), "peer" | "client") {
            return Err(ZenohError::Config {
                setting: "mode",
                reason: format!("{:?} is not peer or client", self.mode),
            });
        }
        let json_list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let mut set = |key: &'static str, value: String| {
            c.insert_json5(key, &value).map_err(|e| ZenohError::Config {
                setting: key,
                reason: e.to_string(),
            })
        };
        set("mode", format!("{:?}", self.mode))?;
        // Nothing to listen on means no listener: Zenoh's own default would listen on every
        // interface (`tcp/[::]:0` for a peer), in the clear.
        if !self.listen.is_empty() || self.config_file.is_none() {
            set("listen/endpoints", json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", json_list(&self.connect))?;
        }
        set(
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        if self.low_latency {
            set("transport/unicast/lowlatency", "true".into())?;
            set("transport/unicast/qos/enabled", "false".into())?;
        }
        if let Some(tls) = &self.tls {
            for (setting, path) in [
                ("tls.ca", &tls.ca),
                ("tls.certificate", &tls.certificate),
                ("tls.key", &tls.key),
            ] {
                std::fs::File::open(path).map_err(|e| ZenohError::Config {
                    setting,
                    reason: format!("{}: {e}", path.display()),
                })?;
            }
            let path = |p: &PathBuf| format!("{:?}", p.display().to_string());
            set("transport/link/tls/root_ca_certificate", path(&tls.ca))?;
            set(
                "transport/link/tls/listen_certificate",
                path(&tls.certificate),
            )?;
            set("transport/link/tls/listen_private_key", path(&tls.key))?;
            set(
                "transport/link/tls/connect_certificate",
                path(&tls.certificate),
            )?;
            set("transport/link/tls/connect_private_key", path(&tls.key))?;
            set("transport/link/tls/enable_mtls", "true".into())?;
            set("transport/link/tls/verify_name_on_connect", "true".into())?;
        }
        // Certificates from [zenoh.tls] or from the JSON5 file.
        let have_tls = c
            .get_json("transport/link/tls/root_ca_certificate")
            .is_ok_and(|v| v != "null");
        for (setting, key) in [
            ("listen", "listen/endpoints"),
            ("connect", "connect/endpoints"),
        ] {
            let endpoints = c.get_json(key).unwrap_or_default();
            check_endpoints(
                setting,
                &endpoints,
                &self.mode,
                have_tls,
                self.insecure_plaintext,
            )?;
        }
        Ok(c)
    }
}

/// Refuses what would send a station's traffic in the clear beyond this host, or ask for TLS
/// without certificates. `endpoints` is Zenoh's JSON for the setting: a list, or a map from
/// mode to list (of which `mode`'s counts).
fn check_endpoints(
    setting: &'static str,
    endpoints: &str,
    mode: &str,
    have_tls: bool,
    insecure_plaintext: bool,
) -> Result<(), ZenohError> {
    fn strings(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
            serde_json::Value::Object(m) => m.values().for_each(|v| strings(v, out)),
            _ => {}
        }
    }
    let mut list = Vec::new();
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(endpoints) {
        match v.as_object() {
            Some(by_mode) => by_mode
                .get(mode)
                .into_iter()
                .for_each(|v| strings(v, &mut list)),
            None => strings(&v, &mut list),
        }
    }
    for endpoint in list {
        // `proto/address[?metadata][#config]`.
        let (proto, rest) = endpoint.split_once('/').unwrap_or(("", &endpoint));
        let address = rest.split(['?', '#']).next().unwrap_or(rest);
        if proto == "tls" && !have_tls {
            return Err(ZenohError::Config {
                setting,
                reason: format!(
                    "{endpoint} is a TLS endpoint but no certificates are set ([zenoh.tls])"
                ),
            });
        }
        if matches!(proto, "tcp" | "udp" | "ws") && !insecure_plaintext && !is_loopback(address) {
            return Err(ZenohError::Config {
                setting,
                reason: format!(
                    "{endpoint} is plaintext beyond loopback: use tls/… with [zenoh.tls], or set \
                     insecure_plaintext = true on an isolated network"
                ),
            });
        }
    }
    Ok(())
}

/// Whether `host:port` names this host only (127.0.0.0/8, `::1`, `localhost`).
#[must_use]
pub fn is_loopback(address: &str) -> bool {
    let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

impl ZenohConfig {
    /// The first endpoint of `listen` or `connect` (`key`) as a socket address.
    fn first_address(&self, endpoints: &[String]) -> Option<SocketAddr> {
        endpoints.iter().find_map(|e| endpoint_address(e))
    }

    /// Where the sample datagram socket binds by default: the first listen endpoint's
    /// address (UDP beside Zenoh's TCP).
    fn sample_listen_hint(&self) -> Option<SocketAddr> {
        self.first_address(&self.listen)
    }

    /// Where the master sends datagrams by default: in peer mode, the first connect
    /// endpoint's address (the slave, or the network emulator in front of it). In client mode
    /// that is a router, not the slave: `[zenoh.samples] peer` says where.
    fn sample_destination_hint(&self) -> Option<SocketAddr> {
        (self.mode == "peer")
            .then(|| self.first_address(&self.connect))
            .flatten()
    }
}

/// Opening Zenoh failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ZenohError {
    /// A configuration setting was refused.
    #[error("zenoh configuration `{setting}`: {reason}")]
    Config {
        /// The setting.
        setting: &'static str,
        /// Zenoh's reason.
        reason: String,
    },
    /// The session or a declaration failed.
    #[error("zenoh: {0}")]
    Session(String),
}

/// Received sample frames queued for the link thread: two full batches.
const SAMPLE_QUEUE: usize = 2 * MAX_BATCH_FRAMES;

/// A station's Zenoh link to its peer.
pub struct ZenohLink {
    session: zenoh::Session,
    state: zenoh::pubsub::Publisher<'static>,
    control: zenoh::pubsub::Publisher<'static>,
    status_key: String,
    /// The sample batch being sent, reused.
    batch: Vec<u8>,
    samples: Arc<FrameQueue>,
    controls: Arc<FrameQueue>,
    commands: Arc<FrameQueue>,
    /// Undeclared first when the link drops ([`Drop`] below).
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Undeclared first when the link drops: the peer learns at once that this station left.
    token: Option<zenoh::liveliness::LivelinessToken>,
    /// The sample path (shared memory, sealed datagrams), once the stations agreed on it.
    endpoint: SampleEndpoint,
    /// An agreement made in a Zenoh callback, for the link thread to install.
    agreed: Arc<AgreementSlot>,
    /// The slave's answer to the master's offer.
    _offers: Option<zenoh::query::Queryable<()>>,
    trial: TrialName,
    role: Role,
    /// Until when samples wait for the sample path after a pairing ([`SAMPLE_PATH_WAIT`]).
    hold_until: Option<std::time::Instant>,
    /// Set by the Zenoh sample subscriber: the peer sent samples on Zenoh (since the flag was
    /// last cleared). A slave that agreed on datagrams and hears the master on Zenoh instead
    /// knows the master has no datagram path, and stops waiting for one.
    zenoh_samples: Arc<AtomicBool>,
}

/// How long after a pairing a station holds its samples back while the sample path is agreed
/// (one query and its answer, across the network), and the master's query's timeout: it falls
/// back to Zenoh only when the query has failed. Sent on Zenoh meanwhile, the samples would
/// queue behind the TCP stream's retransmissions on a lossy link, and Zenoh drops what does not
/// fit; held, they are never sent, so the peer does not count them lost (its count starts at
/// the first sample it receives). 2 s was too short once under burst loss (profile B-GE: a
/// lost burst costs TCP backed-off retransmissions): the pair spent part of a trial on Zenoh
/// and measured a 184.5 ms round trip where the datagrams give 92.3 ms.
pub const SAMPLE_PATH_WAIT: Duration = Duration::from_secs(5);

/// Where a Zenoh callback leaves an [`Agreement`] for the link thread: a flag the link reads
/// on every send and receive (one atomic load), and the agreement behind a lock taken only
/// when the flag is set.
#[derive(Debug, Default)]
struct AgreementSlot {
    ready: AtomicBool,
    agreement: Mutex<Option<Agreement>>,
}

impl AgreementSlot {
    fn put(&self, agreement: Agreement) {
        *self
            .agreement
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(agreement);
        self.ready.store(true, Ordering::Release);
    }

    fn take(&self) -> Option<Agreement> {
        if !self.ready.swap(false, Ordering::Acquire) {
            return None;
        }
        self.agreement
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take()
    }
}

impl std::fmt::Debug for ZenohLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohLink")
            .field("status_key", &self.status_key)
            .finish_non_exhaustive()
    }
}

impl ZenohLink {
    /// Opens a session and declares this station's publishers, subscribers and token.
    ///
    /// # Errors
    /// [`ZenohError`] for a refused configuration or a failed declaration.
    pub fn open(config: &ZenohConfig, trial: &TrialName, role: Role) -> Result<Self, ZenohError> {
        let session = zenoh::open(config.to_zenoh()?)
            .wait()
            .map_err(|e| ZenohError::Session(e.to_string()))?;
        let key = |role, stream| StationKey::new(trial.clone(), role, stream).to_string();
        let err = |e: zenoh::Error| ZenohError::Session(e.to_string());
        let state = session
            .declare_publisher(key(role, Stream::State))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            // Not express: see "Samples are batched under back-pressure" in the module docs.
            .express(false)
            .wait()
            .map_err(err)?;
        let control = session
            .declare_publisher(key(role, Stream::Control))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .express(true)
            .wait()
            .map_err(err)?;
        // Control frames: 200 ms of a 10 kHz flood (about 1 MB), longer than the development
        // VM's longest stall (100 ms, the host's CPU quota), so that a stalled link thread
        // counts a garbage flood as refused rather than dropping it unseen.
        let (samples, controls) = (
            Arc::new(FrameQueue::new(SAMPLE_QUEUE)),
            Arc::new(FrameQueue::new(2048)),
        );
        let (s, c) = (samples.clone(), controls.clone());
        let zenoh_samples = Arc::new(AtomicBool::new(false));
        let seen = zenoh_samples.clone();
        let sample_sub = session
            .declare_subscriber(key(role.peer(), Stream::State))
            .callback(move |sample| {
                seen.store(true, Ordering::Relaxed);
                s.deliver_batch(&sample.payload().to_bytes());
            })
            .wait()
            .map_err(err)?;
        let commands = Arc::new(FrameQueue::new(16));
        let c2 = commands.clone();
        let control_sub = session
            .declare_subscriber(key(role.peer(), Stream::Control))
            .callback(move |sample| c.deliver(&sample.payload().to_bytes()))
            .wait()
            .map_err(err)?;
        // Operator commands (a status service's e-stop) have their own queue: the pump takes
        // only `Control` messages from it, never a handshake.
        let command_sub = session
            .declare_subscriber(key(role, Stream::Command))
            .callback(move |sample| c2.deliver(&sample.payload().to_bytes()))
            .wait()
            .map_err(err)?;
        let token = session
            .liveliness()
            .declare_token(format!("{PREFIX}/{trial}/{}", role.as_str()))
            .wait()
            .map_err(err)?;
        let (endpoint, warnings) = SampleEndpoint::open(
            role,
            &config.samples,
            config.sample_listen_hint(),
            config.sample_destination_hint(),
            &format!("{trial}-{}", role.as_str()),
        );
        for w in warnings {
            tracing::warn!(station = role.as_str(), "{w}");
        }
        let agreed = Arc::new(AgreementSlot::default());
        // The slave answers the master's offer with its own (module docs of `sample_path`).
        let offers = if role == Role::Slave && endpoint.offers() {
            let (slot, template, context) = (
                agreed.clone(),
                endpoint
                    .offer(&KeyExchange::new().map_err(|e| ZenohError::Session(e.to_string()))?),
                trial.to_string(),
            );
            Some(
                session
                    .declare_queryable(key(role, Stream::Samples))
                    .callback(move |query| {
                        let Some(offer) = query
                            .payload()
                            .map(|p| p.to_bytes())
                            .and_then(|b| Offer::from_peer(&b, Role::Master).ok())
                        else {
                            return;
                        };
                        let Ok(exchange) = KeyExchange::new() else {
                            return;
                        };
                        let mine = Offer {
                            public_key: crate::sample_path::hex_key(&exchange.public()),
                            ..template.clone()
                        };
                        if let Ok(agreement) =
                            SampleEndpoint::agree(Role::Slave, exchange, offer, context.as_bytes())
                        {
                            slot.put(agreement);
                            let _ = query.reply(query.key_expr().clone(), mine.to_json()).wait();
                        }
                    })
                    .wait()
                    .map_err(err)?,
            )
        } else {
            None
        };
        Ok(Self {
            status_key: key(role, Stream::Status),
            batch: Vec::with_capacity(MAX_BATCH_BYTES),
            session,
            state,
            control,
            samples,
            controls,
            commands,
            subscribers: vec![sample_sub, control_sub, command_sub],
            token: Some(token),
            endpoint,
            agreed,
            _offers: offers,
            trial: trial.clone(),
            role,
            hold_until: None,
            zenoh_samples,
        })
    }

    /// The master offers its sample path to the slave (a query with its offer); the slave's
    /// answer, when it comes, is installed on the next send or receive. Called on every
    /// pairing ([`Link::on_paired`]); the slave answers and does nothing here.
    pub fn establish_samples(&mut self) {
        if self.role != Role::Master || !self.endpoint.offers() {
            return;
        }
        let Ok(exchange) = KeyExchange::new() else {
            tracing::warn!(
                station = "master",
                "no ephemeral key: samples stay on Zenoh"
            );
            return;
        };
        let offer = self.endpoint.offer(&exchange);
        let exchange = Mutex::new(Some(exchange));
        let (slot, context) = (self.agreed.clone(), self.trial.to_string());
        let key = StationKey::new(self.trial.clone(), Role::Slave, Stream::Samples).to_string();
        let asked = self
            .session
            .get(key)
            .payload(offer.to_json())
            .timeout(SAMPLE_PATH_WAIT)
            .callback(move |reply| {
                let Some(offer) = reply
                    .result()
                    .ok()
                    .and_then(|s| Offer::from_peer(&s.payload().to_bytes(), Role::Slave).ok())
                else {
                    return;
                };
                let Some(exchange) = exchange
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .take()
                else {
                    return;
                };
                if let Ok(agreement) =
                    SampleEndpoint::agree(Role::Master, exchange, offer, context.as_bytes())
                {
                    slot.put(agreement);
                }
            })
            .wait();
        if let Err(e) = asked {
            tracing::warn!(station = "master", error = %e, "offering the sample path failed: samples stay on Zenoh");
        }
    }

    /// Installs an agreement a callback left, and says which path samples now take.
    fn install_agreed(&mut self) {
        if let Some(agreement) = self.agreed.take() {
            let (path, why) = self.endpoint.install(agreement);
            let station = self.role.as_str();
            self.zenoh_samples.store(false, Ordering::Relaxed);
            if self.role == Role::Master && path == ActivePath::Zenoh {
                // Nothing better is coming.
                self.hold_until = None;
            }
            match why {
                Some(why) => tracing::warn!(station, path = path.name(), why, "sample path agreed"),
                None if self.role == Role::Slave && path == ActivePath::Zenoh => tracing::info!(
                    station,
                    path = "datagram",
                    "sample path agreed: datagrams from the master's first one on"
                ),
                None => tracing::info!(station, path = path.name(), "sample path agreed"),
            }
        }
    }

    /// Waits up to `timeout` for a sample frame on whichever path it comes: the peer's
    /// shared-memory writes or datagrams once agreed, Zenoh's queue before. For an I/O thread
    /// that should sleep rather than spin (the link-latency bench's echo and pinger).
    ///
    /// # Errors
    /// [`LinkError`] if the link is unusable.
    pub fn recv_sample_timeout(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        if let Some(f) = self.try_recv_sample()? {
            return Ok(Some(f));
        }
        if !self.endpoint.agreed() {
            return self.samples.pop_timeout(timeout);
        }
        if let Some(f) = self.endpoint.wait(timeout) {
            return Ok(Some(f));
        }
        self.try_recv_sample()
    }

    /// Sample frames as Zenoh's subscriber queues them (and as [`Link::try_recv_sample`] moves
    /// them in from the agreed sample path), for an I/O thread that should wait on Zenoh's
    /// samples rather than spin; [`ZenohLink::recv_sample_timeout`] waits on every path.
    #[must_use]
    pub fn samples(&self) -> FrameReceiver {
        FrameReceiver(self.samples.clone())
    }

    /// The Zenoh session, for what else the station serves on it (its recordings).
    #[must_use]
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Received control frames, likewise.
    #[must_use]
    pub fn controls(&self) -> FrameReceiver {
        FrameReceiver(self.controls.clone())
    }

    /// This station's status and command channel, on the same session (the command
    /// subscriber lives as long as this link).
    #[must_use]
    pub fn supervision(&self) -> ZenohSupervision {
        ZenohSupervision {
            session: self.session.clone(),
            status_key: self.status_key.clone(),
            commands: self.commands.clone(),
        }
    }
}

impl Link for ZenohLink {
    fn send_sample(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.send_samples(std::slice::from_ref(frame))
    }

    fn send_samples(&mut self, frames: &[Frame]) -> Result<(), LinkError> {
        self.install_agreed();
        if self.endpoint.send(frames)? {
            self.hold_until = None;
            return Ok(());
        }
        if self.endpoint.take_lost_reader() {
            tracing::warn!(
                station = self.role.as_str(),
                full_ms = crate::shm_ring::READER_GONE.as_millis() as u64,
                "the peer's ring is no longer read (the peer was killed?): samples go on Zenoh \
                 until the next pairing"
            );
        }
        if let Some(until) = self.hold_until {
            let master_on_zenoh =
                self.endpoint.agreed() && self.zenoh_samples.load(Ordering::Relaxed);
            if std::time::Instant::now() < until && !master_on_zenoh {
                return Ok(());
            }
            self.hold_until = None;
            tracing::warn!(
                station = self.role.as_str(),
                "no shared-memory or datagram path with the peer: samples go on Zenoh"
            );
        }
        frames.chunks(MAX_BATCH_FRAMES).try_for_each(|chunk| {
            encode_batch(chunk, &mut self.batch)?;
            self.state.put(self.batch.clone()).wait().map_err(transport)
        })
    }

    fn try_recv_sample(&mut self) -> Result<Option<Frame>, LinkError> {
        self.install_agreed();
        if let Some(f) = self.samples.pop()? {
            return Ok(Some(f));
        }
        let samples = &self.samples;
        self.endpoint.receive(SAMPLE_QUEUE, |f| samples.deliver(f));
        self.samples.pop()
    }

    fn on_paired(&mut self) {
        if self.endpoint.offers() {
            self.hold_until = Some(std::time::Instant::now() + SAMPLE_PATH_WAIT);
        }
        self.establish_samples();
    }

    fn sample_path(&self) -> &'static str {
        self.endpoint.active().name()
    }

    fn samples_unopened(&self) -> u64 {
        self.endpoint.unopened()
    }

    fn send_control(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.control
            .put(frame.as_slice().to_vec())
            .wait()
            .map_err(transport)
    }

    fn try_recv_control(&mut self) -> Result<Option<Frame>, LinkError> {
        self.controls.pop()
    }

    fn frames_refused(&self) -> u64 {
        self.samples.refused()
            + self.controls.refused()
            + self.commands.refused()
            + self.endpoint.refused()
    }
}

/// How long a closing link waits between undeclaring its subscribers and letting the session
/// go: the peer stops sending once it has seen the undeclaration (well under a millisecond on
/// loopback), and what it sent before lands on a session that still knows the peer's key
/// expressions.
const CLOSE_LINGER: Duration = Duration::from_millis(50);

/// Closing in order: without it the session was torn down while the peer's samples were still
/// arriving, and Zenoh logged `ERROR … Received Data for unknown expr_id` for each (a clean
/// `deploy/live-trial.sh` ended with that line as the master closed).
impl Drop for ZenohLink {
    fn drop(&mut self) {
        // The token first: the peer learns at once that this station left (its watchdog
        // would otherwise expire over the linger while this station sends nothing).
        self.token = None;
        self.subscribers.clear();
        std::thread::sleep(CLOSE_LINGER);
    }
}

/// A Zenoh station's status and command channel ([`ZenohLink::supervision`]): status as JSON
/// on `telehaptic/<trial>/<role>/status`, commands from `…/command`.
#[derive(Debug, Clone)]
pub struct ZenohSupervision {
    session: zenoh::Session,
    status_key: String,
    commands: Arc<FrameQueue>,
}

impl Supervision for ZenohSupervision {
    fn publish_status(&mut self, status: &StationStatus) -> Result<(), LinkError> {
        let json = status
            .to_json()
            .map_err(|_| LinkError::Transport("status is not valid JSON"))?;
        self.session
            .put(&self.status_key, json)
            .wait()
            .map_err(transport)
    }

    fn try_recv_command(&mut self) -> Result<Option<Frame>, LinkError> {
        self.commands.pop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(toml_listen: &[&str], connect: &[&str]) -> ZenohConfig {
        ZenohConfig {
            listen: toml_listen.iter().map(|s| (*s).to_owned()).collect(),
            connect: connect.iter().map(|s| (*s).to_owned()).collect(),
            ..ZenohConfig::default()
        }
    }

    #[test]
    fn plaintext_stays_on_loopback_unless_declared_isolated() {
        for ok in [
            config(&["tcp/127.0.0.1:7447"], &["tcp/127.0.0.1:7448"]),
            config(&["tcp/[::1]:7447"], &["udp/localhost:7448"]),
        ] {
            assert!(ok.to_zenoh().is_ok(), "{ok:?}");
        }
        let beyond = config(&[], &["tcp/10.77.2.2:7447"]);
        let err = beyond.to_zenoh().unwrap_err().to_string();
        assert!(
            err.contains("`connect`") && err.contains("plaintext"),
            "{err}"
        );
        let all = config(&["tcp/0.0.0.0:7447"], &[]);
        assert!(all.to_zenoh().unwrap_err().to_string().contains("`listen`"));
        let isolated = ZenohConfig {
            insecure_plaintext: true,
            ..beyond
        };
        assert!(isolated.to_zenoh().is_ok());
    }

    #[test]
    fn tls_needs_readable_certificates() {
        let bare = config(&[], &["tls/router-a.lab:7447"]);
        let err = bare.to_zenoh().unwrap_err().to_string();
        assert!(err.contains("no certificates"), "{err}");
        let dir = std::env::temp_dir().join(format!("zenoh-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["ca.pem", "master.pem"] {
            std::fs::write(dir.join(f), "-----BEGIN CERTIFICATE-----\n").unwrap();
        }
        let tls = |key: &str| ZenohTls {
            ca: dir.join("ca.pem"),
            certificate: dir.join("master.pem"),
            key: dir.join(key),
        };
        let missing_key = ZenohConfig {
            tls: Some(tls("master.key")),
            ..bare.clone()
        };
        let err = missing_key.to_zenoh().unwrap_err().to_string();
        assert!(
            err.contains("`tls.key`") && err.contains("master.key"),
            "{err}"
        );
        std::fs::write(dir.join("master.key"), "").unwrap();
        let c = ZenohConfig {
            tls: Some(tls("master.key")),
            ..bare
        }
        .to_zenoh()
        .unwrap();
        assert_eq!(
            c.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
