//! Which joint angles each robot takes at a state. The inverse kinematics returns the solution of
//! best manipulability; where that body comes closer than `limits.min_arm_clearance_m` to the
//! mold, the sheet or another robot (or its wrist touches one), the other solutions for the same
//! TCP pose are looked at: the best-manipulability one among those that clear (and keep the
//! manipulability limit), else the one that comes closest to clearing. Constraint 8 then fails
//! (`constraints::with_clearance`), naming the robot and the obstacle, when some robot does not
//! clear.

use crate::constraints::{
    ArmBodyCapsules, ArmChoice, Limits, Obstacle, Surroundings, arm_capsules, clearance_among,
};
use crate::part::Grasp;
use crate::robot::{ArmModel, IkParams, IkPreference, RobotSetup, solve_ik_all};

/// Seeds of the inverse kinematics when the first solution's body does not clear: enough to find
/// every branch of a 6-DOF arm (up to 8) and several self-motions of a 7-DOF one.
pub(crate) const ALTERNATIVE_SEEDS: usize = 48;

/// Chooses the joint angles of every robot (robot k holds `grasps[k]`), starting from
/// `joints` (the best-manipulability solutions of the reachability check). Robots are taken in
/// order, each against the others' current bodies.
pub fn choose_arms(
    robots: &[RobotSetup],
    grasps: &[Grasp],
    joints: &[Option<Vec<f64>>],
    around: &Surroundings,
    limits: &Limits,
    ik: &IkParams,
) -> ArmChoice {
    let n = robots.len().min(grasps.len()).min(joints.len());
    let mut joints = joints[..n].to_vec();
    let mut bodies: Vec<ArmBodyCapsules> = robots
        .iter()
        .zip(&joints)
        .map(|(r, q)| q.as_ref().map(|q| arm_capsules(r, q)).unwrap_or_default())
        .collect();
    let clearance_of = |r: usize, body: &ArmBodyCapsules, bodies: &[ArmBodyCapsules]| {
        clearance_among(robots, grasps, r, body, bodies, around)
    };
    let limit = limits.min_arm_clearance_m;
    for r in 0..n {
        if joints[r].is_none() {
            continue;
        }
        let now = clearance_of(r, &bodies[r], &bodies);
        // A wrist into the mold or the sheet is the grasp pose's, the same for every solution.
        let hopeless = now.wrist.gap_m < 0.0 && !matches!(now.wrist.against, Obstacle::Robot(_));
        if now.holds(limit) || hopeless {
            continue;
        }
        let params = IkParams {
            seeds: ik.seeds.max(ALTERNATIVE_SEEDS),
            preference: IkPreference::Manipulability,
            start: joints[r].clone(),
            ..ik.clone()
        };
        let target = robots[r].flange_target(&grasps[r].pose);
        let first = joints[r].clone().unwrap_or_default();
        let mut options: Vec<(f64, Vec<f64>)> = solve_ik_all(&robots[r].arm, &target, &params)
            .into_iter()
            .filter(|s| s.manipulability >= limits.min_manipulability)
            .map(|s| (s.manipulability, unwound(&robots[r].arm, &s.q, &first)))
            .collect();
        options.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut best: Option<(f64, Vec<f64>, ArmBodyCapsules)> = None;
        for (_, q) in options {
            let body = arm_capsules(&robots[r], &q);
            let short = clearance_of(r, &body, &bodies).shortfall_m(limit);
            let better = best.as_ref().is_none_or(|(s, _, _)| short < *s);
            if better {
                best = Some((short, q, body));
            }
            if short <= 0.0 {
                break;
            }
        }
        if let Some((_, q, body)) = best {
            joints[r] = Some(q);
            bodies[r] = body;
        }
    }
    ArmChoice::at(robots, grasps, joints, around)
}

/// `q` (rad) with every joint turned by whole turns as near to `reference` as its limits allow:
/// the same pose of the arm, without gratuitous full turns of a joint against the first solution.
pub(crate) fn unwound(arm: &ArmModel, q: &[f64], reference: &[f64]) -> Vec<f64> {
    let turn = std::f64::consts::TAU;
    q.iter()
        .zip(&arm.joints)
        .enumerate()
        .map(|(i, (&v, j))| {
            let Some(&target) = reference.get(i) else {
                return v;
            };
            let shifted = v + ((target - v) / turn).round() * turn;
            [shifted, shifted - turn, shifted + turn]
                .into_iter()
                .filter(|c| (j.min_rad..=j.max_rad).contains(c))
                .min_by(|a, b| (a - target).abs().total_cmp(&(b - target).abs()))
                .unwrap_or(v)
        })
        .collect()
}
