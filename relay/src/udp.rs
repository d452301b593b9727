//! The UDP relay: datagrams from any client to `listen` go to `upstream` from a socket of
//! their own (one per client, so replies find their way back), and replies return to that
//! client; each direction of each client is impaired on its own.

use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use protocol::clock::Clock;

use crate::Relay;
use crate::release::Sink;

/// The largest datagram relayed (the UDP maximum).
const MAX_DATAGRAM: usize = 65_535;
/// Clients relayed at once (three threads each); datagrams from further ones are dropped
/// until an idle client expires.
pub const MAX_CLIENTS: usize = 64;
/// A client heard from in neither direction for this long is forgotten, its socket and
/// threads with it (Zenoh's UDP links send a keep-alive every 2.5 s by default).
pub const DEFAULT_IDLE_EXPIRY: Duration = Duration::from_secs(30);
/// How often the relay looks for idle clients, and how long a reply reader waits before
/// checking whether its client was forgotten.
const SWEEP: Duration = Duration::from_millis(250);

/// A receive that found nothing to relay: the read timeout (time to sweep or to check
/// whether the client was forgotten), a signal, or an ICMP refusal of an earlier send (what
/// the network would do too). Anything else ends the socket's reader.
fn is_quiet(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
            | std::io::ErrorKind::ConnectionRefused
    )
}

/// A client being relayed: where it goes, and when it was last heard of.
struct Client {
    forward: crate::Direction,
    last_ns: Arc<AtomicU64>,
    forgotten: Arc<AtomicBool>,
}

impl Drop for Client {
    fn drop(&mut self) {
        self.forgotten.store(true, Ordering::Release);
    }
}

struct SendTo {
    socket: Arc<UdpSocket>,
    to: SocketAddr,
}

impl Sink for SendTo {
    fn deliver(&mut self, data: &[u8]) -> std::io::Result<()> {
        // A refused datagram (nobody listening yet) is what the network would do too.
        match self.socket.send_to(data, self.to) {
            Err(e) if e.kind() != std::io::ErrorKind::ConnectionRefused => Err(e),
            _ => Ok(()),
        }
    }
}

/// Binds `listen` and relays to `upstream` on a thread of its own; returns the bound address
/// (port 0 picks one).
///
/// # Errors
/// The socket could not be bound or the thread started.
pub fn start(
    relay: &Arc<Relay>,
    listen: SocketAddr,
    upstream: SocketAddr,
    idle_expiry: Duration,
) -> std::io::Result<SocketAddr> {
    let socket = Arc::new(UdpSocket::bind(listen)?);
    socket.set_read_timeout(Some(SWEEP))?;
    let bound = socket.local_addr()?;
    let relay = relay.clone();
    std::thread::Builder::new()
        .name("relay-udp".into())
        .spawn(move || {
            relay.prepare_reader();
            if let Err(e) = serve(&relay, &socket, upstream, idle_expiry) {
                eprintln!("telehaptic-relay: udp {bound} -> {upstream} stopped: {e}");
            }
        })?;
    Ok(bound)
}

fn serve(
    relay: &Arc<Relay>,
    listen: &Arc<UdpSocket>,
    upstream: SocketAddr,
    idle_expiry: Duration,
) -> std::io::Result<()> {
    let mut clients: HashMap<SocketAddr, Client> = HashMap::new();
    let mut buf = vec![0u8; MAX_DATAGRAM];
    let (mut refused, mut last_sweep_ns) = (0_u64, relay.clock.now_ns());
    let idle_ns = idle_expiry.as_nanos() as u64;
    loop {
        let received = match listen.recv_from(&mut buf) {
            Ok(r) => Some(r),
            Err(e) if is_quiet(&e) => None,
            Err(e) => return Err(e),
        };
        let now = relay.clock.now_ns();
        if now.saturating_sub(last_sweep_ns) >= SWEEP.as_nanos() as u64 {
            last_sweep_ns = now;
            let before = clients.len();
            clients.retain(|_, c| now.saturating_sub(c.last_ns.load(Ordering::Acquire)) < idle_ns);
            if clients.len() < before {
                eprintln!(
                    "telehaptic-relay: udp: {} idle clients forgotten, {} relayed",
                    before - clients.len(),
                    clients.len()
                );
            }
        }
        let Some((n, from)) = received else { continue };
        if !clients.contains_key(&from) {
            if clients.len() >= MAX_CLIENTS {
                if refused.is_power_of_two() || refused == 0 {
                    eprintln!(
                        "telehaptic-relay: {MAX_CLIENTS} UDP clients relayed already; dropping datagrams from new ones until one is idle for {idle_expiry:?} ({} so far)",
                        refused + 1
                    );
                }
                refused += 1;
                continue;
            }
            clients.insert(from, open_client(relay, listen, from, upstream)?);
        }
        let client = clients.get_mut(&from).expect("inserted");
        client.last_ns.store(now, Ordering::Release);
        if !client.forward.datagram(&buf[..n]) {
            clients.remove(&from);
        }
    }
}

/// A client's two directions: its own upstream socket, and a thread reading the replies.
fn open_client(
    relay: &Arc<Relay>,
    listen: &Arc<UdpSocket>,
    client: SocketAddr,
    upstream: SocketAddr,
) -> std::io::Result<Client> {
    let any: SocketAddr = if upstream.is_ipv4() {
        "0.0.0.0:0".parse().expect("an address")
    } else {
        "[::]:0".parse().expect("an address")
    };
    let out = Arc::new(UdpSocket::bind(any)?);
    out.set_read_timeout(Some(SWEEP))?;
    let last_ns = Arc::new(AtomicU64::new(relay.clock.now_ns()));
    let forgotten = Arc::new(AtomicBool::new(false));
    let (heard, gone) = (last_ns.clone(), forgotten.clone());
    let forward = relay.start_direction(
        format!("udp {client} -> {upstream}"),
        Box::new(SendTo {
            socket: out.clone(),
            to: upstream,
        }),
    )?;
    let mut back = relay.start_direction(
        format!("udp {upstream} -> {client}"),
        Box::new(SendTo {
            socket: listen.clone(),
            to: client,
        }),
    )?;
    let reader = relay.clone();
    std::thread::Builder::new()
        .name("relay-udp-back".into())
        .spawn(move || {
            reader.prepare_reader();
            let mut buf = vec![0u8; MAX_DATAGRAM];
            while !gone.load(Ordering::Acquire) {
                match out.recv_from(&mut buf) {
                    Ok((n, from)) if from == upstream => {
                        heard.store(reader.clock.now_ns(), Ordering::Release);
                        if !back.datagram(&buf[..n]) {
                            return;
                        }
                    }
                    // Anyone else writing to this socket is not the peer.
                    Ok(_) => {}
                    Err(e) if is_quiet(&e) => {}
                    Err(e) => {
                        eprintln!("telehaptic-relay: udp {upstream} -> {client} stopped: {e}");
                        return;
                    }
                }
            }
        })?;
    Ok(Client {
        forward,
        last_ns,
        forgotten,
    })
}
