//! # sim
//!
//! Virtual-time trials: both stations' cores (`station_runtime::core`) on the simulated plant
//! (`plant`) over the in-memory impaired link, deterministic per seed and faster than real time.
//!
//! - [`trial`]: the engine — a virtual clock, both cores, the impaired link, the deadband;
//! - [`scenario`]: what a trial is (TOML), shared by the stations and the simulator;
//! - [`metrics`]: tracking metrics, the same for virtual-time and live trials;
//! - [`simulated_cores`]: both stations' cores on the simulated rig devices.

use plant::rig::RigConfig;
use plant::simulated_device::{SimulatedMaster, SimulatedSlave, simulated_devices};
use station_runtime::compensation::Compensation;
use station_runtime::core::{BuildError, PassivityConfig, StationCore, station_pair};
use station_runtime::supervisor::SafetyLimits;

pub mod metrics;
pub mod scenario;
pub mod trial;

/// Both stations' cores on the simulated rig devices of `rig`, with `compensation` and
/// `limits`: what `telehaptic-sim` runs in one process and each simulated station runs half
/// of.
///
/// # Errors
/// Refused rig, compensator or limit parameters.
pub fn simulated_cores(
    rig: &RigConfig,
    compensation: Compensation,
    passivity: PassivityConfig,
    limits: SafetyLimits,
) -> Result<(StationCore<SimulatedMaster>, StationCore<SimulatedSlave>), BuildError> {
    let (pipeline, master, slave) = simulated_devices(rig)?;
    station_pair(pipeline, master, slave, compensation, passivity, limits)
}
