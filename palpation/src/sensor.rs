//! The micro force sensor on the probe (FEMTO TOOLS FTS-10000 for the testis, Table 5.2;
//! FTS-100 for the seminiferous tubule, Table 5.6), simulated: the true reaction force plus
//! seeded white noise, through the sensor gain into an ADC of the table's bits, clipped at the
//! sensor's range.
//!
//! # How the tables are read
//!
//! - **Resolution** is quoted "at 10 Hz": the noise's standard deviation once the reading is
//!   averaged to a 10 Hz bandwidth. White noise sampled at `f_s` with standard deviation `σ`
//!   has `σ/√(f_s/2 / 10 Hz)` left in 10 Hz, so each sample carries
//!   `σ = resolution · √(f_s / 20 Hz)`: 11 µN per 10 kHz sample for the FTS-10000, 0.11 µN for
//!   the FTS-100.
//! - **The ADC** spans the sensor's range through its gain, `±range/gain` volts (±2 V for both
//!   sensors), in `2^bits` codes: one code is `2·range/2^bits`, 2.44 µN at 13 bits for the
//!   FTS-10000, 3.05 nN at 16 bits for the FTS-100. The noise is far above one code, so it
//!   dithers the quantisation and averaging recovers forces finer than a code.
//! - **The tip's stiffness** (6666.7 µN/µm) makes the probe deflect by `f/k_tip` under load:
//!   0.11 µm at a control testis's 0.73 mN, 0.02 % of a 500 µm push, and less for a tubule. It
//!   is not modelled: the probe's position is taken as the tissue's deformation.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// A micro force sensor's datasheet (Tables 5.2 and 5.6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSensorSpec {
    /// Noise standard deviation in a 10 Hz bandwidth (N).
    pub resolution_n: f64,
    /// The largest force measured either way (N).
    pub range_n: f64,
    /// Sensor gain (N/V).
    pub gain_n_per_v: f64,
    /// The ADC's resolution (bits).
    pub adc_bits: u32,
}

/// The bandwidth the tables quote the resolution in (Hz).
pub const RESOLUTION_BANDWIDTH_HZ: f64 = 10.0;

impl ForceSensorSpec {
    /// FEMTO TOOLS FTS-10000 with the 13-bit ADC of §5.2.2 (Table 5.2): 0.5 µN, ±10 mN,
    /// 5000 µN/V.
    pub const FTS_10000: Self = Self {
        resolution_n: 0.5e-6,
        range_n: 10e-3,
        gain_n_per_v: 5e-3,
        adc_bits: 13,
    };

    /// FEMTO TOOLS FTS-100 with the 16-bit LTC 1867 of §5.3.2 (Table 5.6): 0.005 µN, ±100 µN,
    /// 50 µN/V.
    pub const FTS_100: Self = Self {
        resolution_n: 0.005e-6,
        range_n: 100e-6,
        gain_n_per_v: 50e-6,
        adc_bits: 16,
    };

    /// One ADC code (N).
    #[must_use]
    pub fn adc_step_n(&self) -> f64 {
        2.0 * self.range_n / f64::from(1_u32 << self.adc_bits.min(31))
    }

    /// The noise on one sample taken every `period_s` (N; module docs).
    #[must_use]
    pub fn sample_noise_n(&self, period_s: f64) -> f64 {
        self.resolution_n * (1.0 / (period_s * 2.0 * RESOLUTION_BANDWIDTH_HZ)).sqrt()
    }

    /// Checks the datasheet, naming the first bad field.
    ///
    /// # Errors
    /// A non-positive or non-finite value, or ADC bits outside 1–24.
    pub fn validate(&self) -> Result<(), SensorError> {
        for (field, v) in [
            ("resolution_n", self.resolution_n),
            ("range_n", self.range_n),
            ("gain_n_per_v", self.gain_n_per_v),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SensorError::Field {
                    field,
                    reason: format!("{v} must be positive and finite"),
                });
            }
        }
        if !(1..=24).contains(&self.adc_bits) {
            return Err(SensorError::Field {
                field: "adc_bits",
                reason: format!("{} must be within 1–24", self.adc_bits),
            });
        }
        Ok(())
    }
}

/// A datasheet that cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    /// A field out of range.
    #[error("sensor.{field}: {reason}")]
    Field {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The sample period is not positive.
    #[error("sample period {0} s must be positive and finite")]
    Period(f64),
}

/// One reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceReading {
    /// The force the ADC reported (N), clipped to the range.
    pub force_n: f64,
    /// Whether the reading hit the end of the ADC's range: the true force may be larger.
    pub saturated: bool,
}

/// A simulated sensor sampled every control period.
#[derive(Debug, Clone)]
pub struct MicroForceSensor {
    spec: ForceSensorSpec,
    noise_n: f64,
    step_n: f64,
    max_code: f64,
    rng: Pcg64Mcg,
}

impl MicroForceSensor {
    /// The sensor of `spec`, sampled every `period_s`, its noise seeded with `seed`.
    ///
    /// # Errors
    /// A bad datasheet or period.
    pub fn new(spec: ForceSensorSpec, period_s: f64, seed: u64) -> Result<Self, SensorError> {
        spec.validate()?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(SensorError::Period(period_s));
        }
        let step_n = spec.adc_step_n();
        Ok(Self {
            spec,
            noise_n: spec.sample_noise_n(period_s),
            step_n,
            max_code: (spec.range_n / step_n).floor(),
            rng: Pcg64Mcg::seed_from_u64(seed),
        })
    }

    /// The datasheet.
    #[must_use]
    pub fn spec(&self) -> &ForceSensorSpec {
        &self.spec
    }

    /// Samples the sensor with `true_force_n` on its tip. A non-finite force reads as
    /// saturated at full scale (a broken input is never reported as a small force).
    pub fn read(&mut self, true_force_n: f64) -> ForceReading {
        let noise: f64 = StandardNormal.sample(&mut self.rng);
        let f = true_force_n + self.noise_n * noise;
        if !f.is_finite() {
            return ForceReading {
                force_n: self.max_code * self.step_n,
                saturated: true,
            };
        }
        let code = (f / self.step_n).round();
        let clipped = code.clamp(-self.max_code, self.max_code);
        ForceReading {
            force_n: clipped * self.step_n,
            saturated: clipped != code,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_sd(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        (
            m,
            (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
        )
    }

    #[test]
    fn the_tables_adc_steps_and_per_sample_noise() {
        let big = ForceSensorSpec::FTS_10000;
        assert!((big.adc_step_n() - 20e-3 / 8192.0).abs() < 1e-18);
        // 0.5 µN in 10 Hz is √500 times more in the 5 kHz a 10 kHz sample sees.
        assert!((big.sample_noise_n(1e-4) - 0.5e-6 * 500_f64.sqrt()).abs() < 1e-15);
        let small = ForceSensorSpec::FTS_100;
        assert!((small.adc_step_n() - 200e-6 / 65536.0).abs() < 1e-18);
    }

    #[test]
    fn readings_are_unbiased_with_the_specified_noise_and_seeded() {
        let spec = ForceSensorSpec::FTS_10000;
        let mut s = MicroForceSensor::new(spec, 1e-4, 3).unwrap();
        let r: Vec<f64> = (0..40_000).map(|_| s.read(0.73e-3).force_n).collect();
        let (m, sd) = mean_sd(&r);
        let expected_sd = spec.sample_noise_n(1e-4);
        // Mean within 4 standard errors, SD within 2 % (quantisation adds step²/12, 0.4 %).
        assert!((m - 0.73e-3).abs() < 4.0 * expected_sd / 200.0, "{m}");
        assert!(
            (sd / expected_sd - 1.0).abs() < 0.02,
            "{sd} against {expected_sd}"
        );
        // Averaged over 50 ms (a boxcar whose noise bandwidth is 1/(2 · 50 ms) = 10 Hz) the
        // noise is the resolution.
        let tenth: Vec<f64> = r.chunks(500).map(|c| mean_sd(c).0).collect();
        let (_, sd_10hz) = mean_sd(&tenth);
        assert!((sd_10hz / spec.resolution_n - 1.0).abs() < 0.3, "{sd_10hz}");
        let mut again = MicroForceSensor::new(spec, 1e-4, 3).unwrap();
        assert_eq!(again.read(0.73e-3).force_n, r[0]);
    }

    #[test]
    fn over_range_and_non_finite_forces_saturate() {
        let mut s = MicroForceSensor::new(ForceSensorSpec::FTS_100, 1e-4, 1).unwrap();
        let r = s.read(1e-3);
        assert!(
            r.saturated && r.force_n <= 100e-6 && r.force_n > 99.9e-6,
            "{r:?}"
        );
        let r = s.read(-1e-3);
        assert!(r.saturated && r.force_n < -99.9e-6, "{r:?}");
        assert!(s.read(f64::NAN).saturated);
        assert!(!s.read(50e-6).saturated);
        let bad = ForceSensorSpec {
            adc_bits: 0,
            ..ForceSensorSpec::FTS_100
        };
        assert!(matches!(
            MicroForceSensor::new(bad, 1e-4, 1),
            Err(SensorError::Field {
                field: "adc_bits",
                ..
            })
        ));
        assert!(MicroForceSensor::new(ForceSensorSpec::FTS_100, 0.0, 1).is_err());
    }
}
