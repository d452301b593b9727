//! The control sample period. The thesis samples every controller at 0.1 ms (Table 4.3); every
//! discrete-time element here is built for an explicit period so that a station running at a
//! different (measured) rate discretises its observers for the rate it actually has.

use serde::{Deserialize, Serialize};

use crate::error::{DesignError, positive};

/// A validated control sample period in seconds (finite, strictly positive).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct SamplePeriod(f64);

impl SamplePeriod {
    /// The thesis's 0.1 ms (10 kHz).
    pub const THESIS: SamplePeriod = SamplePeriod(1.0e-4);

    /// A period of `seconds`, which must be finite and positive.
    ///
    /// # Errors
    /// [`DesignError::NotPositive`] or [`DesignError::NotFinite`] for an unusable value.
    pub fn from_secs(seconds: f64) -> Result<Self, DesignError> {
        positive("sample_period_s", seconds).map(Self)
    }

    /// The period in seconds.
    #[must_use]
    pub fn as_secs(self) -> f64 {
        self.0
    }

    /// The sample rate in hertz.
    #[must_use]
    pub fn rate_hz(self) -> f64 {
        1.0 / self.0
    }
}

impl Default for SamplePeriod {
    fn default() -> Self {
        Self::THESIS
    }
}

impl TryFrom<f64> for SamplePeriod {
    type Error = DesignError;
    fn try_from(value: f64) -> Result<Self, Self::Error> {
        Self::from_secs(value)
    }
}

impl From<SamplePeriod> for f64 {
    fn from(p: SamplePeriod) -> f64 {
        p.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_thesis_period() {
        assert_eq!(SamplePeriod::default().as_secs(), 1.0e-4);
        assert!((SamplePeriod::default().rate_hz() - 10_000.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_unusable_periods() {
        assert!(SamplePeriod::from_secs(0.0).is_err());
        assert!(SamplePeriod::from_secs(-1e-4).is_err());
        assert!(SamplePeriod::from_secs(f64::NAN).is_err());
        assert!(SamplePeriod::from_secs(f64::INFINITY).is_err());
    }
}
