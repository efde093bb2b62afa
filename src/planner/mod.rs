//! The grasp planner (SPEC §5, paper §IV): discretise and bound the grasps of every stage,
//! evaluate the states (cheap checks, FEM, constraints), build the layered time graph with the
//! impedance layer, and take the shortest path. Pure: progress and cancellation are callbacks.

mod ahead;
mod arm_choice;
mod branch;
mod candidates;
mod evaluate_stage;
mod graph;
mod home_moves;
mod params;
mod path_moves;
mod plan;
mod search;
mod transition;

pub use arm_choice::choose_arms;
pub use branch::{BranchLimits, MaterialBranch, Response, judge};
pub use candidates::ply_size_m;
pub use candidates::{Candidate, StageFrame, impedance_point, stage_candidates};
pub use evaluate_stage::{EvaluatedState, StateOutcome};
pub use graph::{
    GraphNode, arc_step_m, brute_force_shortest, layered_shortest_path, transition_time_s,
};
pub use home_moves::retreat;
pub use params::{SearchParams, Tier};
pub use plan::{
    BlockedMoves, Blocking, NoPlan, Plan, PlanCounts, PlanStage, PlannedGrasp, RetreatMove,
    StageCounts,
};
pub use search::{PlanError, Progress, plan};
pub use transition::{
    MoveCheck, MoveEnd, MoveKind, arrival, between_stages, check_move, turn_distance,
};
