//! `impair-hold`: does `Impaired` hold a configured delay in live use, with real threads and
//! real clocks? Run: `cargo bench -p protocol --bench impair_hold`.
//!
//! A sender thread sends a 1-DoF sample every millisecond, stamped with a monotonic clock both
//! threads share; the receiving link thread waits the way a station's link thread does: asleep
//! on the inner link's queue until shortly before the next held sample is due
//! ([`Impaired::accept_sample`] stamps each arrival the moment the thread wakes), then spinning
//! to the release time. For each delivered sample it records
//! `delivered − sent − configured delay`, i.e. the transport's one-way latency plus the
//! injection's hold error. Each link is measured with `delay=0` (the transport alone) and with
//! the configured delays, in the same run; on the in-memory link the transport is a queue
//! hand-off, so its rows are the hold error itself.

use std::time::{Duration, Instant};

use protocol::clock::{Clock, MonotonicClock};
use protocol::impair::ImpairmentProfile;
use protocol::impaired::Impaired;
use protocol::keyexpr::TrialName;
use protocol::memory::MemoryLink;
use protocol::zenoh_link::{ZenohConfig, ZenohLink};
use protocol::{Expect, Frame, FrameReceiver, Link, Message, Role, Sample, decode};

const SAMPLES: usize = 3_000;
const PERIOD: Duration = Duration::from_millis(1);
/// The link thread wakes this long before a release and spins the rest.
const SPIN_BEFORE_RELEASE_NS: u64 = 150_000;

/// Sends `SAMPLES` samples at 1 kHz on absolute deadlines.
fn send_all(mut link: impl Link, clock: MonotonicClock) {
    let t0 = Instant::now();
    for seq in 0..SAMPLES {
        let deadline = t0 + PERIOD * seq as u32;
        while Instant::now() < deadline {
            std::thread::sleep(Duration::from_micros(50));
        }
        let sample = Sample {
            seq: seq as u32,
            sender_time_ns: clock.now_ns(),
            ..Sample::zeros(1)
        };
        link.send_sample(&Frame::encode(1, &Message::Sample(sample)).expect("encodes"))
            .expect("send");
    }
    // Keep the link (and its session) alive while the tail is delivered.
    std::thread::sleep(Duration::from_millis(300));
}

/// The link thread: returns `delivered − sent − delay` in ns for every sample.
fn receive_all<L: Link>(
    link: L,
    samples: &FrameReceiver,
    profile: ImpairmentProfile,
    clock: MonotonicClock,
) -> Vec<i64> {
    let delay_ns = (profile.delay_ms * 1e6) as i64;
    let mut impaired = Impaired::new(link, clock, profile).expect("valid profile");
    let mut errors = Vec::with_capacity(SAMPLES);
    let give_up = Instant::now() + PERIOD * SAMPLES as u32 + Duration::from_secs(5);
    while errors.len() < SAMPLES && Instant::now() < give_up {
        let now = clock.now_ns();
        let sleep_ns = impaired.next_release_ns().map_or(1_000_000, |t| {
            t.saturating_sub(now).saturating_sub(SPIN_BEFORE_RELEASE_NS)
        });
        if sleep_ns > 0 {
            if let Some(f) = samples
                .recv_timeout(Duration::from_nanos(sleep_ns))
                .expect("queue")
            {
                impaired.accept_sample(&f);
            }
            continue;
        }
        while let Some(f) = impaired.try_recv_sample().expect("link") {
            if let Ok((_, Message::Sample(s))) = decode(f.as_slice(), &Expect::ANY) {
                let delivered = clock.now_ns() as i64;
                errors.push(delivered - s.sender_time_ns as i64 - delay_ns);
            }
        }
        std::hint::spin_loop();
    }
    errors
}

/// Sends from `tx` on a thread while this thread receives on `rx`.
fn measure(
    tx: impl Link + Send + 'static,
    rx: impl Link,
    samples: &FrameReceiver,
    profile: ImpairmentProfile,
) -> Vec<i64> {
    let clock = MonotonicClock::new();
    let sender = std::thread::spawn(move || send_all(tx, clock));
    let errors = receive_all(rx, samples, profile, clock);
    sender.join().expect("sender");
    errors
}

fn zenoh_pair(port: u16) -> (ZenohLink, ZenohLink) {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let trial = TrialName::new("impair-hold").expect("valid trial name");
    let slave = ZenohLink::open(
        &ZenohConfig {
            listen: vec![endpoint.clone()],
            low_latency: true,
            ..ZenohConfig::default()
        },
        &trial,
        Role::Slave,
    )
    .expect("slave session");
    let master = ZenohLink::open(
        &ZenohConfig {
            connect: vec![endpoint],
            low_latency: true,
            ..ZenohConfig::default()
        },
        &trial,
        Role::Master,
    )
    .expect("master session");
    // Wait until the master's samples reach the slave.
    let mut probe = master;
    let rx = slave.samples();
    let start = Instant::now();
    loop {
        probe
            .send_sample(&Frame::from_slice(&[0]).expect("probe"))
            .expect("send");
        if rx
            .recv_timeout(Duration::from_millis(20))
            .expect("queue")
            .is_some()
        {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "zenoh pair never connected"
        );
    }
    while rx.try_recv().expect("queue").is_some() {}
    (probe, slave)
}

fn percentile_us(sorted: &[i64], p: f64) -> f64 {
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i] as f64 / 1e3
}

#[allow(unsafe_code)]
fn main() {
    // SAFETY: first statement of `main`, before any thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("port");
    println!(
        "{:<7} {:>9} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "link", "delay_ms", "samples", "min_us", "p50_us", "p99_us", "p999_us", "max_us"
    );
    for link in ["memory", "zenoh"] {
        for delay in ["0ms", "5ms", "50ms"] {
            let profile: ImpairmentProfile = format!("delay={delay}").parse().expect("profile");
            let delay_ms = profile.delay_ms;
            let mut errors = if link == "memory" {
                let (tx, rx) = MemoryLink::pair(256);
                let samples = rx.samples();
                measure(tx, rx, &samples, profile)
            } else {
                let (tx, rx) = zenoh_pair(port);
                let samples = rx.samples();
                measure(tx, rx, &samples, profile)
            };
            errors.sort_unstable();
            println!(
                "{:<7} {:>9} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                link,
                delay_ms,
                errors.len(),
                percentile_us(&errors, 0.0),
                percentile_us(&errors, 0.5),
                percentile_us(&errors, 0.99),
                percentile_us(&errors, 0.999),
                percentile_us(&errors, 1.0)
            );
        }
    }
}
