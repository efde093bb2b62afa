//! The planner's result: the plan Ω with its archive, or why no plan exists (SPEC §5, §8).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::constraints::ConstraintReport;

/// One robot's grasp at a stage.
#[derive(Clone, Debug, Serialize)]
pub struct PlannedGrasp {
    pub robot: usize,
    /// Φ as arc length along the outline from its first point, counter-clockwise (m).
    pub boundary_s_m: f64,
    /// Φ as the ply point (u, v) (m).
    pub boundary_point: [f64; 2],
    /// Ψ: TCP position in the cell frame (m).
    pub position: [f64; 3],
    /// Ψ: TCP rotation, row-major 3×3.
    pub rotation: [[f64; 3]; 3],
    /// Ψ: TCP rotation vector (axis × angle, rad).
    pub rotation_vector: [f64; 3],
    /// Joint angles (rad).
    pub joints: Vec<f64>,
    /// Smallest gap (m) between this robot's links (`robots[k].link_radius` capsules at
    /// `joints`, all but the base column and the last link) and the mold, the predicted sheet
    /// beyond its jaw or another robot (constraint 8 wants at least
    /// `limits.min_arm_clearance_m`); absent without link capsules.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_clearance_m: Option<f64>,
    /// What that gap is to: `mold`, `sheet` or `robot k`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_clearance_to: Option<String>,
    /// The same for the wrist (the last link and the tool, `robots[k].tool_radius` from the
    /// flange towards the TCP), which the grasp pose alone places (constraint 8 wants ≥ 0: no
    /// contact); absent without wrist capsules.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_clearance_m: Option<f64>,
    /// What the wrist's gap is to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_clearance_to: Option<String>,
    /// How the robot got here from the previous stage: `carried` (its grasp point stayed: a
    /// straight TCP move holding the sheet) or `regrasp` (a joint-by-joint move after letting
    /// go); at stage 0 `home` (the joint-by-joint approach from `robots[k].home_joints`) or none
    /// (a job without home angles).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub move_kind: Option<String>,
    /// Smallest gap (m) of its links along that move, to the mold, another robot or the sheet
    /// (moving linearly between the two states' predicted shapes, away from the jaws);
    /// constraint 8 wants at least `limits.min_arm_clearance_m`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub move_arm_clearance_m: Option<f64>,
    /// What that gap is to: `mold`, `sheet` or `robot k`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub move_arm_clearance_to: Option<String>,
    /// The same for the wrist (≥ 0: no contact).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub move_wrist_clearance_m: Option<f64>,
    /// What the wrist's gap along the move is to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub move_wrist_clearance_to: Option<String>,
    /// Simulated force of the gripper on the sheet (N) — the reference for force monitoring.
    pub reaction_force_n: [f64; 3],
    /// Simulated moment of the gripper on the sheet about the TCP (N·m).
    pub reaction_moment_nm: [f64; 3],
}

/// One robot's move back to its home angles after the last stage (`robots[k].home_joints`):
/// joint by joint, all robots together, holding nothing.
#[derive(Clone, Debug, Serialize)]
pub struct RetreatMove {
    pub robot: usize,
    /// Where it ends (rad): the home angles, each turned by whole turns towards the last
    /// stage's where the joint limits allow (the same arm pose).
    pub joints: Vec<f64>,
    /// Smallest gap (m) of its links along the move, to the mold or another robot (constraint 8
    /// wants at least `limits.min_arm_clearance_m`); absent without link capsules.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_clearance_m: Option<f64>,
    /// What that gap is to: `mold` or `robot k`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_clearance_to: Option<String>,
    /// The same for the wrist (≥ 0: no contact).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_clearance_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrist_clearance_to: Option<String>,
    /// Its time (s): the slowest joint's turn at `search.joint_speed_fraction` of its largest
    /// speed.
    pub time_s: f64,
}

/// One stage ω_i of the plan.
#[derive(Clone, Debug, Serialize)]
pub struct PlanStage {
    /// 0-based stage = zone index.
    pub stage: usize,
    pub grasps: Vec<PlannedGrasp>,
    pub constraints: ConstraintReport,
    /// Time to reach this stage's grasps from the previous stage's impedance layer (s); 0 for the
    /// first stage.
    pub transition_time_s: f64,
    /// Ψ's chord ratio of this state: drape line to grasp as a fraction of the free sheet length.
    pub chord_ratio: f64,
    /// Ψ's height above the drape line as a fraction of the free sheet length.
    pub lift_fraction: f64,
    /// Whether that height is along the mold's normal at the drape line (the widening ladder's
    /// last rung, for drape lines on flanks that fall away ahead) rather than along +z.
    pub lift_along_normal: bool,
    /// Elastic energy (J) of the archived shape.
    pub elastic_energy_j: f64,
    /// The archived predicted sheet: positions per vertex (m), same order as `mesh.rest`.
    pub vertices: Vec<[f64; 3]>,
    /// Vertices tacked onto the mold next to the drape line in the prediction.
    pub tacked_vertices: usize,
    /// The material-branch check of this state (`search.material_branch`): whether the sheet
    /// keeps this equilibrium with its material off both ways, and by how much its forces and
    /// shape respond. Absent when the check is off or the search ran out of time first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub material_branch: Option<super::branch::MaterialBranch>,
}

/// Per-stage search counts.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageCounts {
    pub stage: usize,
    pub candidates: usize,
    /// Rejected by the cheap checks before any FEM solve.
    pub pruned: usize,
    /// States solved by the FEM (the lazy search solves only those it needs).
    pub solved: usize,
    /// FEM solves (including tack re-solves).
    pub fem_solves: usize,
    pub not_converged: usize,
    /// Solved states found feasible (constraints and, where checked, the material branch).
    pub feasible: usize,
    /// Solved states given the material-branch check (those on a candidate plan).
    pub branch_checked: usize,
    pub newton_iterations: usize,
    /// How many states each constraint rejected (a state can fail several).
    pub rejected_by: BTreeMap<String, usize>,
    pub edges: Vec<usize>,
    pub symmetric: bool,
    /// Moves from this stage's states to the next stage's found impossible (the robots' bodies
    /// along them, `move_*` of the grasps): the search took other pairs of states.
    pub moves_blocked: usize,
    /// The chord ratios whose candidates were generated, in order (the search widens a stage to
    /// the next ratio only when every state at the ratios before is infeasible, or when every
    /// pair of feasible states it and a neighbouring stage have is joined by no possible move).
    pub chord_ratios: Vec<f64>,
    /// The heights (fractions of the free length) of each rung tried, parallel to
    /// `chord_ratios`: a job with default heights ends its ladder with the first ratio at the
    /// steep heights (0.65 … 0.9).
    pub lift_fractions: Vec<Vec<f64>>,
    /// Per rung, parallel to `chord_ratios`: heights along the mold's normal at the drape line
    /// (the ladder's last rung) rather than along +z.
    pub lift_along_normal: Vec<bool>,
}

/// Whole-search counts.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PlanCounts {
    /// Candidate states generated (every one gets the cheap checks).
    pub states_evaluated: usize,
    /// Rejected by the cheap checks.
    pub states_pruned: usize,
    /// Solved by the FEM.
    pub states_solved: usize,
    pub states_feasible: usize,
    pub fem_solves: usize,
    pub mean_newton_iterations: f64,
    /// Moves between stages checked along the paths the search tried, and how many of them the
    /// robots could not make.
    pub moves_checked: usize,
    pub moves_blocked: usize,
    pub per_stage: Vec<StageCounts>,
}

/// The sheet mesh the archived shapes refer to.
#[derive(Clone, Debug, Serialize)]
pub struct PlanMesh {
    /// Rest positions (u, v) (m).
    pub rest: Vec<[f64; 2]>,
    pub triangles: Vec<[usize; 3]>,
}

/// A grasp plan Ω.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub name: String,
    pub stages: Vec<PlanStage>,
    /// T: sum of the transition times (s).
    pub total_time_s: f64,
    /// Plan generation time (s).
    pub planning_seconds: f64,
    pub counts: PlanCounts,
    pub mesh: PlanMesh,
    pub exhaustive: bool,
    pub fraction: f64,
    /// True when no cheaper feasible plan exists among the candidate states; false when the
    /// job's time budget ran out first and this is the cheapest path through the states shown
    /// feasible by then, or when the plan had to take states that fail the material-branch
    /// check (`off_branch_stages`).
    pub optimal: bool,
    /// Stages whose state failed the material-branch check (`stages[i].material_branch`): the
    /// plan goes through them only because no plan exists without them (then `optimal` is
    /// false). Empty when every stage passed or the check is off.
    pub off_branch_stages: Vec<usize>,
    /// With home angles in the job, each robot's move back home after the last stage (the
    /// approach is stage 0's `move_*`); empty without them.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub retreat: Vec<RetreatMove>,
    /// With home angles: the approach's time (s), from the home angles to stage 0's, joint by
    /// joint at `search.joint_speed_fraction` of the joints' largest speeds, the robots
    /// together (the slowest robot's). Not part of T (`total_time_s`), which is the search's cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub approach_time_s: Option<f64>,
    /// With home angles: the retreat's time (s), the slowest robot's `retreat[k].time_s`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retreat_time_s: Option<f64>,
    /// With home angles: approach + T + retreat (s), from home to home without the draping
    /// itself.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cycle_time_s: Option<f64>,
}

/// The closest-to-feasible state of a blocking stage.
#[derive(Clone, Debug, Serialize)]
pub struct ClosestState {
    pub grasps: Vec<PlannedGrasp>,
    pub violated: Vec<String>,
    pub constraints: ConstraintReport,
}

/// A stage without a feasible state.
#[derive(Clone, Debug, Serialize)]
pub struct Blocking {
    pub stage: usize,
    pub candidates: usize,
    /// Every candidate at every rung of the stage's widening ladder was evaluated (always so in
    /// a `NoPlan`; in a time-limit report false for a stage the budget cut short).
    pub exhausted: bool,
    pub rejected_by: BTreeMap<String, usize>,
    /// One reason per rejecting constraint (as in `rejected_by`), from the first of the stage's
    /// states that gives one: e.g. which robot reaches its grasp only through what.
    pub reasons: BTreeMap<String, String>,
    pub closest: Option<ClosestState>,
}

/// Why no plan exists.
#[derive(Clone, Debug, Serialize)]
pub struct NoPlan {
    pub name: String,
    pub blocking: Vec<Blocking>,
    pub planning_seconds: f64,
    /// The job's planning time budget (s), when it had one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_limit_s: Option<f64>,
    pub counts: PlanCounts,
    /// Moves between stages that could not be made, per starting stage (empty when none was
    /// blocked): the search then took other paths, and where none was left, no plan.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub moves: Vec<BlockedMoves>,
}

/// The moves from one stage to the next that could not be made.
#[derive(Clone, Debug, Serialize)]
pub struct BlockedMoves {
    pub from_stage: usize,
    pub to_stage: usize,
    /// How many pairs of states were found joined by no move the robots can make.
    pub blocked: usize,
    /// The first one's reason (which robot, what it meets, where).
    pub reason: String,
}
