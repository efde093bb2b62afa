//! `plan`: candidates and cheap checks for every stage, then a lazy shortest-path search: the
//! shortest path over all states that are still possible is computed from the transition times
//! alone (they need no FEM); only the states on it that are not solved yet are solved (in
//! parallel; while some stage has no feasible state, only that stage's — its state on the path
//! and the one the next cheapest path would take); infeasible ones are dropped and the path
//! recomputed, until every state on the path is feasible; then its moves between stages are
//! walked (`path_moves.rs`) and an edge whose move cannot be made is dropped the same way. Every
//! node and edge of the final path is verified and every cheaper path ran through a state shown
//! infeasible or a move shown impossible, so the result is the optimum over all feasible states
//! and makeable moves — what evaluating everything first would give (a move is judged from the
//! arm configuration the path brings to it) — at a fraction of the FEM solves. Before its moves
//! are walked, each state of a path whose states are all feasible gets the material-branch check
//! (`branch.rs`); a state that fails it is dropped like an infeasible one. Only when no plan
//! exists without such states is the cheapest plan through them returned, with the check's
//! findings in its stages. Threads a batch leaves idle solve states the search will likely ask
//! for next into a cache (`ahead.rs`): that changes the wall time only.

use std::collections::{BTreeMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use super::ahead::{Pool, ShutdownOnDrop, Task};
use super::branch::{BranchJobs, check as check_branch};
use super::candidates::{StageFrame, stage_candidates};
use super::evaluate_stage::{EvaluatedState, StateOutcome, cheap_check, solve_state};
use super::graph::{GraphNode, layered_shortest_path, transition_time_s};
use super::path_moves::{MoveCache, Unwalkable, Walked, walk};
use super::plan::{
    BlockedMoves, Blocking, ClosestState, NoPlan, Plan, PlanCounts, PlanMesh, PlanStage,
    PlannedGrasp, RetreatMove, StageCounts,
};
use super::transition::MoveCheck;
use crate::constraints::{ArmClearance, ConstraintKind, ConstraintValue, Gap};
use crate::input::Job;
use crate::robot::RobotSetup;
use crate::shell::Workspace;

/// Progress of a running search.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    /// Stage of the state just solved (0-based).
    pub stage: usize,
    pub stages: usize,
    /// States solved so far, and the number of candidate states in all (an upper bound: the lazy
    /// search usually finishes long before).
    pub done: usize,
    pub total: usize,
    /// Candidate states per stage (after discretisation, before any check).
    pub candidates: Vec<usize>,
    /// Wall time of the state solve just finished (FEM with tack re-solves), s; 0 in the first
    /// report.
    pub last_solve_s: f64,
}

/// Why `plan` returned no plan.
#[derive(Clone, Debug)]
pub enum PlanError {
    /// `cancel` was set.
    Cancelled,
    /// Some stage has no feasible state.
    NoPlan(Box<NoPlan>),
    /// The job's time budget (`SearchParams::time_limit_s`) ran out while some stage had no
    /// feasible state yet: what the search learned up to then (`blocking` lists the stages
    /// without a feasible state so far; `exhausted` says whether each was fully searched).
    TimeLimit(Box<NoPlan>),
}

impl PlanError {
    /// The machine-readable kind: `cancelled`, `no_feasible_plan` or `time_limit`.
    pub fn kind(&self) -> &'static str {
        match self {
            PlanError::Cancelled => "cancelled",
            PlanError::NoPlan(_) => "no_feasible_plan",
            PlanError::TimeLimit(_) => "time_limit",
        }
    }

    /// The report of the stages without a feasible state (none for a cancellation).
    pub fn report(&self) -> Option<&NoPlan> {
        match self {
            PlanError::Cancelled => None,
            PlanError::NoPlan(np) | PlanError::TimeLimit(np) => Some(np),
        }
    }

    /// One line for a person.
    pub fn message(&self) -> String {
        let stages = |np: &NoPlan| {
            np.blocking
                .iter()
                .map(|b| b.stage.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let moves = |np: &NoPlan| {
            np.moves
                .iter()
                .map(|m| format!("stage {} to {}: {}", m.from_stage, m.to_stage, m.reason))
                .collect::<Vec<_>>()
                .join("; ")
        };
        match self {
            PlanError::Cancelled => "planning cancelled".into(),
            PlanError::NoPlan(np) if np.blocking.is_empty() => format!(
                "no feasible plan: every stage has feasible states, but every sequence of them \
                 needs a move between stages the robots cannot make ({})",
                moves(np)
            ),
            PlanError::NoPlan(np) => {
                format!(
                    "no feasible plan: stage(s) {} have no feasible state",
                    stages(np)
                )
            }
            PlanError::TimeLimit(np) if np.blocking.is_empty() => format!(
                "planning time limit of {} s reached after {:.1} s: the states found feasible \
                 by then are joined by no moves the robots can make ({})",
                np.time_limit_s.unwrap_or_default(),
                np.planning_seconds,
                moves(np)
            ),
            PlanError::TimeLimit(np) => format!(
                "planning time limit of {} s reached after {:.1} s: stage(s) {} have no \
                 feasible state yet",
                np.time_limit_s.unwrap_or_default(),
                np.planning_seconds,
                stages(np)
            ),
        }
    }
}

/// How the search loop ended.
enum Ended {
    /// Every state on this path (one index per stage) is feasible, so is every move along it,
    /// and no cheaper path is left.
    Path(Vec<usize>, Vec<Walked>),
    /// Some stage ran out of states at every rung.
    NoPath,
    /// The time budget ran out.
    OutOfTime,
}

fn v3(p: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn planned_grasps(s: &EvaluatedState) -> Vec<PlannedGrasp> {
    // A part's gap where it has capsules (an empty part's is infinite and not reported).
    let gap = |r: usize, part: fn(&ArmClearance) -> Gap| {
        s.clearances
            .get(r)
            .copied()
            .flatten()
            .map(|c| part(&c))
            .filter(|g| g.gap_m.is_finite())
    };
    let (links, wrist) = (|c: &ArmClearance| c.links, |c: &ArmClearance| c.wrist);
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
                arm_clearance_m: gap(r, links).map(|g| g.gap_m),
                arm_clearance_to: gap(r, links).map(|g| g.against.name()),
                wrist_clearance_m: gap(r, wrist).map(|g| g.gap_m),
                wrist_clearance_to: gap(r, wrist).map(|g| g.against.name()),
                move_kind: None,
                move_arm_clearance_m: None,
                move_arm_clearance_to: None,
                move_wrist_clearance_m: None,
                move_wrist_clearance_to: None,
                reaction_force_n: reaction.map(|x| v3(&x.force_n)).unwrap_or_default(),
                reaction_moment_nm: reaction.map(|x| v3(&x.moment_nm)).unwrap_or_default(),
            }
        })
        .collect()
}

/// The grasps with how each robot got there from the previous stage.
fn with_moves(mut grasps: Vec<PlannedGrasp>, check: Option<&MoveCheck>) -> Vec<PlannedGrasp> {
    let Some(m) = check else {
        return grasps;
    };
    let finite = |g: Option<&Gap>| g.copied().filter(|g| g.gap_m.is_finite());
    for (r, g) in grasps.iter_mut().enumerate() {
        g.move_kind = m.kinds.get(r).map(|k| k.name().to_string());
        let (links, wrist) = (finite(m.links.get(r)), finite(m.wrist.get(r)));
        g.move_arm_clearance_m = links.map(|x| x.gap_m);
        g.move_arm_clearance_to = links.map(|x| x.against.name());
        g.move_wrist_clearance_m = wrist.map(|x| x.gap_m);
        g.move_wrist_clearance_to = wrist.map(|x| x.against.name());
    }
    grasps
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

/// The plan's joint angles turned by whole turns (the same arm poses) as near to the previous
/// stage's as the joint limits allow, so that a cell moving joint by joint from stage to stage
/// makes no full turn of a joint the poses do not need.
fn continuous_joints(mut stages: Vec<PlanStage>, robots: &[RobotSetup]) -> Vec<PlanStage> {
    for i in 1..stages.len() {
        let (before, after) = stages.split_at_mut(i);
        for (g, prev) in after[0].grasps.iter_mut().zip(&before[i - 1].grasps) {
            if let Some(robot) = robots.get(g.robot) {
                if g.joints.len() == prev.joints.len() {
                    g.joints = super::arm_choice::unwound(&robot.arm, &g.joints, &prev.joints);
                }
            }
        }
    }
    stages
}

/// With home angles in the job, stage 0's joint angles turned by whole turns towards them (the
/// approach the walk checked goes there).
fn from_home(mut stages: Vec<PlanStage>, job: &Job) -> Vec<PlanStage> {
    let (Some(homes), Some(first)) = (&job.homes, stages.first_mut()) else {
        return stages;
    };
    for g in &mut first.grasps {
        if let (Some(robot), Some(home)) = (job.robots.get(g.robot), homes.get(g.robot)) {
            if g.joints.len() == home.len() {
                g.joints = super::arm_choice::unwound(&robot.arm, &g.joints, home);
            }
        }
    }
    stages
}

/// The retreat after the last stage `last` as the plan tells it: per robot where it ends (the
/// home angles turned by whole turns towards its last stage's) and how far it clears.
fn retreat_moves(m: &MoveCheck, last: &PlanStage, job: &Job) -> Vec<RetreatMove> {
    let finite = |g: Option<&Gap>| g.copied().filter(|g| g.gap_m.is_finite());
    let homes = job.homes.as_deref().unwrap_or_default();
    last.grasps
        .iter()
        .map(|g| {
            let (links, wrist) = (finite(m.links.get(g.robot)), finite(m.wrist.get(g.robot)));
            let joints = match (job.robots.get(g.robot), homes.get(g.robot)) {
                (Some(robot), Some(home)) if home.len() == g.joints.len() => {
                    super::arm_choice::unwound(&robot.arm, home, &g.joints)
                }
                _ => Vec::new(),
            };
            let time_s = job.robots.get(g.robot).map_or(0.0, |r| {
                r.arm
                    .ptp_time_s(&g.joints, &joints, job.search.joint_speed_fraction)
            });
            RetreatMove {
                robot: g.robot,
                time_s,
                joints,
                arm_clearance_m: links.map(|x| x.gap_m),
                arm_clearance_to: links.map(|x| x.against.name()),
                wrist_clearance_m: wrist.map(|x| x.gap_m),
                wrist_clearance_to: wrist.map(|x| x.against.name()),
            }
        })
        .collect()
}

/// With home angles, the approach's time (s): every robot from its home angles to stage 0's
/// (`first`), joint by joint, the robots together (the slowest one's).
fn approach_time(first: Option<&PlanStage>, job: &Job) -> Option<f64> {
    let (homes, first) = (job.homes.as_ref()?, first?);
    let times = first.grasps.iter().filter_map(|g| {
        let (robot, home) = (job.robots.get(g.robot)?, homes.get(g.robot)?);
        Some(
            robot
                .arm
                .ptp_time_s(home, &g.joints, job.search.joint_speed_fraction),
        )
    });
    Some(times.fold(0.0, f64::max))
}

/// The distance each robot's TCP moves between two states (m), in robot order.
fn tcp_moves<'a>(a: &'a EvaluatedState, b: &'a EvaluatedState) -> impl Iterator<Item = f64> + 'a {
    a.candidate
        .grasps
        .iter()
        .zip(&b.candidate.grasps)
        .map(|(x, y)| (x.pose.translation - y.pose.translation).norm())
}

/// The largest distance between the TCPs of the same robot in two states (m).
fn largest_tcp_move(a: &EvaluatedState, b: &EvaluatedState) -> f64 {
    tcp_moves(a, b).fold(0.0, f64::max)
}

/// Squared distance between the TCP sets of two states (m²): "nearest state" for warm starts.
fn pose_distance(a: &EvaluatedState, b: &EvaluatedState) -> f64 {
    tcp_moves(a, b).map(|d| d * d).sum()
}

/// Plans `job`. `progress` is called after every solved state; `cancel` is checked between states
/// and at every Newton iteration of the solves in flight.
pub fn plan(
    job: &Job,
    progress: &(dyn Fn(&Progress) + Sync),
    cancel: &Arc<AtomicBool>,
) -> Result<Plan, PlanError> {
    let start = Instant::now();
    let part = &job.part;
    let params = &job.search;
    // A negative or NaN budget is spent at once; one too large for the clock is no limit.
    let deadline = params
        .time_limit_s
        .and_then(|t| Duration::try_from_secs_f64(t.max(0.0)).ok())
        .and_then(|d| start.checked_add(d));
    let out_of_time = || deadline.is_some_and(|d| Instant::now() >= d);
    let warm_within = params.warm_start_within_m;
    let n = part.zone_count();
    let branch_jobs = BranchJobs::new(
        job,
        params
            .material_branch_rel
            .unwrap_or(job.monitor.material_halt_rel),
    );

    // Candidates and cheap checks of every stage, at the first chord ratio; a stage is widened to
    // the next ratio only when it runs out of open states.
    let expand = |stage: usize, tier: usize| {
        let (frame, candidates) = stage_candidates(part, &job.robots, stage, params, tier);
        let checked: Vec<EvaluatedState> = candidates
            .into_par_iter()
            .map(|c| cheap_check(part, &job.robots, &job.limits, stage, c, params))
            .collect();
        (frame, checked)
    };
    let mut states: Vec<Vec<EvaluatedState>> = Vec::with_capacity(n);
    let mut frames: Vec<Vec<StageFrame>> = Vec::with_capacity(n);
    for stage in 0..n {
        let (frame, checked) = expand(stage, 0);
        states.push(checked);
        frames.push(vec![frame]);
    }
    let mut nodes: Vec<Vec<GraphNode>> = states
        .iter()
        .map(|l| l.iter().map(node).collect())
        .collect();
    // Adds the candidates of stage `l` at its next chord ratio; false when there is none.
    let widen = |states: &mut Vec<Vec<EvaluatedState>>,
                 frames: &mut Vec<Vec<StageFrame>>,
                 nodes: &mut Vec<Vec<GraphNode>>,
                 l: usize|
     -> bool {
        let tier = frames[l].len();
        if tier >= params.tier_count() {
            return false;
        }
        let (frame, checked) = expand(l, tier);
        nodes[l].extend(checked.iter().map(node));
        states[l].extend(checked);
        frames[l].push(frame);
        true
    };
    let done = AtomicUsize::new(0);
    let perimeter = part.boundary.perimeter_m();
    let cost_full = |nodes: &[Vec<GraphNode>], l: usize, i: usize, j: usize| {
        transition_time_s(
            &nodes[l][i],
            &nodes[l + 1][j],
            params.tcp_speed_m_s,
            params.regrasp_time_s,
            perimeter,
        )
    };

    // An edge whose move cannot be made costs infinity.
    let cost_open = |nodes: &[Vec<GraphNode>],
                     blocked: &HashSet<(usize, usize, usize)>,
                     l: usize,
                     i: usize,
                     j: usize| {
        if blocked.contains(&(l, i, j)) {
            f64::INFINITY
        } else {
            cost_full(nodes, l, i, j)
        }
    };
    // Candidate counts for progress reports (they grow when a stage is widened).
    let sizes: Mutex<Vec<usize>> = Mutex::new(Vec::new());
    let report = |l: usize, seconds: f64| {
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        let per_stage = sizes.lock().unwrap_or_else(|e| e.into_inner()).clone();
        progress(&Progress {
            stage: l,
            stages: n,
            done: d,
            total: per_stage.iter().sum(),
            candidates: per_stage,
            last_solve_s: seconds,
        });
    };
    // One task on a worker: a batch's own (interrupted by cancellation) or one solved ahead
    // (also by its own flag); a solve cut short is not a result.
    let solve_task =
        |ws: &mut Workspace, task: &Task<EvaluatedState>, ahead: Option<&Arc<AtomicBool>>| {
            ws.deadline = deadline;
            ws.interrupts = std::iter::once(Arc::clone(cancel))
                .chain(ahead.cloned())
                .collect();
            if cancel.load(Ordering::Relaxed) || out_of_time() {
                return None;
            }
            let t0 = Instant::now();
            let mut st = task.state.clone();
            // A solved state is handed back for its material-branch check.
            let checking = st.outcome == StateOutcome::Evaluated;
            match (&branch_jobs, checking) {
                (Some(b), true) => {
                    st.branch = Some(check_branch(b, &st, &ws.interrupts, ws.deadline));
                }
                (None, true) => {}
                (_, false) => solve_state(
                    part,
                    &job.robots,
                    &job.limits,
                    &job.gravity,
                    &mut st,
                    ws,
                    task.warm.as_deref(),
                    params,
                ),
            }
            let cut = ahead.is_some_and(|f| f.load(Ordering::SeqCst));
            if cut || cancel.load(Ordering::Relaxed) || out_of_time() {
                return None;
            }
            let seconds = t0.elapsed().as_secs_f64();
            if ahead.is_none() && !checking {
                report(task.key.0, seconds);
            }
            Some((st, seconds))
        };
    let threads = rayon::current_num_threads().max(1);
    let pool = Pool::new();

    // Solves the batch; Ok(false) when the time budget ran out before every state of it was
    // solved (the ones solved are kept, the others stay pending). `ahead`: states the search is
    // likely to ask for next, for threads the batch leaves idle (`ahead.rs`).
    let solve_batch = |states: &mut Vec<Vec<EvaluatedState>>,
                       batch: Vec<(usize, usize)>,
                       ahead: Vec<(usize, usize)>|
     -> Result<bool, PlanError> {
        *sizes.lock().unwrap_or_else(|e| e.into_inner()) = states.iter().map(Vec::len).collect();
        // Warm start: the nearest already solved state of the same stage whose TCPs are all
        // within `warm_start_within_m` (chosen before the batch runs, so the result does not
        // depend on thread timing); none: a cold solve.
        let near = |s: &EvaluatedState, me: &EvaluatedState| largest_tcp_move(s, me) <= warm_within;
        let warm_source = |l: usize, i: usize| {
            let me = &states[l][i];
            states[l]
                .iter()
                .filter(|s| s.positions.is_some() && near(s, me))
                .min_by(|a, b| pose_distance(a, me).total_cmp(&pose_distance(b, me)))
                .and_then(|s| s.positions.clone())
        };
        let tasks: Vec<Task<EvaluatedState>> = batch
            .iter()
            .map(|&(l, i)| Task {
                key: (l, i),
                state: states[l][i].clone(),
                warm: warm_source(l, i),
            })
            .collect();
        // Ahead only what nothing solved or being solved could warm-start (it would be solved
        // warm when asked for, and the cold result could not stand in for it).
        let ahead: Vec<Task<EvaluatedState>> = if threads < 2 {
            Vec::new()
        } else {
            ahead
                .into_iter()
                .filter(|&(l, j)| {
                    let me = &states[l][j];
                    me.outcome == StateOutcome::Pending
                        && !batch.contains(&(l, j))
                        && !states[l].iter().enumerate().any(|(k, s)| {
                            (s.positions.is_some() || batch.contains(&(l, k))) && near(s, me)
                        })
                })
                .map(|(l, j)| Task {
                    key: (l, j),
                    state: states[l][j].clone(),
                    warm: None,
                })
                .collect()
        };
        let solved = pool.batch(tasks, ahead, &report);
        let mut complete = true;
        for (&(l, i), s) in batch.iter().zip(solved) {
            match s {
                Some((st, _)) => states[l][i] = st,
                None if cancel.load(Ordering::Relaxed) => return Err(PlanError::Cancelled),
                None => complete = false,
            }
        }
        Ok(complete)
    };

    progress(&Progress {
        stage: 0,
        stages: n,
        done: 0,
        total: states.iter().map(Vec::len).sum(),
        candidates: states.iter().map(Vec::len).collect(),
        last_solve_s: 0.0,
    });
    // Moves between stages that cannot be made (edge (stage, from, to)), and per starting stage
    // how many and the first reason; the moves checked so far.
    let mut blocked: HashSet<(usize, usize, usize)> = HashSet::new();
    let mut blocked_moves: BTreeMap<usize, (usize, String)> = BTreeMap::new();
    let mut move_cache = MoveCache::default();
    let (path, walked, optimal) = std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| pool.work(Workspace::new(&part.model), &solve_task));
        }
        // The workers end with the search, however it ends.
        let _stop = ShutdownOnDrop(&pool);
        let ended = loop {
            let open: Vec<Vec<usize>> = states
                .iter()
                .map(|l| (0..l.len()).filter(|&i| l[i].open()).collect())
                .collect();
            let empty: Vec<usize> = (0..n).filter(|&l| open[l].is_empty()).collect();
            if !empty.is_empty() {
                // Widen every stage that ran out; no plan when one of them cannot be widened.
                let mut stuck = false;
                for l in empty {
                    stuck |= !widen(&mut states, &mut frames, &mut nodes, l);
                }
                if stuck {
                    break Ended::NoPath;
                }
                continue;
            }
            let cost = |l: usize, i: usize, j: usize| cost_open(&nodes, &blocked, l, i, j);
            let Some(path) = shortest_through(&open, &cost) else {
                // Every path through the open states has a move that cannot be made: more
                // states at the stages those moves join, else no plan.
                let mut widened = false;
                let ends: std::collections::BTreeSet<usize> =
                    blocked_moves.keys().flat_map(|&l| [l, l + 1]).collect();
                for l in ends {
                    widened |= widen(&mut states, &mut frames, &mut nodes, l);
                }
                if widened {
                    continue;
                }
                break Ended::NoPath;
            };
            let pending: Vec<(usize, usize)> = path
                .iter()
                .enumerate()
                .filter(|&(l, &i)| states[l][i].outcome == StateOutcome::Pending)
                .map(|(l, &i)| (l, i))
                .collect();
            if pending.is_empty() {
                // Every state feasible: their material-branch checks (a state that fails is no
                // longer open: the path is recomputed), then the moves between them. A check is
                // solved with its state's own shape as the warm start, so never taken from the
                // ahead cache.
                let unchecked: Vec<(usize, usize)> = path
                    .iter()
                    .enumerate()
                    .filter(|&(l, &i)| branch_jobs.is_some() && states[l][i].branch.is_none())
                    .map(|(l, &i)| (l, i))
                    .collect();
                if !unchecked.is_empty() {
                    if out_of_time() || !solve_batch(&mut states, unchecked, Vec::new())? {
                        break Ended::OutOfTime;
                    }
                    continue;
                }
                match walk(job, &states, &path, perimeter, &mut move_cache) {
                    Ok(w) => break Ended::Path(path, w),
                    Err(e) => {
                        unwalkable(&mut states, &mut blocked, &mut blocked_moves, &path, e);
                        continue;
                    }
                }
            }
            // Feasibility first: while some stage has no feasible state, solve only the path's
            // states at such stages (states elsewhere wait: the path through them changes once
            // the blocked stage's state is known). Part A: 37 instead of 59 states solved, 188
            // instead of ~290 s; part C 135 instead of 208, 77 instead of 111 s (BENCHMARKS.md).
            let pending = {
                let blocked: Vec<(usize, usize)> = pending
                    .iter()
                    .copied()
                    .filter(|&(l, _)| !states[l].iter().any(EvaluatedState::feasible))
                    .collect();
                if blocked.is_empty() {
                    pending
                } else {
                    // With each blocked stage's state on the path, the one the next cheapest path
                    // would take there (two per blocked stage, whatever the thread count).
                    let mut batch = blocked.clone();
                    for &(l, i) in &blocked {
                        let mut alt = open.clone();
                        alt[l].retain(|&k| k != i);
                        if let Some(p) = shortest_through(&alt, &cost) {
                            let j = p[l];
                            if states[l][j].outcome == StateOutcome::Pending
                                && !batch.contains(&(l, j))
                            {
                                batch.push((l, j));
                            }
                        }
                    }
                    batch
                }
            };
            // Ahead of need, on threads the batch leaves idle: per stage of the batch the states
            // the next two cheaper paths would take there once the batch's are shown infeasible
            // (first the next of every stage, then the one after), then the path's states the
            // batch holds back.
            let ahead = {
                let mut stages: Vec<usize> = pending.iter().map(|&(l, _)| l).collect();
                stages.sort_unstable();
                stages.dedup();
                let mut alts: Vec<Vec<usize>> = stages
                    .iter()
                    .map(|&l| {
                        let mut keep = open[l].clone();
                        keep.retain(|&k| !pending.contains(&(l, k)));
                        keep
                    })
                    .collect();
                let mut ahead: Vec<(usize, usize)> = Vec::new();
                for _ in 0..2 {
                    for (&l, keep) in stages.iter().zip(alts.iter_mut()) {
                        if keep.is_empty() {
                            continue;
                        }
                        let mut alt = open.clone();
                        alt[l] = keep.clone();
                        if let Some(p) = shortest_through(&alt, &cost) {
                            let j = p[l];
                            if states[l][j].outcome == StateOutcome::Pending {
                                ahead.push((l, j));
                            }
                            keep.retain(|&k| k != j);
                        }
                    }
                }
                for (l, &i) in path.iter().enumerate() {
                    if states[l][i].outcome == StateOutcome::Pending
                        && !pending.contains(&(l, i))
                        && !ahead.contains(&(l, i))
                    {
                        ahead.push((l, i));
                    }
                }
                ahead
            };
            if out_of_time() || !solve_batch(&mut states, pending, ahead)? {
                break Ended::OutOfTime;
            }
        };

        match ended {
            Ended::Path(path, w) => Ok((path, w, true)),
            Ended::OutOfTime => {
                loop {
                    let feasible: Vec<Vec<bool>> = states
                        .iter()
                        .map(|l| l.iter().map(EvaluatedState::feasible).collect())
                        .collect();
                    let cost = |l: usize, i: usize, j: usize| cost_open(&nodes, &blocked, l, i, j);
                    // Out of time with a feasible state at every stage: the cheapest path through
                    // the states shown feasible whose moves can be made, a valid plan that is not
                    // proven optimal.
                    let Some(path) = cheapest_feasible_path(&feasible, &cost) else {
                        // None through states that pass the material-branch check: one through
                        // those that failed only it, flagged, rather than no plan.
                        if let Some(found) = through_off_branch(
                            job,
                            &mut states,
                            perimeter,
                            &mut blocked,
                            &mut blocked_moves,
                            &mut move_cache,
                            &|b, l, i, j| cost_open(&nodes, b, l, i, j),
                        ) {
                            break Ok(found);
                        }
                        break Err(PlanError::TimeLimit(Box::new(no_plan_report(
                            job,
                            &states,
                            &frames,
                            start,
                            params,
                            &move_cache,
                            &blocked_moves,
                        ))));
                    };
                    match walk(job, &states, &path, perimeter, &mut move_cache) {
                        Ok(w) => break Ok((path, w, false)),
                        Err(e) => {
                            unwalkable(&mut states, &mut blocked, &mut blocked_moves, &path, e)
                        }
                    }
                }
            }
            Ended::NoPath => {
                // No plan through states that pass the material-branch check: the cheapest one
                // through those that failed only it, if there is one (its stages say so).
                if let Some(found) = through_off_branch(
                    job,
                    &mut states,
                    perimeter,
                    &mut blocked,
                    &mut blocked_moves,
                    &mut move_cache,
                    &|b, l, i, j| cost_open(&nodes, b, l, i, j),
                ) {
                    return Ok(found);
                }
                // Some stage ran out of states at every rung. Find every stage that has no feasible
                // state: solve the remaining states of the stages not yet shown feasible (widened as
                // far as needed), nearest-first, until one holds.
                let mut timed_out = false;
                loop {
                    let mut batch: Vec<(usize, usize)> = Vec::new();
                    for l in 0..n {
                        if states[l].iter().any(|s| s.feasible()) {
                            continue;
                        }
                        loop {
                            let pending = states[l]
                                .iter()
                                .position(|s| s.outcome == StateOutcome::Pending);
                            if let Some(i) = pending {
                                batch.push((l, i));
                                break;
                            }
                            if !widen(&mut states, &mut frames, &mut nodes, l) {
                                break;
                            }
                        }
                    }
                    if batch.is_empty() {
                        break;
                    }
                    if out_of_time() || !solve_batch(&mut states, batch, Vec::new())? {
                        timed_out = true;
                        break;
                    }
                }
                let report = Box::new(no_plan_report(
                    job,
                    &states,
                    &frames,
                    start,
                    params,
                    &move_cache,
                    &blocked_moves,
                ));
                Err(if timed_out {
                    PlanError::TimeLimit(report)
                } else {
                    PlanError::NoPlan(report)
                })
            }
        }
    })?;

    let counts = count(&states, &frames, &move_cache, &blocked_moves);
    let mesh = part.model.mesh();
    let mut total_time = 0.0;
    let stages = path
        .iter()
        .enumerate()
        .map(|(stage, &i)| {
            // The state as the path reaches it: on the arrival configuration of a carried move
            // where that is not the state's own.
            let w = &walked[stage];
            let arrived;
            let s = match &w.arrival {
                Some((value, choice)) => {
                    let mut s = states[stage][i].clone();
                    s.joints = choice.joints.clone();
                    s.clearances = choice.clearances.clone();
                    s.report.set(ConstraintKind::Manipulability, value.clone());
                    arrived = s;
                    &arrived
                }
                None => &states[stage][i],
            };
            let t = if stage == 0 {
                0.0
            } else {
                cost_full(&nodes, stage - 1, path[stage - 1], i)
            };
            total_time += t;
            PlanStage {
                stage,
                grasps: with_moves(planned_grasps(s), w.check.as_ref()),
                constraints: s.report.clone(),
                transition_time_s: t,
                chord_ratio: s.candidate.chord_ratio,
                lift_fraction: s.candidate.lift_fraction,
                lift_along_normal: s.candidate.along_normal,
                elastic_energy_j: s.energies.elastic_j(),
                vertices: s
                    .positions
                    .as_ref()
                    .map(|p| p.iter().map(v3).collect())
                    .unwrap_or_default(),
                tacked_vertices: s.tacked,
                material_branch: s.branch.clone(),
            }
        })
        .collect::<Vec<PlanStage>>();
    let stages = continuous_joints(from_home(stages, job), &job.robots);
    let retreat = walked
        .last()
        .and_then(|w| w.retreat.as_ref())
        .zip(stages.last())
        .map(|(m, last)| retreat_moves(m, last, job))
        .unwrap_or_default();
    let approach_time_s = approach_time(stages.first(), job);
    let retreat_time_s =
        (!retreat.is_empty()).then(|| retreat.iter().map(|r| r.time_s).fold(0.0, f64::max));
    let cycle_time_s = approach_time_s
        .zip(retreat_time_s)
        .map(|(a, r)| a + total_time + r);
    let off_branch_stages = stages
        .iter()
        .filter(|s| s.material_branch.as_ref().is_some_and(|b| !b.holds))
        .map(|s| s.stage)
        .collect();
    Ok(Plan {
        off_branch_stages,
        retreat,
        approach_time_s,
        retreat_time_s,
        cycle_time_s,
        name: job.name.clone(),
        stages,
        total_time_s: total_time,
        planning_seconds: start.elapsed().as_secs_f64(),
        counts,
        mesh: PlanMesh {
            rest: mesh.rest.iter().map(|r| [r.x, r.y]).collect(),
            triangles: mesh.triangles.clone(),
        },
        exhaustive: params.exhaustive,
        fraction: params.fraction,
        optimal,
    })
}

/// Edges (stage, from, to) whose move cannot be made.
type Blocked = HashSet<(usize, usize, usize)>;

/// The cheapest path through the states that are feasible or fail only the material-branch
/// check, whose moves can be made (an edge found impossible is blocked on the way), with its
/// walk; None when no state failed the check or there is no such path. Not proven optimal.
#[allow(clippy::too_many_arguments)]
fn through_off_branch(
    job: &Job,
    states: &mut [Vec<EvaluatedState>],
    perimeter: f64,
    blocked: &mut Blocked,
    blocked_moves: &mut BTreeMap<usize, (usize, String)>,
    move_cache: &mut MoveCache,
    cost: &dyn Fn(&Blocked, usize, usize, usize) -> f64,
) -> Option<(Vec<usize>, Vec<Walked>, bool)> {
    if !states.iter().flatten().any(EvaluatedState::off_branch) {
        return None;
    }
    loop {
        let relaxed: Vec<Vec<bool>> = states
            .iter()
            .map(|l| {
                l.iter()
                    .map(EvaluatedState::feasible_unless_branch)
                    .collect()
            })
            .collect();
        let path = cheapest_feasible_path(&relaxed, &|l, i, j| cost(blocked, l, i, j))?;
        match walk(job, states, &path, perimeter, move_cache) {
            Ok(w) => return Some((path, w, false)),
            Err(e) => unwalkable(states, blocked, blocked_moves, &path, e),
        }
    }
}

/// Records why `path` cannot be walked: the edge of a move that cannot be made is blocked; a
/// first state whose home move no branch of the arms can make fails constraint 8 with the
/// reason (so the account of a job without a plan names it).
fn unwalkable(
    states: &mut [Vec<EvaluatedState>],
    blocked: &mut Blocked,
    blocked_moves: &mut BTreeMap<usize, (usize, String)>,
    path: &[usize],
    e: Unwalkable,
) {
    match e {
        Unwalkable::Move(l, why) => block(blocked, blocked_moves, path, l, why),
        Unwalkable::First(why) => {
            let s = &mut states[0][path[0]];
            let kind = ConstraintKind::Manipulability;
            let mut v = s
                .report
                .get(kind)
                .cloned()
                .unwrap_or_else(|| ConstraintValue::judge(kind, 0.0, 0.0));
            v.satisfied = false;
            v.detail = Some(why);
            s.report.set(kind, v);
        }
    }
}

/// The name a failed material-branch check is counted and explained under (`rejected_by`,
/// `reasons`).
const MATERIAL_BRANCH: &str = "material_branch";

/// Records that the move from stage `l` to `l + 1` along `path` cannot be made (`why`): its
/// edge is blocked, and counted with the first reason per starting stage.
fn block(
    blocked: &mut HashSet<(usize, usize, usize)>,
    blocked_moves: &mut BTreeMap<usize, (usize, String)>,
    path: &[usize],
    l: usize,
    why: String,
) {
    blocked.insert((l, path[l], path[l + 1]));
    blocked_moves.entry(l).or_insert((0, why)).0 += 1;
}

/// The cheapest path through feasible nodes only (`feasible[l][i]`: node i of stage l; `cost(l,
/// i, j)` from node i of stage l to node j of stage l + 1, original indices), one index per
/// stage; None when some stage has no feasible node.
fn cheapest_feasible_path(
    feasible: &[Vec<bool>],
    cost: &dyn Fn(usize, usize, usize) -> f64,
) -> Option<Vec<usize>> {
    let keep: Vec<Vec<usize>> = feasible
        .iter()
        .map(|l| (0..l.len()).filter(|&i| l[i]).collect())
        .collect();
    shortest_through(&keep, cost)
}

/// The shortest path through the nodes `keep[l]` of each stage l (original indices, and `cost`
/// takes original indices), one index per stage; None when some stage keeps no node.
fn shortest_through(
    keep: &[Vec<usize>],
    cost: &dyn Fn(usize, usize, usize) -> f64,
) -> Option<Vec<usize>> {
    if keep.iter().any(Vec::is_empty) {
        return None;
    }
    let sizes: Vec<usize> = keep.iter().map(Vec::len).collect();
    let sub = |l: usize, i: usize, j: usize| cost(l, keep[l][i], keep[l + 1][j]);
    let (_, p) = layered_shortest_path(&sizes, &sub)?;
    Some(p.iter().enumerate().map(|(l, &k)| keep[l][k]).collect())
}

/// What the search knows about the stages without a feasible state: for each, the candidates,
/// the rejections per constraint and the closest-to-feasible state; `exhausted` when every
/// candidate at every rung of the stage was evaluated.
fn no_plan_report(
    job: &Job,
    states: &[Vec<EvaluatedState>],
    frames: &[Vec<StageFrame>],
    start: Instant,
    params: &super::SearchParams,
    moves_checked: &MoveCache,
    blocked_moves: &BTreeMap<usize, (usize, String)>,
) -> NoPlan {
    let counts = count(states, frames, moves_checked, blocked_moves);
    let moves = blocked_moves
        .iter()
        .map(|(&l, (count, reason))| BlockedMoves {
            from_stage: l,
            to_stage: l + 1,
            blocked: *count,
            reason: reason.clone(),
        })
        .collect();
    let blocking = (0..states.len())
        .filter(|&l| !states[l].iter().any(|s| s.feasible()))
        .map(|l| {
            let closest = states[l]
                .iter()
                .filter(|s| s.outcome == StateOutcome::Evaluated)
                .min_by(|a, b| {
                    a.report
                        .total_violation()
                        .total_cmp(&b.report.total_violation())
                })
                .or_else(|| states[l].first())
                .map(|s| ClosestState {
                    grasps: planned_grasps(s),
                    violated: s
                        .report
                        .violated()
                        .iter()
                        .map(|k| k.name().to_string())
                        .chain(s.off_branch().then(|| MATERIAL_BRANCH.to_string()))
                        .collect(),
                    constraints: s.report.clone(),
                });
            Blocking {
                stage: l,
                candidates: states[l].len(),
                exhausted: frames[l].len() >= params.tier_count()
                    && states[l].iter().all(|s| s.outcome != StateOutcome::Pending),
                rejected_by: counts.per_stage[l].rejected_by.clone(),
                reasons: reasons(&states[l]),
                closest,
            }
        })
        .collect();
    NoPlan {
        name: job.name.clone(),
        blocking,
        planning_seconds: start.elapsed().as_secs_f64(),
        time_limit_s: params.time_limit_s,
        counts,
        moves,
    }
}

/// The first reason each constraint gives for rejecting one of `layer`'s states (its detail, or
/// the pruning message of a jaw rejection).
fn reasons(layer: &[EvaluatedState]) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for s in layer {
        match &s.outcome {
            StateOutcome::Pruned(why) if s.report.violated().is_empty() => {
                out.entry("jaw".to_string()).or_insert_with(|| why.clone());
            }
            StateOutcome::NotConverged(why) => {
                out.entry("fem_not_converged".to_string())
                    .or_insert_with(|| why.clone());
            }
            _ => {
                for (k, v) in s.report.iter().filter(|(_, v)| !v.satisfied) {
                    if let Some(d) = &v.detail {
                        out.entry(k.name().to_string()).or_insert_with(|| d.clone());
                    }
                }
                if let Some(b) = s.branch.as_ref().filter(|b| !b.holds) {
                    out.entry(MATERIAL_BRANCH.to_string())
                        .or_insert_with(|| b.detail.clone());
                }
            }
        }
    }
    out
}

/// Search counts per stage and in all, from the states as they ended.
fn count(
    states: &[Vec<EvaluatedState>],
    frames: &[Vec<StageFrame>],
    moves: &MoveCache,
    blocked_moves: &BTreeMap<usize, (usize, String)>,
) -> PlanCounts {
    let mut counts = PlanCounts {
        moves_checked: moves.len(),
        moves_blocked: blocked_moves.values().map(|(n, _)| n).sum(),
        ..PlanCounts::default()
    };
    let mut iterations = 0;
    for (l, layer) in states.iter().enumerate() {
        let mut sc = StageCounts {
            stage: l,
            candidates: layer.len(),
            edges: frames[l][0].edges.clone(),
            symmetric: frames[l][0].symmetric,
            chord_ratios: frames[l].iter().map(|f| f.chord_ratio).collect(),
            lift_fractions: frames[l].iter().map(|f| f.lift_fractions.clone()).collect(),
            lift_along_normal: frames[l].iter().map(|f| f.along_normal).collect(),
            moves_blocked: blocked_moves.get(&l).map_or(0, |(n, _)| *n),
            ..Default::default()
        };
        let mut rejected: BTreeMap<String, usize> = BTreeMap::new();
        for s in layer {
            sc.fem_solves += s.fem_solves;
            sc.newton_iterations += s.newton_iterations;
            match &s.outcome {
                StateOutcome::Pruned(_) => {
                    sc.pruned += 1;
                    let v = s.report.violated();
                    if v.is_empty() {
                        *rejected.entry("jaw".into()).or_default() += 1;
                    }
                    for k in v {
                        *rejected.entry(k.name().into()).or_default() += 1;
                    }
                }
                StateOutcome::Pending => {}
                StateOutcome::NotConverged(_) => {
                    sc.solved += 1;
                    sc.not_converged += 1;
                    *rejected.entry("fem_not_converged".into()).or_default() += 1;
                }
                StateOutcome::Evaluated => {
                    sc.solved += 1;
                    if s.feasible() {
                        sc.feasible += 1;
                    }
                    for k in s.report.violated() {
                        *rejected.entry(k.name().into()).or_default() += 1;
                    }
                    if s.branch.as_ref().is_some_and(|b| !b.holds) {
                        *rejected.entry(MATERIAL_BRANCH.into()).or_default() += 1;
                    }
                    if s.branch.is_some() {
                        sc.branch_checked += 1;
                    }
                }
            }
        }
        sc.rejected_by = rejected;
        iterations += sc.newton_iterations;
        counts.states_evaluated += sc.candidates;
        counts.states_pruned += sc.pruned;
        counts.states_solved += sc.solved;
        counts.states_feasible += sc.feasible;
        counts.fem_solves += sc.fem_solves;
        counts.per_stage.push(sc);
    }
    counts.mean_newton_iterations = if counts.fem_solves > 0 {
        iterations as f64 / counts.fem_solves as f64
    } else {
        0.0
    };
    counts
}

#[cfg(test)]
mod tests {
    use super::cheapest_feasible_path;

    /// Against enumeration of every path through feasible nodes, on small random layered graphs.
    #[test]
    fn the_cheapest_feasible_path_is_the_cheapest_through_feasible_nodes_only() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for trial in 0..300 {
            let layers = 1 + (next() * 4.0) as usize;
            let feasible: Vec<Vec<bool>> = (0..layers)
                .map(|_| {
                    (0..1 + (next() * 4.0) as usize)
                        .map(|_| next() < 0.6)
                        .collect()
                })
                .collect();
            let mut w = std::collections::HashMap::new();
            for l in 0..layers.saturating_sub(1) {
                for i in 0..feasible[l].len() {
                    for j in 0..feasible[l + 1].len() {
                        w.insert((l, i, j), next() * 10.0);
                    }
                }
            }
            let cost = |l: usize, i: usize, j: usize| w[&(l, i, j)];
            // Every path through feasible nodes, by odometer.
            let mut best: Option<(f64, Vec<usize>)> = None;
            let mut idx = vec![0usize; layers];
            'all: loop {
                if idx.iter().enumerate().all(|(l, &i)| feasible[l][i]) {
                    let c: f64 = (1..layers).map(|l| cost(l - 1, idx[l - 1], idx[l])).sum();
                    if best.as_ref().is_none_or(|(b, _)| c < *b) {
                        best = Some((c, idx.clone()));
                    }
                }
                for l in (0..layers).rev() {
                    idx[l] += 1;
                    if idx[l] < feasible[l].len() {
                        continue 'all;
                    }
                    idx[l] = 0;
                }
                break;
            }
            let got = cheapest_feasible_path(&feasible, &cost);
            assert_eq!(got, best.map(|(_, p)| p), "trial {trial}: {feasible:?}");
        }
    }
}
