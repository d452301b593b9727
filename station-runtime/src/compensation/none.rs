//! `none`: the uncompensated 4-channel law over the network, the baseline (thesis ch. 3):
//! every stage is the default.

use control_core::DesignError;
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{BuildContext, DelayCompensation};

/// The method's name.
pub const NAME: &str = "none";

/// No parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// No state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State;

/// The baseline.
///
/// # Errors
/// None.
pub fn build(_params: &Params, _context: &BuildContext) -> Result<State, DesignError> {
    Ok(State)
}

impl DelayCompensation for State {}
