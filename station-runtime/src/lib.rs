//! # station-runtime
//!
//! What the master and slave stations share, so neither copies the other
//! (`../shared/DESIGN.md` §2–3, §5, §8):
//!
//! - [`core`]: one station's control period, pure — sense, newest remote sample, delay
//!   compensation, bilateral law, safety supervisor, command, outgoing sample;
//! - [`supervisor`]: the safety state machine enforced inside the loop;
//! - [`device`]: the device trait and the simulated master and slave devices;
//! - [`scenario`]: what a trial is (TOML), shared by stations and the simulator;
//! - [`sim`]: `telehaptic-sim`'s virtual-time trial — both stations' cores over the in-memory
//!   impaired link, deterministic per seed, faster than real time.
//!
//! The real-time thread, the link and recorder tasks and the station binaries build on these.

pub mod core;
pub mod device;
pub mod scenario;
pub mod sim;
pub mod supervisor;
