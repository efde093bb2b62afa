//! Evaluating the candidate states of one stage: cheap checks first (jaws, IK, manipulability),
//! then the FEM (with tack contact), then constraints 1–7. States run in parallel on the rayon
//! pool, each worker with its own solver workspace over the job's one symbolic factorisation.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use rayon::prelude::*;

use super::{Candidate, SearchParams};
use crate::constraints::{ConstraintReport, Limits, SolvedState, evaluate, reachability};
use crate::geometry::Point3;
use crate::part::{Part, SettleParams, settle, stage_supports};
use crate::robot::RobotSetup;
use crate::shell::{Energies, Reaction, Workspace};

/// How a state ended.
#[derive(Clone, Debug, PartialEq)]
pub enum StateOutcome {
    /// Rejected before the FEM (jaw setup or reachability/manipulability).
    Pruned(String),
    /// The FEM did not reach equilibrium: not a valid shape, rejected.
    NotConverged(String),
    /// Solved and judged; see the report.
    Evaluated,
}

/// A candidate with everything known about it.
#[derive(Clone, Debug)]
pub struct EvaluatedState {
    pub candidate: Candidate,
    pub outcome: StateOutcome,
    pub report: ConstraintReport,
    /// Joint angles per robot (rad), where reachable.
    pub joints: Vec<Option<Vec<f64>>>,
    /// Equilibrium positions (m), when solved.
    pub positions: Option<Vec<Point3>>,
    /// Reaction wrench of each gripper on the sheet.
    pub reactions: Vec<Reaction>,
    pub energies: Energies,
    pub fem_solves: usize,
    pub newton_iterations: usize,
    /// Vertices tacked on the mold beyond the draped zones.
    pub tacked: usize,
}

impl EvaluatedState {
    pub fn feasible(&self) -> bool {
        self.outcome == StateOutcome::Evaluated && self.report.feasible()
    }
}

/// Evaluates `candidates` of `stage`; `on_done` is called after each state, `cancel` checked
/// before each. Results are in candidate order (deterministic whatever the thread timing).
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate_candidates(
    part: &Part,
    robots: &[RobotSetup],
    limits: &Limits,
    gravity: &nalgebra::Vector3<f64>,
    stage: usize,
    candidates: Vec<Candidate>,
    params: &SearchParams,
    cancel: &AtomicBool,
    on_done: &(dyn Fn(usize) + Sync),
) -> Option<Vec<EvaluatedState>> {
    let done = AtomicUsize::new(0);
    let jaws: Vec<_> = robots.iter().map(|r| r.jaw).collect();
    let settle_params = SettleParams { gravity: *gravity, ..SettleParams::default() };
    if candidates.is_empty() {
        return Some(Vec::new());
    }
    // The middle candidate is solved first from the flat sheet; every other state of the stage is
    // warm-started from its shape (each depends only on it, so the result does not depend on
    // thread timing). Where it did not converge, every state starts cold.
    let reference = candidates.len() / 2;
    if cancel.load(Ordering::Relaxed) {
        return None;
    }
    let mut ws = Workspace::new(&part.model);
    let first = evaluate_one(part, robots, &jaws, limits, stage, candidates[reference].clone(), params, &settle_params, &mut ws, None);
    on_done(done.fetch_add(1, Ordering::Relaxed) + 1);
    let initial = first.positions.clone();
    let results: Vec<Option<EvaluatedState>> = candidates
        .into_par_iter()
        .enumerate()
        .map_init(
            || Workspace::new(&part.model),
            |ws, (i, cand)| {
                if i == reference {
                    return Some(first.clone());
                }
                if cancel.load(Ordering::Relaxed) {
                    return None;
                }
                let state = evaluate_one(part, robots, &jaws, limits, stage, cand, params, &settle_params, ws, initial.as_deref());
                on_done(done.fetch_add(1, Ordering::Relaxed) + 1);
                Some(state)
            },
        )
        .collect();
    results.into_iter().collect()
}

#[allow(clippy::too_many_arguments)]
fn evaluate_one(
    part: &Part,
    robots: &[RobotSetup],
    jaws: &[crate::robot::Jaw],
    limits: &Limits,
    stage: usize,
    cand: Candidate,
    params: &SearchParams,
    settle_params: &SettleParams,
    ws: &mut Workspace,
    initial: Option<&[Point3]>,
) -> EvaluatedState {
    let mut state = EvaluatedState {
        candidate: cand,
        outcome: StateOutcome::Evaluated,
        report: ConstraintReport::default(),
        joints: Vec::new(),
        positions: None,
        reactions: Vec::new(),
        energies: Energies::default(),
        fem_solves: 0,
        newton_iterations: 0,
        tacked: 0,
    };
    let grasps = &state.candidate.grasps;
    // Cheap: reachability and manipulability.
    let reach = reachability(robots, grasps, limits, &params.ik, None);
    state.joints = reach
        .solutions
        .iter()
        .map(|s| s.as_ref().map(|s| s.q.clone()))
        .collect();
    state.report.set(
        crate::constraints::ConstraintKind::Manipulability,
        reach.manipulability.clone(),
    );
    if !reach.manipulability.satisfied {
        state.outcome = StateOutcome::Pruned(
            reach
                .manipulability
                .detail
                .clone()
                .unwrap_or_else(|| "manipulability".into()),
        );
        return state;
    }
    let supports = match stage_supports(part, stage, grasps, jaws) {
        Ok(s) => s,
        Err(e) => {
            state.outcome = StateOutcome::Pruned(e.to_string());
            return state;
        }
    };
    let settled = settle(part, ws, supports, initial, settle_params);
    state.fem_solves = settled.solves;
    state.newton_iterations = settled.iterations;
    state.tacked = settled.tacked.len();
    if !settled.report.converged() {
        state.outcome = StateOutcome::NotConverged(settled.report.status.as_str().to_string());
        return state;
    }
    let sup = &settled.supports;
    let solved = SolvedState {
        part,
        stage,
        supports: sup,
        grasps,
        positions: &settled.report.positions,
        energies: settled.report.energies,
    };
    state.report = evaluate(&solved, limits, &reach.manipulability);
    state.reactions = settled.report.reactions[sup.first_grasp_set..].to_vec();
    state.energies = settled.report.energies;
    state.positions = Some(settled.report.positions);
    state
}
