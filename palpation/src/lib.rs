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

pub mod stats;
pub mod stiffness;
pub mod tissue;
