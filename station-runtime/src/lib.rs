//! # station-runtime
//!
//! What runs one station, on hardware or a simulated device, with no command line and no
//! application: the pure period and the real-time harness around it.
//!
//! - [`core`]: one station's control period, pure — sense, newest remote sample, delay
//!   compensation, bilateral law, safety supervisor, command, outgoing sample;
//! - [`supervisor`]: the safety state machine enforced inside the loop; [`latch`], a latched
//!   fault kept across restarts;
//! - [`handshake`]: the pairing of two stations (roles, parameters, protocol version);
//! - [`rt`]: the real-time thread (absolute deadlines, waiting strategies, affinity,
//!   `SCHED_FIFO`, `mlockall`) and [`histogram`], its allocation-free timing histograms;
//! - [`live`]: a live station — the core on the real-time thread, the link on an I/O thread,
//!   lock-free rings between them, the monitor thread that records every period.

pub mod compensation;
pub mod core;
pub mod handshake;
pub mod histogram;
pub mod latch;
pub mod live;
pub mod periodic;
pub mod rt;
pub mod supervisor;
