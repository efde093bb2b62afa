//! Evaluating candidate states: cheap checks first (jaws, IK, manipulability: no FEM for hopeless
//! states), then — only for states the search asks about — the FEM with tack contact and
//! constraints 1–7. Each worker thread has its own solver workspace over the job's one symbolic
//! factorisation.

use super::arm_choice::choose_arms;
use super::branch::MaterialBranch;
use super::{Candidate, SearchParams};
use crate::constraints::{
    ARM_HORIZON_M, ArmClearance, ConstraintKind, ConstraintReport, Limits, SolvedState,
    Surroundings, evaluate, reachability, with_clearance,
};
use crate::geometry::Point3;
use crate::part::{Part, SettleParams, settle, stage_supports};
use crate::robot::{Jaw, RobotSetup};
use crate::shell::{Energies, Reaction, Workspace};

/// How far a state has been judged.
#[derive(Clone, Debug, PartialEq)]
pub enum StateOutcome {
    /// Rejected before the FEM (jaw setup or reachability/manipulability).
    Pruned(String),
    /// Passed the cheap checks; not solved yet.
    Pending,
    /// The FEM did not reach equilibrium: not a valid shape, rejected.
    NotConverged(String),
    /// Solved and judged; see the report.
    Evaluated,
}

/// A candidate with everything known about it.
#[derive(Clone, Debug)]
pub struct EvaluatedState {
    pub stage: usize,
    pub candidate: Candidate,
    pub outcome: StateOutcome,
    pub report: ConstraintReport,
    /// Joint angles per robot (rad), where reachable.
    pub joints: Vec<Option<Vec<f64>>>,
    /// How far each robot's body clears the mold, the sheet (once solved) and the other robots
    /// at `joints`; `None` where unreachable or not checked yet.
    pub clearances: Vec<Option<ArmClearance>>,
    /// Equilibrium positions (m), when solved.
    pub positions: Option<Vec<Point3>>,
    /// Reaction wrench of each gripper on the sheet.
    pub reactions: Vec<Reaction>,
    pub energies: Energies,
    pub fem_solves: usize,
    pub newton_iterations: usize,
    /// Vertices tacked on the mold beyond the draped zones.
    pub tacked: usize,
    /// The material-branch check (`branch.rs`), once a candidate plan has asked for it.
    pub branch: Option<MaterialBranch>,
}

impl EvaluatedState {
    pub fn feasible(&self) -> bool {
        self.feasible_unless_branch() && self.branch.as_ref().is_none_or(|b| b.holds)
    }

    /// Solved and every constraint holds, whatever the material-branch check found.
    pub fn feasible_unless_branch(&self) -> bool {
        self.outcome == StateOutcome::Evaluated && self.report.feasible()
    }

    /// Failed the material-branch check (and nothing else).
    pub fn off_branch(&self) -> bool {
        self.feasible_unless_branch() && self.branch.as_ref().is_some_and(|b| !b.holds)
    }

    /// Still a possible node of the plan (feasible, or not solved yet).
    pub fn open(&self) -> bool {
        self.outcome == StateOutcome::Pending || self.feasible()
    }
}

/// The cheap checks of a candidate: reachability and manipulability of every robot, and a valid
/// jaw setup. The state is `Pending` when they pass.
pub(crate) fn cheap_check(
    part: &Part,
    robots: &[RobotSetup],
    limits: &Limits,
    stage: usize,
    candidate: Candidate,
    params: &SearchParams,
) -> EvaluatedState {
    let mut state = EvaluatedState {
        stage,
        candidate,
        outcome: StateOutcome::Pending,
        report: ConstraintReport::default(),
        joints: Vec::new(),
        clearances: Vec::new(),
        positions: None,
        reactions: Vec::new(),
        energies: Energies::default(),
        fem_solves: 0,
        newton_iterations: 0,
        tacked: 0,
        branch: None,
    };
    let grasps = &state.candidate.grasps;
    let reach = reachability(robots, grasps, limits, &params.ik, None);
    state.joints = reach
        .solutions
        .iter()
        .map(|s| s.as_ref().map(|s| s.q.clone()))
        .collect();
    state
        .report
        .set(ConstraintKind::Manipulability, reach.manipulability.clone());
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
    let jaws: Vec<Jaw> = robots.iter().map(|r| r.jaw).collect();
    if let Err(e) = stage_supports(part, stage, grasps, &jaws) {
        state.outcome = StateOutcome::Pruned(e.to_string());
        return state;
    }
    // Bounds: the near-taut sheet runs close to the chord from the drape line to each grasp. Where
    // the mold comes closer to the chord than a tenth of the distance along it (about 6° of
    // climb over the mold; `chord_clearance_m` farther out), the sheet would go through or onto
    // the mold: judged a mold collision without FEM.
    let clearance = params.chord_clearance_m;
    for (k, (g, from)) in grasps.iter().zip(&state.candidate.chord_start).enumerate() {
        let to = g.pose.translation;
        let base = part.mold_query.closest(from).signed_distance_m;
        for i in 1..20 {
            let t = i as f64 / 20.0;
            let p = from + (to - from) * t;
            let gap = part.mold_query.closest(&p).signed_distance_m;
            let chord_height = (p - from).norm() + base;
            if gap < clearance.min(0.1 * chord_height) {
                let margin = limits
                    .contact_margin_m
                    .unwrap_or(part.model.material().thickness_m());
                let mut v = crate::constraints::ConstraintValue::judge(
                    ConstraintKind::MoldCollision,
                    gap.max(0.0),
                    margin,
                )
                .with_detail(format!(
                    "grasp {k}: the chord from the drape line passes {gap:.4} m from the mold"
                ));
                v.satisfied = false;
                state.report.set(ConstraintKind::MoldCollision, v);
                state.outcome = StateOutcome::Pruned(format!("grasp {k}: chord through the mold"));
                return state;
            }
        }
    }
    // The arms' bodies against the mold and each other (the sheet once it is solved). Only
    // whether they clear matters here: the mold is searched just beyond the limit.
    let around = Surroundings {
        mold: &part.mold_query,
        sheet: None,
        horizon_m: limits.min_arm_clearance_m + 0.01,
    };
    let choice = choose_arms(
        robots,
        &state.candidate.grasps,
        &state.joints,
        &around,
        limits,
        &params.ik,
    );
    let reach = with_clearance(&reach.manipulability, robots, &choice, limits);
    state.joints = choice.joints;
    state.clearances = choice.clearances;
    if !reach.satisfied {
        state.outcome = StateOutcome::Pruned(
            reach
                .detail
                .clone()
                .unwrap_or_else(|| "arm clearance".into()),
        );
    }
    state.report.set(ConstraintKind::Manipulability, reach);
    state
}

/// Solves a `Pending` state (warm-started from `initial` when given), judges constraints 1–7
/// and checks the arms' bodies against the solved sheet (constraint 8).
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_state(
    part: &Part,
    robots: &[RobotSetup],
    limits: &Limits,
    gravity: &nalgebra::Vector3<f64>,
    state: &mut EvaluatedState,
    ws: &mut Workspace,
    initial: Option<&[Point3]>,
    params: &SearchParams,
) {
    let jaws: Vec<Jaw> = robots.iter().map(|r| r.jaw).collect();
    let stage = state.stage;
    let grasps = state.candidate.grasps.clone();
    let supports = match stage_supports(part, stage, &grasps, &jaws) {
        Ok(s) => s,
        Err(e) => {
            state.outcome = StateOutcome::Pruned(e.to_string());
            return;
        }
    };
    let mut settle_params = SettleParams {
        gravity: *gravity,
        ..SettleParams::default()
    };
    settle_params.newton.max_iterations = params.max_newton_iterations;
    let settled = settle(part, ws, supports, initial, &settle_params);
    state.fem_solves = settled.solves;
    state.newton_iterations = settled.iterations;
    state.tacked = settled.tacked.len();
    if !settled.report.converged() {
        state.outcome = StateOutcome::NotConverged(settled.report.status.as_str().to_string());
        return;
    }
    let sup = &settled.supports;
    let solved = SolvedState {
        part,
        stage,
        supports: sup,
        grasps: &grasps,
        positions: &settled.report.positions,
        energies: settled.report.energies,
    };
    let manip = state
        .report
        .get(ConstraintKind::Manipulability)
        .cloned()
        .expect("cheap checks ran first");
    // The arms against the solved sheet too: other IK solutions where the first one's body
    // comes too close to it.
    let around = Surroundings {
        mold: &part.mold_query,
        sheet: Some(&settled.report.positions),
        horizon_m: ARM_HORIZON_M,
    };
    let choice = choose_arms(robots, &grasps, &state.joints, &around, limits, &params.ik);
    let manip = with_clearance(&manip, robots, &choice, limits);

    state.joints = choice.joints;
    state.clearances = choice.clearances;
    state.report = evaluate(&solved, limits, &manip);
    state.reactions = settled.report.reactions[sup.first_grasp_set..].to_vec();
    state.energies = settled.report.energies;
    state.positions = Some(settled.report.positions);
    state.outcome = StateOutcome::Evaluated;
}
