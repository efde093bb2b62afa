//! `plan`: stage by stage, candidates → evaluation → feasible nodes; then the layered shortest
//! path and the archive of the chosen states.

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use super::candidates::stage_candidates;
use super::evaluate_stage::{EvaluatedState, StateOutcome, evaluate_candidates};
use super::graph::{GraphNode, layered_shortest_path, transition_time_s};
use super::plan::{
    Blocking, ClosestState, NoPlan, Plan, PlanCounts, PlanMesh, PlanStage, PlannedGrasp,
    StageCounts,
};
use crate::input::Job;

/// Progress of a running search.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    /// 0-based stage being evaluated.
    pub stage: usize,
    pub stages: usize,
    /// States of this stage done so far and in all.
    pub done: usize,
    pub total: usize,
}

/// Why `plan` returned no plan.
#[derive(Clone, Debug)]
pub enum PlanError {
    /// `cancel` was set.
    Cancelled,
    /// Some stage has no feasible state.
    NoPlan(Box<NoPlan>),
}

fn v3(p: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn planned_grasps(s: &EvaluatedState) -> Vec<PlannedGrasp> {
    s.candidate
        .grasps
        .iter()
        .enumerate()
        .map(|(r, g)| {
            let reaction = s.reactions.get(r);
            PlannedGrasp {
                robot: r,
                boundary_s_m: g.at.s_m,
                boundary_point: [g.at.point.x, g.at.point.y],
                position: v3(&g.pose.translation),
                rotation: g.pose.rotation_rows(),
                rotation_vector: v3(&g.pose.rotation_vector()),
                joints: s.joints.get(r).cloned().flatten().unwrap_or_default(),
                reaction_force_n: reaction.map(|x| v3(&x.force_n)).unwrap_or_default(),
                reaction_moment_nm: reaction.map(|x| v3(&x.moment_nm)).unwrap_or_default(),
            }
        })
        .collect()
}

fn node(s: &EvaluatedState) -> GraphNode {
    GraphNode {
        s_m: s.candidate.grasps.iter().map(|g| g.at.s_m).collect(),
        tcp: s
            .candidate
            .grasps
            .iter()
            .map(|g| g.pose.translation)
            .collect(),
        tcp_after: s.candidate.after_impedance.clone(),
        edge_dir: s
            .candidate
            .grasps
            .iter()
            .map(|g| g.pose.rotation * nalgebra::Vector3::x())
            .collect(),
    }
}

/// Plans `job`. `progress` is called after every state; `cancel` is checked between states.
pub fn plan(
    job: &Job,
    progress: &(dyn Fn(&Progress) + Sync),
    cancel: &AtomicBool,
) -> Result<Plan, PlanError> {
    let start = Instant::now();
    let part = &job.part;
    let params = &job.search;
    let n = part.zone_count();
    let mut layers: Vec<Vec<EvaluatedState>> = Vec::with_capacity(n);
    let mut counts = PlanCounts::default();
    let mut blocking = Vec::new();
    for stage in 0..n {
        let t0 = Instant::now();
        let (frame, candidates) = stage_candidates(part, &job.robots, stage, params);
        let total = candidates.len();
        progress(&Progress {
            stage,
            stages: n,
            done: 0,
            total,
        });
        let on_done = |done: usize| {
            progress(&Progress {
                stage,
                stages: n,
                done,
                total,
            })
        };
        let states = evaluate_candidates(
            part,
            &job.robots,
            &job.limits,
            &job.gravity,
            stage,
            candidates,
            params,
            cancel,
            &on_done,
        )
        .ok_or(PlanError::Cancelled)?;
        let mut sc = StageCounts {
            stage,
            candidates: total,
            edges: frame.edges.clone(),
            symmetric: frame.symmetric,
            ..Default::default()
        };
        let mut rejected: BTreeMap<String, usize> = BTreeMap::new();
        for s in &states {
            sc.fem_solves += s.fem_solves;
            sc.newton_iterations += s.newton_iterations;
            match &s.outcome {
                StateOutcome::Pruned(_) => {
                    sc.pruned += 1;
                    for k in s.report.violated() {
                        *rejected.entry(k.name().into()).or_default() += 1;
                    }
                    if s.report.violated().is_empty() {
                        *rejected.entry("jaw".into()).or_default() += 1;
                    }
                }
                StateOutcome::NotConverged(_) => {
                    sc.not_converged += 1;
                    *rejected.entry("fem_not_converged".into()).or_default() += 1;
                }
                StateOutcome::Evaluated => {
                    for k in s.report.violated() {
                        *rejected.entry(k.name().into()).or_default() += 1;
                    }
                }
            }
        }
        let feasible: Vec<EvaluatedState> =
            states.iter().filter(|s| s.feasible()).cloned().collect();
        sc.feasible = feasible.len();
        sc.rejected_by = rejected.clone();
        sc.seconds = t0.elapsed().as_secs_f64();
        counts.states_evaluated += total;
        counts.states_pruned += sc.pruned;
        counts.states_feasible += sc.feasible;
        counts.fem_solves += sc.fem_solves;
        counts.per_stage.push(sc);
        if feasible.is_empty() {
            let closest = states
                .iter()
                .filter(|s| s.outcome == StateOutcome::Evaluated)
                .min_by(|a, b| {
                    a.report
                        .total_violation()
                        .total_cmp(&b.report.total_violation())
                })
                .or_else(|| states.first())
                .map(|s| ClosestState {
                    grasps: planned_grasps(s),
                    violated: s
                        .report
                        .violated()
                        .iter()
                        .map(|k| k.name().to_string())
                        .collect(),
                    constraints: s.report.clone(),
                });
            blocking.push(Blocking {
                stage,
                candidates: total,
                rejected_by: rejected,
                closest,
            });
        }
        layers.push(feasible);
    }
    let iterations: usize = counts.per_stage.iter().map(|s| s.newton_iterations).sum();
    counts.mean_newton_iterations = if counts.fem_solves > 0 {
        iterations as f64 / counts.fem_solves as f64
    } else {
        0.0
    };
    if !blocking.is_empty() {
        return Err(PlanError::NoPlan(Box::new(NoPlan {
            name: job.name.clone(),
            blocking,
            planning_seconds: start.elapsed().as_secs_f64(),
            counts,
        })));
    }
    let nodes: Vec<Vec<GraphNode>> = layers
        .iter()
        .map(|l| l.iter().map(node).collect())
        .collect();
    let sizes: Vec<usize> = nodes.iter().map(Vec::len).collect();
    let perimeter = part.boundary.perimeter_m();
    let cost = |l: usize, i: usize, j: usize| {
        transition_time_s(
            &nodes[l][i],
            &nodes[l + 1][j],
            params.tcp_speed_m_s,
            params.regrasp_time_s,
            perimeter,
        )
    };
    let (total, path) =
        layered_shortest_path(&sizes, &cost).expect("every layer has a feasible node");
    let mesh = part.model.mesh();
    let stages = path
        .iter()
        .enumerate()
        .map(|(stage, &i)| {
            let s = &layers[stage][i];
            PlanStage {
                stage,
                grasps: planned_grasps(s),
                constraints: s.report.clone(),
                transition_time_s: if stage == 0 {
                    0.0
                } else {
                    cost(stage - 1, path[stage - 1], i)
                },
                elastic_energy_j: s.energies.elastic_j(),
                vertices: s
                    .positions
                    .as_ref()
                    .map(|p| p.iter().map(v3).collect())
                    .unwrap_or_default(),
                tacked_vertices: s.tacked,
            }
        })
        .collect();
    Ok(Plan {
        name: job.name.clone(),
        stages,
        total_time_s: total,
        planning_seconds: start.elapsed().as_secs_f64(),
        counts,
        mesh: PlanMesh {
            rest: mesh.rest.iter().map(|r| [r.x, r.y]).collect(),
            triangles: mesh.triangles.clone(),
        },
        exhaustive: params.exhaustive,
        fraction: params.fraction,
    })
}
