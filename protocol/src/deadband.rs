//! Perceptual deadband coding for haptic data (Weber's law, as the haptic codecs of
//! IEEE 1918.1.1-2024 use it):
//! a sample is sent only when some axis has left the band of a Weber fraction `k` around what
//! the receiver is showing (with an absolute floor near zero, where `k·|x|` vanishes), or when
//! the heartbeat interval has passed. The receiver reconstructs between updates by holding the
//! last value (zero-order hold) or extrapolating linearly from the last two (predictive). The
//! encoder runs the receiver's reconstruction itself, so the band holds for either mode.
//!
//! Fixed-size state: encoding and reconstruction allocate nothing.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::message::MAX_DOF;

/// Deadband parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeadbandParams {
    /// Weber fraction `k` (e.g. 0.1 for 10 %).
    pub weber_fraction: f64,
    /// Absolute threshold near zero (same unit as the values).
    pub floor: f64,
    /// Longest time without a transmission (ns).
    pub max_interval_ns: u64,
}

/// Bad deadband parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DeadbandError {
    /// `k` outside (0, 1).
    #[error("weber_fraction must be in (0, 1)")]
    WeberFraction,
    /// A negative or non-finite floor.
    #[error("floor must be finite and not negative")]
    Floor,
    /// More axes than [`MAX_DOF`].
    #[error("at most {MAX_DOF} axes")]
    TooManyAxes,
}

impl DeadbandParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// [`DeadbandError`] for the first bad field.
    pub fn validate(&self) -> Result<(), DeadbandError> {
        if !(self.weber_fraction > 0.0 && self.weber_fraction < 1.0) {
            return Err(DeadbandError::WeberFraction);
        }
        if !(self.floor.is_finite() && self.floor >= 0.0) {
            return Err(DeadbandError::Floor);
        }
        Ok(())
    }

    /// The threshold around a transmitted value `x`: `max(k |x|, floor)`.
    #[must_use]
    pub fn threshold(&self, x: f64) -> f64 {
        (self.weber_fraction * x.abs()).max(self.floor)
    }
}

/// Decides which samples to send.
#[derive(Debug, Clone, Copy)]
pub struct DeadbandEncoder {
    params: DeadbandParams,
    dof: usize,
    receiver: DeadbandDecoder,
    last_ns: Option<u64>,
    offered: u64,
    sent: u64,
}

impl DeadbandEncoder {
    /// An encoder for `dof` axes whose receiver reconstructs with `mode`.
    ///
    /// # Errors
    /// Bad parameters or too many axes.
    pub fn new(
        params: DeadbandParams,
        dof: usize,
        mode: Reconstruction,
    ) -> Result<Self, DeadbandError> {
        params.validate()?;
        if dof > MAX_DOF {
            return Err(DeadbandError::TooManyAxes);
        }
        Ok(Self {
            params,
            dof,
            receiver: DeadbandDecoder::new(mode, dof),
            last_ns: None,
            offered: 0,
            sent: 0,
        })
    }

    /// Whether to send `values` at `now_ns`; if so, the receiver's model is updated with them.
    pub fn should_send(&mut self, values: &[f64], now_ns: u64) -> bool {
        self.offered += 1;
        let n = self.dof.min(values.len());
        let due = self
            .last_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.params.max_interval_ns);
        let mut shown = [0.0; MAX_DOF];
        self.receiver.value_at(now_ns, &mut shown[..n]);
        let moved = values[..n]
            .iter()
            .zip(&shown[..n])
            .any(|(x, shown)| (x - shown).abs() > self.params.threshold(*shown));
        if due || moved {
            self.receiver.on_update(&values[..n], now_ns);
            self.last_ns = Some(now_ns);
            self.sent += 1;
        }
        due || moved
    }

    /// Samples offered and sent.
    #[must_use]
    pub fn counts(&self) -> (u64, u64) {
        (self.offered, self.sent)
    }

    /// The fraction of samples not sent.
    #[must_use]
    pub fn reduction(&self) -> f64 {
        if self.offered == 0 {
            0.0
        } else {
            1.0 - self.sent as f64 / self.offered as f64
        }
    }
}

/// How the receiver fills in between updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reconstruction {
    /// Hold the last value.
    ZeroOrderHold,
    /// Extrapolate linearly from the last two updates.
    Predictive,
}

/// Rebuilds a signal from deadband updates.
#[derive(Debug, Clone, Copy)]
pub struct DeadbandDecoder {
    mode: Reconstruction,
    dof: usize,
    last: [f64; MAX_DOF],
    last_ns: Option<u64>,
    slope_per_ns: [f64; MAX_DOF],
}

impl DeadbandDecoder {
    /// A decoder for `dof` axes (clamped to [`MAX_DOF`]).
    #[must_use]
    pub fn new(mode: Reconstruction, dof: usize) -> Self {
        Self {
            mode,
            dof: dof.min(MAX_DOF),
            last: [0.0; MAX_DOF],
            last_ns: None,
            slope_per_ns: [0.0; MAX_DOF],
        }
    }

    /// An update arrived.
    pub fn on_update(&mut self, values: &[f64], t_ns: u64) {
        let n = self.dof.min(values.len());
        if let Some(t0) = self.last_ns.filter(|&t0| t_ns > t0) {
            let dt = (t_ns - t0) as f64;
            for ((slope, new), old) in self.slope_per_ns[..n]
                .iter_mut()
                .zip(&values[..n])
                .zip(&self.last[..n])
            {
                *slope = (new - old) / dt;
            }
        }
        self.last[..n].copy_from_slice(&values[..n]);
        self.last_ns = Some(t_ns);
    }

    /// The reconstructed values at `t_ns`, written into `out`.
    pub fn value_at(&self, t_ns: u64, out: &mut [f64]) {
        let n = self.dof.min(out.len());
        let dt = self
            .last_ns
            .map_or(0.0, |t0| t_ns.saturating_sub(t0) as f64);
        for ((o, last), slope) in out[..n]
            .iter_mut()
            .zip(&self.last[..n])
            .zip(&self.slope_per_ns[..n])
        {
            *o = match self.mode {
                Reconstruction::ZeroOrderHold => *last,
                Reconstruction::Predictive => last + slope * dt,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sends_on_weber_steps_floor_and_heartbeat() {
        let p = DeadbandParams {
            weber_fraction: 0.1,
            floor: 0.01,
            max_interval_ns: 100_000_000,
        };
        let mut e = DeadbandEncoder::new(p, 1, Reconstruction::ZeroOrderHold).unwrap();
        assert!(e.should_send(&[1.0], 0)); // first
        assert!(!e.should_send(&[1.09], 1)); // within 10 %
        assert!(e.should_send(&[1.11], 2));
        assert!(!e.should_send(&[1.2], 3)); // 1.2 is within 10 % of 1.11
        assert!(e.should_send(&[1.2], 100_000_002)); // heartbeat
        let mut z = DeadbandEncoder::new(p, 1, Reconstruction::ZeroOrderHold).unwrap();
        assert!(z.should_send(&[0.0], 0));
        assert!(!z.should_send(&[0.009], 1)); // floor
        assert!(z.should_send(&[0.011], 2));
        assert!(
            DeadbandEncoder::new(
                DeadbandParams {
                    weber_fraction: 0.0,
                    ..p
                },
                1,
                Reconstruction::Predictive
            )
            .is_err()
        );
    }

    #[test]
    fn predictive_reconstruction_extrapolates() {
        let mut d = DeadbandDecoder::new(Reconstruction::Predictive, 1);
        d.on_update(&[1.0], 0);
        d.on_update(&[2.0], 10);
        let mut out = [0.0];
        d.value_at(15, &mut out);
        assert!((out[0] - 2.5).abs() < 1e-12);
        let mut h = DeadbandDecoder::new(Reconstruction::ZeroOrderHold, 1);
        h.on_update(&[2.0], 10);
        h.value_at(15, &mut out);
        assert_eq!(out[0], 2.0);
    }
}
