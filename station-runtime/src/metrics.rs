//! Tracking metrics of a trial, computed the same way for virtual-time trials
//! ([`crate::sim`]) and for live trials from the two stations' recordings
//! ([`from_recordings`]), so the two can be compared.
//!
//! Over the analysed window (after `settle_s`, which covers the first arrival and alignment):
//! - `position_rms_error_m`: RMS of `q_m(t) − α q_s(t)` (true positions, same instant);
//! - `position_rms_error_aligned_m`: the same with the master shifted by the lag `τ` (0–400 ms,
//!   1 ms steps) that minimises it, `q_m(t − τ) − α q_s(t)`: what is left once the pure
//!   transport delay is forgiven; `alignment_delay_s` is that `τ`;
//! - `motion_amplitude_m`: half the master's peak-to-peak travel;
//! - `force_rms_error_n`: RMS of `f_m + β f_s` (the stations' estimates, same instant);
//! - `peak_tip_force_n`: the largest true contact force;
//! - growth: the aligned tracking error's RMS over the last quarter at most twice that over
//!   the second quarter plus 1 % of the amplitude (a growing oscillation fails it).

use recording::read::{JsonObject, Recording};
use serde::Serialize;

/// Largest lag searched for the aligned error (s).
const MAX_ALIGNMENT_S: f64 = 0.4;

/// The 1 kHz record a trial's metrics come from (module docs).
#[derive(Debug, Clone, Default)]
pub struct TrackingSeries {
    q_m: Vec<f64>,
    q_s: Vec<f64>,
    force_sum: Vec<f64>,
    contact: Vec<f64>,
}

/// What a [`TrackingSeries`] measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackingMetrics {
    /// RMS of `q_m − α q_s` (m).
    pub raw_rms_m: f64,
    /// RMS of `q_m(t − τ) − α q_s(t)` at the best `τ` (m).
    pub aligned_rms_m: f64,
    /// That `τ` (s).
    pub lag_s: f64,
    /// Half the master's peak-to-peak travel (m).
    pub amplitude_m: f64,
    /// RMS of `f_m + β f_s` (N).
    pub force_rms_n: f64,
    /// Largest true contact force (N).
    pub peak_contact_n: f64,
    /// The late aligned error is at most twice the early one plus 1 % of the amplitude.
    pub growth_ok: bool,
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0_usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

impl TrackingSeries {
    /// Room for `n` samples.
    #[must_use]
    pub fn with_capacity(n: usize) -> Self {
        Self {
            q_m: Vec::with_capacity(n),
            q_s: Vec::with_capacity(n),
            force_sum: Vec::with_capacity(n),
            contact: Vec::with_capacity(n),
        }
    }

    /// One sample: true positions, `f_m + β f_s`, true contact force.
    pub fn push(&mut self, q_m: f64, q_s: f64, force_sum: f64, contact: f64) {
        self.q_m.push(q_m);
        self.q_s.push(q_s);
        self.force_sum.push(force_sum);
        self.contact.push(contact);
    }

    /// `q_m(i − lag) − α q_s(i)` for i in `range`.
    fn errors(
        &self,
        alpha: f64,
        lag: usize,
        range: std::ops::Range<usize>,
    ) -> impl Iterator<Item = f64> + '_ {
        range
            .filter(move |&i| i >= lag)
            .map(move |i| self.q_m[i - lag] - alpha * self.q_s[i])
    }

    /// The metrics, for samples `step_s` apart and position scaling `alpha`.
    #[must_use]
    pub fn metrics(&self, alpha: f64, step_s: f64) -> TrackingMetrics {
        let n = self.q_m.len();
        let max_lag = ((MAX_ALIGNMENT_S / step_s) as usize).min(n / 2);
        // Compare every lag on the same samples (those at or after the largest lag).
        let (best_lag, aligned) = (0..=max_lag)
            .map(|lag| (lag, rms(self.errors(alpha, lag, max_lag..n))))
            .fold(
                (0, f64::INFINITY),
                |best, c| if c.1 < best.1 { c } else { best },
            );
        let (lo, hi) = self
            .q_m
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &q| {
                (lo.min(q), hi.max(q))
            });
        let amplitude = if n == 0 { 0.0 } else { (hi - lo) / 2.0 };
        let quarter = n / 4;
        let second = rms(self.errors(alpha, best_lag, quarter..2 * quarter));
        let last = rms(self.errors(alpha, best_lag, 3 * quarter..n));
        TrackingMetrics {
            raw_rms_m: rms(self.errors(alpha, 0, 0..n)),
            aligned_rms_m: if aligned.is_finite() { aligned } else { 0.0 },
            lag_s: best_lag as f64 * step_s,
            amplitude_m: amplitude,
            force_rms_n: rms(self.force_sum.iter().copied()),
            peak_contact_n: self.contact.iter().fold(0.0, |p, &c| p.max(c.abs())),
            growth_ok: last.is_finite() && last <= 2.0 * second + 0.01 * amplitude,
        }
    }
}

fn field(o: &JsonObject, key: &str) -> Option<f64> {
    o.get(key).and_then(serde_json::Value::as_f64)
}

/// The metrics of a live trial from its master's and slave's recordings, made on one host (their
/// `time_ns` share `CLOCK_MONOTONIC`): both resampled every millisecond from `settle_s` after
/// the later of their first engaged periods to the earlier of their ends. True positions when
/// the devices are simulated, sensed positions otherwise.
///
/// # Errors
/// The recordings do not overlap while engaged, or lack a field.
pub fn from_recordings(
    master: &Recording,
    slave: &Recording,
    alpha: f64,
    beta: f64,
    settle_s: f64,
) -> Result<TrackingMetrics, String> {
    let times = |r: &Recording| -> Result<Vec<u64>, String> {
        r.periods
            .iter()
            .map(|p| {
                p.get("time_ns")
                    .and_then(serde_json::Value::as_u64)
                    .ok_or_else(|| "a period without time_ns".to_owned())
            })
            .collect()
    };
    let (tm, ts) = (times(master)?, times(slave)?);
    let engaged = |r: &Recording, t: &[u64]| {
        r.periods
            .iter()
            .position(|p| p["state"] == "engaged")
            .map(|i| t[i])
    };
    let start = engaged(master, &tm)
        .zip(engaged(slave, &ts))
        .map(|(a, b)| a.max(b) + (settle_s * 1e9) as u64)
        .ok_or("one station never engaged")?;
    let end = tm
        .last()
        .zip(ts.last())
        .map(|(a, b)| *a.min(b))
        .ok_or("an empty recording")?;
    if end <= start + 10_000_000 {
        return Err("the recordings overlap for less than 10 ms after settling".into());
    }
    let position = |o: &JsonObject| field(o, "true_position_m").or_else(|| field(o, "position_m"));
    let mut series = TrackingSeries::with_capacity(((end - start) / 1_000_000) as usize + 1);
    let (mut i, mut j) = (0, 0);
    let mut t = start;
    while t <= end {
        while i + 1 < tm.len() && tm[i + 1] <= t {
            i += 1;
        }
        while j + 1 < ts.len() && ts[j + 1] <= t {
            j += 1;
        }
        let (m, s) = (&master.periods[i], &slave.periods[j]);
        let q_m = position(m).ok_or("master period without a position")?;
        let q_s = position(s).ok_or("slave period without a position")?;
        let f_m = field(m, "force_n").ok_or("master period without force_n")?;
        let f_s = field(s, "force_n").ok_or("slave period without force_n")?;
        series.push(
            q_m,
            q_s,
            f_m + beta * f_s,
            field(s, "contact_force_n").unwrap_or(0.0),
        );
        t += 1_000_000;
    }
    Ok(series.metrics(alpha, 1e-3))
}
