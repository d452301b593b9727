//! Clock offset, delay and packet statistics from the timestamps piggy-backed on every sample
//! (the NTP exchange of RFC 5905, on the samples themselves): no separate clock exchange is
//! needed.
//!
//! A station records when it sent each of its samples (`T1`, local clock). The peer echoes the
//! last sequence number it received and how long it held it (`T3 − T2`), and stamps its own send
//! time (`T3`, peer clock). On receipt at `T4` (local clock), as in NTP (RFC 5905):
//!
//! ```text
//! RTT    δ = (T4 − T1) − (T3 − T2)
//! offset θ = ((T2 − T1) + (T3 − T4)) / 2      (peer clock − local clock)
//! ```
//!
//! `θ` is exact when the two directions take equally long and off by half their difference
//! otherwise, so it is always within `δ/2` of the truth. Queueing only ever adds delay, so the
//! sample with the smallest RTT in a window is the most trustworthy (NTP's clock filter); the
//! skew is the slope of those filtered offsets over time. Jitter follows RFC 3550 §6.4.1.
//! Everything is fixed-size: updating allocates nothing.

use serde::Serialize;

use crate::message::Sample;

/// How many of our own send times are remembered (by sequence number modulo this).
const SEND_HISTORY: usize = 1024;
/// Offsets kept for the min-RTT filter.
const FILTER_WINDOW: usize = 64;
/// Filtered offsets kept for the skew fit.
const SKEW_POINTS: usize = 32;

/// What a received sample was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Arrival {
    /// Newer than anything received so far.
    Fresh,
    /// Older than the newest received (reordered or late): not to be used by a control law.
    Stale,
    /// Seen before.
    Duplicate,
}

/// The figures a link's statistics report.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LinkStats {
    /// Latest round-trip time (ns).
    pub rtt_ns: Option<u64>,
    /// Smallest round-trip time seen (ns).
    pub min_rtt_ns: Option<u64>,
    /// Peer clock minus local clock, from the min-RTT filter (ns).
    pub offset_ns: Option<i64>,
    /// Drift of the offset (parts per million).
    pub skew_ppm: Option<f64>,
    /// Latest one-way delay estimate, peer → here (ns).
    pub one_way_delay_ns: Option<i64>,
    /// RFC 3550 interarrival jitter (ns).
    pub jitter_ns: f64,
    /// Samples received (including stale ones, excluding duplicates).
    pub received: u64,
    /// Sequence numbers skipped and never filled in.
    pub lost: u64,
    /// Duplicates.
    pub duplicates: u64,
    /// Samples that arrived after a newer one.
    pub reordered: u64,
    /// Jumps in the sequence (each may hide several lost samples).
    pub gaps: u64,
}

/// Timing and packet accounting for one link direction pair.
#[derive(Debug, Clone)]
pub struct LinkTiming {
    sent: [(u32, u64); SEND_HISTORY],
    filter: [(u64, i64, u64); FILTER_WINDOW],
    filter_len: usize,
    filter_next: usize,
    skew: [(u64, i64); SKEW_POINTS],
    skew_len: usize,
    skew_next: usize,
    last_filtered_ns: u64,
    highest_seq: Option<u32>,
    recent: u64,
    last_transit: Option<i64>,
    stats: LinkStats,
}

impl Default for LinkTiming {
    fn default() -> Self {
        Self::new()
    }
}

impl LinkTiming {
    /// Empty statistics.
    #[must_use]
    pub fn new() -> Self {
        Self {
            sent: [(u32::MAX, 0); SEND_HISTORY],
            filter: [(u64::MAX, 0, 0); FILTER_WINDOW],
            filter_len: 0,
            filter_next: 0,
            skew: [(0, 0); SKEW_POINTS],
            skew_len: 0,
            skew_next: 0,
            last_filtered_ns: 0,
            highest_seq: None,
            recent: 0,
            last_transit: None,
            stats: LinkStats::default(),
        }
    }

    /// Records that our sample `seq` left at local time `t1_ns`.
    pub fn on_send(&mut self, seq: u32, t1_ns: u64) {
        self.sent[seq as usize % SEND_HISTORY] = (seq, t1_ns);
    }

    /// Accounts for a peer sample received at local time `t4_ns`.
    pub fn on_receive(&mut self, sample: &Sample, t4_ns: u64) -> Arrival {
        let arrival = self.account(sample.seq);
        if arrival == Arrival::Duplicate {
            return arrival;
        }
        self.stats.received += 1;
        // RFC 3550 jitter: transit differences, peer clock against ours.
        let transit = t4_ns as i64 - sample.sender_time_ns as i64;
        if let Some(last) = self.last_transit {
            let d = (transit - last).unsigned_abs() as f64;
            self.stats.jitter_ns += (d - self.stats.jitter_ns) / 16.0;
        }
        self.last_transit = Some(transit);
        // RTT and offset from the echo.
        let (seq, t1) = self.sent[sample.echo_seq as usize % SEND_HISTORY];
        if seq == sample.echo_seq && t4_ns >= t1 {
            let t3 = sample.sender_time_ns as i64;
            let t2 = t3 - i64::from(sample.echo_hold_ns);
            let (t1, t4) = (t1 as i64, t4_ns as i64);
            let rtt = (t4 - t1) - (t3 - t2);
            if rtt >= 0 {
                let rtt = rtt as u64;
                let offset = ((t2 - t1) + (t3 - t4)) / 2;
                self.stats.rtt_ns = Some(rtt);
                self.stats.min_rtt_ns = Some(self.stats.min_rtt_ns.map_or(rtt, |m| m.min(rtt)));
                self.filter_push(rtt, offset, t4_ns);
            }
        }
        if let Some(offset) = self.stats.offset_ns {
            self.stats.one_way_delay_ns =
                Some(t4_ns as i64 - (sample.sender_time_ns as i64 - offset));
        }
        arrival
    }

    fn account(&mut self, seq: u32) -> Arrival {
        let Some(high) = self.highest_seq else {
            self.highest_seq = Some(seq);
            self.recent = 1;
            return Arrival::Fresh;
        };
        let ahead = seq.wrapping_sub(high);
        if ahead != 0 && ahead < u32::MAX / 2 {
            if ahead > 1 {
                self.stats.gaps += 1;
                self.stats.lost += u64::from(ahead - 1);
            }
            self.recent = if ahead >= 64 { 0 } else { self.recent << ahead };
            self.recent |= 1;
            self.highest_seq = Some(seq);
            return Arrival::Fresh;
        }
        let behind = high.wrapping_sub(seq);
        if behind < 64 {
            let bit = 1_u64 << behind;
            if self.recent & bit != 0 {
                self.stats.duplicates += 1;
                return Arrival::Duplicate;
            }
            self.recent |= bit;
            // It was counted lost when the sequence jumped past it.
            self.stats.lost = self.stats.lost.saturating_sub(1);
        }
        self.stats.reordered += 1;
        Arrival::Stale
    }

    fn filter_push(&mut self, rtt: u64, offset: i64, t_ns: u64) {
        self.filter[self.filter_next] = (rtt, offset, t_ns);
        self.filter_next = (self.filter_next + 1) % FILTER_WINDOW;
        self.filter_len = (self.filter_len + 1).min(FILTER_WINDOW);
        let best = self.filter[..self.filter_len]
            .iter()
            .min_by_key(|(r, _, t)| (*r, std::cmp::Reverse(*t)))
            .copied()
            .unwrap_or((rtt, offset, t_ns));
        self.stats.offset_ns = Some(best.1);
        if best.2 != self.last_filtered_ns {
            self.last_filtered_ns = best.2;
            self.skew[self.skew_next] = (best.2, best.1);
            self.skew_next = (self.skew_next + 1) % SKEW_POINTS;
            self.skew_len = (self.skew_len + 1).min(SKEW_POINTS);
            self.stats.skew_ppm = self.fit_skew_ppm();
        }
    }

    /// Least-squares slope of the filtered offsets over time.
    fn fit_skew_ppm(&self) -> Option<f64> {
        let pts = &self.skew[..self.skew_len];
        if pts.len() < 4 {
            return None;
        }
        let t0 = pts.iter().map(|p| p.0).min()? as f64;
        let n = pts.len() as f64;
        let (mut st, mut so, mut stt, mut sto) = (0.0, 0.0, 0.0, 0.0);
        for &(t, o) in pts {
            let (t, o) = (t as f64 - t0, o as f64);
            st += t;
            so += o;
            stt += t * t;
            sto += t * o;
        }
        let den = n * stt - st * st;
        (den > 0.0).then(|| (n * sto - st * so) / den * 1e6)
    }

    /// The statistics so far.
    #[must_use]
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u32, sender_time_ns: u64, echo_seq: u32, echo_hold_ns: u32) -> Sample {
        Sample {
            seq,
            sender_time_ns,
            echo_seq,
            echo_hold_ns,
            ..Sample::zeros(1)
        }
    }

    #[test]
    fn ntp_arithmetic_on_one_exchange() {
        // Local sends at 1000; peer (clock +5000) receives after 300, holds 200, answers;
        // the answer takes 100 back: RTT 400, offset estimate 5000 + (300 − 100)/2.
        let mut t = LinkTiming::new();
        t.on_send(7, 1_000);
        let t2_peer = 1_000 + 300 + 5_000;
        let t3_peer = t2_peer + 200;
        let t4 = 1_000 + 300 + 200 + 100;
        assert_eq!(
            t.on_receive(&sample(1, t3_peer, 7, 200), t4),
            Arrival::Fresh
        );
        let s = t.stats();
        assert_eq!(s.rtt_ns, Some(400));
        assert_eq!(s.offset_ns, Some(5_100));
        assert!((s.offset_ns.unwrap() - 5_000).unsigned_abs() <= s.rtt_ns.unwrap() / 2);
    }

    #[test]
    fn sequence_accounting() {
        let mut t = LinkTiming::new();
        let mut arrive = |seq| t.on_receive(&sample(seq, 0, 0, 0), 1);
        assert_eq!(arrive(10), Arrival::Fresh);
        assert_eq!(arrive(11), Arrival::Fresh);
        assert_eq!(arrive(14), Arrival::Fresh); // 12, 13 missing
        assert_eq!(arrive(12), Arrival::Stale); // late, fills one hole
        assert_eq!(arrive(12), Arrival::Duplicate);
        assert_eq!(arrive(15), Arrival::Fresh);
        let s = t.stats();
        assert_eq!(
            (s.received, s.lost, s.duplicates, s.reordered, s.gaps),
            (5, 1, 1, 1, 1)
        );
        // Wrap-around counts as fresh.
        let mut w = LinkTiming::new();
        assert_eq!(w.on_receive(&sample(u32::MAX, 0, 0, 0), 1), Arrival::Fresh);
        assert_eq!(w.on_receive(&sample(0, 0, 0, 0), 1), Arrival::Fresh);
        assert_eq!(w.stats().lost, 0);
    }

    #[test]
    fn skew_of_a_drifting_peer_clock_is_recovered() {
        // Peer clock runs 80 ppm fast; symmetric 500 µs each way; one exchange per ms for 2 s.
        let mut t = LinkTiming::new();
        let peer = |local_ns: u64| local_ns + 3_000_000 + local_ns * 80 / 1_000_000;
        for k in 0..2000_u64 {
            let t1 = 1_000_000 + k * 1_000_000;
            t.on_send(k as u32, t1);
            let t2 = peer(t1 + 500_000);
            let t3 = t2 + 10_000;
            let t4 = t1 + 500_000 + 10_000 + 500_000;
            t.on_receive(&sample(k as u32, t3, k as u32, 10_000), t4);
        }
        let s = t.stats();
        let skew = s.skew_ppm.unwrap();
        assert!((skew - 80.0).abs() < 2.0, "{skew}");
        assert_eq!(s.rtt_ns, Some(1_000_000));
    }
}
