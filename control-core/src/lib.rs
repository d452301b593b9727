//! # control-core
//!
//! The control of Telehaptic, pure and deterministic: no I/O, no threads, no allocation in any
//! `step`, and no simulation (the simulated plants are the `plant` crate's). It implements chapter 2 of the thesis this project builds on
//! (acceleration-based motion control with disturbance and reaction-force observers) and the
//! frequency-domain analysis a researcher needs to tune those observers before running them.
//!
//! - [`actuator`]: actuator parameters: linear and geared rotary, friction and losses, gravity,
//!   parameter variation (Eq. 2.1–2.10, 2.18–2.21);
//! - [`device`]: the device a station controls (a trait: sensor in, current out);
//! - [`observer`]: minimum- and full-order DOB and RFOB (Eq. 2.24–2.33, 2.48–2.49, 2.60–2.62);
//! - [`control`]: acceleration, position and force control (Eq. 2.11–2.17);
//! - [`ehts`]: the electro-hydraulic transmission, its losses and their identification
//!   (Eq. 4.1–4.10, §4.2.4);
//! - [`forceps`]: the slider-crank forceps' kinematics and grasp-force mapping (Eq. 4.11–4.18);
//! - [`measurement_rig`]: the palpation device's probe controller (Table 5.1) and XYZ stage
//!   (Eq. 5.15–5.24, Table 5.7);
//! - [`bilateral`]: 4-channel bilateral control in modal space, scaled and oblique (ch. 3);
//! - [`cdob`]: delay compensation (CDOB with echo re-basing);
//! - [`passivity`]: the time-domain passivity observer and controller on the network;
//! - [`analysis`]: polynomials, Routh–Hurwitz, frequency responses, peaks and cut-offs of the
//!   DOB, position and force loops (Eq. 2.34–2.57, 2.64–2.65);
//! - [`pipeline`]: the bilateral station's observers and law as Table 4.3 builds them;
//! - [`period`]: the sample period (default 0.1 ms, as in the thesis).
//!
//! Equation numbers in the docs refer to the thesis this project implements: *Safety Surgery
//! and Quantitative Pathological Evaluation Based on Haptic Technology*, Ph.D. thesis, Keio
//! University (Ohnishi laboratory), February 2018.

pub mod actuator;
pub mod analysis;
pub mod bilateral;
pub mod cdob;
pub mod control;
pub mod device;
pub mod ehts;
pub mod error;
pub mod forceps;
pub mod impedance_model;
pub mod measurement_rig;
pub mod network_port;
pub mod observer;
pub mod passivity;
pub mod period;
pub mod pipeline;
pub mod wave;

pub use error::DesignError;
pub use period::SamplePeriod;
