//! Received sequence numbers: loss accounting as RTP does it, and a bound on how far ahead a
//! sample may jump.
//!
//! **Loss** follows RFC 3550 §6.4.1 and appendix A.3: the number *expected* is the extended
//! highest sequence number received minus the first plus one; the number *lost* is expected
//! minus received. A sample that arrives late, after newer ones, counts as received: it fills
//! the gap it left, so reordering is not loss (counting gaps as they open, which this replaces,
//! counted 192 895 of 217 061 samples lost on a pair at 50 ms ± 5 ms with 1 % loss).
//! Duplicates count as received too, as in RTP, so a duplicating link can make the loss
//! negative; it is reported as zero then.
//!
//! **Forward jumps are bounded.** A sender advances one sequence number a period, so a sample
//! cannot be further ahead of the last one accepted than the sender's rate times the time since
//! that one was *sent*: the time since it arrived plus its age when it arrived (both known to
//! the receiver, the age as an upper bound from the echo, capped), plus a margin for jitter. A
//! sample beyond that (a forged `+10⁶`) is refused and moves nothing. A resync after a peer's
//! restart happens through the handshake ([`SequenceTracker::reset`]). Samples more than the
//! same window behind the highest are refused as well: they cannot be this session's.
//!
//! One case needs more than the window: a delay that *falls* (2 s to 10 ms) makes the samples
//! sent after the change overtake the backlog still in flight, a jump of the whole old delay
//! ahead of what arrives. The jump is then held on **probation**, as RFC 3550 A.1 does with
//! a sequence that jumps: refused samples that continue one another for [`PROBATION_S`]
//! while *nothing* of the accepted line arrives are taken as the sender's line, and counted.
//! A forged sample, or a forger's stream while the real peer still sends, never passes it.
//!
//! Pure and allocation-free; the stations' link threads run one per session.

/// How long a jump's samples must continue one another, with the accepted line silent, to be
/// taken as the sender's (s; module docs).
pub const PROBATION_S: f64 = 0.05;

/// A jump on probation: where it is, since when, how many.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    /// Extended sequence number of its newest sample.
    newest: u64,
    /// When its first and its latest sample arrived (s).
    since_s: f64,
    last_s: f64,
    count: u64,
}

/// What [`SequenceTracker::accept`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The newest so far (the first of a session included).
    Newest,
    /// Older than the newest (late, reordered or a duplicate): counted as received, not to act
    /// on as the newest state.
    Late,
    /// Further ahead or behind than the sender could be: refused, counted nowhere but
    /// [`SequenceTracker::refused`].
    Refused,
}

/// How far a sequence number may move (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JumpBound {
    /// The sender's rate (samples per second).
    pub rate_hz: f64,
    /// The most a sample's age at arrival may add to the window (s).
    pub max_age_s: f64,
    /// Slack (s of samples): jitter and packetisation.
    pub margin_s: f64,
}

/// One session's received sequence numbers (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceTracker {
    bound: JumpBound,
    /// First sequence number of the session, extended (cycles × 2³²).
    base: Option<u64>,
    /// Highest extended sequence number accepted.
    highest: u64,
    /// When the highest arrived (s) and its age then (s).
    highest_arrival_s: f64,
    highest_age_s: f64,
    received: u64,
    refused: u64,
    candidate: Option<Candidate>,
}

impl SequenceTracker {
    /// A tracker for a new session.
    #[must_use]
    pub fn new(bound: JumpBound) -> Self {
        Self {
            bound,
            base: None,
            highest: 0,
            highest_arrival_s: 0.0,
            highest_age_s: 0.0,
            received: 0,
            refused: 0,
            candidate: None,
        }
    }

    /// Forgets the session (a new handshake): the next sample starts counting afresh. The
    /// totals of the sessions before are the caller's to keep.
    pub fn reset(&mut self) {
        *self = Self::new(self.bound);
    }

    /// Takes sequence number `seq`, arrived at `now_s`, whose age bound at arrival is `age_s`
    /// (`None`: unknown, counted as zero).
    pub fn accept(&mut self, seq: u32, now_s: f64, age_s: Option<f64>) -> SeqVerdict {
        let age_s = age_s.unwrap_or(0.0).clamp(0.0, self.bound.max_age_s);
        let Some(base) = self.base else {
            // Extended numbers start one cycle up, so that a sample older than the first can
            // move the base back.
            let first = (1 << 32) + u64::from(seq);
            self.base = Some(first);
            self.highest = first;
            self.note_highest(now_s, age_s);
            self.received = 1;
            return SeqVerdict::Newest;
        };
        let window_s =
            (now_s - self.highest_arrival_s).max(0.0) + self.highest_age_s + self.bound.margin_s;
        let window = (window_s * self.bound.rate_hz)
            .ceil()
            .min(f64::from(u32::MAX / 4)) as u64;
        // The candidate extended numbers nearest to `seq` around the highest.
        let low = self.highest as u32;
        let forward = u64::from(seq.wrapping_sub(low));
        let backward = u64::from(low.wrapping_sub(seq));
        if forward != 0 && forward <= backward {
            if forward > window {
                return self.on_probation(self.highest + forward, now_s, age_s);
            }
            self.highest += forward;
            self.note_highest(now_s, age_s);
            self.received += 1;
            SeqVerdict::Newest
        } else {
            // Behind the highest (or equal: a duplicate); one older than the first moves the
            // base back, as it extends what was expected.
            if backward > window {
                self.refused += 1;
                return SeqVerdict::Refused;
            }
            self.base = Some(base.min(self.highest - backward));
            self.received += 1;
            SeqVerdict::Late
        }
    }

    /// A sample beyond the window at extended number `ext`: refused, unless it completes the
    /// probation of the jump it continues (module docs).
    fn on_probation(&mut self, ext: u64, now_s: f64, age_s: f64) -> SeqVerdict {
        let step = ((self.bound.margin_s * self.bound.rate_hz).ceil() as u64).max(1);
        // A candidate continues only in sequence and in time: no more than the margin apart.
        let continues = |c: &Candidate| now_s - c.last_s <= self.bound.margin_s;
        let c = match self.candidate {
            Some(c) if continues(&c) && ext > c.newest && ext - c.newest <= step => Candidate {
                newest: ext,
                last_s: now_s,
                count: c.count + 1,
                ..c
            },
            // Late within the candidate's line: neither breaks nor extends it.
            Some(c) if continues(&c) && ext <= c.newest && c.newest - ext <= step => c,
            _ => Candidate {
                newest: ext,
                since_s: now_s,
                last_s: now_s,
                count: 1,
            },
        };
        let silent_s = now_s - self.highest_arrival_s;
        if now_s - c.since_s >= PROBATION_S && silent_s >= PROBATION_S {
            self.candidate = None;
            self.highest = ext;
            self.note_highest(now_s, age_s);
            self.received += c.count;
            return SeqVerdict::Newest;
        }
        self.candidate = Some(c);
        self.refused += 1;
        SeqVerdict::Refused
    }

    fn note_highest(&mut self, now_s: f64, age_s: f64) {
        self.highest_arrival_s = now_s;
        self.highest_age_s = age_s;
    }

    /// Samples expected this session: extended highest − first + 1 (RFC 3550 A.3).
    #[must_use]
    pub fn expected(&self) -> u64 {
        self.base.map_or(0, |b| self.highest - b + 1)
    }

    /// Samples received this session (late and duplicate ones included).
    #[must_use]
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Samples lost this session: expected − received, at least zero.
    #[must_use]
    pub fn lost(&self) -> u64 {
        self.expected().saturating_sub(self.received)
    }

    /// Samples refused this session as out of any window (those of a jump that later passed
    /// its probation included).
    #[must_use]
    pub fn refused(&self) -> u64 {
        self.refused
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOUND: JumpBound = JumpBound {
        rate_hz: 10_000.0,
        max_age_s: 1.0,
        margin_s: 0.1,
    };

    #[test]
    fn reordered_samples_are_received_not_lost_and_gaps_are_lost() {
        let mut t = SequenceTracker::new(BOUND);
        let mut now = 0.0;
        // 0..1000 in order but every tenth pair swapped, and 500 never arrives.
        let mut order: Vec<u32> = (0..1000).filter(|&s| s != 500).collect();
        for k in (0..order.len() - 1).step_by(10) {
            order.swap(k, k + 1);
        }
        for seq in order {
            now += 1e-4;
            assert_ne!(t.accept(seq, now, Some(0.05)), SeqVerdict::Refused);
        }
        assert_eq!((t.expected(), t.received(), t.lost()), (1000, 999, 1));
    }

    #[test]
    fn a_forged_jump_is_refused_and_the_real_peer_goes_on() {
        let mut t = SequenceTracker::new(BOUND);
        for k in 0..100u32 {
            t.accept(k, f64::from(k) * 1e-4, Some(0.02));
        }
        assert_eq!(t.accept(99 + 1_000_000, 0.0100, None), SeqVerdict::Refused);
        assert_eq!(t.accept(100, 0.0100, Some(0.02)), SeqVerdict::Newest);
        assert_eq!((t.lost(), t.refused()), (0, 1));
        // Far behind is refused too.
        assert_eq!(
            t.accept(100u32.wrapping_sub(1_000_000), 0.0101, None),
            SeqVerdict::Refused
        );
    }

    #[test]
    fn a_jump_the_time_since_explains_is_accepted_across_the_wrap() {
        let mut t = SequenceTracker::new(BOUND);
        t.accept(u32::MAX - 5, 0.0, Some(0.0));
        // A 2 s outage: 20 000 periods later, 2 s later.
        assert_eq!(t.accept(19_994, 2.0, Some(0.0)), SeqVerdict::Newest);
        assert_eq!(t.expected(), 20_001);
        assert_eq!(t.lost(), 19_999);
        // Delay falling from 2 s to 10 ms: the sample that arrived was 2 s old, so the next
        // may be 2 s of samples ahead even though it arrives at once (capped at max_age_s: 1 s).
        let mut t = SequenceTracker::new(BOUND);
        t.accept(0, 10.0, Some(2.0));
        assert_eq!(t.accept(10_999, 10.0, Some(0.01)), SeqVerdict::Newest);
        let mut t = SequenceTracker::new(BOUND);
        t.accept(0, 10.0, Some(2.0));
        assert_eq!(t.accept(11_002, 10.0, Some(0.01)), SeqVerdict::Refused);
    }

    #[test]
    fn a_falling_delay_overtakes_its_backlog_and_is_taken_once_the_backlog_is_over() {
        let mut t = SequenceTracker::new(BOUND);
        // 2 s one way: sample k, sent at k × 0.1 ms, arrives 2 s later, 4 s old by its echo.
        for k in 0..20_000u32 {
            t.accept(k, f64::from(k) * 1e-4 + 2.0, Some(4.0));
        }
        // At 4 s the delay falls to 10 ms. What was sent before (up to seq 40 000) still
        // arrives 2 s late, until 6 s; what is sent after arrives 10 ms after it was sent.
        let mut taken_at = None;
        for step in 0..30_000u32 {
            let now = 4.0 + f64::from(step) * 1e-4;
            if step < 20_000 {
                let backlog = 20_000 + step;
                assert_ne!(
                    t.accept(backlog, now, Some(4.0)),
                    SeqVerdict::Refused,
                    "{backlog}"
                );
            }
            if step >= 100
                && t.accept(40_000 + step - 100, now, Some(0.02)) == SeqVerdict::Newest
                && taken_at.is_none()
            {
                taken_at = Some(now);
            }
        }
        // The backlog's last sample arrived at 5.9999 s; the fresh line is taken 50 ms later.
        let at = taken_at.expect("the fresh line was never taken");
        assert!((at - (5.9999 + PROBATION_S)).abs() < 2e-4, "taken at {at}");
        assert_eq!(
            t.lost(),
            0,
            "expected {} received {}",
            t.expected(),
            t.received()
        );
    }

    #[test]
    fn a_forged_stream_while_the_peer_sends_never_passes_probation() {
        let mut t = SequenceTracker::new(BOUND);
        for k in 0..20_000u32 {
            let now = f64::from(k) * 1e-4;
            assert_ne!(t.accept(k, now, Some(0.02)), SeqVerdict::Refused);
            // A forger streams its own line a million ahead, in step.
            assert_eq!(
                t.accept(1_000_000 + k, now, Some(0.02)),
                SeqVerdict::Refused
            );
        }
        assert_eq!(t.lost(), 0);
    }

    #[test]
    fn reset_starts_a_new_session() {
        let mut t = SequenceTracker::new(BOUND);
        t.accept(5_000, 0.0, None);
        t.accept(5_010, 0.001, None);
        assert_eq!(t.lost(), 9);
        t.reset();
        assert_eq!(t.accept(0, 0.002, None), SeqVerdict::Newest);
        assert_eq!((t.expected(), t.lost()), (1, 0));
    }
}
