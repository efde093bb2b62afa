//! The moves between the robots' home angles and the plan (`robots[k].home_joints`): before
//! stage 0 every robot goes joint by joint (PTP) from its home angles to its stage-0 grasp, and
//! after the last stage from its last grasp back home, all robots together at the same fraction
//! of their moves (as between stages, `transition.rs`). They hold no sheet on the way: the
//! approach is checked against the mold and the other robots (where the sheet lies before it is
//! grasped is not part of the job), the retreat against the mold and the other robots too (the
//! sheet is then draped on the mold, within its thickness of the surface, and
//! `limits.min_arm_clearance_m` keeps the links that far from the mold anyway). A job without
//! home angles has neither move.

use nalgebra::Vector3;

use super::transition::{MoveCheck, MoveEnd, MoveKind, check_moves_of};
use crate::input::Job;
use crate::part::Grasp;

/// How the messages name the approach.
pub(crate) const APPROACH: &str = "from the home poses to stage 0's grasps";

/// How the messages name the retreat after stage `last`.
pub(crate) fn retreat_name(last: usize) -> String {
    format!("from stage {last}'s grasps back to the home poses")
}

/// The joint-by-joint move of every robot from `from` to `to` (rad per robot), the robots'
/// TCPs at `grasps` at the stage's end.
fn home_move(
    job: &Job,
    moves: &str,
    grasps: &[Grasp],
    from: &[Option<Vec<f64>>],
    to: &[Option<Vec<f64>>],
) -> MoveCheck {
    let tcps: Vec<Vector3<f64>> = grasps.iter().map(|g| g.pose.translation).collect();
    let kinds = vec![MoveKind::Home; job.robots.len()];
    let end = |joints| MoveEnd {
        grasps,
        joints,
        impedance: &tcps,
        sheet: None,
    };
    check_moves_of(
        &job.robots,
        &job.part.mold_query,
        &job.limits,
        moves,
        &end(from),
        &end(to),
        &kinds,
    )
}

/// The job's home angles as move ends; `None` without them.
fn homes(job: &Job) -> Option<Vec<Option<Vec<f64>>>> {
    job.homes
        .as_ref()
        .map(|h| h.iter().cloned().map(Some).collect())
}

/// The approach from the home angles to stage 0's grasps `grasps` at `joints` (rad per robot);
/// `None` when the job has no home angles. Its `arrival` is the stage-0 angles turned by whole
/// turns towards the home ones (the move the check made).
pub(crate) fn approach(
    job: &Job,
    grasps: &[Grasp],
    joints: &[Option<Vec<f64>>],
) -> Option<MoveCheck> {
    let home = homes(job)?;
    Some(home_move(job, APPROACH, grasps, &home, joints))
}

/// The retreat from the last stage `last`'s grasps `grasps` at `joints` (rad per robot) back
/// to the home angles; `None` when the job has none. Its `arrival` is the home angles turned
/// by whole turns towards the last stage's (the same arm poses).
pub fn retreat(
    job: &Job,
    last: usize,
    grasps: &[Grasp],
    joints: &[Option<Vec<f64>>],
) -> Option<MoveCheck> {
    let home = homes(job)?;
    Some(home_move(job, &retreat_name(last), grasps, joints, &home))
}
