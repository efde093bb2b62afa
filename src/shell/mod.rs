//! The thin-shell finite-element model of the prepreg sheet (SPEC §3): StVK membrane, quadratic
//! (cotangent) bending, lumped gravity, Dirichlet sets, and a Newton static solver on faer.

pub mod bending;
pub mod boundary;
pub mod forced_stretch;
pub mod free_system;
pub mod gravity;
pub mod hhj;
pub mod material;
pub mod membrane;
pub mod model;
pub mod newton;
pub mod pattern;
pub mod report;
pub mod sparse_cholesky;

pub use boundary::FixedSet;
pub use forced_stretch::{ForcedStretch, forced_stretch};
pub use material::{Material, MaterialError, Membrane};
pub use model::{BendingModel, ShellModel};
pub use model::{ModelError, Supports};
pub use newton::{
    NewtonParams, ROUND_OFF_LOAD_SHARE, Workspace, coordinate_reach_m, round_off_from_bending,
    solve, solve_with, unresolvable_round_off,
};
pub use report::{Energies, Reaction, SolveReport, SolveStatus};
