//! What a trial is, shared by both stations and `telehaptic-sim`: the instrument and its
//! environment, the operator's motion, the compensation, the network impairment and the safety
//! limits. TOML with unknown fields refused; `deploy/scenarios/` has the standard ones.

use std::path::Path;

use control_core::pipeline::Instrument;
use plant::environment::OperatorHand;
use plant::rig::{RigConfig, RigEnvironment};
use protocol::impair::ImpairmentProfile;
use serde::Deserialize;

use crate::trial::{SampleDeadband, VirtualTrial};
use station_runtime::compensation::Compensation;
use station_runtime::core::PassivityConfig;
use station_runtime::supervisor::SafetyLimits;

/// A trial description (see the module docs and `deploy/scenarios/*.toml`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// `forceps` or `probe`.
    pub instrument: Instrument,
    /// `free`, `soft` or `hard`.
    pub environment: RigEnvironment,
    /// Duration (s).
    #[serde(default = "default_seconds")]
    pub seconds: f64,
    /// Operator motion frequency (Hz); the thesis's experiment for the instrument by default.
    #[serde(default)]
    pub frequency_hz: Option<f64>,
    /// Operator peak-to-peak travel (m); the instrument's default travel otherwise.
    #[serde(default)]
    pub travel_m: Option<f64>,
    /// The operator's hand on the master: a preset (`operator = "grip-relaxed"`) or `[operator]
    /// mass_kg = …, stiffness_n_per_m = …, damping_n_s_per_m = …, release_s = …`
    /// ([`OperatorHand`]); Table 4.3's 0.5 kg, 5 kN/m and 100 N·s/m by default.
    #[serde(default)]
    pub operator: OperatorHand,
    /// Delay compensation: `{ method = "none" }` or `{ method = "cdob", cutoff_rad_s = … }`.
    #[serde(default = "default_compensation")]
    pub compensation: Compensation,
    /// The network impairment in the compact form (`delay=50ms,jitter=5ms,loss=1%`); empty for
    /// none.
    #[serde(default)]
    pub impairment: String,
    /// Instead of `impairment`: a named profile of `deploy/profiles/` (`"toumai-satellite"`,
    /// [`protocol::profiles`]) or a profile file's path.
    #[serde(default)]
    pub profile: Option<String>,
    /// Seed of every random decision.
    #[serde(default)]
    pub seed: u64,
    /// Metrics ignore the first this many seconds (first arrival and alignment).
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// Safety limits.
    #[serde(default)]
    pub safety: SafetyLimits,
    /// The TDPA passivity observer (always on) and controller (off unless asked for).
    #[serde(default)]
    pub passivity: PassivityConfig,
    /// The slave's EHTS: `"line"` (the fluid line, `plant::ehts_line`, the default) or
    /// `"rigid"` (Eq. 4.7–4.10, for comparison).
    #[serde(default)]
    pub ehts: EhtsChoice,
    /// The perceptual deadband on both stations' samples (virtual-time trials only so far):
    /// `{ weber_fraction = 0.1 }`, floors and heartbeat optional.
    #[serde(default)]
    pub deadband: Option<SampleDeadband>,
}

/// Which EHTS model a scenario's slave drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EhtsChoice {
    /// The fluid line with [`plant::ehts_line::LineDynamics::IDENTIFIED`].
    #[default]
    Line,
    /// The rigid transmission.
    Rigid,
}

fn default_seconds() -> f64 {
    10.0
}
fn default_settle_s() -> f64 {
    1.0
}
fn default_compensation() -> Compensation {
    Compensation::None(Default::default())
}

/// A scenario could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed or names an unknown field (the message names it).
    #[error("scenario: {0}")]
    Toml(#[from] toml::de::Error),
    /// The impairment string is refused.
    #[error("scenario `impairment`: {0}")]
    Impairment(#[from] protocol::impair::ProfileError),
    /// The named profile is refused.
    #[error("scenario `profile`: {0}")]
    Profile(protocol::impair::ProfileError),
    /// Both `impairment` and `profile` are given.
    #[error("scenario: give `impairment` or `profile`, not both")]
    ImpairmentAndProfile,
}

impl Scenario {
    /// Parses TOML.
    ///
    /// # Errors
    /// [`ScenarioError::Toml`] naming the field.
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        Ok(toml::from_str(text)?)
    }

    /// Reads a file.
    ///
    /// # Errors
    /// Unreadable or invalid.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text)
    }

    /// The impairment profile: the named one, the compact string's, or none.
    ///
    /// # Errors
    /// A refused profile, or both forms given.
    pub fn impairment_profile(&self) -> Result<ImpairmentProfile, ScenarioError> {
        let compact = !self.impairment.trim().is_empty();
        match &self.profile {
            Some(_) if compact => Err(ScenarioError::ImpairmentAndProfile),
            Some(name) => protocol::profiles::resolve(name).map_err(ScenarioError::Profile),
            None if compact => Ok(self.impairment.parse()?),
            None => Ok(ImpairmentProfile::default()),
        }
    }

    /// The virtual-time trial this scenario describes.
    ///
    /// # Errors
    /// A refused impairment.
    pub fn virtual_trial(&self) -> Result<VirtualTrial, ScenarioError> {
        let mut rig = RigConfig::thesis(self.instrument, self.environment);
        rig.seconds = self.seconds;
        if let Some(f) = self.frequency_hz {
            rig.frequency_hz = f;
        }
        if let Some(t) = self.travel_m {
            rig.travel_m = t;
        }
        rig.seed = self.seed;
        rig.operator_hand = self.operator;
        rig.ehts = match self.ehts {
            EhtsChoice::Line => plant::ehts_line::EhtsModel::default(),
            EhtsChoice::Rigid => plant::ehts_line::EhtsModel::Ideal,
        };
        let impairment = self.impairment_profile()?;
        let limits = if self.profile.is_some() {
            named_profile_limits(&impairment, self.safety)
        } else {
            self.safety
        };
        Ok(VirtualTrial {
            rig,
            compensation: self.compensation,
            passivity: self.passivity,
            impairment,
            limits,
            seconds: self.seconds,
            settle_s: self.settle_s,
            seed: self.seed,
            deadband: self.deadband,
        })
    }
}

/// The safety limits of a trial on a named profile: its data-age bound is the profile's round
/// trip at the 99.9th percentile, unless `limits` sets one (`[safety] expected_round_trip_s`).
/// Measured at pairing instead, a long link's tail would hold the pair, and a round trip past
/// `max_data_age_s` (the ISS's) would never engage. A profile with no delay (N0) leaves the
/// bound to be measured at pairing.
#[must_use]
pub fn named_profile_limits(
    impairment: &ImpairmentProfile,
    mut limits: SafetyLimits,
) -> SafetyLimits {
    let round_trip_s = 2.0 * impairment.one_way_p999_ms() / 1e3;
    if limits.expected_round_trip_s.is_none() && round_trip_s > 0.0 {
        limits.expected_round_trip_s = Some(round_trip_s);
    }
    limits
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scenario_parses_and_unknown_fields_are_named() {
        let s = Scenario::from_toml(
            "instrument = \"forceps\"\nenvironment = \"soft\"\nimpairment = \"delay=50ms,jitter=5ms,loss=1%\"\ncompensation = { method = \"cdob\", cutoff_rad_s = 500.0 }\n",
        )
        .unwrap();
        assert_eq!(
            s.compensation,
            Compensation::Cdob(station_runtime::compensation::cdob::Params {
                cutoff_rad_s: 500.0,
                rebase_rad_s: 10.0
            })
        );
        assert_eq!(s.impairment_profile().unwrap().delay_ms, 50.0);
        let e =
            Scenario::from_toml("instrument = \"forceps\"\nenvironment = \"soft\"\nspeed = 3\n")
                .unwrap_err();
        assert!(e.to_string().contains("speed"), "{e}");
        let e =
            Scenario::from_toml("instrument = \"scalpel\"\nenvironment = \"soft\"\n").unwrap_err();
        assert!(e.to_string().contains("scalpel"), "{e}");
    }

    #[test]
    fn a_scenario_takes_a_named_profile_or_a_compact_one_but_not_both() {
        let base = "instrument = \"forceps\"\nenvironment = \"soft\"\n";
        let sat = Scenario::from_toml(&format!("{base}profile = \"toumai-satellite\"\n")).unwrap();
        assert_eq!(
            sat.impairment_profile().unwrap(),
            protocol::profiles::named("toumai-satellite").unwrap()
        );
        let both = Scenario::from_toml(&format!(
            "{base}profile = \"C50\"\nimpairment = \"delay=5ms\"\n"
        ))
        .unwrap();
        assert!(matches!(
            both.virtual_trial(),
            Err(ScenarioError::ImpairmentAndProfile)
        ));
        // The named profile sets the data-age bound: its round trip at the 99.9th percentile.
        let bound = sat.virtual_trial().unwrap().limits.expected_round_trip_s;
        assert_eq!(bound, Some(0.632));
        let none = Scenario::from_toml(&format!("{base}profile = \"N0\"\n")).unwrap();
        assert_eq!(
            none.virtual_trial().unwrap().limits.expected_round_trip_s,
            None
        );
        let own = Scenario::from_toml(&format!(
            "{base}profile = \"toumai-satellite\"\n[safety]\nexpected_round_trip_s = 0.7\n"
        ))
        .unwrap();
        assert_eq!(
            own.virtual_trial().unwrap().limits.expected_round_trip_s,
            Some(0.7)
        );
        let e = Scenario::from_toml(&format!("{base}profile = \"toumai-moon\"\n"))
            .unwrap()
            .virtual_trial()
            .unwrap_err()
            .to_string();
        assert!(e.contains("profile") && e.contains("toumai-moon"), "{e}");
    }

    #[test]
    fn the_slave_drives_the_fluid_line_unless_the_rigid_ehts_is_asked_for() {
        let base = "instrument = \"forceps\"\nenvironment = \"soft\"\n";
        let line = Scenario::from_toml(base).unwrap().virtual_trial().unwrap();
        assert_eq!(line.rig.ehts, plant::ehts_line::EhtsModel::default());
        assert!(matches!(
            line.rig.ehts,
            plant::ehts_line::EhtsModel::Dynamic(_)
        ));
        let rigid = Scenario::from_toml(&format!("{base}ehts = \"rigid\"\n"))
            .unwrap()
            .virtual_trial()
            .unwrap();
        assert_eq!(rigid.rig.ehts, plant::ehts_line::EhtsModel::Ideal);
        let e = Scenario::from_toml(&format!("{base}ehts = \"ideal\"\n")).unwrap_err();
        assert!(e.to_string().contains("ideal"), "{e}");
    }

    #[test]
    fn the_operator_hand_is_table_4_3_unless_given() {
        let base = "instrument = \"forceps\"\nenvironment = \"soft\"\n";
        let s = Scenario::from_toml(base).unwrap();
        assert_eq!(
            s.virtual_trial().unwrap().rig.operator_hand,
            OperatorHand::TABLE_4_3
        );
        let soft =
            format!("{base}[operator]\nstiffness_n_per_m = 300.0\ndamping_n_s_per_m = 5.0\n");
        let hand = Scenario::from_toml(&soft)
            .unwrap()
            .virtual_trial()
            .unwrap()
            .rig
            .operator_hand;
        assert_eq!(
            (hand.stiffness_n_per_m, hand.damping_n_s_per_m),
            (300.0, 5.0)
        );
        let e = Scenario::from_toml(&format!("{base}[operator]\nstiffness = 300.0\n")).unwrap_err();
        assert!(e.to_string().contains("stiffness"), "{e}");
        let relaxed = Scenario::from_toml(&format!("{base}operator = \"grip-relaxed\"\n")).unwrap();
        assert_eq!(relaxed.operator, OperatorHand::GRIP_RELAXED);
    }
}
