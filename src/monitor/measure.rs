//! Constraint values of the observed sheet (SPEC §6): the observed shape judged by the same
//! constraint code as the plan, for the constraints a depth cloud can measure — mold collision
//! (2), the draping region's distance to its target (4), the undraped sheet's distance to the
//! mold (5), droop (6), alignment (7). Elastic energy is judged through the gripper forces
//! instead (the energy proxy), self-collision and manipulability are not measured.

use crate::constraints::{ConstraintKind, ConstraintReport, Limits, SolvedState, evaluate};
use crate::geometry::Point3;
use crate::part::{Grasp, Part, StageSupports};
use crate::shell::Energies;

/// The constraints a cloud measures.
pub const CLOUD_MEASURED: [ConstraintKind; 5] = [
    ConstraintKind::MoldCollision,
    ConstraintKind::DrapingDistance,
    ConstraintKind::UndrapedDistance,
    ConstraintKind::Droop,
    ConstraintKind::Alignment,
];

/// The constraint report of a sheet shape at a stage held by `grasps` (manipulability carried in
/// from `manipulability`).
pub fn judge_shape(
    part: &Part,
    stage: usize,
    supports: &StageSupports,
    grasps: &[Grasp],
    positions: &[Point3],
    limits: &Limits,
    manipulability: &crate::constraints::ConstraintValue,
) -> ConstraintReport {
    let state = SolvedState {
        part,
        stage,
        supports,
        grasps,
        positions,
        energies: Energies::default(),
    };
    evaluate(&state, limits, manipulability)
}

/// Which vertices hang free (neither draped nor held) at a stage.
pub fn free_mask(supports: &StageSupports) -> Vec<bool> {
    supports
        .draped
        .iter()
        .zip(&supports.held)
        .map(|(d, h)| !d && !h)
        .collect()
}
