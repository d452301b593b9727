//! `passthrough` (tests only): a method that takes every stage and changes nothing, to show
//! that a new method is this module plus one registration line, and that the stages it takes
//! reproduce the uncompensated law exactly.

use control_core::DesignError;
use control_core::bilateral::SideState;
use protocol::Sample;
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{
    BuildContext, Compensated, DelayCompensation, LawChoice, LawStage, Outgoing,
};

/// The method's name.
pub const NAME: &str = "passthrough";

/// No parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// What it saw, so the test can tell every stage ran.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Samples received.
    pub received: u64,
    /// Periods compensated (with a remote sample).
    pub compensated: u64,
}

/// Builds it.
///
/// # Errors
/// None.
pub fn build(_params: &Params, _context: &BuildContext) -> Result<State, DesignError> {
    Ok(State::default())
}

impl DelayCompensation for State {
    fn receive(&mut self, _sample: &Sample) {
        self.received += 1;
    }
    fn compensate(&mut self, received: &SideState<1>, _remote: &Sample) -> Option<Compensated> {
        self.compensated += 1;
        Some(Compensated {
            remote: *received,
            round_trip_ticks: None,
        })
    }
    fn law(&mut self, _stage: &LawStage<'_>) -> LawChoice {
        LawChoice::FourChannel {
            slave_reference: false,
        }
    }
    fn outgoing(&mut self, _slave_reference_m_s2: Option<f64>, _seq: &mut u32) -> Outgoing {
        Outgoing::default()
    }
}
