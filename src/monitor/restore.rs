//! Per-gripper force restoring: every gripper moves along its own pull by its own distance until
//! each one's pull magnitude is its own target. Trust-region Gauss–Newton (Levenberg–Marquardt)
//! on a finite-difference Jacobian with Broyden updates; every evaluation is a re-simulation,
//! handed in as a closure, so this file is plain arithmetic.
//!
//! Used when the grippers' forces are off in opposite senses (one pulls more than expected, the
//! other less): a common move along the pulls changes the mean pull only and cannot act then.

use nalgebra::{DMatrix, DVector, Vector3};

use crate::part::Grasp;

/// Settings of the per-gripper search.
#[derive(Clone, Debug, PartialEq)]
pub struct RestoreEach {
    /// The probe of each gripper for the Jacobian, m.
    pub probe_m: f64,
    /// Largest move of one gripper in one Newton step, m.
    pub step_m: f64,
    /// Largest move of one gripper from where it is, m.
    pub max_m: f64,
    /// Newton steps at most (after the probes).
    pub steps: usize,
    /// Done when every pull is within this share of its target (0.01 = 1 %).
    pub tolerance_rel: f64,
}

/// The unit direction of each gripper's pull on the sheet (`forces`, N; up where a gripper
/// feels no force).
pub fn pull_directions(forces: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    forces
        .iter()
        .map(|f| {
            if f.norm() > 0.0 {
                f.normalize()
            } else {
                Vector3::z()
            }
        })
        .collect()
}

/// The grasps with gripper k moved by `by_m[k]` (m) along the unit vector `dirs[k]`.
pub fn moved_each(grasps: &[Grasp], dirs: &[Vector3<f64>], by_m: &[f64]) -> Vec<Grasp> {
    grasps
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let mut g = *g;
            if let (Some(d), Some(x)) = (dirs.get(k), by_m.get(k)) {
                g.pose.translation += d * *x;
            }
            g
        })
        .collect()
}

/// Per-gripper moves (m, along each gripper's pull) that bring the pull magnitudes `pulls(x)`
/// (N; None where the sheet does not settle) to `targets` (N), starting from `at_start` (the
/// pulls at x = 0). Returns the best moves found (smallest largest relative gap), or None when
/// the start is already within the tolerance, the pulls cannot be simulated, or no move does
/// better than the start.
pub fn restore_each(
    at_start: &[f64],
    targets: &[f64],
    pulls: &dyn Fn(&[f64]) -> Option<Vec<f64>>,
    p: &RestoreEach,
) -> Option<Vec<f64>> {
    let n = targets.len();
    if n == 0 || at_start.len() != n {
        return None;
    }
    let gap = |f: &[f64]| -> Option<DVector<f64>> {
        (f.len() == n).then(|| DVector::from_iterator(n, f.iter().zip(targets).map(|(a, t)| a - t)))
    };
    let score = |g: &DVector<f64>| -> f64 {
        g.iter()
            .zip(targets)
            .map(|(e, t)| e.abs() / t.abs().max(1e-9))
            .fold(0.0, f64::max)
    };
    let g0 = gap(at_start)?;
    if score(&g0) <= p.tolerance_rel {
        return None;
    }
    let mut best = (DVector::zeros(n), score(&g0));
    // The Jacobian column by column: each gripper probed on its own, towards its target; a
    // probe that changes some pull by more than `PROBE_CHANGE_MAX` of it is beyond the linear
    // range (a taut sheet) and is repeated a quarter as long, up to `PROBE_SHRINKS` times.
    let mut jac = DMatrix::zeros(n, n);
    let mut longest_probe = 0.0f64;
    for k in 0..n {
        let mut h = if g0[k] > 0.0 { -p.probe_m } else { p.probe_m };
        for shrink in 0..=PROBE_SHRINKS {
            let mut x = DVector::zeros(n);
            x[k] = h;
            let g = gap(&pulls(x.as_slice())?)?;
            jac.set_column(k, &((&g - &g0) / h));
            if score(&g) < best.1 {
                best = (x, score(&g));
            }
            let change = (0..n)
                .map(|r| (g[r] - g0[r]).abs() / at_start[r].abs().max(1e-9))
                .fold(0.0, f64::max);
            if change <= PROBE_CHANGE_MAX || shrink == PROBE_SHRINKS {
                longest_probe = longest_probe.max(h.abs());
                break;
            }
            h *= 0.25;
        }
    }
    let clamp = |v: DVector<f64>| v.map(|c| c.clamp(-p.max_m, p.max_m));
    // Trust-region Gauss–Newton on the relative gaps (Levenberg–Marquardt): each step from
    // the best point so far by the sum of squared relative gaps, no longer than the radius,
    // the radius shrunk after a step that did not lower it. Grippers holding one sheet taut
    // between them pull nearly alike whatever their moves, so the Jacobian is nearly
    // singular and a plain Newton step is long along the moves that change no pull; the
    // damping cuts that direction first and keeps the well-determined one.
    let w = DVector::from_iterator(n, targets.iter().map(|t| 1.0 / t.abs().max(1e-9)));
    let objective = |g: &DVector<f64>| g.component_mul(&w).norm_squared();
    let (mut x, mut g) = (DVector::<f64>::zeros(n), g0);
    // The first radius follows the probes: where they had to be shortened, so must the steps.
    let mut radius = (FIRST_RADIUS_PER_PROBE * longest_probe).min(p.step_m);
    for _ in 0..p.steps {
        if best.1 <= p.tolerance_rel || radius.is_nan() || radius <= 0.0 {
            break;
        }
        let jw = DMatrix::from_fn(n, n, |r, c| jac[(r, c)] * w[r]);
        let Some(dx) = damped_step(&jw, &g.component_mul(&w), radius) else {
            break;
        };
        let length = dx.amax();
        let trial = clamp(&x + &dx);
        let Some(gn) = pulls(trial.as_slice()).and_then(|f| gap(&f)) else {
            // A trial the sheet cannot settle in: a shorter step.
            radius = 0.25 * length;
            continue;
        };
        let s = &trial - &x;
        let ss = s.norm_squared();
        if ss <= 0.0 {
            break;
        }
        // Broyden's update: the Jacobian made to reproduce the step just taken.
        let y = &gn - &g;
        jac += (&y - &jac * &s) * s.transpose() / ss;
        if score(&gn) < best.1 {
            best = (trial.clone(), score(&gn));
        }
        if objective(&gn) < objective(&g) {
            (x, g) = (trial, gn);
            radius = (2.0 * length).max(radius).min(p.step_m);
        } else {
            radius = 0.25 * length;
        }
    }
    (best.0.amax() > 0.0).then(|| best.0.iter().copied().collect())
}

/// Largest relative change of a pull that a Jacobian probe may make (beyond it the probe is
/// shortened).
const PROBE_CHANGE_MAX: f64 = 0.25;
/// The first trust radius as a multiple of the longest probe that stayed within the linear
/// range.
const FIRST_RADIUS_PER_PROBE: f64 = 16.0;
/// Most times a probe is shortened (to 4⁻³ = 1/64 of `RestoreEach::probe_m`).
const PROBE_SHRINKS: usize = 3;

/// The Levenberg–Marquardt step −(JᵀJ + λI)⁻¹Jᵀr with the smallest λ ≥ 0 that keeps every
/// component within `radius` (m); None when it is not finite.
fn damped_step(j: &DMatrix<f64>, r: &DVector<f64>, radius: f64) -> Option<DVector<f64>> {
    let svd = j.clone().svd(true, true);
    let (u, vt) = (svd.u.as_ref()?, svd.v_t.as_ref()?);
    let ur = u.transpose() * r;
    let sv = &svd.singular_values;
    let step = |lambda: f64| -> DVector<f64> {
        let mut c = DVector::zeros(sv.len());
        for i in 0..sv.len() {
            let d = sv[i] * sv[i] + lambda;
            c[i] = if d > 0.0 { -sv[i] * ur[i] / d } else { 0.0 };
        }
        vt.transpose() * c
    };
    let s0 = step(0.0);
    if !s0.iter().all(|c| c.is_finite()) {
        return None;
    }
    if s0.amax() <= radius {
        return Some(s0);
    }
    // The step shrinks monotonically with λ: bisect on log λ.
    let top = sv.iter().fold(0.0f64, |m, s| m.max(s * s)).max(1e-300);
    let (mut lo, mut hi) = (1e-16 * top, 1e16 * top);
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if step(mid).amax() > radius {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi / lo < 1.0 + 1e-6 {
            break;
        }
    }
    let s = step(hi);
    s.iter().all(|c| c.is_finite()).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RestoreEach {
        RestoreEach {
            probe_m: 1e-4,
            step_m: 0.003,
            max_m: 0.02,
            steps: 8,
            tolerance_rel: 0.01,
        }
    }

    #[test]
    fn a_coupled_linear_response_is_solved_exactly() {
        // Two grippers pulling on one sheet: moving either one out raises both pulls.
        let f0 = [5.7, 3.8];
        let a = [[900.0, 400.0], [400.0, 700.0]]; // N/m
        let pulls = |x: &[f64]| {
            Some(vec![
                f0[0] + a[0][0] * x[0] + a[0][1] * x[1],
                f0[1] + a[1][0] * x[0] + a[1][1] * x[1],
            ])
        };
        let targets = [4.5, 4.9];
        let x = restore_each(&f0, &targets, &pulls, &params()).unwrap();
        // The exact answer, by Cramer's rule.
        let (r0, r1) = (targets[0] - f0[0], targets[1] - f0[1]);
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        let want = [
            (r0 * a[1][1] - a[0][1] * r1) / det,
            (a[0][0] * r1 - a[1][0] * r0) / det,
        ];
        for k in 0..2 {
            assert!((x[k] - want[k]).abs() < 1e-9, "{x:?} vs {want:?}");
        }
        // Opposite senses: gripper 0 gives, gripper 1 pulls further.
        assert!(x[0] < 0.0 && x[1] > 0.0);
    }

    #[test]
    fn a_stiffening_response_reaches_the_targets_within_the_tolerance() {
        // Pulls that stiffen as the sheet goes taut (exponential in the move).
        let pulls = |x: &[f64]| {
            Some(vec![
                2.0 * (300.0 * (x[0] + 0.3 * x[1])).exp() + 1.0,
                3.0 * (250.0 * (x[1] + 0.2 * x[0])).exp(),
            ])
        };
        let at = pulls(&[0.0, 0.0]).unwrap();
        let targets = [2.0, 4.5];
        let x = restore_each(&at, &targets, &pulls, &params()).unwrap();
        let f = pulls(&x).unwrap();
        for k in 0..2 {
            assert!(
                (f[k] - targets[k]).abs() <= 0.01 * targets[k],
                "{f:?} vs {targets:?}"
            );
        }
    }

    #[test]
    fn a_taut_chord_between_the_grippers_still_gets_its_gaps_lowered() {
        // One sheet held taut between two grippers (the table job's stage 0): its tension
        // grows exponentially with the stretch, 300 kN/m at the start; stretching (x0 + x1)
        // raises both pulls alike, moving the chord sideways (d = x0 − x1) separates them only
        // weakly (2 % per mm) and tautens it as a 5 cm chord would (d²/0.1 m) — 3 mm of d
        // gives ~750 N. The Jacobian at the start is nearly singular.
        let (t0, kappa, a) = (5.515, 3e5 / 5.515, 20.0);
        let pulls = |x: &[f64]| {
            let d = x[0] - x[1];
            let t = t0 * (kappa * (x[0] + x[1] + d * d / 0.1)).exp();
            Some(vec![t * (1.0 + a * d) + 0.235, t * (1.0 - a * d) - 0.235])
        };
        let f0 = pulls(&[0.0, 0.0]).unwrap();
        let targets = [4.27, 6.85];
        let score = |f: &[f64]| {
            (0..2)
                .map(|i| (f[i] - targets[i]).abs() / targets[i])
                .fold(0.0, f64::max)
        };
        let x = restore_each(
            &f0,
            &targets,
            &pulls,
            &RestoreEach {
                steps: 6,
                ..params()
            },
        )
        .unwrap();
        let got = score(&pulls(&x).unwrap());
        // Stretching alone (d = 0) gives pulls T ± 0.235 N; the least sum of squared relative
        // gaps over T (what the search lowers) is at T = 4.888 N, a largest gap of 0.321
        // (0.347 at the start). Six steps must beat that, with the sideways move.
        assert!(got < 0.32, "largest relative gap {got} at {x:?}");
    }

    #[test]
    fn nothing_to_do_or_nothing_to_simulate_gives_none() {
        let p = params();
        assert_eq!(
            restore_each(&[4.0, 5.0], &[4.01, 4.99], &|_| Some(vec![0.0; 2]), &p),
            None
        );
        assert_eq!(restore_each(&[4.0, 5.0], &[3.0, 6.0], &|_| None, &p), None);
        assert_eq!(restore_each(&[4.0], &[3.0, 6.0], &|_| None, &p), None);
    }

    #[test]
    fn moves_are_along_each_grippers_own_direction() {
        let g = Grasp {
            at: crate::part::BoundaryPoint {
                s_m: 0.0,
                point: crate::geometry::Point2::new(0.0, 0.0),
                tangent: crate::geometry::Point2::new(1.0, 0.0),
                inward: crate::geometry::Point2::new(0.0, 1.0),
                edge: 0,
            },
            pose: crate::robot::Pose::identity(),
        };
        let dirs = [Vector3::x(), Vector3::z()];
        let m = moved_each(&[g, g], &dirs, &[0.01, -0.02]);
        assert!((m[0].pose.translation - Vector3::new(0.01, 0.0, 0.0)).norm() < 1e-15);
        assert!((m[1].pose.translation - Vector3::new(0.0, 0.0, -0.02)).norm() < 1e-15);
    }
}
