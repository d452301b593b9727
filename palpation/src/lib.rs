//! Quantitative palpation (thesis chapter 5): hardness as a quantitative index for pathology.
//!
//! The thesis measures a specimen by pushing a probe into it at a slow constant velocity and
//! reads its stiffness from the position–force record (Eqs. 5.6–5.8 for the testis, 5.13–5.14
//! for the seminiferous tubule); cohorts are then compared with t-tests (Tables 5.5 and 5.10).
//! This crate is the pure part of that: no device, no I/O.
//!
//! - [`stiffness`]: the stiffness index `K̃` and the minor stiffnesses `K_j` of one push.
//! - [`tissue`]: depth-dependent viscoelastic specimens and the cohorts they are drawn from.
//! - [`stats`]: the group statistics (Welch's, Student's and the paired t-test, the one-way
//!   ANOVA) with the thesis's group summaries.
//! - [`sensor`]: the micro force sensors of Tables 5.2 and 5.6, simulated.
//! - [`procedure`]: the measurement protocol (stage to each point, find the surface, push at
//!   constant velocity to the depth, retract) as an allocation-free state machine the
//!   station's loop steps; it also stops the measurement at the force limit.
//! - [`push`]: a recorded push's deformation from first contact, and the viscosity check
//!   over pushes at several velocities (Eq. 5.9).
//! - [`trial_analysis`]: a whole recorded trial — every push's index, each specimen's mean, the
//!   group comparison and the viscosity checks.
//!
//! The station runs the protocol on its device (`station-runtime`'s palpation trial); this
//! crate depends on no control or device code, so the analysis runs anywhere.

pub mod procedure;
pub mod push;
pub mod sensor;
pub mod stats;
pub mod stiffness;
pub mod tissue;
pub mod trial_analysis;
