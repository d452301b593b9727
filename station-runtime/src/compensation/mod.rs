//! Delay compensation, one module per method, each owning its state at both stations.
//!
//! A method sits in the station's period at fixed stages ([`crate::core`] module docs): it sees
//! every arriving sample ([`DelayCompensation::receive`]), prepares the period from the local
//! state ([`DelayCompensation::remote`]), may replace the remote state the law uses
//! ([`DelayCompensation::compensate`]), may replace the 4-channel law's structure at either
//! station ([`DelayCompensation::law`]), writes the wire fields it owns into the outgoing
//! sample ([`DelayCompensation::outgoing`]) and resets with a new session. The defaults are the
//! uncompensated law, so a method implements only the stages it changes.
//!
//! **Adding a method** is one module implementing [`DelayCompensation`] (with its parameters,
//! `Params`, and `build`) and one line in the [`methods!`] registration below; the
//! configuration (`method = "…"` in a scenario's `[compensation]`), the name, `from_name` and
//! the dispatch follow from that line. The test-only `passthrough` method shows it.
//!
//! **Wire fields.** A method owns the [`Sample`] fields it fills and reads (`cdob` the
//! [`protocol::SlaveReference`], `wave` the wave variable). A method needing a new field (model-
//! mediated teleoperation's environment parameters) adds it to the `Sample` envelope, a
//! versioned change of the codec with its golden bytes, and owns it the same way.

use control_core::bilateral::{ModalBilateral, Role, SideState};
use control_core::{DesignError, SamplePeriod};
use protocol::{Sample, SlaveReference};
use serde::{Deserialize, Serialize};

use crate::core::HoldGains;
use crate::supervisor::SafetyState;

pub mod cdob;
pub mod none;
#[cfg(test)]
pub mod passthrough;
pub mod tdpa;
pub mod wave;

/// What a method is built with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildContext {
    /// The station's role.
    pub role: Role,
    /// The control period.
    pub period: SamplePeriod,
}

/// The `remote` stage's view: this period's local state, before the law.
#[derive(Debug, Clone, Copy)]
pub struct RemoteStage<'a> {
    /// This station's state as sensed.
    pub local: &'a SideState<1>,
    /// The supervisor's state before this period's update.
    pub state: SafetyState,
    /// The hold behaviour's gains (the servo gains of Table 4.3).
    pub hold: &'a HoldGains,
}

/// What the `compensate` stage gives the law in place of the received remote state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compensated {
    /// The remote state the law uses.
    pub remote: SideState<1>,
    /// The method's round trip in periods, where it measures one.
    pub round_trip_ticks: Option<u32>,
}

/// The `law` stage's view.
#[derive(Debug, Clone, Copy)]
pub struct LawStage<'a> {
    /// This station's role.
    pub role: Role,
    /// This station's state as sensed.
    pub local: &'a SideState<1>,
    /// The newest remote sample, as received.
    pub remote: Option<&'a Sample>,
    /// The alignment ramp, 0 → 1 while aligning.
    pub ramp: f64,
    /// The 4-channel law (its gains and scaling).
    pub law: &'a ModalBilateral<1>,
    /// The hold behaviour's gains.
    pub hold: &'a HoldGains,
}

/// The law a method asks for this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawChoice {
    /// The 4-channel law (Eq. 3.10); with `slave_reference`, also the slave's acceleration
    /// reference, handed to [`DelayCompensation::outgoing`].
    FourChannel {
        /// Compute the slave's reference too (a `cdob` master sends it).
        slave_reference: bool,
    },
    /// This acceleration reference (m/s²) in place of the law.
    Replaced(f64),
}

/// The wire fields a method fills in this period's sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outgoing {
    /// A `cdob` master's reference for the slave.
    pub reference: Option<SlaveReference>,
    /// A wave channel's outgoing wave.
    pub wave: Option<f64>,
}

/// One delay compensation method at one station. Every stage defaults to the uncompensated
/// law; no stage may allocate, lock or block (it runs in the control period).
pub trait DelayCompensation {
    /// Whether the TDPA controller acts on this station's port (its observer always runs).
    fn passivity_controller(&self) -> bool {
        false
    }
    /// A sample arrived (called for every arrival, before it may become the newest).
    fn receive(&mut self, sample: &Sample) {
        let _ = sample;
    }
    /// The period's first stage after sensing.
    fn remote(&mut self, stage: &RemoteStage<'_>) {
        let _ = stage;
    }
    /// The remote state for the law, or `None` for the state as received.
    fn compensate(&mut self, received: &SideState<1>, remote: &Sample) -> Option<Compensated> {
        let _ = (received, remote);
        None
    }
    /// The law this period.
    fn law(&mut self, stage: &LawStage<'_>) -> LawChoice {
        let _ = stage;
        LawChoice::FourChannel {
            slave_reference: false,
        }
    }
    /// A position the received data makes this station servo to, checked against the stroke
    /// with the received positions (the receiver's envelope).
    fn envelope_position_m(&self) -> Option<f64> {
        None
    }
    /// The station enters `Aligning`: the channel restarts where the devices are.
    fn on_alignment(&mut self) {}
    /// A new session with a (possibly restarted) peer.
    fn begin_session(&mut self) {}
    /// Whether the method numbers the outgoing samples (through `seq`) instead of the core's
    /// counter.
    fn owns_sequence(&self) -> bool {
        false
    }
    /// The wire fields of this period's sample, with the slave's reference if the law computed
    /// one; a method that [owns the sequence](DelayCompensation::owns_sequence) sets `seq`.
    fn outgoing(&mut self, slave_reference_m_s2: Option<f64>, seq: &mut u32) -> Outgoing {
        let _ = (slave_reference_m_s2, seq);
        Outgoing::default()
    }
    /// The sequence number to echo in place of the newest received one.
    fn echo_seq(&self) -> Option<u32> {
        None
    }
    /// The period is over; `law_applied` if the law (not a hold) drove the device.
    fn period_end(&mut self, law_applied: bool) {
        let _ = law_applied;
    }
}

/// The registration: one line per method, `Variant => module`. The module has `Params`
/// (its configuration: serde, `Default`, `Copy`, `PartialEq`), a `NAME`, and a
/// `build(&Params, &BuildContext) -> Result<State, DesignError>` whose `State` implements
/// [`DelayCompensation`].
macro_rules! methods {
    ($($(#[$meta:meta])* $variant:ident => $module:ident,)+) => {
        /// Which delay compensation a trial uses, with its parameters: `method = "…"` and the
        /// method's fields in a scenario's `[compensation]`.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "method", rename_all = "snake_case")]
        pub enum Compensation {
            $($(#[$meta])* #[doc = concat!("`", stringify!($module), "`: [`", stringify!($module), "`].")] $variant($module::Params),)+
        }

        /// A method's state at one station.
        #[derive(Debug, Clone)]
        pub enum MethodState {
            $($(#[$meta])* #[doc = concat!("[`", stringify!($module), "`].")] $variant($module::State),)+
        }

        impl Compensation {
            /// The method `name` with its default parameters.
            ///
            /// # Errors
            /// An unknown name (the message lists the known ones).
            pub fn from_name(name: &str) -> Result<Self, String> {
                $($(#[$meta])* if name == $module::NAME {
                    return Ok(Self::$variant($module::Params::default()));
                })+
                let known: &[&str] = &[$($(#[$meta])* $module::NAME,)+];
                Err(format!("unknown compensation {name:?} ({})", known.join(" | ")))
            }

            /// The method's name.
            #[must_use]
            pub fn name(&self) -> &'static str {
                match self {
                    $($(#[$meta])* Self::$variant(_) => $module::NAME,)+
                }
            }

            /// The method's state at a station.
            ///
            /// # Errors
            /// Refused parameters.
            pub fn build(&self, context: &BuildContext) -> Result<MethodState, DesignError> {
                Ok(match self {
                    $($(#[$meta])* Self::$variant(p) => MethodState::$variant($module::build(p, context)?),)+
                })
            }
        }

        impl DelayCompensation for MethodState {
            fn passivity_controller(&self) -> bool {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.passivity_controller(),)+
                }
            }
            fn receive(&mut self, sample: &Sample) -> () {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.receive(sample),)+
                }
            }
            fn remote(&mut self, stage: &RemoteStage<'_>) -> () {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.remote(stage),)+
                }
            }
            fn compensate(&mut self, received: &SideState<1>, remote: &Sample) -> Option<Compensated> {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.compensate(received, remote),)+
                }
            }
            fn law(&mut self, stage: &LawStage<'_>) -> LawChoice {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.law(stage),)+
                }
            }
            fn envelope_position_m(&self) -> Option<f64> {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.envelope_position_m(),)+
                }
            }
            fn on_alignment(&mut self) -> () {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.on_alignment(),)+
                }
            }
            fn begin_session(&mut self) -> () {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.begin_session(),)+
                }
            }
            fn owns_sequence(&self) -> bool {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.owns_sequence(),)+
                }
            }
            fn outgoing(&mut self, slave_reference_m_s2: Option<f64>, seq: &mut u32) -> Outgoing {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.outgoing(slave_reference_m_s2, seq),)+
                }
            }
            fn echo_seq(&self) -> Option<u32> {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.echo_seq(),)+
                }
            }
            fn period_end(&mut self, law_applied: bool) -> () {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.period_end(law_applied),)+
                }
            }
        }
    };
}

methods! {
    None => none,
    Cdob => cdob,
    Tdpa => tdpa,
    Wave => wave,
    #[cfg(test)]
    Passthrough => passthrough,
}

/// The first axis of a wire vector (0 when empty).
pub(crate) fn first(a: &protocol::Axes) -> f64 {
    a.as_slice().first().copied().unwrap_or(0.0)
}

/// A one-axis wire vector.
pub(crate) fn axes1(v: f64) -> protocol::Axes {
    let mut a = protocol::Axes::zeros(1);
    a.as_mut_slice()[0] = v;
    a
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;

    use control_core::pipeline::Instrument;
    use plant::device::simulated_devices;
    use plant::rig::{RigConfig, RigEnvironment};

    use super::*;
    use crate::core::{PassivityConfig, PeriodOutput, station_pair};
    use crate::supervisor::SafetyLimits;

    /// Both cores of `compensation` over a 20-period (2 ms) delay each way for 2 s; every
    /// period's outputs.
    fn run(compensation: Compensation) -> Vec<(PeriodOutput, PeriodOutput)> {
        let rig = RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft);
        let (pipeline, m, s) = simulated_devices(&rig).unwrap();
        let (mut master, mut slave) = station_pair(
            pipeline,
            m,
            s,
            compensation,
            PassivityConfig::default(),
            SafetyLimits::default(),
        )
        .unwrap();
        master.supervisor().start();
        slave.supervisor().start();
        let (mut to_slave, mut to_master) = (VecDeque::new(), VecDeque::new());
        let mut out = Vec::new();
        for k in 0..20_000_u32 {
            let now_s = f64::from(k) * 1e-4;
            let at_master = (to_master.len() >= 20)
                .then(|| to_master.pop_front())
                .flatten();
            let at_slave = (to_slave.len() >= 20)
                .then(|| to_slave.pop_front())
                .flatten();
            let om = master.step(now_s, at_master.as_ref(), false);
            let os = slave.step(now_s, at_slave.as_ref(), false);
            to_slave.push_back(om.sample);
            to_master.push_back(os.sample);
            out.push((om, os));
        }
        out
    }

    #[test]
    fn a_method_registered_by_one_line_takes_its_stages_and_a_pass_through_changes_nothing() {
        // The registration gives the method its configuration, name and dispatch.
        let parsed: Compensation = toml::from_str("method = \"passthrough\"").unwrap();
        assert_eq!(parsed, Compensation::Passthrough(passthrough::Params {}));
        assert_eq!(parsed.name(), "passthrough");
        assert_eq!(Compensation::from_name("passthrough"), Ok(parsed));
        let e = Compensation::from_name("mmt").unwrap_err();
        assert!(e.contains("none | cdob | tdpa | wave | passthrough"), "{e}");
        let e = toml::from_str::<Compensation>("method = \"passthrough\"\ngain = 1.0").unwrap_err();
        assert!(e.to_string().contains("gain"), "{e}");
        // Its stages run, and reproduce the uncompensated law bit for bit.
        let none = run(Compensation::None(none::Params {}));
        let through = run(parsed);
        assert_eq!(none.len(), through.len());
        let engaged = none
            .iter()
            .filter(|(m, _)| m.state == SafetyState::Engaged)
            .count();
        assert!(engaged > 15_000, "the pair engaged for {engaged} periods");
        for (k, (a, b)) in none.iter().zip(&through).enumerate() {
            assert_eq!(a, b, "period {k}");
        }
        let mut state = parsed
            .build(&BuildContext {
                role: Role::Master,
                period: SamplePeriod::THESIS,
            })
            .unwrap();
        state.receive(&none[0].1.sample);
        assert!(matches!(state, MethodState::Passthrough(p) if p.received == 1));
    }

    #[test]
    fn every_registered_method_parses_by_name_and_keeps_its_toml_form() {
        for name in ["none", "cdob", "tdpa", "wave"] {
            let c = Compensation::from_name(name).unwrap();
            assert_eq!(c.name(), name);
            let text = toml::to_string(&c).unwrap();
            assert!(text.starts_with(&format!("method = \"{name}\"")), "{text}");
            assert_eq!(toml::from_str::<Compensation>(&text).unwrap(), c);
        }
        let cdob: Compensation = toml::from_str("method = \"cdob\"\ncutoff_rad_s = 500.0").unwrap();
        assert_eq!(
            cdob,
            Compensation::Cdob(cdob::Params {
                cutoff_rad_s: 500.0,
                rebase_rad_s: 10.0
            })
        );
    }
}
