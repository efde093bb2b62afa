//! Settling a stage of a job at the grasps the cell holds: the one solve the monitor's
//! re-simulations and the experiment's "real" sheet share.

use nalgebra::Vector3;

use crate::geometry::Point3;
use crate::input::Job;
use crate::part::{Grasp, SettleParams, Settled, settle, stage_supports, with_tack_of};
use crate::robot::Jaw;
use crate::shell::Workspace;

/// A settled stage and the force of each gripper on the sheet (N, robot order).
pub struct Held {
    pub settled: Settled,
    pub forces: Vec<Vector3<f64>>,
}

/// The jaw of each robot of `job`, in robot order.
pub fn jaws(job: &Job) -> Vec<Jaw> {
    job.robots.iter().map(|r| r.jaw).collect()
}

/// Settles `stage` of `job` held by `grasps`, warm-started from `warm`, with the sheet tacked
/// onto the mold where `tacked` (a settled shape of the stage) has it, within `max_iterations`
/// Newton iterations (None: the solver's default budget). None when the jaws do not fit or the
/// solve does not converge: an unsettled shape is never a result.
pub fn settle_held(
    job: &Job,
    stage: usize,
    grasps: &[Grasp],
    warm: Option<&[Point3]>,
    tacked: Option<&[Point3]>,
    max_iterations: Option<usize>,
) -> Option<Held> {
    let part = &job.part;
    let supports = stage_supports(part, stage, grasps, &jaws(job)).ok()?;
    let supports = match tacked {
        Some(shape) => with_tack_of(part, supports, shape),
        None => supports,
    };
    let mut ws = Workspace::new(&part.model);
    let mut params = SettleParams {
        gravity: job.gravity,
        ..SettleParams::default()
    };
    if let Some(n) = max_iterations {
        params.newton.max_iterations = n;
    }
    let settled = settle(part, &mut ws, supports, warm, &params);
    if !settled.report.converged() {
        return None;
    }
    let first = settled.supports.first_grasp_set;
    let forces = settled.report.reactions[first..]
        .iter()
        .map(|r| r.force_n)
        .collect();
    Some(Held { settled, forces })
}
