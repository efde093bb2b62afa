//! Per-gripper force restoring: every gripper moves along its own pull by its own distance until
//! each one's pull magnitude is its own target. Newton's method on a finite-difference Jacobian
//! with Broyden updates; every evaluation is a re-simulation, handed in as a closure, so this
//! file is plain arithmetic.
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
    // The Jacobian column by column: each gripper probed on its own, towards its target.
    let mut jac = DMatrix::zeros(n, n);
    for k in 0..n {
        let h = if g0[k] > 0.0 { -p.probe_m } else { p.probe_m };
        let mut x = DVector::zeros(n);
        x[k] = h;
        let g = gap(&pulls(x.as_slice())?)?;
        jac.set_column(k, &((&g - &g0) / h));
        if score(&g) < best.1 {
            best = (x, score(&g));
        }
    }
    let clamp = |v: DVector<f64>| v.map(|c| c.clamp(-p.max_m, p.max_m));
    let (mut x, mut g) = (DVector::<f64>::zeros(n), g0);
    for _ in 0..p.steps {
        if best.1 <= p.tolerance_rel {
            break;
        }
        let Some(mut dx) = jac.clone().lu().solve(&(-&g)) else {
            break;
        };
        let largest = dx.amax();
        if !largest.is_finite() {
            break;
        }
        if largest > p.step_m {
            dx *= p.step_m / largest;
        }
        // A trial the sheet cannot settle in: half the step, once.
        let trial = clamp(&x + &dx);
        let (xn, gn) = match pulls(trial.as_slice()).and_then(|f| gap(&f)) {
            Some(gn) => (trial, gn),
            None => {
                let half = clamp(&x + &dx * 0.5);
                match pulls(half.as_slice()).and_then(|f| gap(&f)) {
                    Some(gn) => (half, gn),
                    None => break,
                }
            }
        };
        let s = &xn - &x;
        let ss = s.norm_squared();
        if ss <= 0.0 {
            break;
        }
        // Broyden's update: the Jacobian made to reproduce the step just taken.
        let y = &gn - &g;
        jac += (&y - &jac * &s) * s.transpose() / ss;
        if score(&gn) < best.1 {
            best = (xn.clone(), score(&gn));
        }
        (x, g) = (xn, gn);
    }
    (best.0.amax() > 0.0).then(|| best.0.iter().copied().collect())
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
