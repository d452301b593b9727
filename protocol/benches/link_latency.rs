//! `link-latency`: round-trip time of a 1-DoF sample between two processes on loopback, for
//! raw UDP (the floor), the stations' own sample paths, Zenoh over TCP and Zenoh over UDP,
//! and QUIC datagrams, at 1 kHz and 10 kHz offered rate, all in one run. Run:
//! `cargo bench -p protocol --bench link_latency [-- --json] [--only udp,quic] [--rates 1000]`.
//!
//! The pinger sends encoded samples at absolute deadlines (sleeping to 60 µs before each, then
//! spinning), waits for the echo for up to half a period after each send, and matches echoes by
//! sequence number, so a slow echo does not slow the offered rate. The echo process (this binary
//! run with `--echo`) returns every frame unchanged. `zenoh-tcp-ll` is Zenoh's low-latency
//! unicast transport (QoS off) on both sides.
//!
//! `default` and `wan` are the stations' own `ZenohLink` with its default sample path
//! (`protocol::sample_path`): `default` as two stations on one host get it (the shared-memory
//! ring), `wan` as two hosts get it (`path = "datagram"`: sealed UDP datagrams), here on
//! loopback. Both agree on their path over Zenoh first, as stations do on pairing. The `zenoh-*`
//! rows keep samples on Zenoh (`path = "zenoh"`).
//!
//! `--wait spin|block` (default `block`) is how both processes wait for a frame: `spin` polls
//! without sleeping (the floor for raw UDP, but on two cores it starves the transports' own
//! runtime threads), `block` sleeps in the kernel (UDP) or on the link's queue (Zenoh, QUIC),
//! as a station's I/O thread does. `--wait both` runs each cell both ways. Zenoh runs with the
//! stations' runtime layout (`protocol::zenoh_link::STATION_RUNTIME`) unless `ZENOH_RUNTIME`
//! is set (`ZENOH_RUNTIME='()'` gives Zenoh's own default).

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use protocol::keyexpr::TrialName;
use protocol::quic_link::{QuicLink, QuicListener, QuicTimeouts, ServerIdentity};
use protocol::sample_path::{PathChoice, SamplePathConfig};
use protocol::zenoh_link::{ZenohConfig, ZenohLink};
use protocol::{Expect, Frame, Link, MAX_FRAME_BYTES, Message, Role, Sample, decode};

const WARMUP: usize = 1_000;

/// How a process waits for the next frame.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Wait {
    Spin,
    Block,
}

impl Wait {
    fn name(self) -> &'static str {
        match self {
            Wait::Spin => "spin",
            Wait::Block => "block",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Wait::Spin, Wait::Block]
            .into_iter()
            .find(|w| w.name() == s)
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Transport {
    Udp,
    Default,
    Wan,
    ZenohTcp,
    ZenohTcpLowLatency,
    ZenohUdp,
    Quic,
}

impl Transport {
    const ALL: [Transport; 7] = [
        Transport::Udp,
        Transport::Default,
        Transport::Wan,
        Transport::ZenohTcp,
        Transport::ZenohTcpLowLatency,
        Transport::ZenohUdp,
        Transport::Quic,
    ];

    fn name(self) -> &'static str {
        match self {
            Transport::Udp => "udp",
            Transport::Default => "default",
            Transport::Wan => "wan",
            Transport::ZenohTcp => "zenoh-tcp",
            Transport::ZenohTcpLowLatency => "zenoh-tcp-ll",
            Transport::ZenohUdp => "zenoh-udp",
            Transport::Quic => "quic",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Transport::ALL.into_iter().find(|t| t.name() == s)
    }
}

/// Either end of a link under test.
enum End {
    Udp(UdpSocket),
    Zenoh(Box<ZenohLink>),
    Quic(Box<QuicLink>),
}

impl End {
    fn send(&mut self, frame: &Frame) {
        match self {
            End::Udp(s) => {
                let _ = s.send(frame.as_slice());
            }
            End::Zenoh(z) => {
                let _ = z.send_sample(frame);
            }
            End::Quic(q) => {
                let _ = q.send_sample(frame);
            }
        }
    }

    fn try_recv(&mut self) -> Option<Frame> {
        match self {
            End::Udp(s) => {
                let mut buf = [0u8; MAX_FRAME_BYTES];
                s.recv(&mut buf)
                    .ok()
                    .and_then(|n| Frame::from_slice(&buf[..n]).ok())
            }
            End::Zenoh(z) => z.try_recv_sample().ok().flatten(),
            End::Quic(q) => q.try_recv_sample().ok().flatten(),
        }
    }

    /// Waits up to `timeout` for a frame: polling (`Spin`) or asleep (`Block`).
    fn recv_within(&mut self, wait: Wait, timeout: Duration) -> Option<Frame> {
        if wait == Wait::Spin {
            let until = Instant::now() + timeout;
            loop {
                if let Some(f) = self.try_recv() {
                    return Some(f);
                }
                if Instant::now() >= until {
                    return None;
                }
                std::hint::spin_loop();
            }
        }
        let timeout = timeout.max(Duration::from_micros(1));
        match self {
            End::Udp(s) => {
                let mut buf = [0u8; MAX_FRAME_BYTES];
                s.set_nonblocking(false).expect("blocking");
                s.set_read_timeout(Some(timeout)).expect("timeout");
                let got = s.recv(&mut buf);
                s.set_nonblocking(true).expect("nonblocking");
                got.ok().and_then(|n| Frame::from_slice(&buf[..n]).ok())
            }
            End::Zenoh(z) => z.recv_sample_timeout(timeout).ok().flatten(),
            End::Quic(q) => q.recv_sample_timeout(timeout).ok().flatten(),
        }
    }
}

fn zenoh_end(transport: Transport, port: u16, role: Role, listen: bool) -> End {
    let proto = if transport == Transport::ZenohUdp {
        "udp"
    } else {
        "tcp"
    };
    let endpoint = format!("{proto}/127.0.0.1:{port}");
    let path = match transport {
        Transport::Default => PathChoice::Auto,
        Transport::Wan => PathChoice::Datagram,
        _ => PathChoice::Zenoh,
    };
    let mut config = ZenohConfig {
        low_latency: transport == Transport::ZenohTcpLowLatency,
        samples: SamplePathConfig {
            path,
            ..SamplePathConfig::default()
        },
        ..ZenohConfig::default()
    };
    if listen {
        config.listen = vec![endpoint];
    } else {
        config.connect = vec![endpoint];
    }
    let trial = TrialName::new("link-latency").expect("valid trial name");
    End::Zenoh(Box::new(
        ZenohLink::open(&config, &trial, role).expect("zenoh session"),
    ))
}

/// QUIC on loopback: the slave (echo) listens on `port` with a self-signed certificate in a
/// directory named after the port; the master waits for that certificate and pins it.
fn quic_end(port: u16, role: Role) -> End {
    let dir = std::env::temp_dir().join(format!("telehaptic-link-latency-{port}"));
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    if role == Role::Slave {
        let _ = std::fs::remove_dir_all(&dir);
        let identity = ServerIdentity::SelfSigned { cert_dir: dir };
        let listener = QuicListener::bind(addr, &identity, "localhost", QuicTimeouts::default())
            .expect("quic listener");
        return End::Quic(Box::new(listener.accept().expect("quic peer")));
    }
    let cert = dir.join("cert.pem");
    let start = Instant::now();
    loop {
        if cert.exists()
            && let Ok(link) = QuicLink::connect(addr, "localhost", &cert, QuicTimeouts::default())
        {
            let _ = std::fs::remove_dir_all(&dir);
            return End::Quic(Box::new(link));
        }
        assert!(start.elapsed() < Duration::from_secs(20), "no QUIC echo");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// One end of `transport` on loopback: UDP bound to `port` and talking to `peer_port`, a QUIC
/// endpoint, or a Zenoh station (the slave listens on `zenoh_port`, the master connects to it).
fn open_end(transport: Transport, port: u16, peer_port: u16, zenoh_port: u16, role: Role) -> End {
    match transport {
        Transport::Quic => quic_end(zenoh_port, role),
        Transport::Udp => {
            let s = UdpSocket::bind(("127.0.0.1", port)).expect("bind");
            s.connect(("127.0.0.1", peer_port)).expect("connect");
            s.set_nonblocking(true).expect("nonblocking");
            End::Udp(s)
        }
        _ => zenoh_end(transport, zenoh_port, role, role == Role::Slave),
    }
}

/// The echo side: returns every frame as it comes.
fn echo(transport: Transport, wait: Wait, port: u16, peer_port: u16) {
    let mut end = open_end(transport, port, peer_port, port, Role::Slave);
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut idle_since = Instant::now();
    while Instant::now() < deadline {
        match end.recv_within(wait, Duration::from_millis(5)) {
            Some(f) if f.len() == 1 => return, // stop marker
            Some(f) => {
                end.send(&f);
                idle_since = Instant::now();
            }
            None => {}
        }
        if idle_since.elapsed() > Duration::from_secs(30) {
            return;
        }
    }
}

fn spawn_echo(transport: Transport, wait: Wait, port: u16, peer_port: u16) -> Child {
    Command::new(std::env::current_exe().expect("own path"))
        .args([
            "--echo",
            transport.name(),
            wait.name(),
            &port.to_string(),
            &peer_port.to_string(),
        ])
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn the echo process")
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("port")
}

struct Result_ {
    transport: Transport,
    wait: Wait,
    rate_hz: u32,
    rtts_ns: Vec<u64>,
    lost: usize,
}

fn frame(seq: u32) -> Frame {
    Frame::encode(
        1,
        &Message::Sample(Sample {
            seq,
            ..Sample::zeros(1)
        }),
    )
    .expect("encodes")
}

fn run(transport: Transport, wait: Wait, rate_hz: u32, samples: usize) -> Result_ {
    let (port, my_port) = (free_udp_port(), free_udp_port());
    let mut child = spawn_echo(transport, wait, port, my_port);
    let mut end = open_end(transport, my_port, port, port, Role::Master);
    // Wait until echoes come back.
    let start = Instant::now();
    loop {
        end.send(&frame(u32::MAX));
        std::thread::sleep(Duration::from_millis(2));
        if end.try_recv().is_some() || start.elapsed() > Duration::from_secs(20) {
            break;
        }
    }
    while end.try_recv().is_some() {}
    // The stations' own paths: agree on one, as a pairing does, and wait until it is up.
    if matches!(transport, Transport::Default | Transport::Wan) {
        if let End::Zenoh(z) = &mut end {
            z.establish_samples();
        }
        let path = |end: &End| match end {
            End::Zenoh(z) => z.sample_path(),
            _ => "",
        };
        let start = Instant::now();
        while path(&end) == "zenoh" {
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "{}: no sample path agreed",
                transport.name()
            );
            end.send(&frame(u32::MAX));
            std::thread::sleep(Duration::from_millis(2));
            while end.try_recv().is_some() {}
        }
        // More round trips, so that the echo has learned where to answer.
        for _ in 0..50 {
            end.send(&frame(u32::MAX));
            std::thread::sleep(Duration::from_millis(1));
            while end.try_recv().is_some() {}
        }
        eprintln!("  {}: samples on {}", transport.name(), path(&end));
    }
    let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
    let total = WARMUP + samples;
    let mut sent_at = vec![None; total];
    let mut rtts = Vec::with_capacity(samples);
    let t0 = Instant::now();
    let handle = |f: Frame, rtts: &mut Vec<u64>, sent_at: &mut Vec<Option<Instant>>| {
        if let Ok((_, Message::Sample(s))) = decode(f.as_slice(), &Expect::ANY)
            && let Some(Some(at)) = sent_at.get(s.seq as usize).copied()
        {
            sent_at[s.seq as usize] = None;
            if s.seq as usize >= WARMUP {
                rtts.push(at.elapsed().as_nanos() as u64);
            }
        }
    };
    for seq in 0..total {
        let deadline = t0 + period * seq as u32;
        // Sleep to 50 µs before the deadline, then spin, draining echoes all along.
        loop {
            while let Some(f) = end.try_recv() {
                handle(f, &mut rtts, &mut sent_at);
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            if deadline - now > Duration::from_micros(60) {
                std::thread::sleep(Duration::from_micros(20));
            } else {
                std::hint::spin_loop();
            }
        }
        sent_at[seq] = Some(Instant::now());
        end.send(&frame(seq as u32));
        // Wait for the echo for up to half a period (at most 500 µs).
        let wait_until = Instant::now() + (period / 2).min(Duration::from_micros(500));
        while sent_at[seq].is_some() {
            let now = Instant::now();
            if now >= wait_until {
                break;
            }
            if let Some(f) = end.recv_within(wait, wait_until - now) {
                handle(f, &mut rtts, &mut sent_at);
            }
        }
    }
    let drain_until = Instant::now() + Duration::from_millis(200);
    while Instant::now() < drain_until {
        if let Some(f) = end.try_recv() {
            handle(f, &mut rtts, &mut sent_at);
        }
    }
    for _ in 0..5 {
        end.send(&Frame::from_slice(&[0]).expect("marker"));
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
    let lost = samples - rtts.len();
    Result_ {
        transport,
        wait,
        rate_hz,
        rtts_ns: rtts,
        lost,
    }
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i] as f64 / 1e3
}

#[allow(unsafe_code)]
fn main() {
    // SAFETY: first statement of `main`, before any thread exists. The echo processes inherit
    // the variable. Set `ZENOH_RUNTIME` yourself to measure another layout.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--echo") {
        let transport = Transport::parse(&args[i + 1]).expect("transport");
        echo(
            transport,
            Wait::parse(&args[i + 2]).expect("wait"),
            args[i + 3].parse().expect("port"),
            args[i + 4].parse().expect("peer port"),
        );
        return;
    }
    let json = args.iter().any(|a| a == "--json");
    let value_of = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
    };
    let transports: Vec<Transport> = match value_of("--only") {
        Some(list) => list
            .split(',')
            .map(|t| Transport::parse(t).unwrap_or_else(|| panic!("unknown transport {t:?}")))
            .collect(),
        None => Transport::ALL.to_vec(),
    };
    let rates: Vec<u32> = match value_of("--rates") {
        Some(list) => list
            .split(',')
            .map(|r| r.parse().expect("rate in Hz"))
            .collect(),
        None => vec![1_000, 10_000],
    };
    let waits: Vec<Wait> = match value_of("--wait").map(String::as_str) {
        Some("both") => vec![Wait::Block, Wait::Spin],
        Some(w) => {
            vec![Wait::parse(w).unwrap_or_else(|| panic!("--wait spin|block|both, not {w:?}"))]
        }
        None => vec![Wait::Block],
    };
    let mut results = Vec::new();
    for &wait in &waits {
        for &rate in &rates {
            let samples = if rate <= 1_000 { 5_000 } else { 20_000 };
            for &transport in &transports {
                eprintln!("{} ({}) at {rate} Hz ...", transport.name(), wait.name());
                let mut r = run(transport, wait, rate, samples);
                r.rtts_ns.sort_unstable();
                results.push(r);
            }
        }
    }
    // The floor is raw UDP at the same rate, spinning when that was measured.
    let floor = |rate| {
        let udp = |w| {
            results.iter().find(|r: &&Result_| {
                r.transport == Transport::Udp && r.rate_hz == rate && r.wait == w
            })
        };
        udp(Wait::Spin)
            .or_else(|| udp(Wait::Block))
            .map(|r| percentile(&r.rtts_ns, 0.5))
            .unwrap_or(f64::NAN)
    };
    if json {
        let rows: Vec<String> = results
            .iter()
            .map(|r| {
                format!(
                    "{{\"transport\": \"{}\", \"wait\": \"{}\", \"rate_hz\": {}, \"samples\": {}, \"lost\": {}, \"p50_us\": {:.1}, \"p99_us\": {:.1}, \"p999_us\": {:.1}, \"max_us\": {:.1}}}",
                    r.transport.name(),
                    r.wait.name(),
                    r.rate_hz,
                    r.rtts_ns.len(),
                    r.lost,
                    percentile(&r.rtts_ns, 0.5),
                    percentile(&r.rtts_ns, 0.99),
                    percentile(&r.rtts_ns, 0.999),
                    percentile(&r.rtts_ns, 1.0)
                )
            })
            .collect();
        println!("{{\"results\": [{}]}}", rows.join(", "));
    } else {
        println!(
            "{:<13} {:<5} {:>7} {:>8} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
            "transport",
            "wait",
            "rate_hz",
            "samples",
            "lost",
            "min_us",
            "p50_us",
            "p99_us",
            "p999_us",
            "max_us",
            "p50/udp"
        );
        for r in &results {
            let p50 = percentile(&r.rtts_ns, 0.5);
            println!(
                "{:<13} {:<5} {:>7} {:>8} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10.2}",
                r.transport.name(),
                r.wait.name(),
                r.rate_hz,
                r.rtts_ns.len(),
                r.lost,
                percentile(&r.rtts_ns, 0.0),
                p50,
                percentile(&r.rtts_ns, 0.99),
                percentile(&r.rtts_ns, 0.999),
                percentile(&r.rtts_ns, 1.0),
                p50 / floor(r.rate_hz)
            );
        }
    }
}
