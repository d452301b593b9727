//! The UDP relay: datagrams from any client to `listen` go to `upstream` from a socket of
//! their own (one per client, so replies find their way back), and replies return to that
//! client; each direction of each client is impaired on its own.

use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;

use crate::Relay;
use crate::release::Sink;

/// The largest datagram relayed (the UDP maximum).
const MAX_DATAGRAM: usize = 65_535;
/// Clients relayed at once; datagrams from further ones are dropped (and said so once).
pub const MAX_CLIENTS: usize = 64;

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
) -> std::io::Result<SocketAddr> {
    let socket = Arc::new(UdpSocket::bind(listen)?);
    let bound = socket.local_addr()?;
    let relay = relay.clone();
    std::thread::Builder::new()
        .name("relay-udp".into())
        .spawn(move || {
            relay.prepare_reader();
            if let Err(e) = serve(&relay, &socket, upstream) {
                eprintln!("telehaptic-relay: udp {bound} -> {upstream} stopped: {e}");
            }
        })?;
    Ok(bound)
}

fn serve(relay: &Arc<Relay>, listen: &Arc<UdpSocket>, upstream: SocketAddr) -> std::io::Result<()> {
    let mut clients: HashMap<SocketAddr, crate::Direction> = HashMap::new();
    let mut buf = vec![0u8; MAX_DATAGRAM];
    let mut warned = false;
    loop {
        let (n, from) = listen.recv_from(&mut buf)?;
        if !clients.contains_key(&from) {
            if clients.len() >= MAX_CLIENTS {
                if !warned {
                    eprintln!(
                        "telehaptic-relay: more than {MAX_CLIENTS} UDP clients; dropping {from}"
                    );
                    warned = true;
                }
                continue;
            }
            clients.insert(from, open_client(relay, listen, from, upstream)?);
        }
        let forward = clients.get_mut(&from).expect("inserted");
        if !forward.datagram(&buf[..n]) {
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
) -> std::io::Result<crate::Direction> {
    let any: SocketAddr = if upstream.is_ipv4() {
        "0.0.0.0:0".parse().expect("an address")
    } else {
        "[::]:0".parse().expect("an address")
    };
    let out = Arc::new(UdpSocket::bind(any)?);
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
            loop {
                match out.recv_from(&mut buf) {
                    Ok((n, from)) if from == upstream => {
                        if !back.datagram(&buf[..n]) {
                            return;
                        }
                    }
                    // Anyone else writing to this socket is not the peer.
                    Ok(_) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                    Err(e) => {
                        eprintln!("telehaptic-relay: udp {upstream} -> {client} stopped: {e}");
                        return;
                    }
                }
            }
        })?;
    Ok(forward)
}
