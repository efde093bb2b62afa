//! The eight process constraints of SPEC §4 (paper §III): limits, the report, and their evaluation
//! on a solved state; the cheap ones (reachability, manipulability) before any FEM solve.

mod arm_clearance;
mod evaluate;
mod limits;
mod reach;
mod report;

pub use arm_clearance::{
    ARM_HORIZON_M, ArmBodyCapsules, ArmChoice, ArmClearance, Gap, Obstacle, Surroundings,
    arm_capsules, arm_clearance, clearance_among, jaw_exemption_m, with_clearance,
};
pub use evaluate::{SolvedState, evaluate};
pub use limits::Limits;
pub use reach::{Reachability, reachability};
pub use report::{ConstraintKind, ConstraintReport, ConstraintValue};
