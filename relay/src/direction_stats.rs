//! What each direction of each flow did, and the registry of them the reports read.

use std::sync::{Arc, Mutex, PoisonError};

use protocol::impair::{ImpairmentModel, ImpairmentStats};
use serde::Serialize;

/// What one direction of one flow did: the model's counts and how late frames left.
#[derive(Debug)]
pub struct DirectionStats {
    name: String,
    inner: Mutex<StatsInner>,
}

#[derive(Debug)]
struct StatsInner {
    /// The model's counts (its `delivered` stays 0: delivery is counted here).
    impairment: ImpairmentStats,
    delivered: u64,
    bytes_in: u64,
    /// Datagrams dropped because the direction's held bytes were at their bound.
    dropped_full: u64,
    /// How late each frame left after its release time (ns).
    late_ns: hdrhistogram::Histogram<u64>,
}

/// A direction's figures, as the control socket and the final report give them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DirectionReport {
    /// `udp 10.0.0.1:5000 -> 10.0.1.2:5000` and so on.
    pub direction: String,
    /// Frames (datagrams, or stream reads) that arrived.
    pub arrived: u64,
    /// Bytes that arrived.
    pub bytes_in: u64,
    /// Lost to the loss model (on a stream: retransmissions).
    pub lost: u64,
    /// Lost to (datagrams) or held through (streams) an outage.
    pub in_outage: u64,
    /// Extra copies made.
    pub duplicated: u64,
    /// Frames held back for reordering.
    pub reordered: u64,
    /// Frames handed over.
    pub delivered: u64,
    /// Datagrams dropped because the direction held [`crate::budget::MAX_HELD_BYTES_PER_DIRECTION`] (or the
    /// relay [`crate::budget::MAX_HELD_BYTES`]) already: a consumer slower than its producer.
    pub dropped_full: u64,
    /// How late frames left after their release time: the relay's own delay error (µs).
    pub release_error_p50_us: f64,
    /// Its 99th percentile (µs).
    pub release_error_p99_us: f64,
    /// Its maximum (µs).
    pub release_error_max_us: f64,
}

impl DirectionStats {
    /// Empty figures for the direction called `name`.
    #[must_use]
    pub fn new(name: String) -> Arc<Self> {
        Arc::new(Self {
            name,
            inner: Mutex::new(StatsInner {
                impairment: ImpairmentStats::default(),
                delivered: 0,
                bytes_in: 0,
                dropped_full: 0,
                late_ns: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3)
                    .expect("valid histogram bounds"),
            }),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, StatsInner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// After a frame of `len` bytes arrived: the model's counts.
    pub fn arrived(&self, model: &ImpairmentModel, len: usize) {
        let mut s = self.lock();
        s.impairment = model.stats();
        s.bytes_in += len as u64;
    }

    /// A datagram was dropped: its direction's held bytes were at their bound.
    pub fn dropped_full(&self) {
        self.lock().dropped_full += 1;
    }

    /// A frame left `late_ns` after its release time.
    pub fn released(&self, late_ns: u64) {
        let mut s = self.lock();
        s.delivered += 1;
        s.late_ns.saturating_record(late_ns.max(1));
    }

    /// The figures so far.
    #[must_use]
    pub fn report(&self) -> DirectionReport {
        let s = self.lock();
        let us = |ns: u64| ns as f64 / 1e3;
        let q = |p: f64| {
            if s.late_ns.is_empty() {
                0.0
            } else {
                us(s.late_ns.value_at_quantile(p))
            }
        };
        DirectionReport {
            direction: self.name.clone(),
            arrived: s.impairment.arrived,
            bytes_in: s.bytes_in,
            lost: s.impairment.lost,
            in_outage: s.impairment.lost_in_outage,
            duplicated: s.impairment.duplicated,
            reordered: s.impairment.reordered,
            delivered: s.delivered,
            dropped_full: s.dropped_full,
            release_error_p50_us: q(0.5),
            release_error_p99_us: q(0.99),
            release_error_max_us: if s.late_ns.is_empty() {
                0.0
            } else {
                us(s.late_ns.max())
            },
        }
    }
}

/// Every direction of every flow the relay has carried, for reports.
#[derive(Debug, Default)]
pub struct Registry {
    directions: Mutex<Vec<Arc<DirectionStats>>>,
}

/// Ended directions whose figures the registry keeps for reports (the oldest are forgotten
/// beyond it: a UDP client per source port would otherwise grow it without end).
pub const MAX_ENDED_DIRECTIONS: usize = 256;

impl Registry {
    /// Adds (and returns) a direction's figures, forgetting the oldest ended directions beyond
    /// [`MAX_ENDED_DIRECTIONS`].
    pub fn direction(&self, name: String) -> Arc<DirectionStats> {
        let d = DirectionStats::new(name);
        let mut all = self
            .directions
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        // A direction has ended when only the registry still holds its figures.
        let mut ended = all.iter().filter(|d| Arc::strong_count(d) == 1).count();
        all.retain(|d| {
            let forget = ended > MAX_ENDED_DIRECTIONS && Arc::strong_count(d) == 1;
            ended -= usize::from(forget);
            !forget
        });
        all.push(d.clone());
        d
    }

    /// All reports, in the order the directions appeared.
    #[must_use]
    pub fn reports(&self) -> Vec<DirectionReport> {
        self.directions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .iter()
            .map(|d| d.report())
            .collect()
    }
}
