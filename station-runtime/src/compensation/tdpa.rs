//! `tdpa`: the uncompensated law with the TDPA passivity controller acting at both ports
//! ([`control_core::passivity`]): the law is left as it is, and each port dissipates the energy
//! its observer sees the channel generate. The same as `none` with `[passivity] controller =
//! true`; its damping bound is `[passivity] max_damping_n_s_m`.

use control_core::DesignError;
use serde::{Deserialize, Serialize};

use crate::compensation::stage::{BuildContext, DelayCompensation};

/// The method's name.
pub const NAME: &str = "tdpa";

/// No parameters of its own (`[passivity]` has the controller's).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// No state: the passivity observer and controller are the core's, at every station.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State;

/// The controller switched on.
///
/// # Errors
/// None.
pub fn build(_params: &Params, _context: &BuildContext) -> Result<State, DesignError> {
    Ok(State)
}

impl DelayCompensation for State {
    fn passivity_controller(&self) -> bool {
        true
    }
}
