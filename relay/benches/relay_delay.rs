//! How exactly the relay holds its delay: 48-byte messages at 10 kHz for 3 s, one way over
//! loopback, stamped by the sender and read by a receiver in the same process (one clock), for
//! UDP and TCP, with a constant `delay=10ms` through the relay and — the baseline, in the same
//! run — straight to the receiver. Prints the one-way delay minus the configured 10 ms, and the
//! relay's own release error (how late its timer sent each frame).
//!
//! `cargo bench -p relay --bench relay_delay` (add `-- --spin-us 0` to see the
//! timer without spinning).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

use relay::{Relay, SharedProfile, release, tcp, udp};

const MESSAGE: usize = 48;
const RATE_HZ: u64 = 10_000;
const SECONDS: u64 = 3;
const DELAY_MS: f64 = 10.0;

fn quantiles(mut v: Vec<f64>) -> (f64, f64, f64, usize) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (q(0.5), q(0.99), v[v.len() - 1], v.len())
}

fn stamp(buf: &mut [u8; MESSAGE], origin: Instant) {
    buf[..8].copy_from_slice(&(origin.elapsed().as_nanos() as u64).to_le_bytes());
}

fn age_us(msg: &[u8], origin: Instant) -> f64 {
    let sent = u64::from_le_bytes(msg[..8].try_into().expect("8 bytes"));
    (origin.elapsed().as_nanos() as u64).saturating_sub(sent) as f64 / 1e3
}

/// Paces `send` at RATE_HZ on absolute deadlines for SECONDS.
fn paced(mut send: impl FnMut()) {
    let start = Instant::now();
    let period = Duration::from_nanos(1_000_000_000 / RATE_HZ);
    for k in 0..RATE_HZ * SECONDS {
        let due = start + period * u32::try_from(k).expect("small");
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        send();
    }
}

fn udp_one_way(to_relay: Option<&Arc<Relay>>, origin: Instant) -> Vec<f64> {
    let rx = UdpSocket::bind("127.0.0.1:0").expect("bind");
    rx.set_read_timeout(Some(Duration::from_millis(500)))
        .expect("timeout");
    let target = match to_relay {
        Some(relay) => udp::start(
            relay,
            "127.0.0.1:0".parse().expect("addr"),
            rx.local_addr().expect("addr"),
            udp::DEFAULT_IDLE_EXPIRY,
        )
        .expect("relay"),
        None => rx.local_addr().expect("addr"),
    };
    let reader = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 2048];
        while let Ok(n) = rx.recv(&mut buf) {
            if n == MESSAGE {
                got.push(age_us(&buf, origin));
            }
        }
        got
    });
    let tx = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let mut msg = [0u8; MESSAGE];
    paced(|| {
        stamp(&mut msg, origin);
        let _ = tx.send_to(&msg, target);
    });
    reader.join().expect("reader")
}

fn tcp_one_way(to_relay: Option<&Arc<Relay>>, origin: Instant) -> Vec<f64> {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let server: SocketAddr = listener.local_addr().expect("addr");
    let target = match to_relay {
        Some(relay) => {
            tcp::start(relay, "127.0.0.1:0".parse().expect("addr"), server).expect("relay")
        }
        None => server,
    };
    let reader = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().expect("accept");
        let mut got = Vec::new();
        let mut buf = vec![0u8; 64 * 1024];
        let mut pending = Vec::new();
        loop {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => return got,
                Ok(n) => {
                    pending.extend_from_slice(&buf[..n]);
                    let whole = pending.len() / MESSAGE * MESSAGE;
                    for msg in pending[..whole].chunks(MESSAGE) {
                        got.push(age_us(msg, origin));
                    }
                    pending.drain(..whole);
                }
            }
        }
    });
    let mut tx = TcpStream::connect(target).expect("connect");
    tx.set_nodelay(true).expect("nodelay");
    let mut msg = [0u8; MESSAGE];
    paced(|| {
        stamp(&mut msg, origin);
        tx.write_all(&msg).expect("send");
    });
    drop(tx);
    reader.join().expect("reader")
}

fn main() {
    let mut spin_us = 50;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--spin-us" {
            spin_us = args
                .next()
                .and_then(|v| v.parse().ok())
                .expect("--spin-us N");
        }
    }
    let origin = Instant::now();
    println!(
        "relay delay error: 48-byte messages at {RATE_HZ} Hz for {SECONDS} s, one way on loopback, \
         relay profile delay={DELAY_MS}ms, timer spin {spin_us} µs"
    );
    println!(
        "| path | messages | one-way p50 (µs) | p99 | max | relay release error p50 / p99 / max (µs) |"
    );
    println!("|---|---|---|---|---|---|");
    for transport in ["udp", "tcp"] {
        let one_way = |relay: Option<&Arc<Relay>>| match transport {
            "udp" => udp_one_way(relay, origin),
            _ => tcp_one_way(relay, origin),
        };
        let (p50, p99, max, n) = quantiles(one_way(None));
        println!("| {transport} direct (baseline) | {n} | {p50:.1} | {p99:.1} | {max:.1} | – |");
        let profile = SharedProfile::new(format!("delay={DELAY_MS}ms").parse().expect("profile"))
            .expect("valid");
        let relay = Relay::new(
            profile,
            release::PreciseTimer {
                spin_ns: spin_us * 1_000,
            },
            60,
        );
        let extra: Vec<f64> = one_way(Some(&relay))
            .into_iter()
            .map(|us| us - DELAY_MS * 1e3)
            .collect();
        let (p50, p99, max, n) = quantiles(extra);
        let r = relay.registry.reports();
        let forward = r.first().expect("a direction");
        println!(
            "| {transport} through the relay, minus {DELAY_MS} ms | {n} | {p50:.1} | {p99:.1} | {max:.1} | {:.1} / {:.1} / {:.1} |",
            forward.release_error_p50_us,
            forward.release_error_p99_us,
            forward.release_error_max_us
        );
    }
}
