//! The material-branch check of a state on a candidate plan. SPEC §6's acceptance asks that a
//! sheet whose material is 10 % off be corrected, not halted; that holds only where the stage's
//! equilibrium moves smoothly with the material. Some stages are bistable: the same grasps also
//! hold the sheet in another equilibrium, and a real sheet a few per cent off settles there — its
//! pulls and shape jump (part A's stage 0 at 10 % softer: 3.8 N instead of 6.5 N), which no
//! material error explains, and the monitor halts.
//!
//! The check re-solves the stage at the state's grasps with the material off by ±`rel` — softer
//! and heavier (bending rigidity × (1 − rel), areal density × (1 + rel)), then stiffer and
//! lighter —, each from the state's own shape and with its tack: the solve the monitor's
//! re-simulations and the experiment's "real" sheet make (`monitor::held`). A response close to
//! linear in the error has a small second difference; a jump on either side does not. It is
//! judged against the monitor's own tolerances: per gripper ‖F₊ + F₋ − 2F₀‖ against
//! `monitor.force_tolerance_rel` × max(‖F₀‖, `monitor.force_floor_n`), and the 95th percentile
//! over the sheet's moving vertices of ‖x₊ + x₋ − 2x₀‖ against `monitor.deviation_tolerance_m`.
//! A side whose re-solve does not settle fails too: the monitor could not re-simulate that sheet
//! either.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::EvaluatedState;
use crate::geometry::Point3;
use crate::input::Job;
use crate::monitor::MonitorParams;
use crate::monitor::held::{settle_held_in, with_material_error};
use crate::shell::Workspace;

/// What the check found for one state (the plan's `stages[i].material_branch`; read back from
/// stored plans by the service).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MaterialBranch {
    /// The relative material error checked, both ways.
    pub material_rel: f64,
    /// The state keeps its equilibrium over ±`material_rel`.
    pub holds: bool,
    /// Largest change of a gripper's force on the sheet (N) with the material softer and heavier,
    /// and with it stiffer and lighter (None: that re-solve did not settle).
    pub softer_force_change_n: Option<f64>,
    pub stiffer_force_change_n: Option<f64>,
    /// The gripper whose force second difference ‖F₊ + F₋ − 2F₀‖ is largest against its limit:
    /// that difference (N) and the limit (N).
    pub force_second_difference_n: Option<f64>,
    pub force_limit_n: f64,
    /// 95th percentile over the moving vertices of ‖x₊ + x₋ − 2x₀‖ (m), and its limit (m).
    pub shape_second_difference_m: Option<f64>,
    pub shape_limit_m: f64,
    /// Why it fails, or that it holds, in words.
    pub detail: String,
}

/// One side's re-solve: positions (m) and each gripper's force on the sheet (N).
pub struct Response {
    pub positions: Vec<Point3>,
    pub forces: Vec<Point3>,
}

/// The limits of the judgement, from the job's `monitor` section.
#[derive(Clone, Copy, Debug)]
pub struct BranchLimits {
    pub force_tolerance_rel: f64,
    pub force_floor_n: f64,
    pub shape_tolerance_m: f64,
}

impl BranchLimits {
    pub fn of(m: &MonitorParams) -> Self {
        Self {
            force_tolerance_rel: m.force_tolerance_rel,
            force_floor_n: m.force_floor_n,
            shape_tolerance_m: m.deviation_tolerance_m,
        }
    }
}

/// Judges the nominal state against its two re-solves (None: did not settle).
pub fn judge(
    rel: f64,
    nominal: &Response,
    softer: Option<&Response>,
    stiffer: Option<&Response>,
    limits: BranchLimits,
) -> MaterialBranch {
    let change = |r: Option<&Response>| {
        r.map(|r| {
            r.forces
                .iter()
                .zip(&nominal.forces)
                .map(|(f, f0)| (f - f0).norm())
                .fold(0.0, f64::max)
        })
    };
    let limit_of = |f0: &Point3| limits.force_tolerance_rel * f0.norm().max(limits.force_floor_n);
    let mut out = MaterialBranch {
        material_rel: rel,
        holds: false,
        softer_force_change_n: change(softer),
        stiffer_force_change_n: change(stiffer),
        force_second_difference_n: None,
        force_limit_n: nominal.forces.iter().map(limit_of).fold(0.0, f64::max),
        shape_second_difference_m: None,
        shape_limit_m: limits.shape_tolerance_m,
        detail: String::new(),
    };
    let pct = 100.0 * rel;
    let (Some(s), Some(t)) = (softer, stiffer) else {
        let side = match (softer, stiffer) {
            (None, None) => "softer and heavier, nor stiffer and lighter",
            (None, _) => "softer and heavier",
            _ => "stiffer and lighter",
        };
        out.detail = format!(
            "the sheet re-solved with its material {pct:.0} % {side} does not settle from this state's shape"
        );
        return out;
    };
    // The gripper with the largest second difference against its own limit.
    let mut worst = (f64::NEG_INFINITY, 0.0, 0.0, 0);
    for (k, ((fs, ft), f0)) in s
        .forces
        .iter()
        .zip(&t.forces)
        .zip(&nominal.forces)
        .enumerate()
    {
        let d = (fs + ft - f0 * 2.0).norm();
        let lim = limit_of(f0);
        // A force that is not a number is no linear response (it fails, named as the worst).
        if !d.is_finite() {
            worst = (f64::INFINITY, d, lim, k);
            break;
        }
        let ratio = if lim > 0.0 {
            d / lim
        } else if d > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
        if ratio > worst.0 {
            worst = (ratio, d, lim, k);
        }
    }
    let mut second: Vec<f64> = nominal
        .positions
        .iter()
        .zip(&s.positions)
        .zip(&t.positions)
        .filter(|((x0, xs), xt)| (*xs - *x0).norm() > 1e-9 || (*xt - *x0).norm() > 1e-9)
        .map(|((x0, xs), xt)| (xs + xt - x0 * 2.0).norm())
        .collect();
    second.sort_by(f64::total_cmp);
    let shape = if second.is_empty() {
        0.0
    } else {
        second[((second.len() - 1) as f64 * 0.95).round() as usize]
    };
    out.shape_second_difference_m = Some(shape);
    let force_holds = worst.0 <= 1.0;
    if worst.0 > f64::NEG_INFINITY {
        out.force_second_difference_n = Some(worst.1);
        out.force_limit_n = worst.2;
    }
    let shape_holds = shape <= limits.shape_tolerance_m;
    out.holds = force_holds && shape_holds;
    out.detail = if out.holds {
        format!(
            "keeps its equilibrium with the material {pct:.0} % softer and heavier or stiffer and lighter"
        )
    } else if !force_holds && !worst.1.is_finite() {
        format!(
            "with the material {pct:.0} % off, gripper {k}'s force is not a number: the re-solves give no response to judge",
            k = worst.3
        )
    } else if !force_holds {
        format!(
            "another equilibrium is near: with the material {pct:.0} % off, gripper {k}'s force changes by {a:.3} N (softer and heavier) and {b:.3} N (stiffer and lighter), a second difference of {d:.3} N beyond {lim:.3} N (monitor.force_tolerance_rel of its {f0:.3} N): the response is not what a material error explains",
            k = worst.3,
            a = (s.forces[worst.3] - nominal.forces[worst.3]).norm(),
            b = (t.forces[worst.3] - nominal.forces[worst.3]).norm(),
            d = worst.1,
            lim = worst.2,
            f0 = nominal.forces[worst.3].norm(),
        )
    } else {
        format!(
            "another equilibrium is near: with the material {pct:.0} % off, the sheet's shape changes by a second difference of {shape:.4} m (95th percentile) beyond monitor.deviation_tolerance_m {:.4} m",
            limits.shape_tolerance_m
        )
    };
    out
}

/// The job with its material off both ways, built once per plan.
pub(crate) struct BranchJobs {
    pub rel: f64,
    softer: Job,
    stiffer: Job,
    limits: BranchLimits,
}

impl BranchJobs {
    /// None when `rel` is 0 (the check is off) or the perturbed material is not valid.
    pub fn new(job: &Job, rel: f64) -> Option<Self> {
        if rel <= 0.0 {
            return None;
        }
        Some(Self {
            rel,
            softer: with_material_error(job, -rel, rel)?,
            stiffer: with_material_error(job, rel, -rel)?,
            limits: BranchLimits::of(&job.monitor),
        })
    }
}

/// Checks a solved state (its shape and reactions); the re-solves stop at `interrupts` or the
/// `deadline` (then the caller discards the result).
pub(crate) fn check(
    jobs: &BranchJobs,
    state: &EvaluatedState,
    interrupts: &[Arc<AtomicBool>],
    deadline: Option<Instant>,
) -> MaterialBranch {
    let positions = state.positions.clone().unwrap_or_default();
    let nominal = Response {
        forces: state.reactions.iter().map(|r| r.force_n).collect(),
        positions,
    };
    let solve = |job: &Job| {
        let mut ws = Workspace::new(&job.part.model);
        ws.interrupts = interrupts.to_vec();
        ws.deadline = deadline;
        let held = settle_held_in(
            &mut ws,
            job,
            state.stage,
            &state.candidate.grasps,
            Some(&nominal.positions),
            Some(&nominal.positions),
            None,
        )?;
        Some(Response {
            positions: held.settled.report.positions,
            forces: held.forces,
        })
    };
    let softer = solve(&jobs.softer);
    let stiffer = solve(&jobs.stiffer);
    judge(
        jobs.rel,
        &nominal,
        softer.as_ref(),
        stiffer.as_ref(),
        jobs.limits,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Point3 {
        Point3::new(x, y, z)
    }

    const LIMITS: BranchLimits = BranchLimits {
        force_tolerance_rel: 0.2,
        force_floor_n: 0.2,
        shape_tolerance_m: 0.02,
    };

    fn nominal() -> Response {
        Response {
            positions: (0..100).map(|i| v(i as f64 * 0.01, 0.0, 0.0)).collect(),
            forces: vec![v(0.0, 0.0, 6.5), v(1.0, 0.0, 3.0)],
        }
    }

    /// The nominal response plus `a` × a fixed first-order change plus `b` × a second-order one
    /// (forces by b N, positions by 0.05·b m).
    fn moved(a: f64, b: f64) -> Response {
        let n = nominal();
        Response {
            positions: n
                .positions
                .iter()
                .enumerate()
                .map(|(i, p)| p + v(0.0, 0.0, -0.05 * i as f64 / 99.0) * a + v(0.0, 0.0, -0.05 * b))
                .collect(),
            forces: n
                .forces
                .iter()
                .map(|f| f + v(0.0, 0.0, 0.5) * a + v(0.0, 0.0, b))
                .collect(),
        }
    }

    #[test]
    fn a_linear_response_holds_and_reports_its_changes() {
        let n = nominal();
        let b = judge(
            0.15,
            &n,
            Some(&moved(1.0, 0.0)),
            Some(&moved(-1.0, 0.0)),
            LIMITS,
        );
        assert!(b.holds, "{b:?}");
        assert!(b.force_second_difference_n.unwrap() < 1e-12);
        assert!(b.shape_second_difference_m.unwrap() < 1e-12);
        assert!((b.softer_force_change_n.unwrap() - 0.5).abs() < 1e-12);
        assert!((b.stiffer_force_change_n.unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_jump_of_one_side_fails_on_the_force_or_the_shape() {
        let n = nominal();
        // Gripper 0 pulls 6.5 N: its limit is 1.3 N; a second difference of 2 × 0.7 N passes
        // on neither gripper … and 2 × 0.6 = 1.2 N ≤ 1.3 N would pass on gripper 0 but not on
        // gripper 1 (limit 0.2 × 3.16 N = 0.63 N).
        let jump = |b: f64| {
            let mut s = moved(1.0, 0.0);
            for f in &mut s.forces {
                *f += v(0.0, 0.0, -2.0 * b);
            }
            s
        };
        let b = judge(0.15, &n, Some(&jump(0.7)), Some(&moved(-1.0, 0.0)), LIMITS);
        assert!(!b.holds);
        assert!(
            (b.force_second_difference_n.unwrap() - 1.4).abs() < 1e-9,
            "{b:?}"
        );
        assert!((b.force_limit_n - 0.2 * 10f64.sqrt()).abs() < 1e-9, "{b:?}");
        assert!(b.detail.contains("gripper 1"), "{}", b.detail);
        let b = judge(0.15, &n, Some(&jump(0.15)), Some(&moved(-1.0, 0.0)), LIMITS);
        assert!(b.holds, "0.3 N against 0.63 N: {b:?}");
        // A shape jump of 3 cm at every vertex, forces linear.
        let mut s = moved(1.0, 0.0);
        for p in &mut s.positions {
            *p += v(0.0, 0.0, -0.03);
        }
        let b = judge(0.15, &n, Some(&s), Some(&moved(-1.0, 0.0)), LIMITS);
        assert!(!b.holds);
        assert!(
            (b.shape_second_difference_m.unwrap() - 0.03).abs() < 1e-9,
            "{b:?}"
        );
        assert!(b.detail.contains("deviation_tolerance_m"), "{}", b.detail);
        // A quadratic response within the limits holds.
        let b = judge(
            0.15,
            &n,
            Some(&moved(1.0, 0.1)),
            Some(&moved(-1.0, 0.1)),
            LIMITS,
        );
        assert!(b.holds, "{b:?}");
        assert!((b.force_second_difference_n.unwrap() - 0.2).abs() < 1e-9);
    }

    #[test]
    fn a_side_that_does_not_settle_fails_and_says_which() {
        let n = nominal();
        let b = judge(0.1, &n, None, Some(&moved(-1.0, 0.0)), LIMITS);
        assert!(!b.holds);
        assert_eq!(b.softer_force_change_n, None);
        assert!(b.detail.contains("10 % softer and heavier"), "{}", b.detail);
        let b = judge(0.1, &n, Some(&moved(1.0, 0.0)), None, LIMITS);
        assert!(
            !b.holds && b.detail.contains("stiffer and lighter"),
            "{}",
            b.detail
        );
    }

    #[test]
    fn a_force_that_is_not_a_number_fails_and_so_does_any_change_against_a_zero_limit() {
        let n = nominal();
        let mut s = moved(1.0, 0.0);
        s.forces[1] = v(f64::NAN, 0.0, 0.0);
        let b = judge(0.15, &n, Some(&s), Some(&moved(-1.0, 0.0)), LIMITS);
        assert!(!b.holds, "{b:?}");
        assert!(b.detail.contains("gripper 1") && b.detail.contains("not a number"));
        // With no force floor and no tolerance, any second difference exceeds its limit of 0 N.
        let zero = BranchLimits {
            force_tolerance_rel: 0.0,
            force_floor_n: 0.0,
            shape_tolerance_m: 0.02,
        };
        let b = judge(
            0.15,
            &n,
            Some(&moved(1.0, 0.1)),
            Some(&moved(-1.0, 0.1)),
            zero,
        );
        assert!(!b.holds, "{b:?}");
        let b = judge(
            0.15,
            &n,
            Some(&moved(1.0, 0.0)),
            Some(&moved(-1.0, 0.0)),
            zero,
        );
        assert!(
            b.holds,
            "an exactly linear response meets even a zero limit: {b:?}"
        );
    }
}
