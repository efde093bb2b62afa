//! Constraint 8 along the move a correction commands: before corrected grasps are sent, each
//! robot's way from the grasp it executes to the corrected one is checked as the planner checks
//! the moves between stages (`planner::check_move`) — carried (a straight TCP move holding the
//! sheet) where its grasp point stays, joint by joint where the correction shifts it along the
//! edge (a regrasp) — its links keeping `limits.min_arm_clearance_m` from the mold, the other
//! robots and the sheet (moving linearly from its expected shape to the corrected one), its
//! wrist not touching them. A correction whose move is blocked is not validated.
//!
//! So is the move the cell makes next, from the corrected grasps to the plan's next stage: as
//! the planner's own moves, it leaves from the corrected state's impedance layer (δ towards the
//! drape line, `planner::impedance_point`) and is carried where the next grasp point is the
//! corrected one, a regrasp where it is not (a correction along the edge turns the plan's
//! carried move into a regrasp). After the last stage the next move is the retreat home (with
//! home angles in the job), checked from the corrected grasps (`planner::retreat`).

use nalgebra::Vector3;

use crate::geometry::Point3;
use crate::input::Job;
use crate::part::Grasp;
use crate::planner::{MoveCheck, MoveEnd, check_move};

/// How the messages name the move to the corrected grasps of stage `stage`.
pub fn to_corrected(stage: usize) -> String {
    format!("to the corrected grasps at stage {stage}")
}

/// How the messages name the move from the corrected grasps of stage `stage` to the next stage.
pub fn from_corrected(stage: usize) -> String {
    format!(
        "from the corrected grasps at stage {stage} to stage {}",
        stage + 1
    )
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
    // Straight from pose to pose: no impedance layer within a stage.
    let via_from = tcp_positions(from.grasps);
    let via_to = tcp_positions(to.grasps);
    check_move(
        &job.robots,
        &job.part.mold_query,
        &job.limits,
        &to_corrected(stage),
        &end(from, &via_from),
        &end(to, &via_to),
        &regrasps(job, from.grasps, to.grasps),
    )
}

/// Checks the move from the corrected state `corrected` of stage `stage` to the plan's state
/// `next` of stage `stage + 1`, leaving from the corrected state's impedance layer.
pub fn check_onward_move(job: &Job, stage: usize, corrected: &Side, next: &Side) -> MoveCheck {
    let delta = job.search.compliance_m();
    let after: Vec<Vector3<f64>> = corrected
        .grasps
        .iter()
        .map(|g| {
            crate::planner::impedance_point(&job.part, stage, &g.at, &g.pose.translation, delta)
        })
        .collect();
    let via_next = tcp_positions(next.grasps);
    check_move(
        &job.robots,
        &job.part.mold_query,
        &job.limits,
        &from_corrected(stage),
        &end(corrected, &after),
        &end(next, &via_next),
        &regrasps(job, corrected.grasps, next.grasps),
    )
}

/// Each robot's TCP position (m).
fn tcp_positions(grasps: &[Grasp]) -> Vec<Vector3<f64>> {
    grasps.iter().map(|g| g.pose.translation).collect()
}

/// Per robot: whether its grasp point changes between `from` and `to` (it lets go).
fn regrasps(job: &Job, from: &[Grasp], to: &[Grasp]) -> Vec<bool> {
    let perimeter = job.part.boundary.perimeter_m();
    from.iter()
        .zip(to)
        .map(|(a, b)| crate::planner::arc_step_m(a.at.s_m, b.at.s_m, perimeter).abs() > 1e-9)
        .collect()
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
