//! What a monitoring session has learnt beyond the plan, as plain data: per stage the grasps
//! being executed (where not the plan's), the reference a validated correction made (the
//! re-simulated sheet, its constraint values and gripper forces) and the material the session
//! believes the sheet has. Enough to resume an execution's session on another stream, or after
//! a restart, with the same decisions as if it had never stopped ([`MonitorSession::state`],
//! [`MonitorSession::restore`]). What the session only caches (force sensitivities, the robot
//! mask's angles, the mold's voxels) is rebuilt on demand.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::decision::Reference;
use super::held::with_material_error;
use super::session::MonitorSession;
use crate::constraints::{ConstraintKind, ConstraintReport, ConstraintValue};
use crate::part::Grasp;
use crate::robot::Pose;

/// An execution's session state: the stages where it differs from the plan.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionState {
    pub stages: Vec<StageState>,
}

/// One stage's state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageState {
    pub stage: usize,
    /// The grasps being executed, per robot, where they are not the plan's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasps: Option<Vec<GraspState>>,
    /// The reference a validated correction made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corrected: Option<CorrectedState>,
    /// The material the session believes the sheet has at this stage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belief: Option<BeliefState>,
    /// The material error (relative, + softer and heavier) of the model the stage's reference
    /// was simulated with.
    #[serde(default)]
    pub reference_offset: f64,
}

/// A grasp: the boundary point (arc length, m) and the TCP pose (m; rotation row-major).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspState {
    pub boundary_s_m: f64,
    pub position: [f64; 3],
    pub rotation: [[f64; 3]; 3],
}

/// A corrected stage's reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorrectedState {
    /// By constraint name.
    pub constraints: BTreeMap<String, ValueState>,
    /// Expected force of each gripper on the sheet (N).
    pub forces_n: Vec<[f64; 3]>,
    /// The expected sheet (m, per vertex).
    pub vertices: Vec<[f64; 3]>,
}

/// A constraint value as the reference holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValueState {
    pub value: Option<f64>,
    pub limit: f64,
    pub satisfied: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// A believed material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeliefState {
    pub bending_rigidity_nm: f64,
    pub areal_density_kg_m2: f64,
    /// The believed material error against the job's (relative, + softer and heavier).
    pub offset: f64,
    /// Its standard uncertainty (relative).
    pub sigma: Option<f64>,
}

/// Why a stored state does not fit the session's plan.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RestoreError {
    #[error("stages[{index}].stage: the plan has stages 0..{stages}, got {got}")]
    NoSuchStage {
        index: usize,
        got: usize,
        stages: usize,
    },
    #[error("stages[{index}].stage: stage {stage} given twice")]
    Duplicate { index: usize, stage: usize },
    #[error("stages[{index}].{field}: {got} entries for {expected}")]
    Count {
        index: usize,
        field: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("stages[{index}].{field}: {what}")]
    Invalid {
        index: usize,
        field: String,
        what: &'static str,
    },
}

fn grasp_state(g: &Grasp) -> GraspState {
    let m = g.pose.rotation.matrix();
    GraspState {
        boundary_s_m: g.at.s_m,
        position: g.pose.translation.into(),
        rotation: [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]),
    }
}

fn value_state(v: &ConstraintValue) -> ValueState {
    ValueState {
        value: v.value.filter(|x| x.is_finite()),
        limit: v.limit,
        satisfied: v.satisfied,
        detail: v.detail.clone(),
    }
}

fn finite3(a: &[f64; 3]) -> bool {
    a.iter().all(|x| x.is_finite())
}

impl MonitorSession {
    /// What this session has learnt beyond the plan (empty for a fresh session).
    pub fn state(&self) -> SessionState {
        let mut stages = Vec::new();
        for stage in 0..self.stages() {
            let grasps = (self.grasps[stage] != self.archive[stage].grasps)
                .then(|| self.grasps[stage].iter().map(grasp_state).collect());
            let corrected = self.corrected[stage].then(|| {
                let r = &self.reference[stage];
                CorrectedState {
                    constraints: r
                        .report
                        .iter()
                        .map(|(k, v)| (k.name().to_string(), value_state(v)))
                        .collect(),
                    forces_n: r.forces.iter().map(|f| (*f).into()).collect(),
                    vertices: self.positions[stage].iter().map(|p| (*p).into()).collect(),
                }
            });
            let belief = self.belief[stage].as_ref().map(|job| {
                let m = job.part.model.material();
                BeliefState {
                    bending_rigidity_nm: m.bending_rigidity_nm(),
                    areal_density_kg_m2: m.areal_density_kg_m2(),
                    offset: self.belief_offset[stage],
                    sigma: self.belief_sigma[stage],
                }
            });
            let reference_offset = self.reference_offset[stage];
            if grasps.is_some()
                || corrected.is_some()
                || belief.is_some()
                || reference_offset != 0.0
            {
                stages.push(StageState {
                    stage,
                    grasps,
                    corrected,
                    belief,
                    reference_offset,
                });
            }
        }
        SessionState { stages }
    }

    /// Takes up a stored state (from [`MonitorSession::state`] of a session over the same
    /// plan): the session is then as a fresh one that learnt `state`, whatever it held before.
    /// Checked whole before anything changes: on an error the session is as it was.
    pub fn restore(&mut self, state: &SessionState) -> Result<(), RestoreError> {
        let n = self.stages();
        let robots = self.robots();
        let vertices = self.archive.first().map_or(0, |a| a.positions.len());
        let perimeter = self.job().part.boundary.perimeter_m();
        let mut seen = vec![false; n];
        // Validated and converted first.
        let mut grasps_of = Vec::new();
        let mut beliefs: Vec<(usize, Arc<crate::input::Job>, f64, Option<f64>)> = Vec::new();
        let mut shared: Vec<(f64, f64, Arc<crate::input::Job>)> = Vec::new();
        for (index, s) in state.stages.iter().enumerate() {
            let invalid = |field: String, what| RestoreError::Invalid { index, field, what };
            if s.stage >= n {
                return Err(RestoreError::NoSuchStage {
                    index,
                    got: s.stage,
                    stages: n,
                });
            }
            if std::mem::replace(&mut seen[s.stage], true) {
                return Err(RestoreError::Duplicate {
                    index,
                    stage: s.stage,
                });
            }
            if !s.reference_offset.is_finite() {
                return Err(invalid("reference_offset".into(), "must be finite"));
            }
            if let Some(gs) = &s.grasps {
                if gs.len() != robots {
                    return Err(RestoreError::Count {
                        index,
                        field: "grasps",
                        got: gs.len(),
                        expected: robots,
                    });
                }
                let mut out = Vec::with_capacity(robots);
                for (k, g) in gs.iter().enumerate() {
                    if !(g.boundary_s_m.is_finite() && (0.0..perimeter).contains(&g.boundary_s_m)) {
                        return Err(invalid(
                            format!("grasps[{k}].boundary_s_m"),
                            "must lie on the outline (0 ≤ s < perimeter)",
                        ));
                    }
                    if !finite3(&g.position) {
                        return Err(invalid(format!("grasps[{k}].position"), "must be finite"));
                    }
                    let m = Matrix3::from_row_slice(&g.rotation.concat());
                    if !m.iter().all(|x| x.is_finite())
                        || (m.transpose() * m - Matrix3::identity()).norm() > 1e-9
                        || m.determinant() < 0.0
                    {
                        return Err(invalid(
                            format!("grasps[{k}].rotation"),
                            "must be a proper rotation matrix, row-major",
                        ));
                    }
                    out.push(Grasp {
                        at: self.job().part.boundary.at(g.boundary_s_m),
                        pose: Pose {
                            rotation: Rotation3::from_matrix_unchecked(m),
                            translation: Vector3::from(g.position),
                        },
                    });
                }
                grasps_of.push((s.stage, out));
            }
            if let Some(c) = &s.corrected {
                if c.forces_n.len() != robots {
                    return Err(RestoreError::Count {
                        index,
                        field: "corrected.forces_n",
                        got: c.forces_n.len(),
                        expected: robots,
                    });
                }
                if c.vertices.len() != vertices {
                    return Err(RestoreError::Count {
                        index,
                        field: "corrected.vertices",
                        got: c.vertices.len(),
                        expected: vertices,
                    });
                }
                if !c.forces_n.iter().chain(&c.vertices).all(finite3) {
                    return Err(invalid(
                        "corrected".into(),
                        "forces and vertices must be finite",
                    ));
                }
                for name in c.constraints.keys() {
                    if !ConstraintKind::ALL.iter().any(|k| k.name() == name) {
                        return Err(invalid(
                            format!("corrected.constraints.{name}"),
                            "not a constraint",
                        ));
                    }
                }
            }
            if let Some(b) = &s.belief {
                let positive = |x: f64| x.is_finite() && x > 0.0;
                if !positive(b.bending_rigidity_nm) || !positive(b.areal_density_kg_m2) {
                    return Err(invalid("belief".into(), "material values must be positive"));
                }
                if !b.offset.is_finite() || b.sigma.is_some_and(|x| !x.is_finite() || x < 0.0) {
                    return Err(invalid(
                        "belief".into(),
                        "offset and sigma must be finite (sigma ≥ 0)",
                    ));
                }
                let job = match shared.iter().find(|(bb, rho, _)| {
                    *bb == b.bending_rigidity_nm && *rho == b.areal_density_kg_m2
                }) {
                    Some((_, _, j)) => Arc::clone(j),
                    None => {
                        let m = self.job().part.model.material();
                        let j = with_material_error(
                            self.job(),
                            b.bending_rigidity_nm / m.bending_rigidity_nm() - 1.0,
                            b.areal_density_kg_m2 / m.areal_density_kg_m2() - 1.0,
                        )
                        .ok_or_else(|| invalid("belief".into(), "not a valid material"))?;
                        let j = Arc::new(j);
                        shared.push((b.bending_rigidity_nm, b.areal_density_kg_m2, Arc::clone(&j)));
                        j
                    }
                };
                beliefs.push((s.stage, job, b.offset, b.sigma));
            }
        }
        // Applied to the plan's references: the session is then the one that learnt `state`.
        for stage in 0..n {
            let a = &self.archive[stage];
            self.grasps[stage] = a.grasps.clone();
            self.positions[stage] = a.positions.clone();
            self.reference[stage] = Reference {
                report: a.report.clone(),
                forces: a.forces.clone(),
            };
            self.corrected[stage] = false;
            self.belief[stage] = None;
            self.belief_offset[stage] = 0.0;
            self.belief_sigma[stage] = None;
            self.reference_offset[stage] = 0.0;
        }
        for (stage, g) in grasps_of {
            self.grasps[stage] = g;
        }
        for s in &state.stages {
            self.reference_offset[s.stage] = s.reference_offset;
            if let Some(c) = &s.corrected {
                let mut report = ConstraintReport::default();
                for k in ConstraintKind::ALL {
                    if let Some(v) = c.constraints.get(k.name()) {
                        report.set(
                            k,
                            ConstraintValue {
                                value: v.value,
                                limit: v.limit,
                                satisfied: v.satisfied,
                                detail: v.detail.clone(),
                            },
                        );
                    }
                }
                self.reference[s.stage] = Reference {
                    report,
                    forces: c.forces_n.iter().map(|f| Vector3::from(*f)).collect(),
                };
                self.positions[s.stage] = c.vertices.iter().map(|p| Vector3::from(*p)).collect();
                self.corrected[s.stage] = true;
            }
        }
        for (stage, job, offset, sigma) in beliefs {
            self.belief[stage] = Some(job);
            self.belief_offset[stage] = offset;
            self.belief_sigma[stage] = sigma;
        }
        self.clear_caches();
        self.revision += 1;
        Ok(())
    }
}
