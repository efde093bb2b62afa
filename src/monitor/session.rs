//! A monitoring session over one plan's execution: per stage, the reference the observations are
//! compared with (the plan's archive, replaced by the re-simulated corrected state plus the
//! observed bias once a correction was sent) and the grasps being executed. One observation →
//! one [`Outcome`]: cloud pipeline → observed shape → constraint values → decision.

use std::sync::Arc;

use nalgebra::Vector3;

use super::cloud::{CloudParams, CloudStats, SensorCloud, process_with};
use super::correction_move::{Side, check_correction_move, check_onward_move};
use super::decision::{
    Band, Case, Intervention, MonitorParams, Observed, QuantityError, Reference, Resim, decide,
};
use super::held::{Held, jaws, settle_held, with_material_error};
use super::material_fit::{MaterialFit, ProbeSide, fit_material};
use super::measure::{CLOUD_MEASURED, free_mask, judge_shape};
use super::mold_band::MoldBandCache;
use super::restore::{RestoreEach, moved_each, pull_directions, restore_each};
use super::shape::{ShapeParams, estimate};
use crate::constraints::{
    ARM_HORIZON_M, ArmChoice, ConstraintKind, ConstraintReport, Surroundings, reachability,
    with_clearance,
};
use crate::geometry::Point3;
use crate::input::Job;
use crate::part::{Grasp, StageSupports, stage_supports};
use crate::robot::Pose;

/// What the plan archived of one stage.
#[derive(Clone, Debug)]
pub struct StageArchive {
    pub grasps: Vec<Grasp>,
    /// Predicted sheet (m).
    pub positions: Vec<Point3>,
    pub report: ConstraintReport,
    /// Simulated force of each gripper on the sheet (N).
    pub forces: Vec<Vector3<f64>>,
    /// The plan's joint angles per robot (rad; empty where not known): the configuration the
    /// robots' bodies are masked out of the clouds at, and the seed of the inverse kinematics
    /// of any other commanded pose.
    pub joints: Vec<Vec<f64>>,
}

/// One observation of a stage.
#[derive(Clone, Debug, Default)]
pub struct ObservationInput {
    pub stage: usize,
    pub clouds: Vec<SensorCloud>,
    /// Force on the sheet per gripper (N), where measured.
    pub forces: Vec<Option<Vector3<f64>>>,
    /// The TCP poses the robots were commanded to (default: the session's current grasps).
    pub commanded: Option<Vec<Pose>>,
    /// Constraint values measured by the cell itself (a monitoring-error report).
    pub measured: Vec<(String, f64)>,
    /// The robots' joint angles as the cell reports them (rad, per robot): the robot mask's
    /// configuration (default: the inverse kinematics of the commanded poses).
    pub joints: Option<Vec<Vec<f64>>>,
}

/// Why an observation could not be judged.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObservationError {
    #[error("stage: the plan has stages 0..{stages}, got {got}")]
    NoSuchStage { got: usize, stages: usize },
    #[error("commanded_poses: {got} poses for {robots} robots")]
    PoseCount { got: usize, robots: usize },
    #[error("joint_angles: {got} robots' angles for {robots} robots")]
    JointsCount { got: usize, robots: usize },
    #[error("joint_angles[{robot}]: {got} angles for the {dof} joints of a {model}")]
    JointsDof {
        robot: usize,
        got: usize,
        dof: usize,
        model: String,
    },
    #[error("wrenches: robot {robot} does not exist ({robots} robots)")]
    NoSuchRobot { robot: usize, robots: usize },
    #[error("measured[{0}].name: unknown constraint `{1}`")]
    UnknownConstraint(usize, String),
    #[error("measured[{0}].value: must be finite")]
    NotFinite(usize),
    #[error("observation: give point clouds, measured constraint values or gripper forces")]
    Nothing,
    #[error("{0}")]
    Cloud(#[from] super::cloud::CloudError),
    #[error("stage setup: {0}")]
    Stage(String),
}

/// The decision with what the cloud showed.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub intervention: Intervention,
    pub cloud: Option<CloudStats>,
    pub coverage: Option<f64>,
    pub deviation_mean_m: Option<f64>,
    pub deviation_p95_m: Option<f64>,
}

/// The monitoring of one plan's execution.
pub struct MonitorSession {
    job: Arc<Job>,
    pub(super) archive: Vec<StageArchive>,
    pub(super) reference: Vec<Reference>,
    pub(super) grasps: Vec<Vec<Grasp>>,
    pub(super) positions: Vec<Vec<Point3>>,
    pub params: MonitorParams,
    pub cloud: CloudParams,
    pub shape: ShapeParams,
    /// Per stage: the grasps the force sensitivities were simulated at, and the simulated forces
    /// of the model and of the two probe materials (re-used while the grasps stay the same).
    sensitivity: std::sync::Mutex<Vec<Option<Sensitivity>>>,
    /// Per stage: the job with the material the last validated material correction estimated
    /// (at that stage or an earlier one: the sheet's material does not change between stages).
    pub(super) belief: Vec<Option<Arc<Job>>>,
    /// Per stage: the believed material error against the job's (signed: + softer and heavier,
    /// relative, first order), and that of the model the stage's reference was simulated with.
    pub(super) belief_offset: Vec<f64>,
    pub(super) reference_offset: Vec<f64>,
    /// Per stage: the standard uncertainty of the believed material error (None: the job's
    /// material, not read).
    pub(super) belief_sigma: Vec<Option<f64>>,
    /// Per stage: whether a correction has been validated there (its reference and grasps are
    /// no longer the plan's).
    pub(super) corrected: Vec<bool>,
    /// Which voxels of the cell lie on the mold, from earlier observations.
    mold_band: MoldBandCache,
    /// Per stage: the sheet's shape as last seen (the predicted shape moved onto the cloud),
    /// where the model settles from when it does not from the predicted shape.
    seen: Vec<Option<Vec<Point3>>>,
    /// Per stage and robot: the last TCP pose the robot mask was made for, with its joint
    /// angles (None: unreachable).
    mask_joints: Vec<Vec<Option<MaskJoints>>>,
    /// Counts the changes of what [`MonitorSession::state`] holds.
    pub(super) revision: u64,
}

/// A TCP pose and the joint angles (rad) that reach it (None: unreachable).
type MaskJoints = (Pose, Option<Vec<f64>>);

#[derive(Clone)]
struct Sensitivity {
    grasps: Vec<Grasp>,
    base: Vec<Vector3<f64>>,
    /// The forces with the material PROBE softer / stiffer (None: that re-simulation did not
    /// settle; the reading is then first order from the other side alone).
    soft: Option<Vec<Vector3<f64>>>,
    stiff: Option<Vec<Vector3<f64>>>,
    /// The model's forces with every gripper moved the grasp position uncertainty along its
    /// pull (None: no allowance, or the state did not settle there).
    pulled: Option<Vec<Vector3<f64>>>,
    /// After a correction: the model's forces settled the other way the sheet can have got
    /// there (from the plan's shape of the stage, as the real sheet moved from the plan's grasps)
    /// — how well the model reproduces its own forces at these grasps.
    other_path: Option<Vec<Vector3<f64>>>,
}

impl MonitorSession {
    pub fn new(job: Arc<Job>, archive: Vec<StageArchive>) -> Self {
        let n = archive.len();
        let params = job.monitor.clone();
        let reference = archive
            .iter()
            .map(|a| Reference {
                report: a.report.clone(),
                forces: a.forces.clone(),
            })
            .collect();
        Self {
            job,
            grasps: archive.iter().map(|a| a.grasps.clone()).collect(),
            positions: archive.iter().map(|a| a.positions.clone()).collect(),
            reference,
            archive,
            params,
            cloud: CloudParams::default(),
            shape: ShapeParams::default(),
            sensitivity: std::sync::Mutex::new(vec![None; n]),
            belief: vec![None; n],
            belief_offset: vec![0.0; n],
            reference_offset: vec![0.0; n],
            belief_sigma: vec![None; n],
            corrected: vec![false; n],
            mold_band: MoldBandCache::new(),
            seen: vec![None; n],
            mask_joints: vec![Vec::new(); n],
            revision: 0,
        }
    }

    /// Changes whenever what [`MonitorSession::state`] holds changes (a correction, other
    /// grasps executed, a restored state): the state need not be stored again while it stays.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Forgets what is only cached (force sensitivities, the robot mask's angles): after the
    /// session's state was replaced.
    pub(super) fn clear_caches(&mut self) {
        let n = self.stages();
        *self.sensitivity.lock().expect("sensitivity lock") = vec![None; n];
        self.mask_joints = vec![Vec::new(); n];
    }

    pub fn robots(&self) -> usize {
        self.job.robots.len()
    }

    pub fn job(&self) -> &Arc<Job> {
        &self.job
    }

    pub fn stages(&self) -> usize {
        self.archive.len()
    }

    /// The grasps being executed at a stage (the plan's, or the last validated correction).
    pub fn grasps(&self, stage: usize) -> &[Grasp] {
        &self.grasps[stage]
    }

    /// The robots' body capsules at a stage: at the joint angles the cell `reported`, else with
    /// the TCPs at `grasps` (the plan's joint angles where the pose is the plan's, else the
    /// inverse kinematics nearest to them; a robot that cannot reach its pose is left out).
    fn robot_bodies(
        &mut self,
        stage: usize,
        grasps: &[Grasp],
        reported: Option<&[Vec<f64>]>,
    ) -> Vec<crate::robot::Capsule> {
        let (link, tool) = (
            self.params.robot_mask_link_radius_m,
            self.params.robot_mask_tool_radius_m,
        );
        if link <= 0.0 && tool <= 0.0 {
            return Vec::new();
        }
        if let Some(q) = reported {
            return q
                .iter()
                .zip(&self.job.robots)
                .flat_map(|(q, setup)| crate::robot::body_capsules(setup, q, link, tool))
                .collect();
        }
        let archive = &self.archive[stage];
        let cache = &mut self.mask_joints[stage];
        cache.resize(grasps.len(), None);
        let mut out = Vec::new();
        for (r, (g, setup)) in grasps.iter().zip(&self.job.robots).enumerate() {
            let planned = archive.joints.get(r).map(Vec::as_slice);
            let q = match &cache[r] {
                Some((pose, q)) if *pose == g.pose => q.clone(),
                _ => {
                    let q = setup.joints_near(&g.pose, planned);
                    cache[r] = Some((g.pose, q.clone()));
                    q
                }
            };
            if let Some(q) = q {
                out.extend(crate::robot::body_capsules(setup, &q, link, tool));
            }
        }
        out
    }

    /// The supports of a stage, with the sheet the prediction has tacked counted as draped: as
    /// the tack loop tacks it (`with_tack_of`: within the ply thickness of the mold, connected
    /// to the draped region), and any other vertex on the mold. The observed shape is judged
    /// with the supports the prediction was judged with: part B's stage 1, its tacked vertices
    /// 0.1–0.3 mm above the wall and counted free, read a mold clearance of 4.4 mm for the
    /// prediction itself against its archived 12.0 mm, and every run halted there.
    fn supports(&self, stage: usize, grasps: &[Grasp]) -> Result<StageSupports, ObservationError> {
        let part = &self.job.part;
        let s = stage_supports(part, stage, grasps, &jaws(&self.job))
            .map_err(|e| ObservationError::Stage(e.to_string()))?;
        let mut s = crate::part::with_tack_of(part, s, &self.positions[stage]);
        for (v, p) in self.positions[stage].iter().enumerate() {
            if !s.draped[v] && !s.held[v] && part.mold_query.distance(p) < 1e-5 {
                s.draped[v] = true;
            }
        }
        Ok(s)
    }

    /// Re-simulates a stage at `grasps` with the model (warm-started from the current shape).
    pub fn resimulate(&self, stage: usize, grasps: &[Grasp]) -> Option<Resim> {
        self.resimulate_with(&self.job, stage, grasps)
    }

    /// The job with its material off by a relative error (bending rigidity × (1 + bending),
    /// areal density × (1 + density)); same mesh.
    pub fn perturbed(&self, bending: f64, density: f64) -> Option<Job> {
        with_material_error(&self.job, bending, density)
    }

    /// The material the session believes a stage's sheet has: the model's, or the estimate a
    /// validated correction was made with.
    fn model_of(&self, stage: usize) -> Arc<Job> {
        self.belief[stage]
            .clone()
            .unwrap_or_else(|| Arc::clone(&self.job))
    }

    /// Re-simulates a stage at `grasps` with `job`'s model.
    pub fn resimulate_with(&self, job: &Job, stage: usize, grasps: &[Grasp]) -> Option<Resim> {
        let t = std::time::Instant::now();
        // From the predicted shape; else from where the sheet was seen (the way the real sheet
        // got there, when the model does not settle from the prediction). Either way with the
        // sheet tacked where the predicted shape has it: a re-simulation at the plan's grasps
        // and material then reproduces the plan's state.
        let predicted = &self.positions[stage];
        let r = resimulate_job(job, predicted, predicted, stage, grasps).or_else(|| {
            self.seen[stage]
                .as_deref()
                .and_then(|seen| resimulate_job(job, seen, predicted, stage, grasps))
        });
        if std::env::var_os("LAYUP_DEBUG_MONITOR").is_some() {
            eprintln!("monitor: re-simulation {:?}", t.elapsed());
        }
        r.map(|r| self.with_arms(job, stage, grasps, r))
    }

    /// Constraint 8's bodies in a re-simulated state: each robot at the joint angles the cell
    /// takes to its grasp (the plan's, else the inverse kinematics nearest to them), against
    /// the mold, the re-simulated sheet and the other robots — a correction that would bring an
    /// arm into the sheet is not validated.
    fn with_arms(&self, job: &Job, stage: usize, grasps: &[Grasp], mut r: Resim) -> Resim {
        let joints = self.joints_near_plan(job, stage, grasps);
        let around = Surroundings {
            mold: &job.part.mold_query,
            sheet: Some(&r.positions),
            horizon_m: ARM_HORIZON_M,
        };
        let choice = ArmChoice::at(&job.robots, grasps, joints, &around);
        if let Some(m) = r.report.get(ConstraintKind::Manipulability).cloned() {
            let judged = with_clearance(&m, &job.robots, &choice, &job.limits);
            r.report.set(ConstraintKind::Manipulability, judged);
        }
        r.joints = choice.joints;
        r
    }

    /// Each robot's joint angles with its TCP at `grasps[k]` at a stage: the plan's where the
    /// pose is the plan's, else the inverse kinematics nearest to them (None: unreachable).
    fn joints_near_plan(&self, job: &Job, stage: usize, grasps: &[Grasp]) -> Vec<Option<Vec<f64>>> {
        let planned = &self.archive[stage].joints;
        grasps
            .iter()
            .zip(&job.robots)
            .enumerate()
            .map(|(k, (g, setup))| setup.joints_near(&g.pose, planned.get(k).map(Vec::as_slice)))
            .collect()
    }

    /// A candidate correction's re-simulation `r` with constraint 8 judged along the move to
    /// it as well: from the executed grasps `from` at the robots' angles `from_joints` (the
    /// cell's reported ones, else the inverse kinematics nearest to the plan's) to `to`
    /// (`correction_move.rs`).
    fn with_move(
        &self,
        job: &Job,
        stage: usize,
        (from, from_joints): (&[Grasp], &[Option<Vec<f64>>]),
        to: &[Grasp],
        mut r: Resim,
    ) -> Resim {
        let Some(m) = r.report.get(ConstraintKind::Manipulability).cloned() else {
            return r;
        };
        if !m.satisfied {
            return r;
        }
        let check = check_correction_move(
            job,
            stage,
            &Side {
                grasps: from,
                joints: from_joints,
                sheet: &self.positions[stage],
            },
            &Side {
                grasps: to,
                joints: &r.joints,
                sheet: &r.positions,
            },
        );
        if let Some(why) = check.blocked {
            let mut blocked = m;
            blocked.satisfied = false;
            r.report
                .set(ConstraintKind::Manipulability, blocked.with_detail(why));
            return r;
        }
        // A carried move arrives on the configuration it left with: where that is another
        // branch than the one judged, constraint 8 is judged again there, and those angles are
        // the correction's.
        let moved = check.arrival.iter().zip(&r.joints).any(|(a, b)| {
            b.as_ref()
                .is_none_or(|b| crate::planner::turn_distance(a, b) > 1e-3)
        });
        if moved {
            let (judged, choice) = crate::planner::arrival(
                &job.robots,
                &job.part.mold_query,
                &job.limits,
                to,
                Some(&r.positions),
                &m,
                &check.arrival,
            );
            r.report.set(ConstraintKind::Manipulability, judged);
            r.joints = choice.joints;
        }
        if let Some(why) = self.onward_blocked(job, stage, to, &r) {
            if let Some(mut blocked) = r.report.get(ConstraintKind::Manipulability).cloned() {
                blocked.satisfied = false;
                r.report
                    .set(ConstraintKind::Manipulability, blocked.with_detail(why));
            }
        }
        r
    }

    /// Why the cell could not go on from a corrected state `r` (grasps `to`) of `stage` to the
    /// plan's next stage (`correction_move::check_onward_move`): its move blocked, or the arms
    /// arriving there on a configuration that breaks constraint 8; after the last stage, with
    /// home angles in the job, the retreat home from the corrected grasps blocked
    /// (`planner::retreat`). `None`: it can (or the corrected state already breaks constraint
    /// 8, or `stage` is the last and the job has no home angles).
    fn onward_blocked(&self, job: &Job, stage: usize, to: &[Grasp], r: &Resim) -> Option<String> {
        let next = stage + 1;
        if !r
            .report
            .get(ConstraintKind::Manipulability)
            .is_some_and(|m| m.satisfied)
        {
            return None;
        }
        if next >= self.stages() {
            return crate::planner::retreat(job, stage, to, &r.joints).and_then(|m| m.blocked);
        }
        let grasps = &self.grasps[next];
        let joints = self.joints_near_plan(job, next, grasps);
        let check = check_onward_move(
            job,
            stage,
            &Side {
                grasps: to,
                joints: &r.joints,
                sheet: &r.positions,
            },
            &Side {
                grasps,
                joints: &joints,
                sheet: &self.positions[next],
            },
        );
        if check.blocked.is_some() {
            return check.blocked;
        }
        let moved = check.arrival.iter().zip(&joints).any(|(a, b)| {
            b.as_ref()
                .is_none_or(|b| crate::planner::turn_distance(a, b) > 1e-3)
        });
        if !moved {
            return None;
        }
        let reach = self.reference[next]
            .report
            .get(ConstraintKind::Manipulability)?;
        let (judged, _) = crate::planner::arrival(
            &job.robots,
            &job.part.mold_query,
            &job.limits,
            grasps,
            Some(&self.positions[next]),
            reach,
            &check.arrival,
        );
        (!judged.satisfied).then(|| {
            format!(
                "the arms would arrive at stage {next}'s grasps on the configuration their \
                 straight moves {} keep, and there {}",
                super::correction_move::from_corrected(stage),
                judged.detail.as_deref().unwrap_or("constraint 8 fails")
            )
        })
    }
}

/// Re-simulates a stage of `job` at `grasps`, warm-started from `warm`, with the sheet tacked
/// onto the mold where `tacked` (a settled shape of the stage) has it.
fn resimulate_job(
    job: &Job,
    warm: &[Point3],
    tacked: &[Point3],
    stage: usize,
    grasps: &[Grasp],
) -> Option<Resim> {
    let part = &job.part;
    let reach = reachability(&job.robots, grasps, &job.limits, &job.search.ik, None);
    // The plan's solver budget: a state the planner would not have accepted as settled is not a
    // re-simulation either.
    let Held { settled, forces } = settle_held(
        job,
        stage,
        grasps,
        Some(warm),
        Some(tacked),
        Some(job.search.max_newton_iterations),
    )?;
    let mut report = judge_shape(
        part,
        stage,
        &settled.supports,
        grasps,
        &settled.report.positions,
        &job.limits,
        &reach.manipulability,
    );
    // The elastic energy from the solver's own energies (judge_shape sees shapes only).
    let undraped: Vec<bool> = settled.supports.draped.iter().map(|d| !d).collect();
    let (em, eb) = part.model.elastic_energy_of(
        &settled.report.positions,
        &undraped,
        &part.model.supports_for(&settled.supports.sets),
    );
    report.set(
        ConstraintKind::ElasticEnergy,
        crate::constraints::ConstraintValue::judge(
            ConstraintKind::ElasticEnergy,
            em + eb,
            job.limits.max_elastic_energy_j,
        ),
    );
    Some(Resim {
        report,
        forces,
        positions: settled.report.positions,
        joints: Vec::new(),
    })
}

impl MonitorSession {
    /// A halt when a robot was commanded farther from the stage's grasp (the plan's, or the
    /// last validated correction's, whichever is nearer) than `max_commanded_offset_m` or
    /// `max_commanded_rotation_rad`: the observation is of some other grasp, and judging it
    /// against this stage's model would read the difference as a material or shape error.
    fn commanded_elsewhere(&self, stage: usize, poses: &[Pose]) -> Option<Intervention> {
        let p = &self.params;
        let mut errors = Vec::new();
        let mut why = Vec::new();
        for (r, pose) in poses.iter().enumerate() {
            let off = |g: &[Grasp]| g.get(r).map(|g| g.pose.error_to(pose));
            let (d, a) = [off(&self.grasps[stage]), off(&self.archive[stage].grasps)]
                .into_iter()
                .flatten()
                .fold((f64::INFINITY, f64::INFINITY), |(d, a), (d2, a2)| {
                    (d.min(d2), a.min(a2))
                });
            // NaN (a pose no arithmetic can compare) fails too.
            let far = d.is_nan() || d > p.max_commanded_offset_m;
            let turned = a.is_nan() || a > p.max_commanded_rotation_rad;
            for (bad, name, value, limit, unit) in [
                (far, "commanded_offset", d, p.max_commanded_offset_m, "m"),
                (
                    turned,
                    "commanded_rotation",
                    a,
                    p.max_commanded_rotation_rad,
                    "rad",
                ),
            ] {
                if bad {
                    errors.push(QuantityError {
                        name: format!("{name}[{r}]"),
                        observed: value,
                        reference: 0.0,
                        expected: 0.0,
                        error: value,
                        tolerance: limit,
                        halt: limit,
                        within_limit: false,
                        band: Band::Halt,
                    });
                    why.push(format!(
                        "robot {r} was commanded {value:.3} {unit} from stage {stage}'s grasp \
                         (monitor.max_{name}_{unit} {limit})"
                    ));
                }
            }
        }
        if errors.is_empty() {
            return None;
        }
        let which = if self.corrected[stage] {
            "the plan's and the last validated correction's"
        } else {
            "the plan's"
        };
        Some(Intervention {
            case: Case::Halt,
            errors,
            corrected: None,
            resim: None,
            reason: format!(
                "the cell is not executing this stage's grasps ({which}): {}",
                why.join("; ")
            ),
            uncorrectable: false,
        })
    }

    /// Judges one observation and, on a validated correction, makes it the stage's new
    /// reference.
    pub fn observe(&mut self, input: &ObservationInput) -> Result<Outcome, ObservationError> {
        let stage = input.stage;
        if stage >= self.stages() {
            return Err(ObservationError::NoSuchStage {
                got: stage,
                stages: self.stages(),
            });
        }
        let robots = self.job.robots.len();
        if input.clouds.is_empty() && input.measured.is_empty() && input.forces.is_empty() {
            return Err(ObservationError::Nothing);
        }
        let mut grasps = self.grasps[stage].clone();
        if let Some(poses) = &input.commanded {
            if poses.len() != robots {
                return Err(ObservationError::PoseCount {
                    got: poses.len(),
                    robots,
                });
            }
            for (g, p) in grasps.iter_mut().zip(poses) {
                g.pose = *p;
            }
        }
        if let Some(q) = &input.joints {
            if q.len() != robots {
                return Err(ObservationError::JointsCount {
                    got: q.len(),
                    robots,
                });
            }
            for (r, (q, setup)) in q.iter().zip(&self.job.robots).enumerate() {
                if q.len() != setup.arm.dof() {
                    return Err(ObservationError::JointsDof {
                        robot: r,
                        got: q.len(),
                        dof: setup.arm.dof(),
                        model: setup.arm.name.clone(),
                    });
                }
            }
        }
        if input.forces.len() > robots {
            return Err(ObservationError::NoSuchRobot {
                robot: input.forces.len() - 1,
                robots,
            });
        }
        if let Some(poses) = &input.commanded {
            if let Some(halt) = self.commanded_elsewhere(stage, poses) {
                return Ok(Outcome {
                    intervention: halt,
                    cloud: None,
                    coverage: None,
                    deviation_mean_m: None,
                    deviation_p95_m: None,
                });
            }
        }
        let mut observed = Observed {
            forces: input.forces.clone(),
            ..Observed::default()
        };
        let mut out = Outcome {
            intervention: Intervention::default(),
            cloud: None,
            coverage: None,
            deviation_mean_m: None,
            deviation_p95_m: None,
        };
        let bodies = if input.clouds.is_empty() {
            Vec::new()
        } else {
            self.robot_bodies(stage, &grasps, input.joints.as_deref())
        };
        let part = &self.job.part;
        if !input.clouds.is_empty() {
            let t0 = std::time::Instant::now();
            let sheet = process_with(
                &input.clouds,
                &part.mold_query,
                &bodies,
                &self.cloud,
                &mut self.mold_band,
            )?;
            let t1 = t0.elapsed();
            let supports = self.supports(stage, &grasps)?;
            let free = free_mask(&supports);
            let mesh = part.model.mesh();
            let shape = estimate(
                &self.positions[stage],
                &mesh.triangles,
                &free,
                part.model.mean_edge_m(),
                &sheet,
                &self.shape,
            );
            let manip = self.reference[stage]
                .report
                .get(ConstraintKind::Manipulability)
                .cloned()
                .unwrap_or_else(|| {
                    crate::constraints::ConstraintValue::not_applicable(0.0, "not measured")
                });
            let t2 = t0.elapsed();
            let report = judge_shape(
                part,
                stage,
                &supports,
                &grasps,
                &shape.positions,
                &self.job.limits,
                &manip,
            );
            if std::env::var_os("LAYUP_DEBUG_MONITOR").is_some() {
                eprintln!(
                    "monitor: pipeline {t1:?}, shape {:?}, judge {:?}",
                    t2 - t1,
                    t0.elapsed() - t2
                );
            }
            for k in CLOUD_MEASURED {
                if let Some(v) = report.get(k).and_then(|c| c.value) {
                    observed.values.push((k, v));
                }
            }
            self.seen[stage] = Some(shape.positions.clone());
            observed.deviation_p95_m = Some(shape.deviation_p95_m);
            observed.coverage = Some(shape.coverage);
            out.cloud = Some(sheet.stats);
            out.coverage = Some(shape.coverage);
            out.deviation_mean_m = Some(shape.deviation_mean_m);
            out.deviation_p95_m = Some(shape.deviation_p95_m);
        }
        for (i, (name, value)) in input.measured.iter().enumerate() {
            let kind = ConstraintKind::ALL
                .into_iter()
                .find(|k| k.name() == name)
                .ok_or_else(|| ObservationError::UnknownConstraint(i, name.clone()))?;
            if !value.is_finite() {
                return Err(ObservationError::NotFinite(i));
            }
            observed.values.retain(|(k, _)| *k != kind);
            observed.values.push((kind, *value));
        }
        let reference = self.reference[stage].clone();
        let estimate = self.estimate_material(stage, &grasps, &reference, &mut observed);
        let (estimated, forces_now, offset) = match estimate {
            Some(e) => (Some(e.job), e.forces, Some((e.offset, e.sigma))),
            None => (None, None, None),
        };
        let boundary = &part.boundary;
        let believed = self.model_of(stage);
        let fix = match &estimated {
            Some(est) => {
                self.restore_forces(est, stage, &grasps, &reference, forces_now.as_deref(), 0.0)
            }
            None => self.unexplained_force_fix(stage, &grasps, &reference, &observed, &believed),
        };
        // Where the arms are, resolved once for every candidate's move (and only if there is
        // a candidate).
        let executed_joints = std::cell::OnceCell::new();
        let validate = |g: &[Grasp]| {
            let job: &Job = estimated.as_ref().unwrap_or(&believed);
            let from = executed_joints.get_or_init(|| match &input.joints {
                Some(q) => q.iter().cloned().map(Some).collect(),
                None => self.joints_near_plan(job, stage, &grasps),
            });
            self.resimulate_with(job, stage, g)
                .map(|r| self.with_move(job, stage, (&grasps, from.as_slice()), g, r))
        };
        let intervention = decide(
            &reference,
            &observed,
            &grasps,
            boundary,
            &self.params,
            fix.as_deref(),
            &validate,
        );
        if let (Some(g), Some(resim)) = (&intervention.corrected, &intervention.resim) {
            // What to expect next. Validated with the material as estimated, the re-simulation
            // already explains the forces; otherwise the real sheet keeps its bias against the
            // model at the corrected grasps.
            let mut report = resim.report.clone();
            let mut forces = resim.forces.clone();
            if estimated.is_none() {
                for e in &intervention.errors {
                    if let Some(k) = ConstraintKind::ALL.into_iter().find(|k| k.name() == e.name)
                        && let Some(mut v) = report.get(k).cloned()
                        && let Some(x) = v.value
                    {
                        v.value = Some(x + e.error);
                        report.set(k, v);
                    }
                }
                for (r, f) in forces.iter_mut().enumerate() {
                    if let (Some(o), Some(a)) = (
                        observed.forces.get(r).copied().flatten(),
                        reference.forces.get(r),
                    ) {
                        *f += o - a;
                    }
                }
            }
            if let (Some(est), Some((offset, sigma))) = (&estimated, offset) {
                // The material is the sheet's: this and every later stage believe it now —
                // when it was read at the plan's grasps. A reading at grasps already corrected
                // at this stage informs this stage only: those states are chosen to restore the
                // forces, can hold the sheet near taut, where the forces respond to where the
                // sheet settles more than to its material, and chained readings there drift.
                let est = Arc::new(est.clone());
                let mut cache = self.sensitivity.lock().expect("sensitivity lock");
                let last = if self.corrected[stage] {
                    stage + 1
                } else {
                    self.belief.len()
                };
                for t in stage..last {
                    self.belief[t] = Some(Arc::clone(&est));
                    self.belief_offset[t] = offset;
                    self.belief_sigma[t] = Some(sigma);
                    cache[t] = None;
                }
                drop(cache);
                self.reference_offset[stage] = offset;
            }
            self.reference[stage] = Reference { report, forces };
            self.corrected[stage] = true;
            self.grasps[stage] = g.clone();
            self.positions[stage] = resim.positions.clone();
            self.revision += 1;
        } else if self.grasps[stage] != grasps {
            self.grasps[stage] = grasps;
            self.revision += 1;
        }
        out.intervention = intervention;
        let forces_read = observed.forces.iter().any(Option::is_some);
        if out.intervention.case == Case::Halt
            && out.intervention.uncorrectable
            && forces_read
            && observed.material_error.is_none()
        {
            // Why no rule could act: the forces were never read as a material error.
            out.intervention.reason = format!(
                "the model could not be re-simulated at the executed grasps, so the gripper \
                 forces could not be read as a material error (a plan stored by an earlier \
                 build may need re-planning); {}",
                out.intervention.reason
            );
        }
        Ok(out)
    }
}

/// Relative material perturbation of the force-sensitivity simulations.
const PROBE: f64 = 0.05;

/// A material estimate beyond the tolerance.
struct Estimate {
    /// The job with the material as estimated.
    job: Job,
    /// Its gripper forces at the executed grasps, when the estimate simulated them.
    forces: Option<Vec<Vector3<f64>>>,
    /// The estimated material error against the job's (signed, first order).
    offset: f64,
    /// Its standard uncertainty (relative).
    sigma: f64,
}

/// `grasps` with every gripper moved `by_m` along the pull of its force on the sheet (`forces`;
/// up where a gripper feels no force).
fn pulled_apart(grasps: &[Grasp], forces: &[Vector3<f64>], by_m: f64) -> Vec<Grasp> {
    grasps
        .iter()
        .zip(pull_directions(forces))
        .map(|(g, u)| {
            let mut g = *g;
            g.pose.translation += u * by_m;
            g
        })
        .collect()
}

/// `model` off by the signed relative error `err` (+: softer and heavier).
fn along_belief(model: &Job, err: f64) -> Option<Job> {
    with_material_error(model, -err, err)
}

/// First probe of the force-restoring secant, m.
const RESTORE_PROBE_M: f64 = 1e-4;
/// Largest secant step of the force-restoring search, m.
const RESTORE_STEP_M: f64 = 0.003;
/// Secant re-simulations at most when refining a material estimate beyond the tolerance.
const REFINE_STEPS: usize = 3;
/// A refined estimate is accepted when it explains the observed force change to within this
/// share (0.03 = 3 %).
const REFINE_SHARE_TOL: f64 = 0.03;
/// A refined estimate is used only within this factor of the linear one.
const REFINE_RATIO: f64 = 2.0;
/// The largest material error the refinement considers (relative; 0.9 = 90 %).
const MAX_MATERIAL_ERROR: f64 = 0.9;

impl MonitorSession {
    /// Forces off in a way no material error explains (or that the reading cannot tell): with
    /// the believed material, the grippers move along their pulls until the model's forces plus
    /// the observed bias against the model at these grasps are the reference's — each gripper by
    /// its own distance when one pulls more than expected and another less. None when no force
    /// is beyond its tolerance or the model's forces at these grasps are not known.
    fn unexplained_force_fix(
        &self,
        stage: usize,
        grasps: &[Grasp],
        reference: &Reference,
        observed: &Observed,
        believed: &Job,
    ) -> Option<Vec<Grasp>> {
        let errs = super::decision::errors(reference, observed, &self.params);
        let off = errs
            .iter()
            .any(|e| e.name.starts_with("force[") && e.band == Band::Beyond);
        if !off {
            return None;
        }
        let base = self.sensitivity.lock().expect("sensitivity lock")[stage]
            .as_ref()
            .filter(|c| c.grasps == grasps)
            .map(|c| c.base.clone())?;
        // How much more each gripper pulls than the model at these grasps (N; 0 where not
        // measured).
        let bias: Vec<f64> = (0..reference.forces.len())
            .map(|r| {
                observed
                    .forces
                    .get(r)
                    .copied()
                    .flatten()
                    .zip(base.get(r))
                    .map_or(0.0, |(o, b)| o.norm() - b.norm())
            })
            .collect();
        if opposite_senses(&errs) {
            return self.restore_each_gripper(believed, stage, grasps, reference, &base, &bias);
        }
        let robots = reference.forces.len().max(1) as f64;
        let mean_bias = bias.iter().sum::<f64>() / robots;
        // Moves along the pulls change the pulls' magnitudes only: a force off across them has
        // no such correction.
        self.restore_forces(believed, stage, grasps, reference, Some(&base), mean_bias)
            .filter(|g| g != grasps)
    }

    /// Estimates the material error the gripper forces imply: the measured force change is
    /// fitted to the simulated force sensitivity to a material error in either shape-changing
    /// direction (softer + heavier, stiffer + lighter). Sets `observed.material_error` and the
    /// explained forces; returns the job with the material so estimated when it is beyond the
    /// tolerance (for the correction and its validation), with its simulated gripper forces at
    /// `grasps` when the refinement computed them.
    fn estimate_material(
        &self,
        stage: usize,
        grasps: &[Grasp],
        reference: &Reference,
        observed: &mut Observed,
    ) -> Option<Estimate> {
        let measured: Vec<usize> = (0..observed.forces.len())
            .filter(|&r| observed.forces[r].is_some() && r < reference.forces.len())
            .collect();
        if measured.is_empty() {
            return None;
        }
        let model = self.model_of(stage);
        let cached = self.sensitivity.lock().expect("sensitivity lock")[stage]
            .clone()
            .filter(|c| c.grasps == grasps);
        let sens = match cached {
            Some(c) => c,
            None => {
                let forces =
                    |job: &Job, g: &[Grasp]| self.resimulate_with(job, stage, g).map(|r| r.forces);
                let base = forces(&model, grasps)?;
                let u = self.params.grasp_position_uncertainty_m;
                let pulled = if u > 0.0 {
                    forces(&model, &pulled_apart(grasps, &base, u))
                } else {
                    None
                };
                let other_path = if self.corrected[stage] {
                    let archived = &self.archive[stage].positions;
                    resimulate_job(&model, archived, archived, stage, grasps).map(|r| r.forces)
                } else {
                    None
                };
                let soft =
                    with_material_error(&model, -PROBE, PROBE).and_then(|j| forces(&j, grasps));
                let stiff =
                    with_material_error(&model, PROBE, -PROBE).and_then(|j| forces(&j, grasps));
                if soft.is_none() && stiff.is_none() {
                    return None;
                }
                let c = Sensitivity {
                    other_path,
                    grasps: grasps.to_vec(),
                    soft,
                    stiff,
                    base,
                    pulled,
                };
                self.sensitivity.lock().expect("sensitivity lock")[stage] = Some(c.clone());
                c
            }
        };
        // Against the believed model re-simulated from the current shape (the same way the
        // sheet got there), not the archived numbers alone: the state a sheet settles in can
        // depend on the path (tack), and the re-simulation follows the executed one.
        let delta: Vec<Vector3<f64>> = measured
            .iter()
            .map(|&r| observed.forces[r].expect("measured") - sens.base[r])
            .collect();
        let per = |f: &[Vector3<f64>]| -> Vec<Vector3<f64>> {
            measured
                .iter()
                .map(|&k| (f[k] - sens.base[k]) / PROBE)
                .collect()
        };
        let soft = sens.soft.as_deref().map(per);
        let stiff = sens.stiff.as_deref().map(per);
        let MaterialFit {
            error: err,
            per_unit: d,
            coefficient: coef,
            probe_on_side,
            residual,
        } = fit_material(&delta, soft.as_deref(), stiff.as_deref())?;
        let probe = match probe_on_side {
            Some(ProbeSide::Soft) => sens.soft.as_ref(),
            Some(ProbeSide::Stiff) => sens.stiff.as_ref(),
            None => None,
        };
        let mut explained = reference.forces.clone();
        for (i, &k) in measured.iter().enumerate() {
            explained[k] = sens.base[k] + d[i] * coef;
        }
        let dm: f64 = d.iter().map(|v| v.norm_squared()).sum::<f64>().sqrt();
        // How uncertain the forces are at these grasps: what the grasp position uncertainty
        // makes of them, and (after a correction) how far the model's own forces depend on the
        // way the sheet got there; and what that makes of the reading fitted to them (as if the
        // whole change were along the material's: the grippers may be off in any direction).
        let change = |other: &Option<Vec<Vector3<f64>>>, k: usize| {
            other
                .as_ref()
                .filter(|o| k < o.len() && k < sens.base.len())
                .map_or(0.0, |o| (o[k] - sens.base[k]).norm())
        };
        let force_u: Option<Vec<f64>> =
            (sens.pulled.is_some() || sens.other_path.is_some()).then(|| {
                (0..reference.forces.len())
                    .map(|k| change(&sens.pulled, k).hypot(change(&sens.other_path, k)))
                    .collect()
            });
        let state_u = force_u.as_ref().map_or(0.0, |u| {
            let du: f64 = measured.iter().map(|&k| u[k] * u[k]).sum::<f64>().sqrt();
            if dm > 0.0 { du / dm } else { 0.0 }
        });
        // The fit's own standard error: the force change the material does not explain, per
        // degree of freedom, over the force change per unit material error.
        let components = 3 * measured.len();
        let fit_u = if dm > 0.0 && components > 1 {
            (residual / (components - 1) as f64).sqrt() / dm
        } else {
            0.0
        };
        let reading_u = fit_u.hypot(state_u);
        observed.force_uncertainty_n = force_u;
        // The error is judged against the model the stage's reference was simulated with
        // (the job's, or a correction's estimate); the fit is against the believed one.
        let against = self.belief_offset[stage] - self.reference_offset[stage];
        if std::env::var_os("LAYUP_DEBUG_MONITOR").is_some() {
            let dd: f64 = delta.iter().map(|e| e.norm_squared()).sum();
            eprintln!(
                "monitor: stage {stage} linear err {err:+.4} |delta| {:.4} N |dF/dm| {dm:.3} N \
                 residual share {:.3} against {against:+.4} uncertainty fit {fit_u:.4} state \
                 {state_u:.4} forces {:?} base {:?} observed {:?}",
                dd.sqrt(),
                residual / dd.max(1e-300),
                observed.force_uncertainty_n,
                sens.base,
                observed.forces
            );
        }
        // The reading (absolute: against the job's material) and, once a correction has been
        // made with an estimate (at this stage or an earlier one), its weighted mean with that
        // estimate: the sheet's material does not change from stage to stage, and a stage
        // whose forces respond to where the sheet settles more than to its material (a sheet
        // near taut, tacked differently) then moves the estimate by its share only. Each
        // weighs by the inverse of its variance.
        let judge = |reading: f64| -> (f64, f64) {
            let own = self.belief_offset[stage] + reading;
            match self.belief_sigma[stage] {
                Some(sb) => {
                    let (w0, w1) = (
                        1.0 / sb.max(1e-4).powi(2),
                        1.0 / reading_u.max(1e-4).powi(2),
                    );
                    (
                        (w0 * self.belief_offset[stage] + w1 * own) / (w0 + w1),
                        (w0 + w1).sqrt().recip(),
                    )
                }
                _ => (own, reading_u),
            }
        };
        let within = |(m, u): (f64, f64)| {
            (m - self.reference_offset[stage]).abs() <= self.params.material_tolerance_rel + 2.0 * u
        };
        let record = |observed: &mut Observed, (m, u): (f64, f64)| {
            observed.material_error = Some(m - self.reference_offset[stage]);
            observed.material_uncertainty = Some(u);
        };
        let combined = judge(err);
        observed.explained_forces = Some(explained.clone());
        record(observed, combined);
        if within(combined) {
            return None;
        }
        // An estimate the reading alone does not carry (a mean with an earlier one): the job at
        // the mean, its forces to be simulated.
        let at_mean = |(m, u): (f64, f64)| {
            along_belief(&model, m - self.belief_offset[stage]).map(|job| Estimate {
                job,
                forces: None,
                offset: m,
                sigma: u,
            })
        };
        if err.abs() <= PROBE || combined.0 != self.belief_offset[stage] + err {
            // Within the probe the linear fit is as good as a refinement.
            return at_mean(combined);
        }
        // Beyond the tolerance the estimate matters (it decides between a correction and a
        // halt, and the correction is simulated with it), and far from the ±5 % probe the force
        // response is not linear: refine the magnitude along the fitted direction by secant
        // steps on the re-simulated response, measured as the share of the observed force
        // change it explains (1 = all of it).
        let sign = err.signum();
        let along = |m: f64| with_material_error(&model, -sign * m, sign * m);
        let dd: f64 = delta.iter().map(|e| e.norm_squared()).sum();
        let share = |f: &[Vector3<f64>]| -> f64 {
            measured
                .iter()
                .zip(&delta)
                .map(|(&k, e)| (f[k] - sens.base[k]).dot(e))
                .sum::<f64>()
                / dd.max(1e-300)
        };
        let (mut m0, mut s0) = probe.map_or((0.0, 0.0), |f| (PROBE, share(f)));
        let mut m1 = err.abs();
        let mut best: Option<(f64, f64, Job, Vec<Vector3<f64>>)> = None;
        for _ in 0..REFINE_STEPS {
            let Some(job) = along(m1) else { break };
            let Some(r) = self.resimulate_with(&job, stage, grasps) else {
                break;
            };
            let s1 = share(&r.forces);
            if best
                .as_ref()
                .is_none_or(|b| (s1 - 1.0).abs() < (b.1 - 1.0).abs())
            {
                best = Some((m1, s1, job, r.forces));
            }
            if (s1 - 1.0).abs() <= REFINE_SHARE_TOL || (s1 - s0).abs() < 1e-9 {
                break;
            }
            let m2 = (m1 + (1.0 - s1) * (m1 - m0) / (s1 - s0)).clamp(0.0, MAX_MATERIAL_ERROR);
            (m0, s0) = (m1, s1);
            m1 = m2;
        }
        // A refinement far below the linear estimate means the forces do not respond to the
        // material in one way along this path (a sheet that goes taut or sticks differently):
        // the linear estimate is kept then, so that a large error is never talked down. Far
        // above it, the refinement is taken when it explains the observed force change (a
        // response that saturates beyond the probe, as a stiffer sheet's can: the linear
        // reading of a 20 % error can be 10 %).
        let best = best.filter(|b| {
            let ratio = b.0 / err.abs();
            ratio >= 1.0 / REFINE_RATIO
                && (ratio <= REFINE_RATIO || (b.1 - 1.0).abs() <= REFINE_SHARE_TOL)
        });
        let Some((m, _, job, forces)) = best else {
            // The refinement could not simulate or did not agree: keep the linear estimate.
            return at_mean(combined);
        };
        let err = sign * m;
        if std::env::var_os("LAYUP_DEBUG_MONITOR").is_some() {
            eprintln!("monitor: stage {stage} refined err {err:+.4}");
        }
        for &k in &measured {
            explained[k] = forces[k];
        }
        let refined = judge(err);
        observed.explained_forces = Some(explained);
        record(observed, refined);
        if within(refined) {
            return None;
        }
        Some(Estimate {
            job,
            forces: Some(forces),
            offset: refined.0,
            sigma: refined.1,
        })
    }

    /// Grasps that bring the gripper forces back to the reference under the estimated material:
    /// every gripper moves along its own pull direction by a common distance found by secant
    /// steps on the re-simulated mean force magnitude. `at_grasps`: the forces already simulated
    /// under `est` at `grasps`, if any; `bias_n`: how much more the real sheet pulls than `est`
    /// at `grasps` (mean magnitude, N), kept at the corrected grasps.
    fn restore_forces(
        &self,
        est: &Job,
        stage: usize,
        grasps: &[Grasp],
        reference: &Reference,
        at_grasps: Option<&[Vector3<f64>]>,
        bias_n: f64,
    ) -> Option<Vec<Grasp>> {
        let target: f64 = reference.forces.iter().map(|f| f.norm()).sum::<f64>()
            / reference.forces.len() as f64
            - bias_n;
        let moved = |d: f64| pulled_apart(grasps, &reference.forces, d);
        let mean = |f: &[Vector3<f64>]| f.iter().map(|f| f.norm()).sum::<f64>() / f.len() as f64;
        let gap = |d: f64| -> Option<f64> {
            let r = self.resimulate_with(est, stage, &moved(d))?;
            if std::env::var_os("LAYUP_DEBUG_MONITOR").is_some() {
                eprintln!(
                    "monitor: restore d = {d:.5} m: gap {:.4} N",
                    mean(&r.forces) - target
                );
            }
            Some(mean(&r.forces) - target)
        };
        let max = self.params.max_correction_m;
        let g0 = match at_grasps {
            Some(f) if !f.is_empty() => mean(f) - target,
            _ => gap(0.0)?,
        };
        let (mut d0, g0) = (0.0, g0);
        // A small first probe: a taut sheet (nearly inextensible prepreg) changes its pull by
        // tens of newtons per 0.1 mm, a slack one by little. The pull against the move has a
        // kink where the sheet goes taut, where secant steps overshoot: they extrapolate (by at
        // most `RESTORE_STEP_M` a step) only until the target is bracketed, then the bracket
        // is narrowed by false position (Illinois), never left.
        let d1 = if g0 > 0.0 {
            -RESTORE_PROBE_M
        } else {
            RESTORE_PROBE_M
        };
        let mut a = (d0, g0);
        let mut b = (d1, gap(d1)?);
        let mut best = if b.1.abs() < a.1.abs() { b } else { a };
        let tol = 0.01 * target.max(1e-9);
        for _ in 0..6 {
            if best.1.abs() < tol || (b.1 - a.1).abs() < 1e-12 {
                break;
            }
            let bracketed = a.1.signum() != b.1.signum();
            let secant = -b.1 * (b.0 - a.0) / (b.1 - a.1);
            let d = if bracketed {
                b.0 + secant
            } else {
                b.0 + secant.clamp(-RESTORE_STEP_M, RESTORE_STEP_M)
            }
            .clamp(-max, max);
            // A trial the FEM cannot settle (a stretched or wrinkled sheet) ends neither the
            // search nor the correction: the step is halved back towards the last good point.
            let c = match gap(d) {
                Some(g) => (d, g),
                None => {
                    let half = 0.5 * (b.0 + d);
                    match gap(half) {
                        Some(g) => (half, g),
                        None => break,
                    }
                }
            };
            if c.1.abs() < best.1.abs() {
                best = c;
            }
            if bracketed && c.1.signum() == b.1.signum() {
                a.1 *= 0.5;
            } else {
                a = b;
            }
            b = c;
        }
        d0 = best.0;
        Some(moved(d0))
    }

    /// Grasps that bring every gripper's pull back to its own target under `est`: gripper k
    /// moves along its reference pull by its own distance until the model pulls
    /// |reference k| − `bias_n[k]` (N), `bias_n[k]` being how much more the real sheet pulls
    /// than `est` at `grasps` (kept at the corrected grasps). `base`: the forces `est` gives at
    /// `grasps`.
    fn restore_each_gripper(
        &self,
        est: &Job,
        stage: usize,
        grasps: &[Grasp],
        reference: &Reference,
        base: &[Vector3<f64>],
        bias_n: &[f64],
    ) -> Option<Vec<Grasp>> {
        let n = reference.forces.len();
        if base.len() != n || bias_n.len() != n || grasps.len() != n {
            return None;
        }
        let dirs = pull_directions(&reference.forces);
        let targets: Vec<f64> = (0..n)
            .map(|k| (reference.forces[k].norm() - bias_n[k]).max(0.0))
            .collect();
        let start: Vec<f64> = base.iter().map(|f| f.norm()).collect();
        let pulls = |x: &[f64]| -> Option<Vec<f64>> {
            let r = self.resimulate_with(est, stage, &moved_each(grasps, &dirs, x))?;
            if std::env::var_os("LAYUP_DEBUG_MONITOR").is_some() {
                eprintln!("monitor: restore each {x:?} m: pulls {:?} N", r.forces);
            }
            Some(r.forces.iter().map(|f| f.norm()).collect())
        };
        let p = RestoreEach {
            probe_m: RESTORE_PROBE_M,
            step_m: RESTORE_STEP_M,
            max_m: self.params.max_correction_m,
            steps: 6,
            tolerance_rel: 0.01,
        };
        let x = restore_each(&start, &targets, &pulls, &p)?;
        Some(moved_each(grasps, &dirs, &x))
    }
}

/// Whether the grippers' forces are off in opposite senses: one beyond its tolerance, and
/// another whose pull is off the other way by more than half its tolerance.
fn opposite_senses(errs: &[QuantityError]) -> bool {
    let forces: Vec<&QuantityError> = errs
        .iter()
        .filter(|e| e.name.starts_with("force["))
        .collect();
    let sense = |e: &QuantityError| e.observed - e.reference;
    forces.iter().any(|a| {
        a.band == Band::Beyond
            && forces
                .iter()
                .any(|b| sense(a) * sense(b) < 0.0 && sense(b).abs() > 0.5 * b.tolerance)
    })
}

impl StageArchive {
    /// The grasp at arc length `s_m` held at TCP `position` (m) with `rotation` (row-major).
    pub fn grasp(
        part: &crate::part::Part,
        s_m: f64,
        position: [f64; 3],
        rotation: &[[f64; 3]; 3],
    ) -> Grasp {
        Grasp {
            at: part.boundary.at(s_m),
            pose: Pose::from_matrix(
                Vector3::from(position),
                nalgebra::Matrix3::from_row_slice(&rotation.concat()),
            ),
        }
    }

    /// The archive of every stage of a plan made for `part`.
    pub fn from_plan(part: &crate::part::Part, plan: &crate::planner::Plan) -> Vec<StageArchive> {
        plan.stages
            .iter()
            .map(|s| StageArchive {
                grasps: s
                    .grasps
                    .iter()
                    .map(|g| Self::grasp(part, g.boundary_s_m, g.position, &g.rotation))
                    .collect(),
                positions: s.vertices.iter().map(|p| Vector3::from(*p)).collect(),
                report: s.constraints.clone(),
                forces: s
                    .grasps
                    .iter()
                    .map(|g| Vector3::from(g.reaction_force_n))
                    .collect(),
                joints: s.grasps.iter().map(|g| g.joints.clone()).collect(),
            })
            .collect()
    }
}
