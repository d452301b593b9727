//! Injected impairments match their configuration: over 10⁶ samples the measured mean delay,
//! jitter (standard deviation of the delay), loss rate and mean burst length are within 5 % of
//! what was configured, for several seeds.

use protocol::clock::{Clock, ManualClock};
use protocol::impair::{ImpairmentProfile, Jitter, Loss};
use protocol::impaired::Impaired;
use protocol::memory::MemoryLink;
use protocol::{Frame, Link};

const SAMPLES: u32 = 1_000_000;
const PERIOD_NS: u64 = 1_000_000; // 1 kHz

struct Measured {
    mean_delay_ms: f64,
    delay_std_ms: f64,
    loss_rate: f64,
    mean_burst: f64,
    duplicates: u64,
}

fn measure(profile: ImpairmentProfile) -> Measured {
    let clock = ManualClock::starting_at(0);
    let (mut tx, rx) = MemoryLink::pair(8);
    let mut rx = Impaired::new(rx, clock.clone(), profile).unwrap();
    let mut received = vec![0_u8; SAMPLES as usize];
    let (mut n, mut sum, mut sum_sq) = (0_u64, 0.0, 0.0);
    let mut take = |rx: &mut Impaired<MemoryLink, ManualClock>, received: &mut Vec<u8>| {
        let frame = rx.try_recv_sample().unwrap().unwrap();
        let seq = u32::from_le_bytes(frame.as_slice().try_into().unwrap());
        let delay_ms = (clock.now_ns() - u64::from(seq) * PERIOD_NS) as f64 * 1e-6;
        received[seq as usize] += 1;
        n += 1;
        sum += delay_ms;
        sum_sq += delay_ms * delay_ms;
    };
    for seq in 0..SAMPLES {
        clock.set_ns(u64::from(seq) * PERIOD_NS);
        tx.send_sample(&Frame::from_slice(&seq.to_le_bytes()).unwrap())
            .unwrap();
        rx.poll_arrivals().unwrap();
        let next_send = u64::from(seq + 1) * PERIOD_NS;
        while let Some(due) = rx.next_release_ns().filter(|&t| t < next_send) {
            clock.set_ns(due);
            take(&mut rx, &mut received);
        }
    }
    while let Some(due) = rx.next_release_ns() {
        clock.set_ns(due);
        take(&mut rx, &mut received);
    }
    // Loss and bursts from which sequence numbers never arrived.
    let lost = received.iter().filter(|&&c| c == 0).count();
    let bursts = received
        .windows(2)
        .filter(|w| w[0] != 0 && w[1] == 0)
        .count()
        + usize::from(received[0] == 0);
    let mean = sum / n as f64;
    Measured {
        mean_delay_ms: mean,
        delay_std_ms: (sum_sq / n as f64 - mean * mean).max(0.0).sqrt(),
        loss_rate: lost as f64 / f64::from(SAMPLES),
        mean_burst: lost as f64 / bursts.max(1) as f64,
        duplicates: n - (u64::from(SAMPLES) - lost as u64),
    }
}

fn within_5_percent(name: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= 0.05 * want.abs(),
        "{name}: measured {got}, configured {want}"
    );
}

#[test]
fn normal_jitter_and_gilbert_elliott_bursts_match_their_configuration() {
    for seed in [1, 2, 3] {
        let profile = ImpairmentProfile {
            delay_ms: 50.0,
            jitter: Jitter::Normal { std_ms: 5.0 },
            loss: Loss::GilbertElliott {
                p_good_to_bad: 0.01,
                p_bad_to_good: 0.25,
                loss_in_good: 0.0,
                loss_in_bad: 1.0,
            },
            seed,
            ..ImpairmentProfile::default()
        };
        let m = measure(profile);
        println!(
            "seed {seed}: mean delay {:.3} ms, jitter {:.3} ms, loss {:.4} %, mean burst {:.3} frames",
            m.mean_delay_ms,
            m.delay_std_ms,
            100.0 * m.loss_rate,
            m.mean_burst
        );
        within_5_percent("mean delay", m.mean_delay_ms, 50.0);
        within_5_percent("jitter", m.delay_std_ms, 5.0);
        within_5_percent("loss rate", m.loss_rate, 0.01 / 0.26);
        within_5_percent("mean burst", m.mean_burst, 4.0);
        assert_eq!(m.duplicates, 0);
    }
}

#[test]
fn uniform_jitter_bernoulli_loss_and_duplication_match_their_configuration() {
    for seed in [11, 12, 13] {
        let profile: ImpairmentProfile =
            format!("delay=20ms,jitter=8ms,loss=2%,dup=1%,seed={seed}")
                .parse()
                .unwrap();
        let m = measure(profile);
        println!(
            "seed {seed}: mean delay {:.3} ms, jitter {:.3} ms, loss {:.4} %, mean burst {:.4}, duplicates {}",
            m.mean_delay_ms,
            m.delay_std_ms,
            100.0 * m.loss_rate,
            m.mean_burst,
            m.duplicates
        );
        within_5_percent("mean delay", m.mean_delay_ms, 20.0);
        within_5_percent("jitter", m.delay_std_ms, 8.0 / 3.0_f64.sqrt());
        within_5_percent("loss rate", m.loss_rate, 0.02);
        within_5_percent("mean burst", m.mean_burst, 1.0 / (1.0 - 0.02));
        // Duplicates: 1 % of the delivered first copies.
        within_5_percent(
            "duplicates",
            m.duplicates as f64,
            0.01 * f64::from(SAMPLES) * 0.98,
        );
    }
}

#[test]
fn pareto_jitter_has_its_configured_mean() {
    for seed in [21, 22, 23] {
        let profile = ImpairmentProfile {
            delay_ms: 10.0,
            jitter: Jitter::Pareto {
                scale_ms: 4.0,
                shape: 3.0,
            },
            seed,
            ..ImpairmentProfile::default()
        };
        let m = measure(profile);
        println!(
            "seed {seed}: Pareto mean delay {:.3} ms (configured 12)",
            m.mean_delay_ms
        );
        within_5_percent("mean delay", m.mean_delay_ms, 10.0 + 4.0 / 2.0);
    }
}

#[test]
fn outages_steps_and_traces_shape_the_delay() {
    // A repeating outage drops exactly its share; a trace replays exactly.
    let clock = ManualClock::starting_at(0);
    let (mut tx, rx) = MemoryLink::pair(4);
    let profile: ImpairmentProfile = "outage=0.1s+100ms/1s,step=0.5s:30ms,delay=10ms"
        .parse()
        .unwrap();
    let mut rx = Impaired::new(rx, clock.clone(), profile).unwrap();
    let mut delays = Vec::new();
    for seq in 0..2000_u32 {
        clock.set_ns(u64::from(seq) * PERIOD_NS);
        tx.send_sample(&Frame::from_slice(&seq.to_le_bytes()).unwrap())
            .unwrap();
        rx.poll_arrivals().unwrap();
        while let Some(due) = rx
            .next_release_ns()
            .filter(|&t| t < u64::from(seq + 1) * PERIOD_NS)
        {
            clock.set_ns(due);
            let f = rx.try_recv_sample().unwrap().unwrap();
            let s = u32::from_le_bytes(f.as_slice().try_into().unwrap());
            delays.push((s, clock.now_ns() - u64::from(s) * PERIOD_NS));
        }
    }
    let stats = rx.stats();
    assert_eq!(stats.lost_in_outage, 200, "{stats:?}"); // 100 ms of every second, for 2 s
    assert!(
        delays
            .iter()
            .filter(|(s, _)| *s < 500)
            .all(|(_, d)| *d == 10_000_000)
    );
    assert!(
        delays
            .iter()
            .filter(|(s, _)| *s >= 500 && *s < 1900)
            .all(|(_, d)| *d == 30_000_000)
    );

    let trace = ImpairmentProfile {
        trace_ms: vec![1.0, 3.0, 2.0],
        ..ImpairmentProfile::default()
    };
    let clock = ManualClock::starting_at(0);
    let (mut tx, rx) = MemoryLink::pair(4);
    let mut rx = Impaired::new(rx, clock.clone(), trace).unwrap();
    let mut got = Vec::new();
    for seq in 0..6_u32 {
        clock.set_ns(u64::from(seq) * 10 * PERIOD_NS);
        tx.send_sample(&Frame::from_slice(&seq.to_le_bytes()).unwrap())
            .unwrap();
        rx.poll_arrivals().unwrap();
        let due = rx.next_release_ns().unwrap();
        clock.set_ns(due);
        rx.try_recv_sample().unwrap().unwrap();
        got.push((due - u64::from(seq) * 10 * PERIOD_NS) / 1_000_000);
    }
    assert_eq!(got, vec![1, 3, 2, 1, 3, 2]);
}

#[test]
fn rate_limit_serialises_frames() {
    // 64-byte frames at 512 kbit/s: one per 1 ms; a burst of 10 drains over 10 ms.
    let clock = ManualClock::starting_at(0);
    let (mut tx, rx) = MemoryLink::pair(16);
    let mut rx = Impaired::new(rx, clock.clone(), "rate=512kbit".parse().unwrap()).unwrap();
    for _ in 0..10 {
        tx.send_sample(&Frame::from_slice(&[0u8; 64]).unwrap())
            .unwrap();
    }
    rx.poll_arrivals().unwrap();
    let mut releases = Vec::new();
    while let Some(t) = rx.next_release_ns() {
        clock.set_ns(t);
        rx.try_recv_sample().unwrap().unwrap();
        releases.push(t);
    }
    assert_eq!(releases.len(), 10);
    assert_eq!(*releases.last().unwrap(), 10_000_000);
    assert_eq!(clock.now_ns(), 10_000_000);
}
