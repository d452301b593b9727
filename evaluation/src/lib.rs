//! The delay-compensation evaluation (the scenarios and metrics `docs/evaluation.md` describes):
//! methods × network profiles × tasks × seeds, each cell a
//! virtual-time trial of the stations' own cores, and the report that answers which method
//! keeps the surgeon's hand honest at which delay.
//!
//! - [`matrix`]: the matrix file, its cells and their parallel run;
//! - [`report`]: `cells.csv`, `report.md` and the plots.
//!
//! `telehaptic-sim eval --matrix FILE --out DIR` runs both.

pub mod matrix;
pub mod report;
