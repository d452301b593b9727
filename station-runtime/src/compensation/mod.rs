//! Delay compensation, one module per method, each owning its state at both stations.
//!
//! A method sits in the station's period at fixed stages ([`crate::core`] module docs): it
//! sees every arriving sample ([`stage::DelayCompensation::receive`]), prepares the period from
//! the local state ([`stage::DelayCompensation::remote`]), may replace the remote state the law
//! uses ([`stage::DelayCompensation::compensate`]), may replace the 4-channel law's structure at
//! either station ([`stage::DelayCompensation::law`]), writes the wire fields it owns into the
//! outgoing sample ([`stage::DelayCompensation::outgoing`]) and resets with a new session. The
//! defaults are the uncompensated law, so a method implements only the stages it changes.
//!
//! **Adding a method** is one module implementing [`stage::DelayCompensation`] (with its
//! parameters, `Params`, and `build`) and one line in the `methods!` registration below; the
//! configuration (`method = "…"` in a scenario's `[compensation]`), the name, `from_name` and
//! the dispatch follow from that line. The test-only `passthrough` method shows it.
//!
//! **Wire fields.** A method owns the [`Sample`] fields it fills and reads (`cdob` the
//! [`protocol::SlaveReference`], `wave` the wave variable). A method needing a new field (model-
//! mediated teleoperation's environment parameters) adds it to the `Sample` envelope, a
//! versioned change of the codec with its golden bytes, and owns it the same way.

use control_core::DesignError;
use protocol::Sample;
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, ChannelStage, Compensated, DelayCompensation, LawChoice, LawStage, Outgoing,
    RemoteStage,
};
use control_core::bilateral::SideState;

pub mod cdob;
pub mod mmt;
pub mod none;
#[cfg(test)]
pub mod passthrough;
pub mod stage;
pub mod tdpa;
#[cfg(test)]
mod tests;
pub mod wave;

/// The registration: one line per method, `Variant => module`. The module has `Params`
/// (its configuration: serde, `Default`, `Copy`, `PartialEq`), a `NAME`, and a
/// `build(&Params, &BuildContext) -> Result<State, DesignError>` whose `State` implements
/// [`stage::DelayCompensation`].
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
            fn remote_in_envelope(&self, remote: &Sample, limits: &crate::supervisor::SafetyLimits) -> bool {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.remote_in_envelope(remote, limits),)+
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
            fn channel_power_w(&self, stage: &ChannelStage<'_>) -> f64 {
                match self {
                    $($(#[$meta])* MethodState::$variant(s) => s.channel_power_w(stage),)+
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
    Mmt => mmt,
    #[cfg(test)]
    Passthrough => passthrough,
}
