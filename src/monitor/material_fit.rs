//! The first-order material reading from gripper forces: the observed force change fitted to
//! the change the ±probe material perturbations make (plain least squares, no solver).

use nalgebra::Vector3;

/// Which probe a reading came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProbeSide {
    Soft,
    Stiff,
}

/// A first-order reading.
#[derive(Clone, Debug, PartialEq)]
pub struct MaterialFit {
    /// The signed relative material error (positive: softer than the model, i.e. bending
    /// rigidity lower and areal density higher).
    pub error: f64,
    /// The fitted force change per unit error along the probe used (N, one per measured
    /// gripper) and its coefficient in the observed change.
    pub per_unit: Vec<Vector3<f64>>,
    pub coefficient: f64,
    /// The probe used, when the reading lies on its side (its forces then are a secant point of
    /// the refinement).
    pub probe_on_side: Option<ProbeSide>,
    /// Squared norm of the observed change the fit leaves unexplained (N²).
    pub residual: f64,
}

/// Fits `delta` (observed − base force per measured gripper, N) to the changes the probes make
/// per unit error (`soft`, `stiff`: (probe forces − base) / probe; None when that probe's
/// re-simulation did not settle). With both, each side's coefficient is kept ≥ 0 and the side
/// with the smaller residual wins; with one, its coefficient is signed (the response taken as
/// symmetric to first order). None without either probe.
pub fn fit_material(
    delta: &[Vector3<f64>],
    soft: Option<&[Vector3<f64>]>,
    stiff: Option<&[Vector3<f64>]>,
) -> Option<MaterialFit> {
    let fit = |d: &[Vector3<f64>], clamp: bool| {
        let dd: f64 = d.iter().map(|v| v.norm_squared()).sum();
        let a = if dd > 0.0 {
            d.iter().zip(delta).map(|(v, e)| v.dot(e)).sum::<f64>() / dd
        } else {
            0.0
        };
        let a = if clamp { a.max(0.0) } else { a };
        let res: f64 = d
            .iter()
            .zip(delta)
            .map(|(v, e)| (e - v * a).norm_squared())
            .sum();
        (a, res)
    };
    let reading = |d: &[Vector3<f64>], a: f64, res: f64, side: ProbeSide| MaterialFit {
        error: if side == ProbeSide::Soft { a } else { -a },
        per_unit: d.to_vec(),
        coefficient: a,
        probe_on_side: (a >= 0.0).then_some(side),
        residual: res,
    };
    match (soft, stiff) {
        (Some(so), Some(st)) => {
            let (a, ra) = fit(so, true);
            let (b, rb) = fit(st, true);
            Some(if ra <= rb {
                reading(so, a, ra, ProbeSide::Soft)
            } else {
                reading(st, b, rb, ProbeSide::Stiff)
            })
        }
        (Some(so), None) => {
            let (a, r) = fit(so, false);
            Some(reading(so, a, r, ProbeSide::Soft))
        }
        (None, Some(st)) => {
            let (b, r) = fit(st, false);
            Some(reading(st, b, r, ProbeSide::Stiff))
        }
        (None, None) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// A linear, symmetric response: the stiff probe's change is minus the soft one's.
    fn probes() -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let soft = vec![v(2.0, -1.0, 4.0), v(-3.0, 0.5, 1.0)];
        let stiff = soft.iter().map(|d| -d).collect();
        (soft, stiff)
    }

    #[test]
    fn an_exactly_linear_change_reads_its_error_from_either_or_both_probes() {
        let (soft, stiff) = probes();
        for e in [0.12, -0.07] {
            let delta: Vec<_> = soft.iter().map(|d| d * e).collect();
            for (so, st) in [
                (Some(&soft[..]), Some(&stiff[..])),
                (Some(&soft[..]), None),
                (None, Some(&stiff[..])),
            ] {
                let f = fit_material(&delta, so, st).unwrap();
                assert!((f.error - e).abs() < 1e-12, "{e}: {f:?}");
                assert!(f.residual < 1e-20);
                // The explained change is the observed one.
                for (d, o) in f.per_unit.iter().zip(&delta) {
                    assert!((d * f.coefficient - o).norm() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn a_one_sided_reading_on_the_missing_side_has_no_secant_probe() {
        let (soft, stiff) = probes();
        let stiffer: Vec<_> = soft.iter().map(|d| d * -0.1).collect();
        let f = fit_material(&stiffer, Some(&soft), None).unwrap();
        assert_eq!(f.probe_on_side, None);
        let f = fit_material(&stiffer, None, Some(&stiff)).unwrap();
        assert_eq!(f.probe_on_side, Some(ProbeSide::Stiff));
        assert!(fit_material(&stiffer, None, None).is_none());
    }

    #[test]
    fn a_change_no_probe_explains_leaves_its_whole_norm_as_residual() {
        let (soft, stiff) = probes();
        // Orthogonal to the probes' change: the fit is 0 and nothing is explained.
        let o = vec![v(1.0, 2.0, 0.0), v(0.0, 0.0, 0.0)];
        assert!(
            o.iter()
                .zip(&soft)
                .map(|(a, b)| a.dot(b))
                .sum::<f64>()
                .abs()
                < 1e-12
        );
        let f = fit_material(&o, Some(&soft), Some(&stiff)).unwrap();
        assert!(f.error.abs() < 1e-12);
        assert!((f.residual - 5.0).abs() < 1e-12);
    }
}
