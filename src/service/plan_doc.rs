//! Reading a stored PLAN.json back (for stage data, OBJ downloads and the gRPC messages): the
//! fields of [`crate::planner::Plan`] as the planner wrote them.

use serde::Deserialize;

use super::proto;
use crate::constraints::ConstraintKind;

#[derive(Clone, Debug, Deserialize)]
pub struct GraspDoc {
    pub robot: usize,
    pub boundary_s_m: f64,
    pub boundary_point: [f64; 2],
    pub position: [f64; 3],
    pub rotation: [[f64; 3]; 3],
    pub rotation_vector: [f64; 3],
    pub joints: Vec<f64>,
    pub reaction_force_n: [f64; 3],
    pub reaction_moment_nm: [f64; 3],
    /// Absent in plans stored before the arms' bodies were checked.
    #[serde(default)]
    pub arm_clearance_m: Option<f64>,
    #[serde(default)]
    pub arm_clearance_to: Option<String>,
    #[serde(default)]
    pub wrist_clearance_m: Option<f64>,
    #[serde(default)]
    pub wrist_clearance_to: Option<String>,
    /// Absent at stage 0 and in plans stored before the moves between stages were checked.
    #[serde(default)]
    pub move_kind: Option<String>,
    #[serde(default)]
    pub move_arm_clearance_m: Option<f64>,
    #[serde(default)]
    pub move_arm_clearance_to: Option<String>,
    #[serde(default)]
    pub move_wrist_clearance_m: Option<f64>,
    #[serde(default)]
    pub move_wrist_clearance_to: Option<String>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct ConstraintDoc {
    pub value: Option<f64>,
    pub limit: f64,
    pub satisfied: bool,
    #[serde(default)]
    pub detail: Option<String>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct StageDoc {
    pub stage: usize,
    pub grasps: Vec<GraspDoc>,
    /// By constraint name, in SPEC order.
    pub constraints: serde_json::Map<String, serde_json::Value>,
    pub transition_time_s: f64,
    pub elastic_energy_j: f64,
    pub vertices: Vec<[f64; 3]>,
    pub tacked_vertices: usize,
    /// Absent in plans stored before the material-branch check, or made with it off.
    #[serde(default)]
    pub material_branch: Option<crate::planner::MaterialBranch>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct CountsDoc {
    pub states_evaluated: u64,
    pub states_pruned: u64,
    pub states_solved: u64,
    pub states_feasible: u64,
    pub fem_solves: u64,
    pub mean_newton_iterations: f64,
    /// Absent in plans stored before the moves between stages were checked.
    #[serde(default)]
    pub moves_checked: u64,
    #[serde(default)]
    pub moves_blocked: u64,
}

#[derive(Clone, Debug, Deserialize)]
pub struct MeshDoc {
    pub rest: Vec<[f64; 2]>,
    pub triangles: Vec<[usize; 3]>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct PlanDoc {
    pub name: String,
    pub stages: Vec<StageDoc>,
    pub total_time_s: f64,
    pub planning_seconds: f64,
    pub counts: CountsDoc,
    pub mesh: MeshDoc,
    pub exhaustive: bool,
    pub fraction: f64,
    /// False when the job's time budget ran out before the search finished (plans stored before
    /// the budget existed were all complete searches).
    #[serde(default = "complete")]
    pub optimal: bool,
    /// Absent in plans stored before the material-branch check.
    #[serde(default)]
    pub off_branch_stages: Vec<usize>,
    /// Absent without home angles (and in plans stored before them).
    #[serde(default)]
    pub retreat: Vec<RetreatDoc>,
    /// Absent without home angles (and in plans stored before move times).
    #[serde(default)]
    pub approach_time_s: Option<f64>,
    #[serde(default)]
    pub retreat_time_s: Option<f64>,
    #[serde(default)]
    pub cycle_time_s: Option<f64>,
}

/// A robot's move back home after the last stage (`crate::planner::RetreatMove`).
#[derive(Clone, Debug, Deserialize)]
pub struct RetreatDoc {
    pub robot: usize,
    pub joints: Vec<f64>,
    #[serde(default)]
    pub arm_clearance_m: Option<f64>,
    #[serde(default)]
    pub arm_clearance_to: Option<String>,
    #[serde(default)]
    pub wrist_clearance_m: Option<f64>,
    #[serde(default)]
    pub wrist_clearance_to: Option<String>,
    /// 0 in plans stored before move times.
    #[serde(default)]
    pub time_s: f64,
}

fn complete() -> bool {
    true
}

impl PlanDoc {
    pub fn parse(text: &str) -> Result<PlanDoc, String> {
        serde_json::from_str(text).map_err(|e| format!("stored plan unreadable: {e}"))
    }
}

fn v3(p: &[f64; 3]) -> proto::Vec3 {
    proto::Vec3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

impl GraspDoc {
    pub fn tcp_pose(&self) -> proto::Pose {
        proto::Pose {
            position: Some(v3(&self.position)),
            rotation: self.rotation.iter().flatten().copied().collect(),
            rotation_vector: Some(v3(&self.rotation_vector)),
        }
    }

    fn to_proto(&self) -> proto::Grasp {
        proto::Grasp {
            robot: self.robot as u32,
            boundary_s_m: self.boundary_s_m,
            boundary_u_m: self.boundary_point[0],
            boundary_v_m: self.boundary_point[1],
            tcp: Some(self.tcp_pose()),
            joints_rad: self.joints.clone(),
            reaction_force_n: Some(v3(&self.reaction_force_n)),
            reaction_moment_nm: Some(v3(&self.reaction_moment_nm)),
            arm_clearance_m: self.arm_clearance_m,
            arm_clearance_to: self.arm_clearance_to.clone().unwrap_or_default(),
            wrist_clearance_m: self.wrist_clearance_m,
            wrist_clearance_to: self.wrist_clearance_to.clone().unwrap_or_default(),
            move_kind: self.move_kind.clone().unwrap_or_default(),
            move_arm_clearance_m: self.move_arm_clearance_m,
            move_arm_clearance_to: self.move_arm_clearance_to.clone().unwrap_or_default(),
            move_wrist_clearance_m: self.move_wrist_clearance_m,
            move_wrist_clearance_to: self.move_wrist_clearance_to.clone().unwrap_or_default(),
        }
    }
}

fn unit_of(name: &str) -> &'static str {
    ConstraintKind::ALL
        .into_iter()
        .find(|k| k.name() == name)
        .map_or("", |k| k.unit())
}

impl StageDoc {
    /// The constraints in stored (SPEC) order.
    pub fn constraint_list(&self) -> Vec<(String, ConstraintDoc)> {
        self.constraints
            .iter()
            .filter_map(|(k, v)| {
                serde_json::from_value::<ConstraintDoc>(v.clone())
                    .ok()
                    .map(|c| (k.clone(), c))
            })
            .collect()
    }

    pub fn to_proto(&self) -> proto::Stage {
        proto::Stage {
            stage: self.stage as u32,
            grasps: self.grasps.iter().map(GraspDoc::to_proto).collect(),
            constraints: self
                .constraint_list()
                .into_iter()
                .map(|(name, c)| proto::Constraint {
                    unit: unit_of(&name).to_string(),
                    name,
                    value: c.value,
                    limit: c.limit,
                    satisfied: c.satisfied,
                    detail: c.detail.unwrap_or_default(),
                })
                .collect(),
            transition_time_s: self.transition_time_s,
            elastic_energy_j: self.elastic_energy_j,
            tacked_vertices: self.tacked_vertices as u32,
            material_branch: self
                .material_branch
                .as_ref()
                .map(|b| proto::MaterialBranch {
                    material_rel: b.material_rel,
                    holds: b.holds,
                    softer_force_change_n: b.softer_force_change_n,
                    stiffer_force_change_n: b.stiffer_force_change_n,
                    force_second_difference_n: b.force_second_difference_n,
                    force_limit_n: b.force_limit_n,
                    shape_second_difference_m: b.shape_second_difference_m,
                    shape_limit_m: b.shape_limit_m,
                    detail: b.detail.clone(),
                }),
        }
    }

    pub fn sheet(&self, mesh: &MeshDoc) -> proto::Sheet {
        proto::Sheet {
            vertices: self.vertices.iter().flatten().copied().collect(),
            triangles: mesh.triangles.iter().flatten().map(|&i| i as u32).collect(),
        }
    }

    /// The predicted sheet as Wavefront OBJ.
    pub fn obj(&self, mesh: &MeshDoc) -> String {
        let v: Vec<crate::geometry::Point3> = self
            .vertices
            .iter()
            .map(|p| crate::geometry::Point3::new(p[0], p[1], p[2]))
            .collect();
        crate::geometry::obj::to_obj(&v, &mesh.triangles)
    }
}

impl PlanDoc {
    pub fn to_proto(&self, job_id: &str) -> proto::Plan {
        proto::Plan {
            job_id: job_id.to_string(),
            name: self.name.clone(),
            stages: self.stages.iter().map(StageDoc::to_proto).collect(),
            total_time_s: self.total_time_s,
            planning_seconds: self.planning_seconds,
            counts: Some(proto::Counts {
                states_evaluated: self.counts.states_evaluated,
                states_pruned: self.counts.states_pruned,
                states_solved: self.counts.states_solved,
                states_feasible: self.counts.states_feasible,
                fem_solves: self.counts.fem_solves,
                mean_newton_iterations: self.counts.mean_newton_iterations,
                moves_checked: self.counts.moves_checked,
                moves_blocked: self.counts.moves_blocked,
            }),
            exhaustive: self.exhaustive,
            fraction: self.fraction,
            optimal: self.optimal,
            off_branch_stages: self.off_branch_stages.iter().map(|&s| s as u32).collect(),
            retreat: self
                .retreat
                .iter()
                .map(|r| proto::RetreatMove {
                    robot: r.robot as u32,
                    joints_rad: r.joints.clone(),
                    arm_clearance_m: r.arm_clearance_m,
                    arm_clearance_to: r.arm_clearance_to.clone().unwrap_or_default(),
                    wrist_clearance_m: r.wrist_clearance_m,
                    wrist_clearance_to: r.wrist_clearance_to.clone().unwrap_or_default(),
                    time_s: r.time_s,
                })
                .collect(),
            approach_time_s: self.approach_time_s,
            retreat_time_s: self.retreat_time_s,
            cycle_time_s: self.cycle_time_s,
        }
    }
}

impl PlanDoc {
    /// The archive of every stage as the monitor needs it, on the job's part.
    pub fn archives(&self, part: &crate::part::Part) -> Vec<crate::monitor::StageArchive> {
        use crate::constraints::{ConstraintReport, ConstraintValue};
        use nalgebra::Vector3;
        self.stages
            .iter()
            .map(|s| {
                let grasps = s
                    .grasps
                    .iter()
                    .map(|g| {
                        crate::monitor::StageArchive::grasp(
                            part,
                            g.boundary_s_m,
                            g.position,
                            &g.rotation,
                        )
                    })
                    .collect();
                let mut report = ConstraintReport::default();
                for (name, c) in s.constraint_list() {
                    if let Some(k) = ConstraintKind::ALL.into_iter().find(|k| k.name() == name) {
                        report.set(
                            k,
                            ConstraintValue {
                                value: c.value,
                                limit: c.limit,
                                satisfied: c.satisfied,
                                detail: c.detail,
                            },
                        );
                    }
                }
                crate::monitor::StageArchive {
                    grasps,
                    positions: s.vertices.iter().map(|p| Vector3::from(*p)).collect(),
                    report,
                    forces: s
                        .grasps
                        .iter()
                        .map(|g| Vector3::from(g.reaction_force_n))
                        .collect(),
                    joints: s.grasps.iter().map(|g| g.joints.clone()).collect(),
                }
            })
            .collect()
    }
}
