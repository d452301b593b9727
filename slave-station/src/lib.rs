//! The slave station. Everything it shares with its peer lives in `station-runtime`; this
//! crate only fixes the role (the simulated slave device, its side of the link).

use control_core::bilateral::Role;
use station_runtime::live::LiveSummary;
use station_runtime::station::{StationArgs, run_station};

/// This station's role.
pub const ROLE: Role = Role::Slave;

/// Runs the slave station with `args`.
///
/// # Errors
/// As [`run_station`].
pub fn run(args: &StationArgs) -> anyhow::Result<LiveSummary> {
    run_station(ROLE, args)
}
