//! The TCP relay: each connection accepted on `listen` gets its own connection to `upstream`,
//! and the bytes of each direction are delayed as a reliable stream (order kept, losses cost
//! a retransmission, outages hold the stream). A side that closes half-closes the other; a
//! side that fails closes both.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use crate::Relay;
use crate::release::Sink;

/// How much one read takes at most (one stream piece, released as a whole).
const READ_BYTES: usize = 64 * 1024;
/// How long connecting upstream may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections relayed at once (four threads each); further ones are closed at once.
pub const MAX_CONNECTIONS: usize = 64;
/// How long a write to a side that does not read may block before the connection is closed:
/// a stalled consumer holds its direction's bytes ([`crate::budget::MAX_HELD_BYTES_PER_DIRECTION`])
/// and two threads for this long, not for ever.
pub const STALLED_WRITE_TIMEOUT: Duration = Duration::from_secs(30);

/// One of [`MAX_CONNECTIONS`], given back when both directions' readers have ended.
struct Slot(Arc<AtomicUsize>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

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
    let active = Arc::new(AtomicUsize::new(0));
    std::thread::Builder::new()
        .name("relay-tcp".into())
        .spawn(move || {
            let mut last_refusal_said: Option<Instant> = None;
            for client in listener.incoming() {
                let client = match client {
                    Ok(c) => c,
                    Err(e) => {
                        eprintln!("telehaptic-relay: tcp {bound}: accept failed: {e}");
                        // EMFILE and friends: do not spin on them.
                        std::thread::sleep(Duration::from_millis(10));
                        continue;
                    }
                };
                if active.fetch_add(1, Ordering::AcqRel) >= MAX_CONNECTIONS {
                    active.fetch_sub(1, Ordering::AcqRel);
                    if last_refusal_said.is_none_or(|t| t.elapsed() > Duration::from_secs(10)) {
                        eprintln!(
                            "telehaptic-relay: tcp {bound}: {MAX_CONNECTIONS} connections relayed already; closing new ones"
                        );
                        last_refusal_said = Some(Instant::now());
                    }
                    drop(client);
                    continue;
                }
                let slot = Arc::new(Slot(active.clone()));
                if let Err(e) = relay_connection(&relay, client, upstream, &slot) {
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
    slot: &Arc<Slot>,
) -> std::io::Result<()> {
    let peer = client.peer_addr()?;
    let server = TcpStream::connect_timeout(&upstream, CONNECT_TIMEOUT)?;
    for s in [&client, &server] {
        s.set_nodelay(true)?;
        s.set_write_timeout(Some(STALLED_WRITE_TIMEOUT))?;
    }
    pump(
        relay,
        format!("tcp {peer} -> {upstream}"),
        client.try_clone()?,
        server.try_clone()?,
        slot.clone(),
    )?;
    pump(
        relay,
        format!("tcp {upstream} -> {peer}"),
        server,
        client,
        slot.clone(),
    )
}

/// One direction: a thread reading `from`, the release thread writing `to`.
fn pump(
    relay: &Arc<Relay>,
    name: String,
    mut from: TcpStream,
    to: TcpStream,
    slot: Arc<Slot>,
) -> std::io::Result<()> {
    let closer = to.try_clone()?;
    let mut direction = relay.start_direction(name.clone(), Box::new(StreamSink(to)))?;
    let reader = relay.clone();
    std::thread::Builder::new()
        .name("relay-tcp-read".into())
        .spawn(move || {
            let _slot = slot;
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
