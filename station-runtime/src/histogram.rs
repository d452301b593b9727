//! An allocation-free histogram of durations for the control loop's timing (period, lateness,
//! step time): log-linear buckets — 16 per power of two from 16 ns up, so any recorded value
//! is known to within 1/16 (6.25 %) — in a fixed inline array. Recording is a few integer
//! operations; quantiles are read outside the loop.

/// Sub-buckets per power of two.
const SUB_BITS: u32 = 4;
const SUB: usize = 1 << SUB_BITS;
/// Powers of two covered above the linear range: up to 2⁴⁰ ns (18 min).
const OCTAVES: usize = 40 - SUB_BITS as usize;
const BUCKETS: usize = SUB + OCTAVES * SUB;

/// A duration histogram in nanoseconds.
#[derive(Debug, Clone)]
pub struct DurationHistogram {
    counts: [u64; BUCKETS],
    total: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Default for DurationHistogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket(ns: u64) -> usize {
    if ns < SUB as u64 {
        return ns as usize;
    }
    let msb = 63 - ns.leading_zeros(); // ≥ SUB_BITS
    let octave = (msb - SUB_BITS) as usize;
    let sub = ((ns >> (msb - SUB_BITS)) as usize) & (SUB - 1);
    (SUB + octave * SUB + sub).min(BUCKETS - 1)
}

/// The largest value a bucket holds.
fn upper_bound_ns(index: usize) -> u64 {
    if index < SUB {
        return index as u64;
    }
    let octave = (index - SUB) / SUB;
    let sub = ((index - SUB) % SUB) as u64;
    let shift = octave as u32;
    ((SUB as u64 + sub + 1) << shift) - 1
}

impl DurationHistogram {
    /// An empty histogram.
    #[must_use]
    pub fn new() -> Self {
        Self {
            counts: [0; BUCKETS],
            total: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// Records one duration.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket(ns)] += 1;
        self.total += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// Durations recorded.
    #[must_use]
    pub fn count(&self) -> u64 {
        self.total
    }

    /// The largest recorded duration (exact).
    #[must_use]
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The mean (exact), 0 when empty.
    #[must_use]
    pub fn mean_ns(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.total as f64
        }
    }

    /// The `q` quantile (0–1): the upper bound of the bucket holding it (at most 6.25 % above
    /// the true value, never above the maximum); 0 when empty.
    #[must_use]
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return upper_bound_ns(i).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// How many recorded durations exceeded `ns` (to bucket precision).
    #[must_use]
    pub fn count_above(&self, ns: u64) -> u64 {
        let b = bucket(ns);
        self.counts[b + 1..].iter().sum()
    }

    /// Clears it.
    pub fn reset(&mut self) {
        *self = Self::new();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_lands_in_a_bucket_whose_bound_is_within_one_sixteenth() {
        for ns in (0..100_000_u64)
            .chain((1..40).map(|s| 1_u64 << s))
            .chain([u64::MAX / 2])
        {
            let b = bucket(ns);
            let hi = upper_bound_ns(b);
            if b < BUCKETS - 1 {
                assert!(hi >= ns, "{ns} above its bucket's bound {hi}");
                assert!((hi - ns) as f64 <= ns as f64 / 16.0 + 1.0, "{ns} → {hi}");
            }
            if b > 0 {
                assert!(upper_bound_ns(b - 1) < ns.max(1), "{ns} belongs lower");
            }
        }
    }

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = DurationHistogram::new();
        for ns in 1..=10_000_u64 {
            h.record(ns * 10); // 10 ns … 100 µs, uniform
        }
        assert_eq!(h.count(), 10_000);
        assert_eq!(h.max_ns(), 100_000);
        assert!((h.mean_ns() - 50_005.0).abs() < 1e-9);
        for (q, exact) in [(0.5, 50_000.0), (0.99, 99_000.0), (0.999, 99_900.0)] {
            let got = h.quantile_ns(q) as f64;
            assert!(
                got >= exact && got <= exact * 1.0625 + 1.0,
                "q{q}: {got} vs {exact}"
            );
        }
        assert_eq!(h.quantile_ns(1.0), 100_000);
        assert!((h.count_above(90_000) as i64 - 1_000).abs() <= 70);
        h.reset();
        assert_eq!((h.count(), h.quantile_ns(0.5)), (0, 0));
    }
}
