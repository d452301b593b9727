//! # station-runtime
//!
//! What the master and slave stations share, so neither copies the other:
//!
//! - [`core`]: one station's control period, pure — sense, newest remote sample, delay
//!   compensation, bilateral law, safety supervisor, command, outgoing sample;
//! - [`supervisor`]: the safety state machine enforced inside the loop;
//! - [`device`]: the device trait and the simulated master and slave devices;
//! - [`scenario`]: what a trial is (TOML), shared by stations and the simulator;
//! - [`rt`]: the real-time thread (absolute deadlines, waiting strategies, affinity,
//!   `SCHED_FIFO`, `mlockall`) and [`histogram`], its allocation-free timing histograms;
//! - [`live`]: a live station — the core on the real-time thread, the link on an I/O thread,
//!   lock-free rings between them;
//! - [`metrics`]: tracking metrics, the same for virtual-time and live trials;
//! - [`sim`]: `telehaptic-sim`'s virtual-time trial — both stations' cores over the in-memory
//!   impaired link, deterministic per seed, faster than real time.
//!
//! - [`station`]: what both station binaries do (config, command line, Zenoh, live run).
//! - [`palpation`]: the slave's palpation trial (thesis ch. 5) — the measurement device behind
//!   a rig trait, the protocol on the control thread, virtual-time and live runs, recorded.

pub mod core;
pub mod device;
pub mod handshake;
pub mod histogram;
pub mod latch;
pub mod live;
pub mod metrics;
pub mod palpation;
pub mod rt;
pub mod scenario;
pub mod sim;
pub mod station;
pub mod supervisor;
