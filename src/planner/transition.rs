//! The moves between consecutive stages, and where the robots' bodies go on the way (constraint
//! 8 along the plan's edges, not only at its states).
//!
//! How each robot moves from stage i's state to stage i+1's (SPEC §5's edge: the robots move
//! together):
//! - **carried** (its grasp point stays): it holds the sheet, so its TCP goes straight from the
//!   stage-i pose through the impedance pose i' to the stage-(i+1) pose, the orientation turning
//!   about one axis at a uniform rate (LIN), and its joints follow continuously (the inverse
//!   kinematics seeded from the last sample). An arm cannot change configuration while its TCP
//!   follows a line, so it arrives on the configuration it left with: where that is not the
//!   one the state was judged at (another inverse-kinematics branch of the same TCP pose, e.g.
//!   a wrist flip of equal manipulability), constraint 8 is judged again at the arrival angles
//!   ([`arrival`]) and those are the plan's;
//! - **regrasp** (its grasp point changes): it lets go and moves joint by joint (PTP) from its
//!   stage-i angles to its stage-(i+1) angles.
//!
//! The moves are sampled at the same fraction for every robot, each sample at most
//! [`STEP_M`] of TCP travel, [`STEP_RAD`] of TCP rotation and (PTP) [`STEP_RAD`] of any joint
//! from the last; at every sample the links keep `limits.min_arm_clearance_m` from the mold,
//! the other robots and the sheet, the wrist does not touch them (as at the states). The sheet's
//! shape between two equilibria is not simulated: where both ends give their predicted sheet,
//! its vertices are taken to move linearly from the one to the other, and the sheet within
//! [`jaw_exemption_m`] of any robot's TCP at either end (where the jaws hold it, let go of it
//! or take it) is not checked against.

use crate::constraints::{
    ARM_HORIZON_M, ArmBodyCapsules, ArmChoice, ConstraintValue, Gap, Limits, Surroundings,
    arm_capsules, clearance_among, jaw_exemption_m, with_clearance,
};
use crate::geometry::{MoldQuery, Point3};
use crate::part::Grasp;
use crate::robot::{IkParams, IkPreference, Pose, RobotSetup, rotation_angle, rotation_log};
use nalgebra::{Rotation3, Vector3};

use super::arm_choice::unwound;

/// Largest TCP travel between two samples of a move (m).
pub const STEP_M: f64 = 0.01;
/// Largest TCP rotation, or (PTP) joint rotation, between two samples of a move (rad).
pub const STEP_RAD: f64 = 0.02;
/// A carried move whose joints turn by more than this between two samples passes through (or
/// next to) a singularity (rad): the arm cannot follow the line there.
pub const JOINT_JUMP_RAD: f64 = 0.3;
/// At most this many samples per move.
const MAX_SAMPLES: usize = 4000;

/// How a robot gets from one stage to the next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MoveKind {
    /// Keeps its grasp point: a straight TCP move carrying the sheet.
    Carried,
    /// Lets go and re-grasps elsewhere: a joint-by-joint move.
    Regrasp,
    /// Holds nothing: a joint-by-joint move between the home angles and a stage
    /// (`home_moves.rs`).
    Home,
}

impl MoveKind {
    /// The wire name: `carried` | `regrasp`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Carried => "carried",
            Self::Regrasp => "regrasp",
            Self::Home => "home",
        }
    }
}

/// One end of a move: a state's grasps and the robots' joint angles there.
pub struct MoveEnd<'a> {
    pub grasps: &'a [Grasp],
    /// Joint angles per robot (rad).
    pub joints: &'a [Option<Vec<f64>>],
    /// Each robot's TCP position in the state's impedance layer i' (m), where the draping of
    /// the stage leaves it: a move leaves from there.
    pub impedance: &'a [Vector3<f64>],
    /// The state's predicted sheet (m, per vertex); `None`: the move is not checked against
    /// the sheet.
    pub sheet: Option<&'a [Point3]>,
}

/// What a move showed, per robot.
#[derive(Clone, Debug, PartialEq)]
pub struct MoveCheck {
    pub kinds: Vec<MoveKind>,
    /// Smallest gap of each robot's links along the move (up to where it was blocked).
    pub links: Vec<Gap>,
    /// Smallest gap of each robot's wrist along the move.
    pub wrist: Vec<Gap>,
    /// Why the move cannot be made (naming the robot, the obstacle and where); `None`: it can.
    pub blocked: Option<String>,
    /// Joint angles (rad) per robot at the end of the move: a carried move's tracked ones, a
    /// regrasp's the stage's own (unwound towards the start).
    pub arrival: Vec<Vec<f64>>,
}

/// One robot's path through a move.
enum Path {
    /// TCP poses in the cell frame, visited in order along straight lines.
    Lin(Vec<Pose>),
    /// Joint angles from, to (rad; `to` unwound towards `from`).
    Ptp(Vec<f64>, Vec<f64>),
}

impl Path {
    /// Per leg: its length in samples (fractional).
    fn legs(&self) -> Vec<f64> {
        match self {
            Path::Lin(poses) => poses
                .windows(2)
                .map(|w| {
                    let dp = (w[1].translation - w[0].translation).norm() / STEP_M;
                    let dr = rotation_angle(&(w[0].rotation.inverse() * w[1].rotation)) / STEP_RAD;
                    dp.max(dr)
                })
                .collect(),
            Path::Ptp(a, b) => vec![
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (y - x).abs())
                    .fold(0.0, f64::max)
                    / STEP_RAD,
            ],
        }
    }
}

/// The TCP pose a fraction `t` ∈ [0, 1] along the straight move from `a` to `b`.
fn lerp_pose(a: &Pose, b: &Pose, t: f64) -> Pose {
    let turn = rotation_log(&(a.rotation.inverse() * b.rotation));
    Pose {
        rotation: a.rotation * Rotation3::new(turn * t),
        translation: a.translation + (b.translation - a.translation) * t,
    }
}

/// Where robot `r` is on its path at fraction `sigma` ∈ [0, 1]: a TCP pose (LIN) or joint
/// angles (PTP).
enum At {
    Tcp(Pose),
    Joints(Vec<f64>),
}

fn at(path: &Path, legs: &[f64], sigma: f64) -> At {
    match path {
        Path::Ptp(a, b) => At::Joints(a.iter().zip(b).map(|(x, y)| x + (y - x) * sigma).collect()),
        Path::Lin(poses) => {
            let total: f64 = legs.iter().sum();
            if total <= 0.0 {
                return At::Tcp(poses[poses.len() - 1]);
            }
            let mut left = sigma * total;
            for (k, &len) in legs.iter().enumerate() {
                if left <= len || k + 1 == legs.len() {
                    let t = if len > 0.0 {
                        (left / len).clamp(0.0, 1.0)
                    } else {
                        1.0
                    };
                    return At::Tcp(lerp_pose(&poses[k], &poses[k + 1], t));
                }
                left -= len;
            }
            At::Tcp(poses[poses.len() - 1])
        }
    }
}

/// The largest difference between two joint vectors up to whole turns (rad).
pub fn turn_distance(a: &[f64], b: &[f64]) -> f64 {
    let tau = std::f64::consts::TAU;
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = (x - y).rem_euclid(tau);
            d.min(tau - d)
        })
        .fold(0.0, f64::max)
}

/// How the messages name the move from stage `stage` to the next.
pub fn between_stages(stage: usize) -> String {
    format!("from stage {stage} to stage {}", stage + 1)
}

/// Checks the move from `from` to `to` (named `moves` in the messages, e.g.
/// [`between_stages`]); `regrasp[r]`: whether robot r's grasp point changes.
pub fn check_move(
    robots: &[RobotSetup],
    mold: &MoldQuery,
    limits: &Limits,
    moves: &str,
    from: &MoveEnd,
    to: &MoveEnd,
    regrasp: &[bool],
) -> MoveCheck {
    let kinds: Vec<MoveKind> = regrasp
        .iter()
        .map(|&r| {
            if r {
                MoveKind::Regrasp
            } else {
                MoveKind::Carried
            }
        })
        .collect();
    check_moves_of(robots, mold, limits, moves, from, to, &kinds)
}

/// [`check_move`] with each robot's kind of move given (`kinds[r]`).
pub(crate) fn check_moves_of(
    robots: &[RobotSetup],
    mold: &MoldQuery,
    limits: &Limits,
    moves: &str,
    from: &MoveEnd,
    to: &MoveEnd,
    kinds: &[MoveKind],
) -> MoveCheck {
    let after = from.impedance;
    let n = robots
        .len()
        .min(from.grasps.len())
        .min(to.grasps.len())
        .min(from.joints.len())
        .min(to.joints.len())
        .min(after.len())
        .min(kinds.len());
    let kinds: Vec<MoveKind> = kinds[..n].to_vec();
    let mut out = MoveCheck {
        kinds: kinds.clone(),
        links: vec![Gap::none(); n],
        wrist: vec![Gap::none(); n],
        blocked: None,
        arrival: Vec::new(),
    };
    let mut paths = Vec::with_capacity(n);
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(n);
    for r in 0..n {
        let (Some(qa), Some(qb)) = (&from.joints[r], &to.joints[r]) else {
            out.blocked = Some(format!(
                "robot {r} ({}) has no joint angles at one end of the move {moves}",
                robots[r].arm.name
            ));
            return out;
        };
        let (a, b) = (from.grasps[r].pose, to.grasps[r].pose);
        paths.push(match kinds[r] {
            MoveKind::Carried => Path::Lin(vec![
                a,
                Pose {
                    rotation: a.rotation,
                    translation: after[r],
                },
                b,
            ]),
            MoveKind::Regrasp | MoveKind::Home => {
                Path::Ptp(qa.clone(), unwound(&robots[r].arm, qb, qa))
            }
        });
        q.push(qa.clone());
    }
    let legs: Vec<Vec<f64>> = paths.iter().map(Path::legs).collect();
    let samples = legs
        .iter()
        .map(|l| l.iter().sum::<f64>().ceil() as usize)
        .max()
        .unwrap_or(0)
        .clamp(1, MAX_SAMPLES);
    // Uniform fractions, and every robot's waypoints (where its path turns) exactly.
    let mut fractions: Vec<f64> = (0..=samples).map(|k| k as f64 / samples as f64).collect();
    for l in &legs {
        let total: f64 = l.iter().sum();
        let mut run = 0.0;
        for len in &l[..l.len().saturating_sub(1)] {
            run += len;
            if total > 0.0 {
                fractions.push(run / total);
            }
        }
    }
    fractions.sort_by(f64::total_cmp);
    fractions.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    // The sheet along the move: the vertices both ends have, away from every jaw at either end.
    let sheets: Option<(Vec<Point3>, Vec<Point3>)> = match (from.sheet, to.sheet) {
        (Some(a), Some(b)) if a.len() == b.len() => {
            let jaws: Vec<(Point3, f64)> = (0..n)
                .flat_map(|r| {
                    let e = jaw_exemption_m(&robots[r]);
                    [
                        (from.grasps[r].pose.translation, e),
                        (to.grasps[r].pose.translation, e),
                    ]
                })
                .collect();
            let away = |p: &Point3| jaws.iter().all(|(t, e)| (p - t).norm() > *e);
            Some(
                a.iter()
                    .zip(b)
                    .filter(|(p, q)| away(p) && away(q))
                    .map(|(p, q)| (*p, *q))
                    .unzip(),
            )
        }
        _ => None,
    };
    let mut sheet: Vec<Point3> = sheets.as_ref().map_or_else(Vec::new, |(a, _)| a.clone());
    let limit = limits.min_arm_clearance_m;
    for (k, &sigma) in fractions.iter().enumerate() {
        let percent = 100.0 * sigma;
        if let Some((a, b)) = &sheets {
            for ((p, x), y) in sheet.iter_mut().zip(a).zip(b) {
                *p = x + (y - x) * sigma;
            }
        }
        let around = Surroundings {
            mold,
            sheet: sheets.as_ref().map(|_| sheet.as_slice()),
            horizon_m: ARM_HORIZON_M,
        };
        let mut grasps: Vec<Grasp> = from.grasps[..n].to_vec();
        for r in 0..n {
            match at(&paths[r], &legs[r], sigma) {
                At::Joints(j) => {
                    grasps[r].pose = robots[r].tcp_pose(&j);
                    q[r] = j;
                }
                At::Tcp(pose) => {
                    grasps[r].pose = pose;
                    if k == 0 {
                        continue;
                    }
                    let params = IkParams {
                        seeds: 1,
                        start: Some(q[r].clone()),
                        preference: IkPreference::Nearest(q[r].clone()),
                        ..IkParams::default()
                    };
                    let Some(s) = robots[r].reach(&pose, &params) else {
                        out.blocked = Some(format!(
                            "robot {r} ({}) cannot follow its straight move {moves} carrying the sheet: out of reach or singular {:.0} % of the way",
                            robots[r].arm.name, percent
                        ));
                        return out;
                    };
                    let jump =
                        s.q.iter()
                            .zip(&q[r])
                            .map(|(x, y)| (x - y).abs())
                            .fold(0.0, f64::max);
                    if jump > JOINT_JUMP_RAD {
                        out.blocked = Some(format!(
                            "robot {r} ({}) cannot follow its straight move {moves} carrying the sheet: its joints jump by {jump:.2} rad {:.0} % of the way (a singularity)",
                            robots[r].arm.name, percent
                        ));
                        return out;
                    }
                    q[r] = s.q;
                }
            }
        }
        let bodies: Vec<ArmBodyCapsules> =
            (0..n).map(|r| arm_capsules(&robots[r], &q[r])).collect();
        for r in 0..n {
            let c = clearance_among(robots, &grasps, r, &bodies[r], &bodies, &around);
            out.links[r].consider(c.links.gap_m, c.links.against);
            out.wrist[r].consider(c.wrist.gap_m, c.wrist.against);
            let (part, gap, need) = if c.links.gap_m < limit {
                (
                    "links",
                    c.links,
                    format!("needs at least {limit} m, min_arm_clearance_m"),
                )
            } else if c.wrist.gap_m < 0.0 {
                ("wrist", c.wrist, "no contact".to_string())
            } else {
                continue;
            };
            out.blocked = Some(format!(
                "robot {r} ({}) on its {} move {moves} comes with its {part} {:.3} m from {} {:.0} % of the way ({need})",
                robots[r].arm.name,
                kinds[r].name(),
                gap.gap_m,
                gap.against.describe(),
                percent
            ));
            return out;
        }
    }
    out.arrival = q;
    out
}

/// Constraint 8 at the end of a move whose robots arrive at `joints` (rad per robot) instead of
/// the state's own angles: the state's grasps `grasps`, its solved sheet `sheet` (m), and
/// `reach` its constraint-8 value before the bodies were looked at (satisfied: the TCP poses
/// are reachable). The value with the arrival's manipulability and clearances, and those.
pub fn arrival(
    robots: &[RobotSetup],
    mold: &MoldQuery,
    limits: &Limits,
    grasps: &[Grasp],
    sheet: Option<&[crate::geometry::Point3]>,
    reach: &ConstraintValue,
    joints: &[Vec<f64>],
) -> (ConstraintValue, ArmChoice) {
    let around = Surroundings {
        mold,
        sheet,
        horizon_m: ARM_HORIZON_M,
    };
    let choice = ArmChoice::at(
        robots,
        grasps,
        joints.iter().cloned().map(Some).collect(),
        &around,
    );
    (with_clearance(reach, robots, &choice, limits), choice)
}
