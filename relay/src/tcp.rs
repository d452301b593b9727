//! The TCP relay: each connection accepted on `listen` gets its own connection to `upstream`,
//! and the bytes of each direction are delayed as a reliable stream (order kept, losses cost
//! a retransmission, outages hold the stream). A side that closes half-closes the other; a
//! side that fails closes both.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::time::Duration;

use crate::Relay;
use crate::release::Sink;

/// How much one read takes at most (one stream piece, released as a whole).
const READ_BYTES: usize = 64 * 1024;
/// How long connecting upstream may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

struct StreamSink(TcpStream);

impl Sink for StreamSink {
    fn deliver(&mut self, data: &[u8]) -> std::io::Result<()> {
        self.0.write_all(data)
    }

    fn finish(&mut self) {
        let _ = self.0.shutdown(Shutdown::Write);
    }

    fn coalesces(&self) -> bool {
        true
    }
}

/// Listens on `listen` and relays every connection to `upstream` on threads of their own;
/// returns the bound address (port 0 picks one).
///
/// # Errors
/// The listener could not be bound or the thread started.
pub fn start(
    relay: &Arc<Relay>,
    listen: SocketAddr,
    upstream: SocketAddr,
) -> std::io::Result<SocketAddr> {
    let listener = TcpListener::bind(listen)?;
    let bound = listener.local_addr()?;
    let relay = relay.clone();
    std::thread::Builder::new()
        .name("relay-tcp".into())
        .spawn(move || {
            for client in listener.incoming() {
                let client = match client {
                    Ok(c) => c,
                    Err(e) => {
                        eprintln!("telehaptic-relay: tcp {bound}: accept failed: {e}");
                        continue;
                    }
                };
                if let Err(e) = relay_connection(&relay, client, upstream) {
                    eprintln!("telehaptic-relay: tcp {bound} -> {upstream}: {e}");
                }
            }
        })?;
    Ok(bound)
}

fn relay_connection(
    relay: &Arc<Relay>,
    client: TcpStream,
    upstream: SocketAddr,
) -> std::io::Result<()> {
    let peer = client.peer_addr()?;
    let server = TcpStream::connect_timeout(&upstream, CONNECT_TIMEOUT)?;
    for s in [&client, &server] {
        s.set_nodelay(true)?;
    }
    pump(
        relay,
        format!("tcp {peer} -> {upstream}"),
        client.try_clone()?,
        server.try_clone()?,
    )?;
    pump(relay, format!("tcp {upstream} -> {peer}"), server, client)
}

/// One direction: a thread reading `from`, the release thread writing `to`.
fn pump(
    relay: &Arc<Relay>,
    name: String,
    mut from: TcpStream,
    to: TcpStream,
) -> std::io::Result<()> {
    let closer = to.try_clone()?;
    let mut direction = relay.start_direction(name.clone(), Box::new(StreamSink(to)))?;
    let reader = relay.clone();
    std::thread::Builder::new()
        .name("relay-tcp-read".into())
        .spawn(move || {
            reader.prepare_reader();
            let mut buf = vec![0u8; READ_BYTES];
            loop {
                match from.read(&mut buf) {
                    // Closed: dropping the direction lets the release thread drain and
                    // half-close the other side.
                    Ok(0) => return,
                    Ok(n) => {
                        if !direction.stream(&buf[..n]) {
                            let _ = from.shutdown(Shutdown::Both);
                            return;
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => {
                        eprintln!("telehaptic-relay: {name}: {e}");
                        let _ = closer.shutdown(Shutdown::Both);
                        return;
                    }
                }
            }
        })?;
    Ok(())
}
