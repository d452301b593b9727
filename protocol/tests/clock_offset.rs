//! Offset estimation from piggy-backed timestamps recovers a clock offset within RTT/2 under
//! asymmetric, jittery delay (virtual time), and within 50 µs over real loopback UDP.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use protocol::clock::{Clock, ManualClock, MonotonicClock, OffsetClock};
use protocol::impair::{ImpairmentProfile, Jitter};
use protocol::impaired::Impaired;
use protocol::link_timing::LinkTiming;
use protocol::memory::MemoryLink;
use protocol::{Expect, Frame, Link, MAX_FRAME_BYTES, Message, Sample, decode, encode};

/// One station's side of the exchange.
struct Station {
    timing: LinkTiming,
    seq: u32,
    last_rx: Option<(u32, u64)>,
}

impl Station {
    fn new() -> Self {
        Self {
            timing: LinkTiming::new(),
            seq: 0,
            last_rx: None,
        }
    }

    fn next_sample(&mut self, now: u64) -> Sample {
        self.seq = self.seq.wrapping_add(1);
        self.timing.on_send(self.seq, now);
        let (echo_seq, held) = self.last_rx.map_or((0, 0), |(s, t)| (s, now - t));
        Sample {
            seq: self.seq,
            sender_time_ns: now,
            echo_seq,
            echo_hold_ns: u32::try_from(held).unwrap_or(u32::MAX),
            ..Sample::zeros(1)
        }
    }

    fn receive(&mut self, bytes: &[u8], now: u64) {
        if let Ok((_, Message::Sample(s))) = decode(bytes, &Expect::ANY) {
            self.timing.on_receive(&s, now);
            self.last_rx = Some((s.seq, now));
        }
    }
}

#[test]
fn offset_is_recovered_within_half_the_rtt_under_asymmetric_jittery_delay() {
    for (offset_ns, seed) in [(12_345_000_i64, 1_u64), (-7_000_000, 2), (250_000, 3)] {
        let clock = ManualClock::starting_at(1_000_000_000);
        let peer_clock = OffsetClock {
            base: clock.clone(),
            offset_ns,
        };
        let (a, b) = MemoryLink::pair(64);
        // Local → peer: 3 ms ± 0.5 ms; peer → local: 1 ms ± 0.2 ms.
        let jittery = |delay_ms, std_ms, seed| ImpairmentProfile {
            delay_ms,
            jitter: Jitter::Normal { std_ms },
            seed,
            ..ImpairmentProfile::default()
        };
        let mut local_link = Impaired::new(a, clock.clone(), jittery(1.0, 0.2, seed)).unwrap();
        let mut peer_link = Impaired::new(b, clock.clone(), jittery(3.0, 0.5, seed + 100)).unwrap();
        let (mut local, mut peer) = (Station::new(), Station::new());
        for tick in 0..20_000_u64 {
            clock.set_ns(1_000_000_000 + tick * 100_000); // 100 µs steps for 2 s
            if tick % 10 == 0 {
                let s = local.next_sample(clock.now_ns());
                local_link
                    .send_sample(&Frame::encode(1, &Message::Sample(s)).unwrap())
                    .unwrap();
                let s = peer.next_sample(peer_clock.now_ns());
                peer_link
                    .send_sample(&Frame::encode(1, &Message::Sample(s)).unwrap())
                    .unwrap();
            }
            while let Some(f) = local_link.try_recv_sample().unwrap() {
                local.receive(f.as_slice(), clock.now_ns());
            }
            while let Some(f) = peer_link.try_recv_sample().unwrap() {
                peer.receive(f.as_slice(), peer_clock.now_ns());
            }
        }
        let s = local.timing.stats();
        let estimate = s.offset_ns.unwrap();
        let error = (estimate - offset_ns).unsigned_abs();
        println!(
            "offset {offset_ns} ns: estimate {estimate} ns, error {error} ns, min RTT {} ns, skew {:?} ppm",
            s.min_rtt_ns.unwrap(),
            s.skew_ppm
        );
        // The bound of NTP's arithmetic: half the round trip of the sample the filter chose.
        assert!(error <= s.min_rtt_ns.unwrap() / 2);
    }
}

#[test]
fn offset_over_loopback_udp_is_within_50_us() {
    const OFFSET_NS: i64 = 5_000_000;
    let base = MonotonicClock::new();
    let local_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let peer_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    local_sock.connect(peer_sock.local_addr().unwrap()).unwrap();
    peer_sock.connect(local_sock.local_addr().unwrap()).unwrap();
    for s in [&local_sock, &peer_sock] {
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
    }
    // The peer echoes every sample with its own (offset) clock.
    let peer_clock = OffsetClock {
        base,
        offset_ns: OFFSET_NS,
    };
    let peer = std::thread::spawn(move || {
        let mut station = Station::new();
        let mut buf = [0u8; MAX_FRAME_BYTES];
        while let Ok(n) = peer_sock.recv(&mut buf) {
            if n == 1 {
                break; // stop marker
            }
            station.receive(&buf[..n], peer_clock.now_ns());
            let s = station.next_sample(peer_clock.now_ns());
            let mut out = [0u8; MAX_FRAME_BYTES];
            let len = encode(1, &Message::Sample(s), &mut out).unwrap();
            peer_sock.send(&out[..len]).unwrap();
        }
    });
    let mut local = Station::new();
    let mut buf = [0u8; MAX_FRAME_BYTES];
    let start = Instant::now();
    let mut exchanges = 0;
    while start.elapsed() < Duration::from_millis(1500) {
        let s = local.next_sample(base.now_ns());
        let mut out = [0u8; MAX_FRAME_BYTES];
        let len = encode(1, &Message::Sample(s), &mut out).unwrap();
        local_sock.send(&out[..len]).unwrap();
        if let Ok(n) = local_sock.recv(&mut buf) {
            local.receive(&buf[..n], base.now_ns());
            exchanges += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    local_sock.send(&[0]).unwrap();
    peer.join().unwrap();
    let s = local.timing.stats();
    let error = (s.offset_ns.unwrap() - OFFSET_NS).unsigned_abs();
    println!(
        "loopback UDP, {exchanges} exchanges: offset error {error} ns, min RTT {} ns, last RTT {:?} ns",
        s.min_rtt_ns.unwrap(),
        s.rtt_ns
    );
    assert!(exchanges > 200);
    assert!(error < 50_000, "{error} ns");
}
