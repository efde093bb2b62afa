//! Settling a stage of a job at the grasps the cell holds: the one solve the monitor's
//! re-simulations, the experiment's "real" sheet and the planner's material-branch check
//! (`planner::branch`) share; and the job with its material off by a relative error.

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
    let mut ws = Workspace::new(&job.part.model);
    settle_held_in(&mut ws, job, stage, grasps, warm, tacked, max_iterations)
}

/// `settle_held` on a workspace of `job`'s model (its interrupt flags and deadline apply).
pub fn settle_held_in(
    ws: &mut Workspace,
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
    let mut params = SettleParams {
        gravity: job.gravity,
        ..SettleParams::default()
    };
    if let Some(n) = max_iterations {
        params.newton.max_iterations = n;
    }
    let settled = settle(part, ws, supports, warm, &params);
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

/// `job` with its material off by a relative error: bending rigidity × (1 + `bending`), areal
/// density × (1 + `density`); same mesh and bending discretisation. None when the result is not
/// a valid material (an error of −100 % or less).
pub fn with_material_error(job: &Job, bending: f64, density: f64) -> Option<Job> {
    let m = job.part.model.material();
    let material = crate::shell::Material::new(
        m.areal_density_kg_m2() * (1.0 + density),
        m.thickness_m(),
        m.membrane().clone(),
        m.bending_rigidity_nm() * (1.0 + bending),
    )
    .ok()?;
    let model = crate::shell::ShellModel::with_bending(
        job.part.model.mesh().clone(),
        material,
        job.part.model.bending_model(),
    )
    .ok()?;
    let mut job = job.clone();
    job.part.model = model;
    Some(job)
}
