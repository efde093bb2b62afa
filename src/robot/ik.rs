//! Numerical inverse kinematics: damped least squares (Levenberg–Marquardt style adaptive damping)
//! from several deterministic seeds, joint limits enforced by clamping; among the converged
//! solutions the preferred one is returned (best manipulability for redundant arms by default).

use super::pose::rotation_log;
use super::{ArmModel, Pose, forward, jacobian, manipulability};
use nalgebra::{DVector, Matrix6, Vector6};

/// Which converged solution to return.
#[derive(Clone, Debug, PartialEq)]
pub enum IkPreference {
    /// The largest Yoshikawa manipulability (the default; what the redundant iiwa needs).
    Manipulability,
    /// The smallest joint-space distance to these angles (rad), e.g. the previous stage's.
    Nearest(Vec<f64>),
}

/// Inverse-kinematics settings.
#[derive(Clone, Debug, PartialEq)]
pub struct IkParams {
    /// Number of seeds tried (the first is `start` if given, the others deterministic). Default 12.
    pub seeds: usize,
    /// Iterations per seed. Default 150.
    pub max_iterations: usize,
    /// Position tolerance (m). Default 1e-6.
    pub position_tolerance_m: f64,
    /// Orientation tolerance (rad). Default 1e-6.
    pub orientation_tolerance_rad: f64,
    /// Which solution to prefer among the converged ones.
    pub preference: IkPreference,
    /// Start configuration (rad) tried first, e.g. the previous solution.
    pub start: Option<Vec<f64>>,
}

impl Default for IkParams {
    fn default() -> Self {
        Self {
            seeds: 12,
            max_iterations: 150,
            position_tolerance_m: 1e-6,
            orientation_tolerance_rad: 1e-6,
            preference: IkPreference::Manipulability,
            start: None,
        }
    }
}

/// A converged inverse-kinematics solution.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint angles (rad), within limits.
    pub q: Vec<f64>,
    /// Yoshikawa manipulability at `q`.
    pub manipulability: f64,
    /// Remaining position error (m).
    pub position_error_m: f64,
    /// Remaining orientation error (rad).
    pub orientation_error_rad: f64,
    /// How many seeds converged (distinct or not).
    pub converged_seeds: usize,
}

/// Solves FK(q) = `target` (flange pose in the base frame). `None` when no seed converges within
/// the joint limits: the pose is unreachable (or very nearly singular).
pub fn solve_ik(arm: &ArmModel, target: &Pose, params: &IkParams) -> Option<IkSolution> {
    let all = converged(arm, target, params);
    let count = all.len();
    let mut best: Option<(f64, IkSolution)> = None;
    for s in all {
        let score = match &params.preference {
            IkPreference::Manipulability => -s.manipulability,
            IkPreference::Nearest(r) => s.q.iter().zip(r).map(|(a, b)| (a - b).powi(2)).sum(),
        };
        if best.as_ref().is_none_or(|(b, _)| score < *b - 1e-12) {
            best = Some((score, s));
        }
    }
    best.map(|(_, mut s)| {
        s.converged_seeds = count;
        s
    })
}

/// Every distinct converged solution for `target` (flange pose in the base frame), in the order
/// of the seeds that first found them: solutions within 1e-4 rad of each other in every joint
/// count once (`converged_seeds` says how many seeds reached each). Empty when the pose is
/// unreachable.
pub fn solve_ik_all(arm: &ArmModel, target: &Pose, params: &IkParams) -> Vec<IkSolution> {
    let mut out: Vec<IkSolution> = Vec::new();
    for s in converged(arm, target, params) {
        match out
            .iter_mut()
            .find(|o| o.q.iter().zip(&s.q).all(|(a, b)| (a - b).abs() <= 1e-4))
        {
            Some(same) => same.converged_seeds += 1,
            None => out.push(s),
        }
    }
    out
}

/// The solution of every seed that converges, in seed order (each with `converged_seeds` 1).
fn converged(arm: &ArmModel, target: &Pose, params: &IkParams) -> Vec<IkSolution> {
    // A cheap reachability bound first: no seed can reach beyond the summed link lengths.
    if target.translation.norm() > arm.reach_m() * 1.0001
        || !target.translation.iter().all(|v| v.is_finite())
    {
        return Vec::new();
    }
    let mut seeds: Vec<Vec<f64>> = Vec::with_capacity(params.seeds.max(1));
    if let Some(s) = &params.start {
        if s.len() == arm.dof() {
            seeds.push(clamp(arm, s));
        }
    }
    let mut rng = SplitMix(0x05ee_d1a7_u64);
    while seeds.len() < params.seeds.max(1) {
        let q: Vec<f64> = arm
            .joints
            .iter()
            .map(|j| {
                let lo = j.min_rad.max(-std::f64::consts::PI);
                let hi = j.max_rad.min(std::f64::consts::PI);
                lo + (hi - lo) * rng.next_f64()
            })
            .collect();
        seeds.push(q);
    }
    seeds
        .into_iter()
        .filter_map(|seed| descend(arm, target, seed, params))
        .map(|(q, ep, er)| IkSolution {
            manipulability: manipulability(arm, &q),
            q,
            position_error_m: ep,
            orientation_error_rad: er,
            converged_seeds: 1,
        })
        .collect()
}

fn clamp(arm: &ArmModel, q: &[f64]) -> Vec<f64> {
    q.iter()
        .zip(&arm.joints)
        .map(|(&v, j)| v.clamp(j.min_rad, j.max_rad))
        .collect()
}

/// Pose error as a twist: position difference and rotation vector of R_target·R_currentᵀ, both
/// in the base frame.
fn twist_error(current: &Pose, target: &Pose) -> Vector6<f64> {
    let dp = target.translation - current.translation;
    let dr = rotation_log(&(target.rotation * current.rotation.inverse()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Damped least squares from one seed; Some((q, position error, orientation error)) on convergence.
fn descend(
    arm: &ArmModel,
    target: &Pose,
    mut q: Vec<f64>,
    p: &IkParams,
) -> Option<(Vec<f64>, f64, f64)> {
    let mut lambda = 1e-2;
    let mut e = twist_error(&forward(arm, &q), target);
    let mut cost = e.norm_squared();
    for _ in 0..p.max_iterations {
        let ep = e.fixed_rows::<3>(0).norm();
        let er = e.fixed_rows::<3>(3).norm();
        if ep <= p.position_tolerance_m && er <= p.orientation_tolerance_rad {
            return Some((q, ep, er));
        }
        let j = jacobian(arm, &q);
        let jjt: Matrix6<f64> = Matrix6::from_iterator((&j * j.transpose()).iter().copied());
        let mut improved = false;
        for _ in 0..8 {
            let a = jjt + Matrix6::identity() * (lambda * lambda);
            let Some(y) = a.cholesky().map(|c| c.solve(&e)) else {
                lambda *= 10.0;
                continue;
            };
            let dq = j.transpose() * DVector::from_column_slice(y.as_slice());
            // Trust region: at most 0.5 rad per joint per iteration.
            let scale = (0.5 / dq.amax().max(1e-300)).min(1.0);
            let trial: Vec<f64> = q
                .iter()
                .zip(dq.iter())
                .zip(&arm.joints)
                .map(|((&qi, &d), jt)| (qi + scale * d).clamp(jt.min_rad, jt.max_rad))
                .collect();
            let e_trial = twist_error(&forward(arm, &trial), target);
            let c_trial = e_trial.norm_squared();
            if c_trial < cost {
                q = trial;
                e = e_trial;
                cost = c_trial;
                lambda = (lambda * 0.3).max(1e-6);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            return None;
        }
    }
    let ep = e.fixed_rows::<3>(0).norm();
    let er = e.fixed_rows::<3>(3).norm();
    (ep <= p.position_tolerance_m && er <= p.orientation_tolerance_rad).then_some((q, ep, er))
}

/// A tiny deterministic generator (SplitMix64) so the same pose always gets the same seeds.
struct SplitMix(u64);

impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}
