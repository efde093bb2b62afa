//! The moves along a path of the search, walked in stage order (`transition.rs` checks one):
//! each robot leaves a stage on the joint angles it arrived with, so a carried move's arrival
//! configuration is the next move's start, and the first stage's branch decides the branch of
//! every carried move after it (the other branches of the first pose are tried when the walk
//! fails). A move that cannot be made blocks its edge of the layered graph and the search takes
//! the next cheapest path. With home angles in the job, the walk starts with the approach from
//! them and ends with the retreat to them (`home_moves.rs`): a first state that no branch
//! approaches is no plan's first state.

use std::collections::HashMap;

use super::arm_choice::{ALTERNATIVE_SEEDS, unwound};
use super::evaluate_stage::EvaluatedState;
use super::graph::arc_step_m;
use super::home_moves::{approach, retreat};
use super::transition::{MoveCheck, MoveEnd, arrival, between_stages, check_move, turn_distance};
use crate::constraints::{ArmChoice, ConstraintKind, ConstraintValue};
use crate::input::Job;
use crate::robot::{IkParams, solve_ik_all};

/// A stage of a walked path.
#[derive(Clone, Debug)]
pub(crate) struct Walked {
    /// Joint angles per robot there (rad): the state's own, or where a carried move arrives on
    /// another configuration, the arrival's.
    pub joints: Vec<Option<Vec<f64>>>,
    /// The move into the stage: at stage 0 the approach from the home angles (none without
    /// them).
    pub check: Option<MoveCheck>,
    /// At the last stage, the retreat to the home angles (none without them).
    pub retreat: Option<MoveCheck>,
    /// Constraint 8 and the bodies' clearances at `joints` where they are not the state's own.
    pub arrival: Option<(ConstraintValue, ArmChoice)>,
}

/// A move's outcome from given start angles.
type Outcome = Result<Walked, String>;

/// Joint angles per robot (rad).
type Joints = Vec<Option<Vec<f64>>>;

/// Why a path cannot be walked.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Unwalkable {
    /// The move from stage `.0` to the next cannot be made (or, from the second-last stage,
    /// the retreat after the last cannot): its edge is blocked.
    Move(usize, String),
    /// The first state cannot be used on any branch of its arms: the approach from the home
    /// angles (or, for a one-stage job, the retreat) is blocked.
    First(String),
}

/// A home move's outcome: the check (its `blocked` is `None`) or why it cannot be made.
type HomeOutcome = Result<MoveCheck, String>;

/// Moves already checked: edge (stage, from, to) → the start angles and the outcome; home
/// moves (approach?, state index) → the same.
#[derive(Default)]
pub(crate) struct MoveCache {
    map: HashMap<(usize, usize, usize), Vec<(Joints, Outcome)>>,
    home: HashMap<(bool, usize), Vec<(Joints, HomeOutcome)>>,
}

impl MoveCache {
    /// How many moves were checked (an edge from different start angles counts each time).
    pub fn len(&self) -> usize {
        self.map.values().map(Vec::len).sum::<usize>()
            + self.home.values().map(Vec::len).sum::<usize>()
    }

    /// The home move `(approach?, state index)` from or to `joints`, checked by `check` the
    /// first time.
    fn home_move(
        &mut self,
        key: (bool, usize),
        joints: &Joints,
        check: impl FnOnce() -> Option<MoveCheck>,
    ) -> Option<HomeOutcome> {
        let known = self.home.entry(key).or_default();
        if let Some((_, o)) = known.iter().find(|(j, _)| j == joints) {
            return Some(o.clone());
        }
        let c = check()?;
        let o = match &c.blocked {
            Some(why) => Err(why.clone()),
            None => Ok(c),
        };
        known.push((joints.clone(), o.clone()));
        Some(o)
    }
}

/// How far two joint sets are apart up to whole turns (rad), the largest joint.
fn apart(a: &[Option<Vec<f64>>], b: &[Option<Vec<f64>>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| match (x, y) {
            (Some(x), Some(y)) => turn_distance(x, y),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// A state's constraint-8 value, which [`arrival`] judges again at other angles.
fn reach_of(s: &EvaluatedState) -> ConstraintValue {
    s.report
        .get(ConstraintKind::Manipulability)
        .cloned()
        .unwrap_or_else(|| ConstraintValue::judge(ConstraintKind::Manipulability, 0.0, 0.0))
}

/// The move from `a` (stage `l`) to `b` starting at `start`.
fn one_move(
    job: &Job,
    perimeter: f64,
    l: usize,
    a: &EvaluatedState,
    b: &EvaluatedState,
    start: &[Option<Vec<f64>>],
) -> Outcome {
    let part = &job.part;
    let regrasp: Vec<bool> = a
        .candidate
        .grasps
        .iter()
        .zip(&b.candidate.grasps)
        .map(|(x, y)| arc_step_m(x.at.s_m, y.at.s_m, perimeter).abs() > 1e-9)
        .collect();
    let check = check_move(
        &job.robots,
        &part.mold_query,
        &job.limits,
        &between_stages(l),
        &MoveEnd {
            grasps: &a.candidate.grasps,
            joints: start,
            impedance: &a.candidate.after_impedance,
            sheet: a.positions.as_deref(),
        },
        &MoveEnd {
            grasps: &b.candidate.grasps,
            joints: &b.joints,
            impedance: &b.candidate.after_impedance,
            sheet: b.positions.as_deref(),
        },
        &regrasp,
    );
    if let Some(why) = &check.blocked {
        return Err(why.clone());
    }
    let arrived: Vec<Option<Vec<f64>>> = check.arrival.iter().cloned().map(Some).collect();
    // The same configuration as the state's (within the inverse kinematics' tolerance): the
    // state's own angles and constraint values stand.
    if apart(&arrived, &b.joints) <= 1e-3 {
        return Ok(Walked {
            joints: b.joints.clone(),
            check: Some(check),
            retreat: None,
            arrival: None,
        });
    }
    let reach = reach_of(b);
    let (value, choice) = arrival(
        &job.robots,
        &part.mold_query,
        &job.limits,
        &b.candidate.grasps,
        b.positions.as_deref(),
        &reach,
        &check.arrival,
    );
    if !value.satisfied {
        return Err(format!(
            "the arms arrive at stage {}'s grasps on the configuration their straight moves from stage {l} keep, and there {}",
            l + 1,
            value.detail.as_deref().unwrap_or("constraint 8 fails")
        ));
    }
    Ok(Walked {
        joints: arrived,
        check: Some(check),
        retreat: None,
        arrival: Some((value, choice)),
    })
}

/// Walks the moves of `path` (one state index per stage of `states`, every state feasible):
/// per stage the angles and the move into it, or the first move that cannot be made (its
/// starting stage and why). The robots start on the first state's angles; where a move fails,
/// each robot's other inverse-kinematics branches of its first pose that keep constraint 8
/// there are tried in turn (most manipulable first): a carried move keeps the branch it starts
/// on, so the branch the first state was judged on may not be the one later stages need. The
/// error: the first failed move, or [`Unwalkable::First`] when every branch tried failed its
/// home move.
pub(crate) fn walk(
    job: &Job,
    states: &[Vec<EvaluatedState>],
    path: &[usize],
    perimeter: f64,
    cache: &mut MoveCache,
) -> Result<Vec<Walked>, Unwalkable> {
    let Some(&first) = path.first() else {
        return Ok(Vec::new());
    };
    let s0 = &states[0][first];
    let own = Walked {
        joints: s0.joints.clone(),
        check: None,
        retreat: None,
        arrival: None,
    };
    let mut failed = match walk_from(job, states, path, perimeter, cache, own) {
        Ok(w) => return Ok(w),
        Err(e) => e,
    };
    // The first failed move between stages, once one is found (it blocks an edge; a failed
    // home move of every branch blocks the state).
    let keep = |e: Unwalkable, failed: &mut Unwalkable| {
        if matches!(failed, Unwalkable::First(_)) && matches!(e, Unwalkable::Move(..)) {
            *failed = e;
        }
    };
    let reach = reach_of(s0);
    let params = IkParams {
        seeds: ALTERNATIVE_SEEDS,
        ..IkParams::default()
    };
    for (r, robot) in job.robots.iter().enumerate() {
        let (Some(grasp), Some(Some(mine))) = (s0.candidate.grasps.get(r), s0.joints.get(r)) else {
            continue;
        };
        let target = robot.flange_target(&grasp.pose);
        let mut others: Vec<(f64, Vec<f64>)> = solve_ik_all(&robot.arm, &target, &params)
            .into_iter()
            .filter(|b| b.manipulability >= job.limits.min_manipulability)
            .map(|b| (b.manipulability, unwound(&robot.arm, &b.q, mine)))
            .filter(|(_, q)| turn_distance(q, mine) > 1e-3)
            .collect();
        others.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (_, q) in others {
            let mut joints: Vec<Vec<f64>> = s0.joints.iter().flatten().cloned().collect();
            if joints.len() != job.robots.len() {
                break;
            }
            joints[r] = q;
            let (value, choice) = arrival(
                &job.robots,
                &job.part.mold_query,
                &job.limits,
                &s0.candidate.grasps,
                s0.positions.as_deref(),
                &reach,
                &joints,
            );
            if !value.satisfied {
                continue;
            }
            let start = Walked {
                joints: choice.joints.clone(),
                check: None,
                retreat: None,
                arrival: Some((value, choice)),
            };
            match walk_from(job, states, path, perimeter, cache, start) {
                Ok(w) => return Ok(w),
                Err(e) => keep(e, &mut failed),
            }
        }
    }
    Err(failed)
}

/// [`walk`] from the first stage's angles `start`.
fn walk_from(
    job: &Job,
    states: &[Vec<EvaluatedState>],
    path: &[usize],
    perimeter: f64,
    cache: &mut MoveCache,
    mut start: Walked,
) -> Result<Vec<Walked>, Unwalkable> {
    let s0 = &states[0][path[0]];
    let checked = cache.home_move((true, path[0]), &start.joints, || {
        approach(job, &s0.candidate.grasps, &start.joints)
    });
    match checked {
        Some(Err(why)) => return Err(Unwalkable::First(why)),
        Some(Ok(check)) => start.check = Some(check),
        None => {}
    }
    let mut out = vec![start];
    for l in 1..path.len() {
        let (i, j) = (path[l - 1], path[l]);
        let start = out[l - 1].joints.clone();
        let known = cache.map.entry((l - 1, i, j)).or_default();
        let outcome = match known.iter().find(|(s, _)| *s == start) {
            Some((_, o)) => o.clone(),
            None => {
                let o = one_move(
                    job,
                    perimeter,
                    l - 1,
                    &states[l - 1][i],
                    &states[l][j],
                    &start,
                );
                known.push((start, o.clone()));
                o
            }
        };
        out.push(outcome.map_err(|why| Unwalkable::Move(l - 1, why))?);
    }
    let last = path.len() - 1;
    let s = &states[last][path[last]];
    let ended = out[last].joints.clone();
    let checked = cache.home_move((false, path[last]), &ended, || {
        retreat(job, last, &s.candidate.grasps, &ended)
    });
    match checked {
        Some(Err(why)) if last == 0 => return Err(Unwalkable::First(why)),
        Some(Err(why)) => return Err(Unwalkable::Move(last - 1, why)),
        Some(Ok(check)) => out[last].retreat = Some(check),
        None => {}
    }
    Ok(out)
}
