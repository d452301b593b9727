//! The path samples take between two stations, apart from the control path: never behind a
//! retransmission, and the shortest one the two hosts allow.
//!
//! - **Shared memory** ([`crate::shm_ring`]) when both stations run on one host: the same
//!   kernel boot, network namespace, mount namespace and user ([`host_identity`]). Two
//!   stations in different network namespaces of one machine are treated as two hosts, so a
//!   namespace trial goes through its emulated network.
//! - **Sealed UDP datagrams** ([`crate::sealed`]) between hosts: each packet of samples is one
//!   datagram, encrypted and authenticated under keys agreed for the pairing; a lost datagram
//!   is a lost packet of samples, and nothing waits for it.
//! - **Zenoh** (the `…/state` publisher over the control session) until one of the above is
//!   up, and whenever `path = "zenoh"` or the peer offers neither.
//!
//! The two stations agree on the path over the control session: the master sends its
//! [`Offer`] in a query on `telehaptic/<trial>/slave/samples` and the slave answers with its
//! own (`zenoh_link` does the asking). Each offer carries an ephemeral X25519 public key, the
//! offering host's identity, its ring (path and token) and its datagram port. A receiver
//! always takes samples from all three paths, so a sender may switch at any time.
//!
//! Who sends datagrams where: the master to `[zenoh.samples] peer` when set, else to the host
//! and port of its first Zenoh `connect` endpoint in peer mode (where the slave listens, or the
//! network emulator in front of it), else to the address the slave offered; the slave to
//! wherever the master's newest authenticated datagram came from (so a NAT or a relay in
//! between is no obstacle). The datagram socket binds `[zenoh.samples] listen`, else the host
//! and port of the first Zenoh `listen` endpoint (UDP, beside Zenoh's TCP), else any port.

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::batch::{MAX_BATCH_BYTES, MAX_BATCH_FRAMES, batch_frames, encode_batch};
use crate::link::{Frame, LinkError};
use crate::message::Role;
use crate::sealed::{KeyExchange, MAX_DATAGRAM_BYTES, Opener, PUBLIC_KEY_BYTES, Sealer};
use crate::shm_ring::{RingReceiver, RingSender};

/// Which paths a station may use for its samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PathChoice {
    /// Shared memory on one host, sealed datagrams between hosts (the default).
    #[default]
    Auto,
    /// Sealed datagrams even on one host.
    Datagram,
    /// Samples stay on Zenoh's publisher (the control session's transport).
    Zenoh,
}

impl PathChoice {
    /// Its configuration name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            PathChoice::Auto => "auto",
            PathChoice::Datagram => "datagram",
            PathChoice::Zenoh => "zenoh",
        }
    }
}

/// `[zenoh.samples]`: the sample path (module docs).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplePathConfig {
    /// `auto` (default), `datagram` or `zenoh`.
    #[serde(default)]
    pub path: PathChoice,
    /// The UDP address the datagram socket binds.
    #[serde(default)]
    pub listen: Option<SocketAddr>,
    /// Where the master sends its datagrams (the slave, or what forwards to it): `host:port`,
    /// resolved when the link opens.
    #[serde(default)]
    pub peer: Option<String>,
}

/// The largest offer taken from the network (bytes of JSON).
pub const MAX_OFFER_BYTES: usize = 2048;

/// What a station offers its peer for the samples it should receive (JSON, in a query and
/// its reply).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Offer {
    /// The offering station.
    pub role: Role,
    /// Its ephemeral X25519 public key, hex.
    pub public_key: String,
    /// [`host_identity`], hex.
    pub host: String,
    /// Its ring for same-host samples, if it made one.
    pub ring: Option<RingOffer>,
    /// Its datagram socket, if it has one (the address it bound; unspecified when it bound
    /// every interface).
    pub datagram: Option<SocketAddr>,
}

/// A ring in an [`Offer`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RingOffer {
    /// The file.
    pub path: PathBuf,
    /// Its token, hex.
    pub token: String,
}

/// An offer that is not one.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum OfferError {
    /// Larger than [`MAX_OFFER_BYTES`].
    #[error("an offer of {len} bytes exceeds {MAX_OFFER_BYTES}")]
    Oversize {
        /// Its length.
        len: usize,
    },
    /// Not the JSON of an offer.
    #[error("not an offer: {0}")]
    Malformed(String),
    /// From the wrong role (a station offering as ourselves, or the master answering).
    #[error("an offer from the {0}, not from the peer")]
    WrongRole(&'static str),
    /// A field that does not decode.
    #[error("offer field `{0}` is not valid")]
    Field(&'static str),
}

/// A public key as an offer carries it.
#[must_use]
pub fn hex_key(key: &[u8; PUBLIC_KEY_BYTES]) -> String {
    hex(key)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex<const N: usize>(s: &str, field: &'static str) -> Result<[u8; N], OfferError> {
    let bytes = s.as_bytes();
    if bytes.len() != 2 * N {
        return Err(OfferError::Field(field));
    }
    let mut out = [0u8; N];
    for (i, pair) in bytes.chunks(2).enumerate() {
        let text = std::str::from_utf8(pair).map_err(|_| OfferError::Field(field))?;
        out[i] = u8::from_str_radix(text, 16).map_err(|_| OfferError::Field(field))?;
    }
    Ok(out)
}

impl Offer {
    /// The JSON.
    #[must_use]
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Parses an offer from `peer`, refusing anything larger than [`MAX_OFFER_BYTES`].
    ///
    /// # Errors
    /// [`OfferError`].
    pub fn from_peer(bytes: &[u8], peer: Role) -> Result<Self, OfferError> {
        if bytes.len() > MAX_OFFER_BYTES {
            return Err(OfferError::Oversize { len: bytes.len() });
        }
        let offer: Self =
            serde_json::from_slice(bytes).map_err(|e| OfferError::Malformed(e.to_string()))?;
        if offer.role != peer {
            return Err(OfferError::WrongRole(offer.role.as_str()));
        }
        offer.public_key()?;
        unhex::<32>(&offer.host, "host")?;
        if let Some(r) = &offer.ring {
            unhex::<16>(&r.token, "ring.token")?;
        }
        Ok(offer)
    }

    fn public_key(&self) -> Result<[u8; PUBLIC_KEY_BYTES], OfferError> {
        unhex(&self.public_key, "public_key")
    }
}

/// This process's host, as far as same-host samples go: a digest of the kernel's boot id,
/// the network and mount namespaces, and the user. Equal for two processes exactly when they
/// can share a ring in `/dev/shm` and reach each other without a network in between.
#[must_use]
pub fn host_identity() -> [u8; 32] {
    let boot = std::fs::read_to_string("/proc/sys/kernel/random/boot_id").unwrap_or_default();
    let ns = |n: &str| {
        std::fs::read_link(format!("/proc/self/ns/{n}"))
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    };
    let text = format!(
        "{}|{}|{}|{}",
        boot.trim(),
        ns("net"),
        ns("mnt"),
        nix::unistd::getuid()
    );
    let digest = ring::digest::digest(&ring::digest::SHA256, text.as_bytes());
    digest.as_ref().try_into().expect("32 bytes")
}

/// The path samples go out on now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActivePath {
    /// The control session's transport (Zenoh).
    Zenoh,
    /// Sealed UDP datagrams.
    Datagram,
    /// The peer's shared-memory ring.
    SharedMemory,
}

impl ActivePath {
    /// Its name in summaries and logs.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            ActivePath::Zenoh => "zenoh",
            ActivePath::Datagram => "datagram",
            ActivePath::SharedMemory => "shm",
        }
    }
}

/// A pairing's agreement, made where the offers meet (a Zenoh callback), installed by the
/// link thread.
#[derive(Debug)]
pub struct Agreement {
    sealer: Sealer,
    opener: Opener,
    peer: Offer,
}

/// Where a station stands before any agreement: its socket, its ring and its identity.
pub struct SampleEndpoint {
    role: Role,
    choice: PathChoice,
    host: [u8; 32],
    socket: Option<UdpSocket>,
    ring: Option<RingReceiver>,
    /// Where the master sends datagrams, decided before the offers (config or Zenoh).
    destination_hint: Option<SocketAddr>,
    active: ActivePath,
    sealer: Option<Sealer>,
    opener: Option<Opener>,
    destination: Option<SocketAddr>,
    peer_ring: Option<RingSender>,
    send_buf: Vec<u8>,
    batch: Vec<u8>,
    recv_buf: Vec<u8>,
    refused: u64,
    unopened: u64,
    lost_reader: bool,
}

impl std::fmt::Debug for SampleEndpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SampleEndpoint")
            .field("role", &self.role)
            .field("active", &self.active)
            .field("destination", &self.destination)
            .finish_non_exhaustive()
    }
}

/// The host and port of a Zenoh endpoint (`tcp/10.0.0.2:7447`), as a socket address.
#[must_use]
pub fn endpoint_address(endpoint: &str) -> Option<SocketAddr> {
    let (_, rest) = endpoint.split_once('/')?;
    let address = rest.split(['?', '#']).next()?;
    address.parse().ok().or_else(|| {
        use std::net::ToSocketAddrs;
        address.to_socket_addrs().ok()?.next()
    })
}

impl SampleEndpoint {
    /// Binds the datagram socket and creates the ring `config` allows. `listen_hint` is the
    /// first Zenoh listen endpoint's address, `destination_hint` the master's default
    /// destination (module docs). A socket or ring that cannot be made is logged by the caller
    /// from [`SampleEndpoint::warnings`] and left out; samples then take the next path.
    #[must_use]
    pub fn open(
        role: Role,
        config: &SamplePathConfig,
        listen_hint: Option<SocketAddr>,
        destination_hint: Option<SocketAddr>,
        ring_tag: &str,
    ) -> (Self, Vec<String>) {
        let mut warnings = Vec::new();
        let configured_peer = config.peer.as_deref().and_then(|p| {
            use std::net::ToSocketAddrs;
            match p.to_socket_addrs().map(|mut a| a.next()) {
                Ok(Some(a)) => Some(a),
                Ok(None) | Err(_) => {
                    warnings.push(format!(
                        "[zenoh.samples] peer = {p:?} does not resolve to an address"
                    ));
                    None
                }
            }
        });
        let (socket, ring) = if config.path == PathChoice::Zenoh {
            (None, None)
        } else {
            let want = config.listen.or(listen_hint);
            let any = SocketAddr::from((Ipv4Addr::UNSPECIFIED, 0));
            let socket = match want.map(UdpSocket::bind) {
                Some(Ok(s)) => Some(s),
                Some(Err(e)) => {
                    // The port is taken (Zenoh itself may listen on `udp/` there): any port of
                    // the same address.
                    let fallback = want.map_or(any, |a| SocketAddr::new(a.ip(), 0));
                    warnings.push(format!(
                        "sample datagrams: binding {}: {e}; binding {fallback} instead",
                        want.map_or_else(String::new, |a| a.to_string())
                    ));
                    UdpSocket::bind(fallback).ok()
                }
                None => UdpSocket::bind(any).ok(),
            };
            let socket = socket.and_then(|s| s.set_nonblocking(true).ok().map(|()| s));
            if socket.is_none() {
                warnings.push("sample datagrams: no UDP socket; samples stay on Zenoh".into());
            }
            let ring = if config.path == PathChoice::Auto {
                crate::shm_ring::default_dir().and_then(|dir| {
                    RingReceiver::create(&dir, ring_tag)
                        .map_err(|e| warnings.push(format!("same-host ring: {e}")))
                        .ok()
                })
            } else {
                None
            };
            (socket, ring)
        };
        (
            Self {
                role,
                choice: config.path,
                host: host_identity(),
                socket,
                ring,
                destination_hint: configured_peer.or(destination_hint),
                active: ActivePath::Zenoh,
                sealer: None,
                opener: None,
                destination: None,
                peer_ring: None,
                send_buf: Vec::with_capacity(MAX_DATAGRAM_BYTES),
                batch: Vec::with_capacity(MAX_BATCH_BYTES),
                recv_buf: vec![0; MAX_DATAGRAM_BYTES + 1],
                refused: 0,
                unopened: 0,
                lost_reader: false,
            },
            warnings,
        )
    }

    /// Whether this station takes part in the offers at all.
    #[must_use]
    pub fn offers(&self) -> bool {
        self.choice != PathChoice::Zenoh && (self.socket.is_some() || self.ring.is_some())
    }

    /// This station's offer with `exchange`'s public key.
    #[must_use]
    pub fn offer(&self, exchange: &KeyExchange) -> Offer {
        Offer {
            role: self.role,
            public_key: hex(&exchange.public()),
            host: hex(&self.host),
            ring: self.ring.as_ref().map(|r| RingOffer {
                path: r.path().to_owned(),
                token: hex(&r.token()),
            }),
            datagram: self.socket.as_ref().and_then(|s| s.local_addr().ok()),
        }
    }

    /// Agrees with the peer's `offer` (`context`: the trial's name).
    ///
    /// # Errors
    /// The peer's key is not valid.
    pub fn agree(
        role: Role,
        exchange: KeyExchange,
        offer: Offer,
        context: &[u8],
    ) -> Result<Agreement, OfferError> {
        let peer_key = offer.public_key()?;
        let (sealer, opener) = exchange
            .agree(role, &peer_key, context)
            .map_err(|_| OfferError::Field("public_key"))?;
        Ok(Agreement {
            sealer,
            opener,
            peer: offer,
        })
    }

    /// Installs a pairing's agreement and chooses the sending path; returns it and, when a
    /// better path could not be used, why.
    pub fn install(&mut self, agreement: Agreement) -> (ActivePath, Option<String>) {
        let Agreement {
            sealer,
            opener,
            peer,
        } = agreement;
        self.sealer = Some(sealer);
        self.opener = Some(opener);
        self.peer_ring = None;
        self.destination = None;
        self.active = ActivePath::Zenoh;
        let mut why = None;
        let same_host = unhex::<32>(&peer.host, "host").is_ok_and(|h| h == self.host);
        if same_host
            && self.choice == PathChoice::Auto
            && let Some(r) = &peer.ring
        {
            match unhex::<16>(&r.token, "ring.token")
                .map_err(|e| e.to_string())
                .and_then(|t| RingSender::open(&r.path, &t).map_err(|e| e.to_string()))
            {
                Ok(ring) => {
                    self.peer_ring = Some(ring);
                    self.active = ActivePath::SharedMemory;
                    return (self.active, None);
                }
                Err(e) => why = Some(format!("the peer's ring: {e}")),
            }
        }
        if self.socket.is_some() && peer.datagram.is_some() {
            match self.role {
                Role::Master => {
                    self.destination = self.destination_hint.or_else(|| {
                        peer.datagram
                            .filter(|a| !a.ip().is_unspecified() && a.port() != 0)
                    });
                    if self.destination.is_some() {
                        self.active = ActivePath::Datagram;
                    } else {
                        why = Some("no address to send the peer datagrams to".into());
                    }
                }
                // The slave learns where from the master's first datagram.
                Role::Slave => {}
            }
        }
        (self.active, why)
    }

    /// Whether the peer's ring stopped being read since the last call (its sender went back to
    /// Zenoh).
    pub fn take_lost_reader(&mut self) -> bool {
        std::mem::take(&mut self.lost_reader)
    }

    /// Whether a pairing's agreement is installed.
    #[must_use]
    pub fn agreed(&self) -> bool {
        self.opener.is_some()
    }

    /// The path samples go out on.
    #[must_use]
    pub fn active(&self) -> ActivePath {
        self.active
    }

    /// Datagrams and ring entries refused (not from the peer, replayed, or malformed).
    #[must_use]
    pub fn refused(&self) -> u64 {
        self.refused + self.ring.as_ref().map_or(0, RingReceiver::refused)
    }

    /// Sends `frames` on the active path; `Ok(false)` when that is Zenoh (the caller sends).
    ///
    /// # Errors
    /// A batch that does not encode or seal, or a socket error other than a full buffer.
    pub fn send(&mut self, frames: &[Frame]) -> Result<bool, LinkError> {
        match self.active {
            ActivePath::Zenoh => Ok(false),
            ActivePath::SharedMemory => {
                let Some(r) = &mut self.peer_ring else {
                    return Ok(false);
                };
                r.send(frames);
                if r.reader_gone() {
                    // Killed, or stalled beyond any stall: back to Zenoh, which a restarted
                    // peer hears (and then pairs again, and agrees on a new ring).
                    self.peer_ring = None;
                    self.active = ActivePath::Zenoh;
                    self.lost_reader = true;
                    return Ok(false);
                }
                Ok(true)
            }
            ActivePath::Datagram => {
                let (Some(socket), Some(sealer), Some(to)) =
                    (&self.socket, &mut self.sealer, self.destination)
                else {
                    return Ok(false);
                };
                for chunk in frames.chunks(MAX_BATCH_FRAMES) {
                    encode_batch(chunk, &mut self.batch)?;
                    sealer
                        .seal(&self.batch, &mut self.send_buf)
                        .map_err(|_| LinkError::Transport("sealing a sample batch failed"))?;
                    match socket.send_to(&self.send_buf, to) {
                        Ok(_) => {}
                        // A full socket buffer or an unreachable peer loses this packet, as
                        // the network would.
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock
                                    | std::io::ErrorKind::ConnectionRefused
                            ) => {}
                        Err(_) => return Err(LinkError::Transport("sending a datagram failed")),
                    }
                }
                Ok(true)
            }
        }
    }

    /// Moves what has arrived on the ring and the socket into `deliver`, one frame at a time,
    /// no more than `room` frames (the receiving queue's free space: a datagram is taken only
    /// whole, so nothing is dropped for want of room); returns how many. The slave starts
    /// sending datagrams once the master's first one authenticated (and follows its newest
    /// one's source).
    pub fn receive(&mut self, room: usize, mut deliver: impl FnMut(&[u8])) -> usize {
        let mut n = 0;
        if let Some(ring) = &mut self.ring {
            while n < room
                && let Some(f) = ring.try_recv()
            {
                deliver(f.as_slice());
                n += 1;
            }
        }
        let Some(socket) = &self.socket else {
            return n;
        };
        while n + MAX_BATCH_FRAMES <= room {
            let (len, from) = match socket.recv_from(&mut self.recv_buf) {
                Ok(got) => got,
                Err(_) => return n,
            };
            let Some(opener) = &mut self.opener else {
                self.refused += 1;
                self.unopened += 1;
                continue;
            };
            if len > MAX_DATAGRAM_BYTES {
                self.refused += 1;
                continue;
            }
            match opener.open(&mut self.recv_buf[..len]) {
                Ok(opened) => {
                    let newest = opened.newest;
                    match batch_frames(opened.batch) {
                        Ok(frames) => frames.for_each(|f| {
                            deliver(f);
                            n += 1;
                        }),
                        Err(_) => self.refused += 1,
                    }
                    if newest && self.role == Role::Slave && self.peer_ring.is_none() {
                        self.destination = Some(from);
                        self.active = ActivePath::Datagram;
                    }
                }
                Err(e) => {
                    self.refused += 1;
                    if e == crate::sealed::SealError::Forged {
                        self.unopened += 1;
                    }
                }
            }
        }
        n
    }

    /// Datagrams that could not be opened: no keys agreed yet, or sealed under other keys
    /// (or forged) ([`crate::link::Link::samples_unopened`]).
    #[must_use]
    pub fn unopened(&self) -> u64 {
        self.unopened
    }

    /// Waits up to `timeout` for something on the path the peer sends on (the ring when it
    /// has one of ours, else the socket); the caller then calls [`SampleEndpoint::receive`].
    /// Returns a frame taken from the ring while waiting, if any.
    pub fn wait(&mut self, timeout: std::time::Duration) -> Option<Frame> {
        if self.active == ActivePath::SharedMemory
            && let Some(ring) = &mut self.ring
        {
            return ring.recv_timeout(timeout);
        }
        if let Some(socket) = &self.socket {
            use std::os::fd::AsFd;
            let mut fds = [nix::poll::PollFd::new(
                socket.as_fd(),
                nix::poll::PollFlags::POLLIN,
            )];
            let ms = u16::try_from(timeout.as_millis().max(1)).unwrap_or(u16::MAX);
            let _ = nix::poll::poll(&mut fds, nix::poll::PollTimeout::from(ms));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_offer_round_trips_and_a_hostile_one_is_refused() {
        let (e, _) = SampleEndpoint::open(
            Role::Slave,
            &SamplePathConfig {
                listen: Some("127.0.0.1:0".parse().unwrap()),
                ..SamplePathConfig::default()
            },
            None,
            None,
            "offer-test",
        );
        let offer = e.offer(&KeyExchange::new().unwrap());
        let json = offer.to_json();
        assert_eq!(Offer::from_peer(&json, Role::Slave).unwrap(), offer);
        assert_eq!(
            Offer::from_peer(&json, Role::Master),
            Err(OfferError::WrongRole("slave"))
        );
        assert!(matches!(
            Offer::from_peer(&vec![b' '; MAX_OFFER_BYTES + 1], Role::Slave),
            Err(OfferError::Oversize { .. })
        ));
        let mut bad = offer.clone();
        bad.public_key = "zz".repeat(32);
        assert_eq!(
            Offer::from_peer(&bad.to_json(), Role::Slave),
            Err(OfferError::Field("public_key"))
        );
        let unknown = String::from_utf8(json)
            .unwrap()
            .replace("\"host\"", "\"hots\"");
        assert!(matches!(
            Offer::from_peer(unknown.as_bytes(), Role::Slave),
            Err(OfferError::Malformed(_))
        ));
    }

    proptest::proptest! {
        /// An offer from the network is parsed or refused with a typed error, never a panic.
        #[test]
        fn arbitrary_offers_are_refused_not_panicked_on(
            bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..MAX_OFFER_BYTES + 64),
        ) {
            proptest::prop_assert!(Offer::from_peer(&bytes, Role::Master).is_err());
        }
    }

    fn endpoints(master: PathChoice, slave: PathChoice) -> (SampleEndpoint, SampleEndpoint) {
        let cfg = |path| SamplePathConfig {
            path,
            listen: Some("127.0.0.1:0".parse().unwrap()),
            peer: None,
        };
        let (s, _) = SampleEndpoint::open(Role::Slave, &cfg(slave), None, None, "s");
        let to = s.socket.as_ref().unwrap().local_addr().unwrap();
        let (m, _) = SampleEndpoint::open(Role::Master, &cfg(master), None, Some(to), "m");
        (m, s)
    }

    fn agree(m: &mut SampleEndpoint, s: &mut SampleEndpoint) -> (ActivePath, ActivePath) {
        let (mx, sx) = (KeyExchange::new().unwrap(), KeyExchange::new().unwrap());
        let (mo, so) = (m.offer(&mx), s.offer(&sx));
        let sa = SampleEndpoint::agree(Role::Slave, sx, mo, b"t").unwrap();
        let ma = SampleEndpoint::agree(Role::Master, mx, so, b"t").unwrap();
        (s.install(sa).0, m.install(ma).0)
    }

    fn frames(n: u32) -> Vec<Frame> {
        (0..n)
            .map(|i| Frame::from_slice(&i.to_le_bytes()).unwrap())
            .collect()
    }

    fn receive_all(e: &mut SampleEndpoint) -> Vec<Vec<u8>> {
        let mut got = Vec::new();
        for _ in 0..100 {
            e.receive(64, |f| got.push(f.to_vec()));
            if !got.is_empty() {
                break;
            }
            e.wait(std::time::Duration::from_millis(10));
        }
        got
    }

    #[test]
    fn one_host_agrees_on_shared_memory_and_datagram_when_told() {
        let (mut m, mut s) = endpoints(PathChoice::Auto, PathChoice::Auto);
        assert_eq!(
            agree(&mut m, &mut s),
            (ActivePath::SharedMemory, ActivePath::SharedMemory)
        );
        assert!(m.send(&frames(3)).unwrap());
        assert_eq!(receive_all(&mut s).len(), 3);
        let (mut m, mut s) = endpoints(PathChoice::Datagram, PathChoice::Auto);
        // The master sends datagrams; the slave waits for the first before it answers.
        assert_eq!(
            agree(&mut m, &mut s),
            (ActivePath::Zenoh, ActivePath::Datagram)
        );
        assert!(
            !s.send(&frames(1)).unwrap(),
            "the slave has nowhere to send yet"
        );
        assert!(m.send(&frames(12)).unwrap());
        assert_eq!(receive_all(&mut s).len(), 12);
        assert_eq!(s.active(), ActivePath::Datagram);
        assert!(s.send(&frames(2)).unwrap());
        assert_eq!(receive_all(&mut m).len(), 2);
        assert_eq!(m.refused() + s.refused(), 0);
    }

    #[test]
    fn a_datagram_from_anyone_else_is_refused_and_teaches_the_slave_nothing() {
        let (mut m, mut s) = endpoints(PathChoice::Datagram, PathChoice::Datagram);
        agree(&mut m, &mut s);
        let to = s.socket.as_ref().unwrap().local_addr().unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        m.send(&frames(1)).unwrap();
        // A copy of the master's datagram from another address, and garbage.
        stranger.send_to(&m.send_buf, to).unwrap();
        stranger
            .send_to(b"TD\x01\x00garbage-garbage-garbage", to)
            .unwrap();
        let got = receive_all(&mut s);
        std::thread::sleep(std::time::Duration::from_millis(20));
        s.receive(64, |_| panic!("nothing more is a sample"));
        assert_eq!(got.len(), 1);
        assert_eq!(s.refused(), 2);
        assert_eq!(
            s.destination,
            Some(m.socket.as_ref().unwrap().local_addr().unwrap())
        );
    }
}
