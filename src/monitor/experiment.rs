//! The paper's material-error experiment (§V), as pure helpers: the "real" sheet is the job's
//! sheet with bending rigidity and areal density off by a relative error, simulated at the
//! grasps the cell executes, and seen by simulated depth sensors together with the mold and the
//! robots (tubes around their links and tools); its gripper forces carry force/torque-sensor
//! noise.

use nalgebra::Vector3;

use super::cloud::SensorCloud;
use super::held::settle_held;
use super::sensor_sim::{DepthSensor, Rng, render, trimesh, tube_mesh};
use crate::geometry::Point3;
use crate::input::{InputError, Job, JobDoc};
use crate::part::Grasp;
use crate::robot::{Capsule, body_capsules};

/// A relative material error: the real value is the model's × (1 + error).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialError {
    pub bending: f64,
    pub density: f64,
}

/// The job with its material off by `err` (same mesh, mold, zones, robots).
pub fn real_job(doc: &JobDoc, model: &Job, err: MaterialError) -> Result<Job, InputError> {
    let mut d = doc.clone();
    d.material.bending_rigidity *= 1.0 + err.bending;
    if let Some(a) = d.material.areal_density.as_mut() {
        *a *= 1.0 + err.density;
    }
    if let Some(r) = d.material.density.as_mut() {
        *r *= 1.0 + err.density;
    }
    d.build(model.part.mold.clone())
}

/// The real sheet at a stage held by `grasps`: positions (m) and the force of each gripper on
/// the sheet (N); None when the solve does not converge. `tacked`: a settled shape of the stage
/// whose tack the real sheet has too (the drape tool presses the sheet where the plan says; a
/// sheet that comes down further tacks further).
pub fn simulate_real(
    real: &Job,
    stage: usize,
    grasps: &[Grasp],
    warm: Option<&[Point3]>,
    tacked: Option<&[Point3]>,
) -> Option<(Vec<Point3>, Vec<Vector3<f64>>)> {
    // The default Newton budget (more than the plan's): the real sheet settles where it can.
    let held = settle_held(real, stage, grasps, warm, tacked, None)?;
    Some((held.settled.report.positions, held.forces))
}

/// Three sensors about 1.2 m from the ply's draped footprint, looking at it from the front and
/// both sides, `width` × `height` pixels each.
pub fn default_sensors(job: &Job, width: usize, height: usize) -> Vec<DepthSensor> {
    let t = &job.part.draping.targets;
    let (mut lo, mut hi) = (t[0], t[0]);
    for p in t {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let c = (lo + hi) * 0.5 + Vector3::new(0.0, 0.0, 0.1);
    let up = hi.z + 0.8;
    [
        ("front", Vector3::new(c.x, c.y - 0.9, up)),
        ("left", Vector3::new(c.x - 0.8, c.y + 0.5, up)),
        ("right", Vector3::new(c.x + 0.8, c.y + 0.5, up)),
    ]
    .into_iter()
    .map(|(id, eye)| DepthSensor::look_at(id, eye, c, width, height))
    .collect()
}

/// Radius of the robots' links as the experiment's sensors see them (m): inside the monitor's
/// default mask of 0.08 m with room for the sensors' noise.
pub const SEEN_LINK_RADIUS_M: f64 = 0.05;
/// Radius of the tools (flange to TCP) as seen (m), inside the default 0.05 m tool mask.
pub const SEEN_TOOL_RADIUS_M: f64 = 0.03;

/// The robots' bodies as the sensors see them with the TCPs at `grasps`, the joint angles those
/// a cell running `planned` (per robot, rad; empty where not known) takes there.
pub fn robot_bodies(job: &Job, grasps: &[Grasp], planned: &[Vec<f64>]) -> Vec<Capsule> {
    grasps
        .iter()
        .zip(&job.robots)
        .enumerate()
        .filter_map(|(r, (g, setup))| {
            let q = setup.joints_near(&g.pose, planned.get(r).map(Vec::as_slice))?;
            Some(body_capsules(
                setup,
                &q,
                SEEN_LINK_RADIUS_M,
                SEEN_TOOL_RADIUS_M,
            ))
        })
        .flatten()
        .collect()
}

/// What the sensors see of the mold, a sheet shape and the robots' bodies.
pub fn observe_clouds(
    job: &Job,
    sheet: &[Point3],
    robots: &[Capsule],
    sensors: &[DepthSensor],
    rng: &mut Rng,
) -> Vec<SensorCloud> {
    let mesh = job.part.model.mesh();
    let sheet_mesh = trimesh(sheet, &mesh.triangles);
    let mold = job.part.mold_query.trimesh();
    let bodies: Vec<_> = robots
        .iter()
        .filter_map(|c| {
            let (v, t) = tube_mesh(c, 16);
            trimesh(&v, &t)
        })
        .collect();
    let mut scene = vec![mold];
    if let Some(m) = &sheet_mesh {
        scene.push(m);
    }
    scene.extend(bodies.iter());
    sensors
        .iter()
        .map(|s| SensorCloud {
            sensor_id: s.id.clone(),
            points: render(s, &scene, rng),
            sensor_to_cell: s.pose,
        })
        .collect()
}

/// Force/torque-sensor noise: σ per component (N).
pub fn noisy_forces(forces: &[Vector3<f64>], sigma_n: f64, rng: &mut Rng) -> Vec<Vector3<f64>> {
    forces
        .iter()
        .map(|f| f + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_n)
        .collect()
}
