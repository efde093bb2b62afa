//! Execution monitoring (SPEC §6): compare what the cell measured with what the plan archived
//! and decide — continue, correct, or halt. Pure: plain data in, a decision out.

pub mod decision;

pub use decision::{ArchivedConstraint, Case, ConstraintError, Decision, decide_from_measured};
