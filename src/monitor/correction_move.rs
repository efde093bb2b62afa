//! Constraint 8 along the move a correction commands: before corrected grasps are sent, each
//! robot's way from the grasp it executes to the corrected one is checked as the planner checks
//! the moves between stages (`planner::check_move`) — carried (a straight TCP move holding the
//! sheet) where its grasp point stays, joint by joint where the correction shifts it along the
//! edge (a regrasp) — its links keeping `limits.min_arm_clearance_m` from the mold, the other
//! robots and the sheet (moving linearly from its expected shape to the corrected one), its
//! wrist not touching them. A correction whose move is blocked is not validated.

use nalgebra::Vector3;

use crate::geometry::Point3;
use crate::input::Job;
use crate::part::Grasp;
use crate::planner::{MoveCheck, MoveEnd, check_move};

/// How the messages name the move to the corrected grasps of stage `stage`.
pub fn to_corrected(stage: usize) -> String {
    format!("to the corrected grasps at stage {stage}")
}

/// One end of a correction's move.
pub struct Side<'a> {
    pub grasps: &'a [Grasp],
    /// Joint angles per robot (rad): at the start the cell's reported ones, else the inverse
    /// kinematics nearest to the plan's; at the end the corrected state's.
    pub joints: &'a [Option<Vec<f64>>],
    /// The sheet there (m): as the session expects it at the start, the corrected state's
    /// re-simulated one at the end.
    pub sheet: &'a [Point3],
}

/// Checks the move from `from` to `to` at stage `stage`.
pub fn check_correction_move(job: &Job, stage: usize, from: &Side, to: &Side) -> MoveCheck {
    let perimeter = job.part.boundary.perimeter_m();
    let regrasp: Vec<bool> = from
        .grasps
        .iter()
        .zip(to.grasps)
        .map(|(a, b)| crate::planner::arc_step_m(a.at.s_m, b.at.s_m, perimeter).abs() > 1e-9)
        .collect();
    // Straight from pose to pose: no impedance layer within a stage.
    let via = |g: &[Grasp]| -> Vec<Vector3<f64>> { g.iter().map(|g| g.pose.translation).collect() };
    let (via_from, via_to) = (via(from.grasps), via(to.grasps));
    check_move(
        &job.robots,
        &job.part.mold_query,
        &job.limits,
        &to_corrected(stage),
        &end(from, &via_from),
        &end(to, &via_to),
        &regrasp,
    )
}

/// A side of a correction's move as the planner's move end, leaving from (or arriving at) its
/// TCP positions `impedance` (m).
fn end<'a>(side: &Side<'a>, impedance: &'a [Vector3<f64>]) -> MoveEnd<'a> {
    MoveEnd {
        grasps: side.grasps,
        joints: side.joints,
        impedance,
        sheet: Some(side.sheet),
    }
}
