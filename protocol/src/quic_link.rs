//! The QUIC link (quinn 0.11): a point-to-point alternative to Zenoh for two stations that know
//! each other's address, with TLS 1.3 always on.
//!
//! - **Samples** are QUIC unreliable datagrams (RFC 9221): no retransmission, no head-of-line
//!   blocking, encrypted and authenticated like everything else on the connection.
//! - **Control** frames travel on one unidirectional stream per direction, each frame prefixed
//!   by its length (`u16`, little endian); a length above [`MAX_FRAME_BYTES`] is hostile and
//!   closes the connection.
//! - **Certificates**: the listening side presents either given PEM files or a self-signed
//!   certificate it generates on first run in `cert_dir` and reuses after; the connecting side
//!   trusts exactly the certificates in its `trust` file (pinning: no system roots).
//!
//! quinn is async; this link runs it on a *current-thread* tokio runtime that the caller's
//! thread drives: every `send_*`/`try_recv_*` runs quinn's ready tasks and polls the socket
//! without blocking, and [`QuicLink::recv_sample_timeout`] parks in the runtime's own epoll.
//! So a sample costs no thread hand-off on either side: with a worker thread instead, each
//! one-way trip paid three thread wake-ups (sender's worker, receiver's worker, receiving
//! thread) and the 1 kHz round trip measured 190 µs at p50 here, against 30 µs for blocking raw
//! UDP (`link-latency`, see docs/guide.md). The price: the link only advances while it is polled,
//! so its owner (a station's link thread, never a tokio task and never the control loop) must
//! call it at least every few milliseconds, which an I/O loop at the sample rate does anyway.
//!
//! `send_datagram` hands quinn a `Bytes` copy of the frame: one allocation per sample, inside
//! quinn's API, on the I/O side (never on the control loop's thread).
//!
//! One link is one connection: when the peer goes away the link reports
//! [`LinkError::Closed`] and the station opens a new one (a listener accepts again).

use std::fs;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use bytes::Bytes;
use quinn::rustls::RootCertStore;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use serde::{Deserialize, Serialize};
use tokio::sync::mpsc;

use crate::link::{Frame, FrameQueue, Link, LinkError};
use crate::message::MAX_FRAME_BYTES;

/// Sample frames buffered on arrival before the oldest is dropped.
const SAMPLE_QUEUE: usize = 64;
/// Control frames buffered in each direction before the sender is told to back off.
const CONTROL_QUEUE: usize = 256;
/// The application error code a link closes with when it is dropped.
const CLOSE_NORMAL: u32 = 0;
/// The code for a peer that sent a malformed control stream.
const CLOSE_PROTOCOL_VIOLATION: u32 = 1;

/// The certificate the listening side presents.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum ServerIdentity {
    /// A self-signed certificate for `server_name`, generated in this directory on first run
    /// (`cert.pem`, and `key.pem` readable by the owner only) and reused after.
    SelfSigned {
        /// Where `cert.pem` and `key.pem` live.
        cert_dir: PathBuf,
    },
    /// A certificate chain and its private key, both PEM.
    Files {
        /// The certificate chain.
        cert: PathBuf,
        /// The private key.
        key: PathBuf,
    },
}

/// Timeouts of a QUIC link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuicTimeouts {
    /// Silence after which the connection is declared dead.
    #[serde(default = "default_idle_ms")]
    pub idle_ms: u64,
    /// Keep-alive period (well under `idle_ms`).
    #[serde(default = "default_keep_alive_ms")]
    pub keep_alive_ms: u64,
    /// How long `connect`/`accept` wait for the handshake.
    #[serde(default = "default_handshake_ms")]
    pub handshake_ms: u64,
}

fn default_idle_ms() -> u64 {
    2_000
}
fn default_keep_alive_ms() -> u64 {
    250
}
fn default_handshake_ms() -> u64 {
    5_000
}

impl Default for QuicTimeouts {
    fn default() -> Self {
        Self {
            idle_ms: default_idle_ms(),
            keep_alive_ms: default_keep_alive_ms(),
            handshake_ms: default_handshake_ms(),
        }
    }
}

/// Setting up a QUIC link failed.
#[derive(Debug, thiserror::Error)]
pub enum QuicError {
    /// A certificate or key file could not be read, parsed or written.
    #[error("certificate `{path}`: {reason}")]
    Certificate {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The TLS or transport configuration was refused.
    #[error("QUIC configuration: {0}")]
    Config(String),
    /// Binding the UDP socket or starting the runtime failed.
    #[error("QUIC I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The handshake failed (including an untrusted certificate).
    #[error("QUIC handshake with {peer}: {reason}")]
    Handshake {
        /// The peer's address.
        peer: SocketAddr,
        /// quinn's reason.
        reason: String,
    },
    /// Nobody connected, or the handshake did not finish, in time.
    #[error("QUIC: no connection within {0:?}")]
    Timeout(Duration),
    /// The endpoint was closed.
    #[error("QUIC endpoint closed")]
    EndpointClosed,
}

fn cert_error(path: &Path, reason: impl std::fmt::Display) -> QuicError {
    QuicError::Certificate {
        path: path.to_owned(),
        reason: reason.to_string(),
    }
}

/// Reads a PEM certificate chain.
fn read_certs(path: &Path) -> Result<Vec<CertificateDer<'static>>, QuicError> {
    let certs = CertificateDer::pem_file_iter(path)
        .map_err(|e| cert_error(path, e))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| cert_error(path, e))?;
    if certs.is_empty() {
        return Err(cert_error(path, "no certificate in the file"));
    }
    Ok(certs)
}

/// Writes `contents` to `path`, readable by the owner only when `private`.
fn write_pem(path: &Path, contents: &str, private: bool) -> Result<(), QuicError> {
    use std::io::Write;
    let mut options = fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    #[cfg(not(unix))]
    let _ = private;
    options
        .open(path)
        .and_then(|mut f| f.write_all(contents.as_bytes()))
        .map_err(|e| cert_error(path, e))
}

impl ServerIdentity {
    /// The chain and key, generating the self-signed pair on first use.
    fn load(
        &self,
        server_name: &str,
    ) -> Result<(Vec<CertificateDer<'static>>, PrivateKeyDer<'static>), QuicError> {
        let (cert, key) = match self {
            Self::Files { cert, key } => (cert.clone(), key.clone()),
            Self::SelfSigned { cert_dir } => {
                let (cert, key) = (cert_dir.join("cert.pem"), cert_dir.join("key.pem"));
                if !cert.exists() {
                    fs::create_dir_all(cert_dir).map_err(|e| cert_error(cert_dir, e))?;
                    let generated =
                        rcgen::generate_simple_self_signed(vec![server_name.to_owned()])
                            .map_err(|e| cert_error(&cert, e))?;
                    write_pem(&key, &generated.signing_key.serialize_pem(), true)?;
                    write_pem(&cert, &generated.cert.pem(), false)?;
                }
                (cert, key)
            }
        };
        let chain = read_certs(&cert)?;
        let key = PrivateKeyDer::from_pem_file(&key).map_err(|e| cert_error(&key, e))?;
        Ok((chain, key))
    }
}

fn transport_config(timeouts: &QuicTimeouts) -> Result<Arc<quinn::TransportConfig>, QuicError> {
    let mut t = quinn::TransportConfig::default();
    t.max_idle_timeout(Some(
        quinn::IdleTimeout::try_from(Duration::from_millis(timeouts.idle_ms))
            .map_err(|e| QuicError::Config(format!("idle_ms: {e}")))?,
    ))
    .keep_alive_interval(Some(Duration::from_millis(timeouts.keep_alive_ms)))
    .datagram_receive_buffer_size(Some(SAMPLE_QUEUE * MAX_FRAME_BYTES))
    .datagram_send_buffer_size(SAMPLE_QUEUE * MAX_FRAME_BYTES);
    Ok(Arc::new(t))
}

fn io_runtime() -> Result<Arc<tokio::runtime::Runtime>, QuicError> {
    Ok(Arc::new(
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?,
    ))
}

/// Runs the runtime's ready tasks and polls its socket and timers once, without blocking.
/// Two yields: the first lets the runtime read the socket (waking quinn's endpoint driver),
/// the second lets the woken drivers and our receive tasks run to completion.
fn drive(runtime: &tokio::runtime::Runtime) {
    runtime.block_on(async {
        tokio::task::yield_now().await;
        tokio::task::yield_now().await;
    });
}

/// The listening side: binds, then accepts a peer (again after a peer left).
pub struct QuicListener {
    runtime: Arc<tokio::runtime::Runtime>,
    endpoint: quinn::Endpoint,
    timeouts: QuicTimeouts,
}

impl std::fmt::Debug for QuicListener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QuicListener")
            .field("local_addr", &self.endpoint.local_addr().ok())
            .finish_non_exhaustive()
    }
}

impl QuicListener {
    /// Binds `listen` and presents `identity` as `server_name`.
    ///
    /// # Errors
    /// [`QuicError`] for unreadable certificates, a refused configuration or a failed bind.
    pub fn bind(
        listen: SocketAddr,
        identity: &ServerIdentity,
        server_name: &str,
        timeouts: QuicTimeouts,
    ) -> Result<Self, QuicError> {
        let (chain, key) = identity.load(server_name)?;
        let mut server = quinn::ServerConfig::with_single_cert(chain, key)
            .map_err(|e| QuicError::Config(e.to_string()))?;
        server.transport_config(transport_config(&timeouts)?);
        let runtime = io_runtime()?;
        let endpoint = {
            let _context = runtime.enter();
            quinn::Endpoint::server(server, listen)?
        };
        Ok(Self {
            runtime,
            endpoint,
            timeouts,
        })
    }

    /// The bound address (useful after binding port 0).
    ///
    /// # Errors
    /// The socket's error.
    pub fn local_addr(&self) -> Result<SocketAddr, QuicError> {
        Ok(self.endpoint.local_addr()?)
    }

    /// Waits up to the handshake timeout for a peer and completes its handshake.
    ///
    /// # Errors
    /// [`QuicError::Timeout`], [`QuicError::Handshake`] or [`QuicError::EndpointClosed`].
    pub fn accept(&self) -> Result<QuicLink, QuicError> {
        let limit = Duration::from_millis(self.timeouts.handshake_ms);
        let connection = self.runtime.block_on(async {
            let incoming = tokio::time::timeout(limit, self.endpoint.accept())
                .await
                .map_err(|_| QuicError::Timeout(limit))?
                .ok_or(QuicError::EndpointClosed)?;
            let peer = incoming.remote_address();
            tokio::time::timeout(limit, incoming)
                .await
                .map_err(|_| QuicError::Timeout(limit))?
                .map_err(|e| QuicError::Handshake {
                    peer,
                    reason: e.to_string(),
                })
        })?;
        Ok(QuicLink::start(
            self.runtime.clone(),
            self.endpoint.clone(),
            connection,
        ))
    }
}

/// A station's QUIC link to its peer.
pub struct QuicLink {
    runtime: Arc<tokio::runtime::Runtime>,
    endpoint: quinn::Endpoint,
    connection: quinn::Connection,
    samples: Arc<FrameQueue>,
    controls: Arc<FrameQueue>,
    control_out: mpsc::Sender<Frame>,
}

impl std::fmt::Debug for QuicLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QuicLink")
            .field("peer", &self.connection.remote_address())
            .finish_non_exhaustive()
    }
}

impl QuicLink {
    /// Connects to `server` (whose certificate must be for `server_name`), trusting only the
    /// PEM certificates in `trust`.
    ///
    /// # Errors
    /// [`QuicError`] for an unreadable trust file, a failed bind, a refused or untrusted
    /// handshake, or a timeout.
    pub fn connect(
        server: SocketAddr,
        server_name: &str,
        trust: &Path,
        timeouts: QuicTimeouts,
    ) -> Result<Self, QuicError> {
        let mut roots = RootCertStore::empty();
        for cert in read_certs(trust)? {
            roots.add(cert).map_err(|e| cert_error(trust, e))?;
        }
        let mut client = quinn::ClientConfig::with_root_certificates(Arc::new(roots))
            .map_err(|e| QuicError::Config(e.to_string()))?;
        client.transport_config(transport_config(&timeouts)?);
        let runtime = io_runtime()?;
        let local: SocketAddr = if server.is_ipv4() {
            (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let endpoint = {
            let _context = runtime.enter();
            quinn::Endpoint::client(local)?
        };
        let limit = Duration::from_millis(timeouts.handshake_ms);
        let handshake = |e: &dyn std::fmt::Display| QuicError::Handshake {
            peer: server,
            reason: e.to_string(),
        };
        let connection = runtime.block_on(async {
            let connecting = endpoint
                .connect_with(client, server, server_name)
                .map_err(|e| handshake(&e))?;
            tokio::time::timeout(limit, connecting)
                .await
                .map_err(|_| QuicError::Timeout(limit))?
                .map_err(|e| handshake(&e))
        })?;
        Ok(Self::start(runtime, endpoint, connection))
    }

    /// Spawns the tasks that feed the receive queues and drain the control queue.
    fn start(
        runtime: Arc<tokio::runtime::Runtime>,
        endpoint: quinn::Endpoint,
        connection: quinn::Connection,
    ) -> Self {
        let samples = Arc::new(FrameQueue::new(SAMPLE_QUEUE));
        let controls = Arc::new(FrameQueue::new(CONTROL_QUEUE));
        let (control_out, control_rx) = mpsc::channel(CONTROL_QUEUE);
        runtime.spawn(receive_datagrams(connection.clone(), samples.clone()));
        runtime.spawn(send_controls(connection.clone(), control_rx));
        runtime.spawn(receive_controls(connection.clone(), controls.clone()));
        Self {
            runtime,
            endpoint,
            connection,
            samples,
            controls,
            control_out,
        }
    }

    /// The peer's address.
    #[must_use]
    pub fn peer_addr(&self) -> SocketAddr {
        self.connection.remote_address()
    }

    /// Waits up to `timeout` for the next sample frame, asleep in the runtime's epoll (so QUIC's
    /// timers and control stream advance meanwhile). tokio's timer rounds `timeout` up to
    /// whole milliseconds; a frame ends the wait as soon as it arrives.
    ///
    /// # Errors
    /// [`LinkError::Closed`] when the connection has closed and nothing is queued.
    pub fn recv_sample_timeout(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        let samples = self.samples.clone();
        let frame = self.runtime.block_on(async move {
            tokio::time::timeout(timeout, samples.pop_async())
                .await
                .ok()
                .transpose()
        })?;
        self.closed_if_empty(frame)
    }

    /// The smoothed round-trip time QUIC itself measures.
    #[must_use]
    pub fn quic_rtt(&self) -> Duration {
        self.connection.rtt()
    }

    /// Why the connection closed, if it has.
    #[must_use]
    pub fn close_reason(&self) -> Option<String> {
        self.connection.close_reason().map(|e| e.to_string())
    }

    fn closed_if_empty(&self, frame: Option<Frame>) -> Result<Option<Frame>, LinkError> {
        match frame {
            None if self.connection.close_reason().is_some() => Err(LinkError::Closed),
            other => Ok(other),
        }
    }
}

impl Drop for QuicLink {
    fn drop(&mut self) {
        self.connection
            .close(quinn::VarInt::from_u32(CLOSE_NORMAL), b"station left");
        // Let the CONNECTION_CLOSE frame leave before the runtime goes.
        let endpoint = self.endpoint.clone();
        let _ = self.runtime.block_on(async {
            tokio::time::timeout(Duration::from_millis(100), endpoint.wait_idle()).await
        });
    }
}

/// Datagrams into the sample queue until the connection ends.
async fn receive_datagrams(connection: quinn::Connection, samples: Arc<FrameQueue>) {
    while let Ok(datagram) = connection.read_datagram().await {
        samples.deliver(&datagram);
    }
}

/// The control queue onto this side's unidirectional stream, length-prefixed.
async fn send_controls(connection: quinn::Connection, mut frames: mpsc::Receiver<Frame>) {
    let Ok(mut stream) = connection.open_uni().await else {
        return;
    };
    while let Some(frame) = frames.recv().await {
        let mut buf = [0u8; 2 + MAX_FRAME_BYTES];
        let n = frame.len();
        buf[..2].copy_from_slice(&(n as u16).to_le_bytes());
        buf[2..2 + n].copy_from_slice(frame.as_slice());
        if stream.write_all(&buf[..2 + n]).await.is_err() {
            return;
        }
    }
}

/// A control frame's length prefix, refusing what no frame can be.
fn control_frame_len(prefix: [u8; 2]) -> Option<usize> {
    let n = usize::from(u16::from_le_bytes(prefix));
    (n <= MAX_FRAME_BYTES).then_some(n)
}

/// The peer's control stream into the control queue. Back-pressure, never loss: while the
/// queue is full the stream is not read, so QUIC's flow control slows the peer down.
async fn receive_controls(connection: quinn::Connection, controls: Arc<FrameQueue>) {
    let Ok(mut stream) = connection.accept_uni().await else {
        return;
    };
    let mut body = [0u8; MAX_FRAME_BYTES];
    loop {
        let mut prefix = [0u8; 2];
        if stream.read_exact(&mut prefix).await.is_err() {
            return;
        }
        let Some(n) = control_frame_len(prefix) else {
            connection.close(
                quinn::VarInt::from_u32(CLOSE_PROTOCOL_VIOLATION),
                b"oversize control frame",
            );
            return;
        };
        if stream.read_exact(&mut body[..n]).await.is_err() {
            return;
        }
        let Ok(frame) = Frame::from_slice(&body[..n]) else {
            return;
        };
        while let Err(LinkError::ControlFull) = controls.try_push(frame) {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
}

impl Link for QuicLink {
    fn send_sample(&mut self, frame: &Frame) -> Result<(), LinkError> {
        use quinn::SendDatagramError as E;
        match self
            .connection
            .send_datagram(Bytes::copy_from_slice(frame.as_slice()))
        {
            Ok(()) => {
                drive(&self.runtime);
                Ok(())
            }
            Err(E::ConnectionLost(_)) => Err(LinkError::Closed),
            Err(E::TooLarge) => Err(LinkError::Oversize { len: frame.len() }),
            Err(E::UnsupportedByPeer | E::Disabled) => Err(LinkError::Transport(
                "the peer does not accept QUIC datagrams",
            )),
        }
    }

    fn try_recv_sample(&mut self) -> Result<Option<Frame>, LinkError> {
        drive(&self.runtime);
        let frame = self.samples.pop()?;
        self.closed_if_empty(frame)
    }

    fn send_control(&mut self, frame: &Frame) -> Result<(), LinkError> {
        if self.connection.close_reason().is_some() {
            return Err(LinkError::Closed);
        }
        self.control_out.try_send(*frame).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => LinkError::ControlFull,
            mpsc::error::TrySendError::Closed(_) => LinkError::Closed,
        })?;
        drive(&self.runtime);
        Ok(())
    }

    fn try_recv_control(&mut self) -> Result<Option<Frame>, LinkError> {
        drive(&self.runtime);
        let frame = self.controls.pop()?;
        self.closed_if_empty(frame)
    }

    fn frames_refused(&self) -> u64 {
        self.samples.refused()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{ControlCommand, ControlMessage, Expect, Message, Sample, decode};
    use std::time::Instant;

    fn temp_dir(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("telehaptic-quic-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    fn listener(dir: &Path) -> QuicListener {
        QuicListener::bind(
            "127.0.0.1:0".parse().unwrap(),
            &ServerIdentity::SelfSigned {
                cert_dir: dir.to_owned(),
            },
            "slave.telehaptic",
            QuicTimeouts::default(),
        )
        .unwrap()
    }

    fn recv_within(mut poll: impl FnMut() -> Option<Frame>) -> Frame {
        let until = Instant::now() + Duration::from_secs(5);
        while Instant::now() < until {
            if let Some(f) = poll() {
                return f;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        panic!("nothing arrived within 5 s");
    }

    #[test]
    fn samples_and_ordered_control_cross_a_pinned_tls_connection() {
        let dir = temp_dir("exchange");
        let server = listener(&dir);
        let addr = server.local_addr().unwrap();
        let accept = std::thread::spawn(move || server.accept().unwrap());
        let mut master = QuicLink::connect(
            addr,
            "slave.telehaptic",
            &dir.join("cert.pem"),
            QuicTimeouts::default(),
        )
        .unwrap();
        let mut slave = accept.join().unwrap();

        let sample = Message::Sample(Sample {
            seq: 42,
            ..Sample::zeros(3)
        });
        master
            .send_sample(&Frame::encode(7, &sample).unwrap())
            .unwrap();
        let got = recv_within(|| slave.try_recv_sample().unwrap());
        assert_eq!(decode(got.as_slice(), &Expect::ANY).unwrap().1, sample);

        for seq in 0..20 {
            let c = Message::Control(ControlMessage {
                seq,
                command: ControlCommand::Start,
            });
            slave.send_control(&Frame::encode(7, &c).unwrap()).unwrap();
        }
        for seq in 0..20 {
            let f = recv_within(|| master.try_recv_control().unwrap());
            match decode(f.as_slice(), &Expect::ANY).unwrap().1 {
                Message::Control(c) => assert_eq!(c.seq, seq, "control frames arrive in order"),
                other => panic!("unexpected {other:?}"),
            }
        }
        drop(master);
        let until = Instant::now() + Duration::from_secs(5);
        loop {
            match slave.try_recv_sample() {
                Err(LinkError::Closed) => break,
                _ if Instant::now() > until => panic!("the peer's close was not noticed"),
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_generated_certificate_is_reused_and_a_stranger_is_refused() {
        let (dir, other) = (temp_dir("reuse"), temp_dir("stranger"));
        let server = listener(&dir);
        let first = fs::read(dir.join("cert.pem")).unwrap();
        drop(server);
        let server = listener(&dir);
        assert_eq!(fs::read(dir.join("cert.pem")).unwrap(), first);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = fs::metadata(dir.join("key.pem"))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o077, 0, "the private key is private");
        }
        // A client that pins a different certificate must not connect.
        drop(listener(&other));
        let addr = server.local_addr().unwrap();
        let accept = std::thread::spawn(move || server.accept());
        let refused = QuicLink::connect(
            addr,
            "slave.telehaptic",
            &other.join("cert.pem"),
            QuicTimeouts::default(),
        );
        assert!(
            matches!(refused, Err(QuicError::Handshake { .. })),
            "{refused:?}"
        );
        assert!(accept.join().unwrap().is_err());
        let _ = fs::remove_dir_all(&dir);
        let _ = fs::remove_dir_all(&other);
    }

    #[test]
    fn a_missing_trust_file_names_the_file() {
        let e = QuicLink::connect(
            "127.0.0.1:9".parse().unwrap(),
            "x",
            Path::new("/nonexistent/trust.pem"),
            QuicTimeouts::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("/nonexistent/trust.pem"), "{e}");
    }

    #[test]
    fn control_length_prefix_is_bounded() {
        assert_eq!(control_frame_len([0, 0]), Some(0));
        assert_eq!(
            control_frame_len((MAX_FRAME_BYTES as u16).to_le_bytes()),
            Some(MAX_FRAME_BYTES)
        );
        assert_eq!(
            control_frame_len((MAX_FRAME_BYTES as u16 + 1).to_le_bytes()),
            None
        );
        assert_eq!(control_frame_len([0xff, 0xff]), None);
    }
}
