//! # telehaptic-relay
//!
//! A userspace network emulator between real processes (DESIGN §7, issue 7). This machine's
//! kernel has no `netem` qdisc, so delay, jitter, loss, bursts, reordering, duplication and
//! outages between two stations are applied here: the relay listens where a station expects
//! its peer, forwards to the real peer, and impairs each direction with
//! [`protocol::impair::ImpairmentModel`] — the model the in-process `Impaired` link uses, so a
//! profile means the same thing in a virtual-time simulation, a loopback trial and a
//! namespace drill.
//!
//! - [`udp`]: datagrams, each lost, duplicated, reordered or delayed on its own (Zenoh `udp/`,
//!   QUIC, raw UDP).
//! - [`tcp`]: byte streams, impaired as a reliable channel: order kept, a loss costs a
//!   retransmission, an outage holds the stream (Zenoh `tcp/`, the default).
//! - [`release`]: the thread per direction that hands frames over at their release time, with
//!   its own precise timer ([`release::PreciseTimer`]: sleep with 1 ns timer slack to shortly
//!   before the deadline, then spin) because tokio's timer has 1 ms granularity here; it
//!   measures how late every frame left, the relay's own delay error.
//! - [`control_socket`]: a Unix socket (and SIGHUP) to change the profile while a trial runs.
//! - [`netem`]: the same profile as `tc netem` arguments, for kernels that have it.

pub mod budget;
pub mod control_socket;
pub mod direction_stats;
pub mod netem;
pub mod release;
pub mod tcp;
pub mod udp;

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use protocol::impair::{ImpairmentModel, ImpairmentProfile, ProfileError};

use crate::budget::{HeldBudget, Reservation};
use crate::direction_stats::{DirectionStats, Registry};

/// The profile every direction applies, replaceable at run time: readers compare a generation
/// number (one atomic load per frame) and re-read the profile only when it changed.
#[derive(Debug)]
pub struct SharedProfile {
    generation: AtomicU64,
    profile: Mutex<ImpairmentProfile>,
}

impl SharedProfile {
    /// Starts with `profile`.
    ///
    /// # Errors
    /// An invalid profile.
    pub fn new(profile: ImpairmentProfile) -> Result<Arc<Self>, ProfileError> {
        profile.validate()?;
        Ok(Arc::new(Self {
            generation: AtomicU64::new(0),
            profile: Mutex::new(profile),
        }))
    }

    /// Replaces the profile; returns the new generation.
    ///
    /// # Errors
    /// An invalid profile (the current one stays).
    pub fn set(&self, profile: ImpairmentProfile) -> Result<u64, ProfileError> {
        profile.validate()?;
        *self.profile.lock().unwrap_or_else(PoisonError::into_inner) = profile;
        Ok(self.generation.fetch_add(1, Ordering::AcqRel) + 1)
    }

    /// The current profile.
    #[must_use]
    pub fn get(&self) -> ImpairmentProfile {
        self.profile
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    fn generation(&self) -> u64 {
        self.generation.load(Ordering::Acquire)
    }
}

/// One direction's impairment: its own model (and random stream), following the shared
/// profile. Each direction's seed is the profile's plus `stream`, so the two directions (and
/// several flows) are independent yet reproducible.
#[derive(Debug)]
pub struct DirectionModel {
    shared: Arc<SharedProfile>,
    seen: u64,
    stream: u64,
    model: ImpairmentModel,
}

fn seeded(mut p: ImpairmentProfile, stream: u64) -> ImpairmentProfile {
    p.seed = p.seed.wrapping_add(stream);
    p
}

impl DirectionModel {
    /// A model of the shared profile for random stream `stream`.
    #[must_use]
    pub fn new(shared: Arc<SharedProfile>, stream: u64) -> Self {
        let seen = shared.generation();
        let model = ImpairmentModel::new(seeded(shared.get(), stream))
            .expect("the shared profile was validated");
        Self {
            shared,
            seen,
            stream,
            model,
        }
    }

    /// The model, on the current profile.
    pub fn current(&mut self) -> &mut ImpairmentModel {
        let now = self.shared.generation();
        if now != self.seen {
            self.seen = now;
            self.model
                .set_profile(seeded(self.shared.get(), self.stream))
                .expect("the shared profile was validated");
        }
        &mut self.model
    }
}

/// What the relay shares between its threads.
#[derive(Debug)]
pub struct Relay {
    /// The profile every direction follows.
    pub profile: Arc<SharedProfile>,
    /// Every direction's figures.
    pub registry: Registry,
    /// The release threads' timer.
    pub timer: release::PreciseTimer,
    /// `SCHED_FIFO` priority for the release threads (0: ordinary scheduling).
    pub fifo_priority: u8,
    /// The one clock arrivals are stamped and releases timed with.
    pub clock: protocol::clock::MonotonicClock,
    streams: AtomicU64,
    /// Bytes waiting for release in every direction.
    held_bytes: Arc<AtomicUsize>,
}

impl Relay {
    /// A relay applying `profile`.
    #[must_use]
    pub fn new(
        profile: Arc<SharedProfile>,
        timer: release::PreciseTimer,
        fifo_priority: u8,
    ) -> Arc<Self> {
        Arc::new(Self {
            profile,
            registry: Registry::default(),
            timer,
            fifo_priority,
            clock: protocol::clock::MonotonicClock::new(),
            streams: AtomicU64::new(0),
            held_bytes: Arc::new(AtomicUsize::new(0)),
        })
    }

    /// Prepares a thread that reads arrivals: it stamps them, so it gets the release threads'
    /// priority (a reader woken late stamps late, an error the release histogram cannot see).
    pub fn prepare_reader(&self) {
        for why in release::prepare_thread(self.fifo_priority) {
            eprintln!("telehaptic-relay: reader thread: {why} not applied");
        }
    }

    /// A model for a new direction, with its own random stream.
    #[must_use]
    pub fn direction_model(&self) -> DirectionModel {
        let stream = self.streams.fetch_add(1, Ordering::Relaxed);
        DirectionModel::new(self.profile.clone(), stream)
    }

    /// Starts a direction called `name`: its release thread delivering into `sink`. Returns
    /// the channel its reader feeds, the model it decides with and its figures.
    ///
    /// # Errors
    /// The thread could not be started.
    pub fn start_direction(
        self: &Arc<Self>,
        name: String,
        mut sink: Box<dyn release::Sink>,
    ) -> std::io::Result<Direction> {
        let stats = self.registry.direction(name.clone());
        // Unbounded as a channel, bounded in bytes by the budget every frame reserves.
        let (tx, rx) = std::sync::mpsc::channel();
        let relay = self.clone();
        let thread_stats = stats.clone();
        let budget = HeldBudget::new(self.held_bytes.clone());
        let thread_budget = budget.clone();
        std::thread::Builder::new()
            .name("relay-release".into())
            .spawn(move || {
                for why in release::prepare_thread(relay.fifo_priority) {
                    eprintln!("telehaptic-relay: release thread: {why} not applied");
                }
                release::release_loop(&rx, sink.as_mut(), relay.clock, relay.timer, &thread_stats);
                thread_budget.close();
            })?;
        Ok(Direction {
            tx,
            model: self.direction_model(),
            stats,
            clock: self.clock,
            order: 0,
            budget,
        })
    }
}

/// The reading end of a direction: decides each arriving frame's fate and hands it to the
/// release thread.
#[derive(Debug)]
pub struct Direction {
    tx: std::sync::mpsc::Sender<release::Held>,
    model: DirectionModel,
    stats: Arc<DirectionStats>,
    clock: protocol::clock::MonotonicClock,
    order: u64,
    budget: Arc<HeldBudget>,
}

impl Direction {
    fn hold(&mut self, release_ns: u64, data: Vec<u8>, bytes: Reservation) -> bool {
        self.order += 1;
        self.tx
            .send(release::Held {
                release_ns,
                order: self.order,
                data,
                bytes,
            })
            .is_ok()
    }

    /// Bytes this direction holds for release now.
    #[must_use]
    pub fn held_bytes(&self) -> usize {
        self.budget.held()
    }

    /// A datagram arrived (stamped now): lose, duplicate or delay it. Returns false when the
    /// release thread is gone.
    pub fn datagram(&mut self, data: &[u8]) -> bool {
        use protocol::clock::Clock;
        let now = self.clock.now_ns();
        let model = self.model.current();
        let fate = model.datagram(now, data.len());
        self.stats.arrived(model, data.len());
        match fate {
            protocol::impair::Fate::Deliver {
                release_ns,
                copy_release_ns,
            } => {
                let mut alive = true;
                for at in std::iter::once(release_ns).chain(copy_release_ns) {
                    match self.budget.try_reserve(data.len()) {
                        Some(bytes) => alive &= self.hold(at, data.to_vec(), bytes),
                        None => self.stats.dropped_full(),
                    }
                }
                alive && !self.budget.is_closed()
            }
            _ => !self.budget.is_closed(),
        }
    }

    /// A piece of a stream arrived (stamped now): delay it in order. Returns false when the
    /// release thread is gone.
    pub fn stream(&mut self, data: &[u8]) -> bool {
        use protocol::clock::Clock;
        let now = self.clock.now_ns();
        let model = self.model.current();
        let release = model.reliable(now, data.len());
        self.stats.arrived(model, data.len());
        // A full direction: wait (the reader stops reading, so the sender's TCP window
        // closes) until the release thread has sent enough, or is gone.
        let bytes = loop {
            if let Some(bytes) = self.budget.try_reserve(data.len()) {
                break bytes;
            }
            if self.budget.is_closed() {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        self.hold(release, data.to_vec(), bytes)
    }
}

/// The median one-way delay (ms) a profile gives a flow of one small frame every `1/rate_hz`
/// over `seconds`, as datagrams or as a reliable stream — what a trial through the relay
/// should measure. For a constant delay it is the delay; jitter on a stream (which keeps its
/// order) and retransmissions move it up.
///
/// # Errors
/// An invalid profile.
pub fn expected_one_way_ms(
    profile: &ImpairmentProfile,
    rate_hz: f64,
    seconds: f64,
    reliable: bool,
) -> Result<f64, ProfileError> {
    let mut model = ImpairmentModel::new(profile.clone())?;
    let period_ns = 1e9 / rate_hz;
    let n = (rate_hz * seconds).round() as u64;
    let mut delays: Vec<u64> = Vec::with_capacity(n as usize);
    for k in 0..n {
        let at = (k as f64 * period_ns) as u64;
        if reliable {
            delays.push(model.reliable(at, 64) - at);
        } else if let protocol::impair::Fate::Deliver { release_ns, .. } = model.datagram(at, 64) {
            delays.push(release_ns - at);
        }
    }
    delays.sort_unstable();
    Ok(delays
        .get(delays.len() / 2)
        .map_or(0.0, |&d| d as f64 / 1e6))
}

/// The median one-way delay (ms) of the datagrams that arrive *newest* — not overtaken by a
/// later one — in a flow of one datagram every `1/packet_rate_hz` over `seconds`. A station
/// acts on the newest sample it has, and its round trip comes from the echo of the newest one
/// the peer has, so this (twice) is the round trip the stations measure on datagrams: under
/// jitter, below the datagrams' own median, since the ones that arrive newest are mostly the
/// ones that came fast.
///
/// # Errors
/// An invalid profile.
pub fn expected_newest_delay_ms(
    profile: &ImpairmentProfile,
    packet_rate_hz: f64,
    seconds: f64,
) -> Result<f64, ProfileError> {
    let mut model = ImpairmentModel::new(profile.clone())?;
    let period_ns = 1e9 / packet_rate_hz;
    let n = (packet_rate_hz * seconds).round() as u64;
    let mut arrivals: Vec<(u64, u64)> = (0..n)
        .filter_map(|k| {
            let at = (k as f64 * period_ns) as u64;
            match model.datagram(at, 600) {
                protocol::impair::Fate::Deliver { release_ns, .. } => Some((release_ns, at)),
                _ => None,
            }
        })
        .collect();
    arrivals.sort_unstable();
    let mut newest_sent = None;
    let mut delays: Vec<u64> = Vec::with_capacity(arrivals.len());
    for (release, sent) in arrivals {
        if newest_sent.is_none_or(|s| sent > s) {
            newest_sent = Some(sent);
            delays.push(release - sent);
        }
    }
    delays.sort_unstable();
    Ok(delays
        .get(delays.len() / 2)
        .map_or(0.0, |&d| d as f64 / 1e6))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_datagrams_are_the_fast_ones_under_jitter() {
        let c50: ImpairmentProfile = "delay=50ms".parse().unwrap();
        assert_eq!(expected_newest_delay_ms(&c50, 1000.0, 2.0).unwrap(), 50.0);
        // ±10 ms uniform every millisecond: a datagram arrives newest only when none of the
        // later ones overtook it, which favours the fast ones.
        let j: ImpairmentProfile = "delay=50ms,jitter=10ms".parse().unwrap();
        let newest = expected_newest_delay_ms(&j, 1000.0, 5.0).unwrap();
        assert!(newest > 40.0 && newest < 47.0, "{newest}");
    }

    #[test]
    fn expected_delays_follow_the_profile_and_the_transport() {
        let c50: ImpairmentProfile = "delay=50ms".parse().unwrap();
        for reliable in [false, true] {
            assert_eq!(
                expected_one_way_ms(&c50, 1000.0, 2.0, reliable).unwrap(),
                50.0
            );
        }
        // ±10 ms uniform: datagrams keep a 50 ms median; a stream, held behind the slowest
        // recent frame, sits near the top of the range.
        let j: ImpairmentProfile = "delay=50ms,jitter=10ms".parse().unwrap();
        let datagrams = expected_one_way_ms(&j, 10_000.0, 2.0, false).unwrap();
        let stream = expected_one_way_ms(&j, 10_000.0, 2.0, true).unwrap();
        assert!((datagrams - 50.0).abs() < 0.5, "{datagrams}");
        assert!(stream > 58.0 && stream <= 60.0, "{stream}");
    }

    #[test]
    fn directions_get_independent_streams_and_follow_profile_changes() {
        let shared = SharedProfile::new("delay=10ms,jitter=5ms,seed=1".parse().unwrap()).unwrap();
        let relay = Relay::new(shared.clone(), release::PreciseTimer::default(), 0);
        let (mut a, mut b) = (relay.direction_model(), relay.direction_model());
        let fate = |m: &mut DirectionModel| m.current().datagram(0, 10);
        assert_ne!(
            fate(&mut a),
            fate(&mut b),
            "two directions draw differently"
        );
        assert_eq!(shared.set("delay=150ms".parse().unwrap()).unwrap(), 1);
        assert_eq!(
            fate(&mut a),
            protocol::impair::Fate::Deliver {
                release_ns: 150_000_000,
                copy_release_ns: None
            }
        );
        let bad = ImpairmentProfile {
            delay_ms: f64::NAN,
            ..Default::default()
        };
        assert!(shared.set(bad).is_err());
        assert_eq!(shared.get().delay_ms, 150.0);
    }

    #[test]
    fn reports_count_what_arrived_and_how_late_it_left() {
        let registry = Registry::default();
        let d = registry.direction("udp a -> b".into());
        let mut m = ImpairmentModel::new("loss=50%,seed=2".parse().unwrap()).unwrap();
        for i in 0..1000u64 {
            if let protocol::impair::Fate::Deliver { .. } = m.datagram(i, 100) {
                d.released(2_000 + i % 10);
            }
            d.arrived(&m, 100);
        }
        let r = &registry.reports()[0];
        assert_eq!((r.arrived, r.bytes_in), (1000, 100_000));
        assert_eq!(r.lost + r.delivered, 1000);
        assert!((400..600).contains(&r.lost), "{r:?}");
        assert!((2.0..2.02).contains(&r.release_error_p50_us), "{r:?}");
    }
}
