//! Tracking metrics of a trial, computed the same way for virtual-time trials
//! ([`crate::trial`]) and for live trials from the two stations' recordings
//! ([`from_recordings`]), so the two can be compared.
//!
//! Over the analysed window (after `settle_s`, which covers the first arrival and alignment):
//! - `position_rms_error_m`: RMS of `q_m(t) − α q_s(t)` (true positions, same instant);
//! - `position_rms_error_aligned_m`: the same with the master shifted by the lag `τ` (0–400 ms,
//!   1 ms steps) that minimises it, `q_m(t − τ) − α q_s(t)`: what is left once the pure
//!   transport delay is forgiven; `alignment_delay_s` is that `τ`;
//! - `motion_amplitude_m`: half the master's peak-to-peak travel;
//! - `force_rms_error_n`: RMS of `f_m + β f_s` (the stations' estimates, same instant);
//! - `force_rms_error_aligned_n`: the same with the slave's force shifted by the lag that
//!   minimises it, `f_m(t) + β f_s(t − τ_f)` (the force travels from slave to master), and
//!   `force_rms_error_normalised`: that divided by the RMS of `β f_s` (0 is perfect, 1 is as bad
//!   as feeling nothing);
//! - `peak_operator_force_n`: the largest `|f_m|`, what the operator's hand pushes;
//! - `transmitted_stiffness_n_per_m` and `environment_stiffness_n_per_m`: least-squares slopes
//!   of `|f_m|` over `q_m` and of the contact force over `q_s`, on the samples in contact
//!   (contact force above 10 mN), or `None` with fewer than 100 such samples. With position
//!   scaling α (`q_m = α q_s`) and force scaling β (`f_m = −β f_s`), a transparent channel
//!   shows `β/α` times the environment's;
//!   [`TrackingMetrics::stiffness_ratio`] divides that out;
//! - `peak_tip_force_n`: the largest true contact force;
//! - growth: the aligned tracking error's RMS over the last quarter at most twice that over
//!   the second quarter plus 1 % of the amplitude (a growing oscillation fails it).

use recording::read::{JsonObject, Recording};
use serde::Serialize;

/// Largest lag searched for the aligned error (s): beyond the one-way delay of the longest
/// named profile (`analog-1`, 390 ms plus a Pareto tail). The search also stays below one
/// period of the operator's motion ([`TrackingSeries::metrics`]): a periodic motion aligns
/// as well one period later, so a longer search reports that alias as the lag.
const MAX_ALIGNMENT_S: f64 = 1.0;
/// A sample is in contact above this true contact force (N).
const CONTACT_N: f64 = 0.01;
/// Fewest samples in contact a stiffness is estimated from.
const MIN_CONTACT_SAMPLES: usize = 100;

/// The 1 kHz record a trial's metrics come from (module docs).
#[derive(Debug, Clone, Default)]
pub struct TrackingSeries {
    q_m: Vec<f64>,
    q_s: Vec<f64>,
    f_m: Vec<f64>,
    beta_f_s: Vec<f64>,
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
    /// RMS of `f_m(t) + β f_s(t − τ_f)` at the best `τ_f` (N).
    pub force_rms_aligned_n: f64,
    /// That RMS over the RMS of `β f_s` (0 when the slave felt nothing).
    pub force_rms_normalised: f64,
    /// Largest `|f_m|` (N).
    pub peak_operator_force_n: f64,
    /// Slope of `|f_m|` over `q_m` in contact (N/m).
    pub transmitted_stiffness_n_per_m: Option<f64>,
    /// Slope of the contact force over `q_s` in contact (N/m).
    pub environment_stiffness_n_per_m: Option<f64>,
    /// Largest true contact force (N).
    pub peak_contact_n: f64,
    /// The late aligned error is at most twice the early one plus 1 % of the amplitude.
    pub growth_ok: bool,
}

impl TrackingMetrics {
    /// The transmitted stiffness over what a transparent channel with scalings `alpha`, `beta`
    /// shows of the environment's (`β k_e / α`): 1 is transparent, below 1 feels softer.
    #[must_use]
    pub fn stiffness_ratio(&self, alpha: f64, beta: f64) -> Option<f64> {
        match (
            self.transmitted_stiffness_n_per_m,
            self.environment_stiffness_n_per_m,
        ) {
            (Some(t), Some(e)) if e > 0.0 && beta > 0.0 => Some(t * alpha / (beta * e)),
            _ => None,
        }
    }
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0_usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// The RMS of `pair(a[i], b[i])` over the shorter slice, summed in four lanes so that the
/// compiler can vectorise the lag search's inner loop (one running sum is a dependency chain).
fn rms_of_pairs(a: &[f64], b: &[f64], pair: &impl Fn(f64, f64) -> f64) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut lanes = [0.0; 4];
    for (a, b) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
        for k in 0..4 {
            let v = pair(a[k], b[k]);
            lanes[k] += v * v;
        }
    }
    let tail = n - n % 4;
    let rest: f64 = a[tail..]
        .iter()
        .zip(&b[tail..])
        .map(|(&a, &b)| pair(a, b).powi(2))
        .sum();
    let sum = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]) + rest;
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

impl TrackingSeries {
    /// Room for `n` samples.
    #[must_use]
    pub fn with_capacity(n: usize) -> Self {
        Self {
            q_m: Vec::with_capacity(n),
            q_s: Vec::with_capacity(n),
            f_m: Vec::with_capacity(n),
            beta_f_s: Vec::with_capacity(n),
            contact: Vec::with_capacity(n),
        }
    }

    /// One sample: true positions, the master's force estimate `f_m`, the slave's scaled by the
    /// force scaling (`β f_s`), the true contact force.
    pub fn push(&mut self, q_m: f64, q_s: f64, f_m: f64, beta_f_s: f64, contact: f64) {
        self.q_m.push(q_m);
        self.q_s.push(q_s);
        self.f_m.push(f_m);
        self.beta_f_s.push(beta_f_s);
        self.contact.push(contact);
    }

    /// The lag (samples) in `0..=max_lag` minimising the RMS of `pair(lagged[i − lag], x[i])`
    /// over `i` in `max_lag..n`, and that RMS. Slices rather than indices, so that the inner
    /// loop, which runs `n × max_lag` times per trial, has no bounds checks.
    fn best_lag(
        lagged: &[f64],
        x: &[f64],
        max_lag: usize,
        pair: impl Fn(f64, f64) -> f64,
    ) -> (usize, f64) {
        let n = x.len().min(lagged.len());
        let max_lag = max_lag.min(n);
        let x = &x[max_lag..n];
        (0..=max_lag)
            .map(|lag| {
                let lagged = &lagged[max_lag - lag..n - lag];
                (lag, rms_of_pairs(lagged, x, &pair))
            })
            .fold(
                (0, f64::INFINITY),
                |best, c| if c.1 < best.1 { c } else { best },
            )
    }

    /// Least-squares slope of `y` over `x` on the samples in contact (module docs).
    fn contact_slope(&self, x: &[f64], y: impl Fn(usize) -> f64) -> Option<f64> {
        let in_contact: Vec<usize> = (0..self.contact.len())
            .filter(|&i| self.contact[i].abs() > CONTACT_N)
            .collect();
        if in_contact.len() < MIN_CONTACT_SAMPLES {
            return None;
        }
        let n = in_contact.len() as f64;
        let mx = in_contact.iter().map(|&i| x[i]).sum::<f64>() / n;
        let my = in_contact.iter().map(|&i| y(i)).sum::<f64>() / n;
        let (sxy, sxx) = in_contact.iter().fold((0.0, 0.0), |(sxy, sxx), &i| {
            let dx = x[i] - mx;
            (sxy + dx * (y(i) - my), sxx + dx * dx)
        });
        (sxx > 0.0).then(|| sxy / sxx)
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

    /// The metrics, for samples `step_s` apart, position scaling `alpha`, and an operator
    /// motion of period `motion_period_s` (the lag is searched below it; `f64::INFINITY` for
    /// a motion that does not repeat).
    #[must_use]
    pub fn metrics(&self, alpha: f64, step_s: f64, motion_period_s: f64) -> TrackingMetrics {
        let n = self.q_m.len();
        let search_s = MAX_ALIGNMENT_S.min(motion_period_s);
        let max_lag = ((search_s / step_s) as usize).min(n / 2);
        // Compare every lag on the same samples (those at or after the largest lag).
        let (best_lag, aligned) =
            Self::best_lag(&self.q_m, &self.q_s, max_lag, |q_m, q_s| q_m - alpha * q_s);
        let (_, force_aligned) =
            Self::best_lag(&self.beta_f_s, &self.f_m, max_lag, |beta_f_s, f_m| {
                f_m + beta_f_s
            });
        let slave_force_rms = rms(self.beta_f_s.iter().copied());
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
            force_rms_n: rms((0..n).map(|i| self.f_m[i] + self.beta_f_s[i])),
            force_rms_aligned_n: if force_aligned.is_finite() {
                force_aligned
            } else {
                0.0
            },
            force_rms_normalised: if slave_force_rms > 0.0 && force_aligned.is_finite() {
                force_aligned / slave_force_rms
            } else {
                0.0
            },
            peak_operator_force_n: self.f_m.iter().fold(0.0, |p, &f| p.max(f.abs())),
            transmitted_stiffness_n_per_m: self
                .contact_slope(&self.q_m, |i| self.f_m[i].abs())
                .map(f64::abs),
            environment_stiffness_n_per_m: self
                .contact_slope(&self.q_s, |i| self.contact[i].abs())
                .map(f64::abs),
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
    motion_period_s: f64,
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
            f_m,
            beta * f_s,
            field(s, "contact_force_n").unwrap_or(0.0),
        );
        t += 1_000_000;
    }
    Ok(series.metrics(alpha, 1e-3, motion_period_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sinusoidal master, a slave that follows it `lag` samples late (scaled by α), a contact
    /// of stiffness `k_e` on the slave's positive side, and a master that feels the slave's force
    /// `force_lag` samples late (scaled by β): the closed form every metric must recover.
    fn series(alpha: f64, beta: f64, k_e: f64, lag: usize, force_lag: usize) -> TrackingSeries {
        let n = 4_000;
        let q_m: Vec<f64> = (0..n)
            .map(|i| 1e-3 * (2.0 * std::f64::consts::PI * i as f64 * 1e-3).sin())
            .collect();
        let q_s: Vec<f64> = (0..n)
            .map(|i| if i >= lag { q_m[i - lag] / alpha } else { 0.0 })
            .collect();
        let contact: Vec<f64> = q_s.iter().map(|q| k_e * q.max(0.0)).collect();
        // The slave's RFOB reports the force the tip exerts: −contact.
        let beta_f_s: Vec<f64> = contact.iter().map(|c| -beta * c).collect();
        let mut s = TrackingSeries::with_capacity(n);
        for i in 0..n {
            let f_m = if i >= force_lag {
                -beta_f_s[i - force_lag]
            } else {
                0.0
            };
            s.push(q_m[i], q_s[i], f_m, beta_f_s[i], contact[i]);
        }
        s
    }

    #[test]
    fn the_lag_search_stays_below_one_motion_period_so_it_does_not_report_an_alias() {
        // The probe's 1.4 Hz motion (period 0.714 s) delayed 11 ms, with a little noise so
        // that no lag fits exactly: searched up to 1 s, one period later fits about as well.
        let n = 8_000;
        let period_s = 1.0 / 1.4;
        let mut noise = 0x9e37_79b9_u64;
        let mut s = TrackingSeries::with_capacity(n);
        let q = |i: usize| 1e-3 * (2.0 * std::f64::consts::PI * 1.4 * i as f64 * 1e-3).sin();
        for i in 0..n {
            noise = noise
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            let e = 1e-6 * ((noise >> 33) as f64 / f64::from(1_u32 << 31) - 0.5);
            let q_s = if i >= 11 { q(i - 11) } else { 0.0 };
            s.push(q(i), q_s + e, 0.0, 0.0, 0.0);
        }
        let m = s.metrics(1.0, 1e-3, period_s);
        assert!((m.lag_s - 0.011).abs() < 1e-9, "{m:?}");
        assert!(m.aligned_rms_m < 1e-6, "{m:?}");
    }

    #[test]
    fn a_pure_transport_delay_is_forgiven_by_the_aligned_errors() {
        let (alpha, beta) = (2.0, 0.5);
        let m = series(alpha, beta, 500.0, 50, 50).metrics(alpha, 1e-3, f64::INFINITY);
        assert!((m.lag_s - 0.050).abs() < 1e-12, "{m:?}");
        assert!(m.aligned_rms_m < 1e-12, "{m:?}");
        assert!(m.raw_rms_m > 1e-4, "the raw error sees the delay: {m:?}");
        assert!(
            m.force_rms_aligned_n < 1e-12 && m.force_rms_normalised < 1e-9,
            "{m:?}"
        );
        assert!(m.force_rms_n > 1e-3, "{m:?}");
        assert!(
            (m.peak_operator_force_n - beta * 500.0 * 1e-3 / alpha).abs() < 1e-6,
            "{m:?}"
        );
    }

    #[test]
    fn a_transparent_channel_transmits_the_environments_stiffness() {
        let (alpha, beta, k_e) = (2.0, 0.5, 500.0);
        let m = series(alpha, beta, k_e, 0, 0).metrics(alpha, 1e-3, f64::INFINITY);
        let e = m.environment_stiffness_n_per_m.unwrap();
        assert!((e - k_e).abs() < 1e-6 * k_e, "{m:?}");
        assert!(
            (m.stiffness_ratio(alpha, beta).unwrap() - 1.0).abs() < 1e-6,
            "{m:?}"
        );
        // Free motion has no contact, so no stiffness.
        let free = series(alpha, beta, 0.0, 0, 0).metrics(alpha, 1e-3, f64::INFINITY);
        assert_eq!(free.transmitted_stiffness_n_per_m, None);
        assert_eq!(free.stiffness_ratio(alpha, beta), None);
    }
}
