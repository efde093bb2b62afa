//! St. Venant–Kirchhoff constant-strain triangle (CST) membrane with Green strain, in the material
//! (fibre) frame: Ψ = A · ½ εᵀ (h·C) ε, ε = (E11, E22, 2E12), E = ½(FᵀF − I).

use nalgebra::{Matrix2, Matrix3, Matrix3x2, SMatrix, Vector2, Vector3};

/// One membrane triangle with its rest-shape data.
#[derive(Debug, Clone)]
pub struct MembraneElement {
    /// Mesh vertex indices.
    pub v: [usize; 3],
    /// Gradients of the three linear shape functions in the material frame, 1/m.
    pub g: [Vector2<f64>; 3],
    /// Rest area, m².
    pub area_m2: f64,
}

/// Energy (J), gradient (N) and the 9×9 Hessian (N/m) of one element.
pub struct ElementTerms {
    pub energy: f64,
    pub gradient: [Vector3<f64>; 3],
    pub hessian: SMatrix<f64, 9, 9>,
}

impl MembraneElement {
    /// `rest` are the element's rest positions already expressed in the material frame (m).
    /// Returns `None` for a degenerate triangle.
    pub fn new(v: [usize; 3], rest: [Vector2<f64>; 3]) -> Option<Self> {
        let dm = Matrix2::from_columns(&[rest[1] - rest[0], rest[2] - rest[0]]);
        let area = 0.5 * dm.determinant();
        if area.is_nan() || area <= 0.0 {
            return None;
        }
        let b = dm.try_inverse()?;
        let g1 = Vector2::new(b[(0, 0)], b[(0, 1)]);
        let g2 = Vector2::new(b[(1, 0)], b[(1, 1)]);
        Some(Self {
            v,
            g: [-(g1 + g2), g1, g2],
            area_m2: area,
        })
    }

    /// Deformation gradient F (3×2) at positions `x` (m).
    pub fn deformation(&self, x: &[Vector3<f64>]) -> Matrix3x2<f64> {
        let mut f = Matrix3x2::zeros();
        for k in 0..3 {
            f += x[self.v[k]] * self.g[k].transpose();
        }
        f
    }

    /// Green strain in Voigt form (E11, E22, 2E12).
    pub fn strain(&self, f: &Matrix3x2<f64>) -> Vector3<f64> {
        let (f0, f1) = (f.column(0), f.column(1));
        Vector3::new(
            0.5 * (f0.dot(&f0) - 1.0),
            0.5 * (f1.dot(&f1) - 1.0),
            f0.dot(&f1),
        )
    }

    /// Elastic energy, J. `c` is the membrane stiffness h·C (N/m).
    pub fn energy(&self, x: &[Vector3<f64>], c: &Matrix3<f64>) -> f64 {
        let eps = self.strain(&self.deformation(x));
        0.5 * self.area_m2 * eps.dot(&(c * eps))
    }

    /// Energy and gradient (force is minus the gradient).
    pub fn gradient(&self, x: &[Vector3<f64>], c: &Matrix3<f64>) -> (f64, [Vector3<f64>; 3]) {
        let f = self.deformation(x);
        let eps = self.strain(&f);
        let s = c * eps;
        let sm = Matrix2::new(s[0], s[2], s[2], s[1]);
        let fs = f * sm;
        let a = self.area_m2;
        (
            0.5 * a * eps.dot(&s),
            [a * fs * self.g[0], a * fs * self.g[1], a * fs * self.g[2]],
        )
    }

    /// Energy, gradient and Hessian. With `project`, the second Piola–Kirchhoff stress in the
    /// geometric term has its negative principal values clamped to zero, which makes the element
    /// Hessian positive semi-definite (compression gives no negative stiffness); the material term
    /// DᵀCD is PSD already. Exact where the element is in tension.
    ///
    /// `geometric_stress` (Voigt, N/m), when given, replaces the element's own stress in the
    /// geometric term only (the energy and gradient stay exact): the mixed-integration-point
    /// Newton of [`super::newton`] carries the stress as its own iterate.
    pub fn hessian(
        &self,
        x: &[Vector3<f64>],
        c: &Matrix3<f64>,
        project: bool,
        geometric_stress: Option<&Vector3<f64>>,
    ) -> ElementTerms {
        let f = self.deformation(x);
        let eps = self.strain(&f);
        let s = c * eps;
        let sm = Matrix2::new(s[0], s[2], s[2], s[1]);
        let a = self.area_m2;
        let fs = f * sm;
        let gradient = [a * fs * self.g[0], a * fs * self.g[1], a * fs * self.g[2]];
        let sg = match geometric_stress {
            Some(t) => Matrix2::new(t[0], t[2], t[2], t[1]),
            None => sm,
        };
        let sg = if project { clamp_psd(&sg) } else { sg };
        let (f0, f1) = (f.column(0).into_owned(), f.column(1).into_owned());
        // dε/dx_i as a 3×3 matrix (rows: Voigt components).
        let d: [Matrix3<f64>; 3] = std::array::from_fn(|i| {
            let g = self.g[i];
            Matrix3::from_rows(&[
                (f0 * g[0]).transpose(),
                (f1 * g[1]).transpose(),
                (f1 * g[0] + f0 * g[1]).transpose(),
            ])
        });
        let mut hessian = SMatrix::<f64, 9, 9>::zeros();
        for i in 0..3 {
            let dc = d[i].transpose() * c;
            for j in i..3 {
                let geo = self.g[i].dot(&(sg * self.g[j]));
                let mut block = dc * d[j];
                block[(0, 0)] += geo;
                block[(1, 1)] += geo;
                block[(2, 2)] += geo;
                block *= a;
                hessian
                    .fixed_view_mut::<3, 3>(3 * i, 3 * j)
                    .copy_from(&block);
                if i != j {
                    hessian
                        .fixed_view_mut::<3, 3>(3 * j, 3 * i)
                        .copy_from(&block.transpose());
                }
            }
        }
        ElementTerms {
            energy: 0.5 * a * eps.dot(&s),
            gradient,
            hessian,
        }
    }

    /// The stress (Voigt, N/m) at `x` linearised along the displacement `dx` (m):
    /// c·(ε(x) + ∂ε/∂x·dx), the stress the quadratic model of a Newton step predicts.
    pub fn linearised_stress(
        &self,
        x: &[Vector3<f64>],
        dx: &[Vector3<f64>],
        c: &Matrix3<f64>,
    ) -> Vector3<f64> {
        let f = self.deformation(x);
        let df = self.deformation(dx);
        let (f0, f1) = (f.column(0), f.column(1));
        let (d0, d1) = (df.column(0), df.column(1));
        let de = Vector3::new(f0.dot(&d0), f1.dot(&d1), f0.dot(&d1) + f1.dot(&d0));
        c * (self.strain(&f) + de)
    }

    /// The stress (Voigt, N/m) at `x`: c·ε(x).
    pub fn stress(&self, x: &[Vector3<f64>], c: &Matrix3<f64>) -> Vector3<f64> {
        c * self.strain(&self.deformation(x))
    }
}

/// The symmetric 2×2 matrix with negative eigenvalues set to zero.
fn clamp_psd(m: &Matrix2<f64>) -> Matrix2<f64> {
    let (a, b, d) = (m[(0, 0)], m[(0, 1)], m[(1, 1)]);
    let mean = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let (l1, l2) = (mean + r, mean - r);
    if l2 >= 0.0 {
        return *m;
    }
    if l1 <= 0.0 {
        return Matrix2::zeros();
    }
    if b == 0.0 {
        return Matrix2::new(a.max(0.0), 0.0, 0.0, d.max(0.0));
    }
    // Eigenvector for l1; (b, l1 − a) is non-zero when b ≠ 0.
    let v = Vector2::new(b, l1 - a);
    let n2 = v.norm_squared();
    v * v.transpose() * (l1 / n2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn element() -> (MembraneElement, Vec<Vector3<f64>>, Matrix3<f64>) {
        let e = MembraneElement::new(
            [0, 1, 2],
            [
                Vector2::new(0.0, 0.0),
                Vector2::new(0.03, 0.002),
                Vector2::new(0.01, 0.025),
            ],
        )
        .unwrap();
        let x = vec![
            Vector3::new(0.001, -0.002, 0.003),
            Vector3::new(0.031, 0.004, -0.004),
            Vector3::new(0.008, 0.024, 0.006),
        ];
        let c = Matrix3::new(2e5, 5e4, 1e3, 5e4, 1.5e5, -2e3, 1e3, -2e3, 4e4);
        (e, x, c)
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (e, x, c) = element();
        let (_, g) = e.gradient(&x, &c);
        let h = 1e-7;
        for v in 0..3 {
            for k in 0..3 {
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[v][k] += h;
                xm[v][k] -= h;
                let fd = (e.energy(&xp, &c) - e.energy(&xm, &c)) / (2.0 * h);
                assert!(
                    (fd - g[v][k]).abs() <= 1e-6 * g[v][k].abs().max(1.0),
                    "{fd} vs {}",
                    g[v][k]
                );
            }
        }
    }

    #[test]
    fn hessian_matches_finite_differences_of_gradient() {
        let (e, x, c) = element();
        let t = e.hessian(&x, &c, false, None);
        let h = 1e-7;
        let scale = t.hessian.abs().max();
        for v in 0..3 {
            for k in 0..3 {
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[v][k] += h;
                xm[v][k] -= h;
                let (_, gp) = e.gradient(&xp, &c);
                let (_, gm) = e.gradient(&xm, &c);
                for w in 0..3 {
                    for l in 0..3 {
                        let fd = (gp[w][l] - gm[w][l]) / (2.0 * h);
                        let an = t.hessian[(3 * w + l, 3 * v + k)];
                        assert!(
                            (fd - an).abs() <= 1e-6 * scale,
                            "H[{w}{l},{v}{k}] {fd} vs {an}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn linearised_stress_is_the_tangent_of_the_stress() {
        let (e, x, c) = element();
        let dx = vec![
            Vector3::new(0.3, -0.1, 0.2),
            Vector3::new(-0.2, 0.4, 0.1),
            Vector3::new(0.1, 0.2, -0.5),
        ];
        let s0 = e.stress(&x, &c);
        let lin = e.linearised_stress(&x, &dx, &c) - s0;
        let h = 1e-6;
        let at = |a: f64| {
            let xa: Vec<_> = x.iter().zip(&dx).map(|(p, d)| p + d * a).collect();
            e.stress(&xa, &c)
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);
        assert!(
            (fd - lin).norm() <= 1e-6 * fd.norm(),
            "finite differences {fd:?} vs linearised {lin:?}"
        );
    }

    #[test]
    fn hessian_with_its_own_stress_is_the_exact_hessian_and_another_stress_changes_only_geometry() {
        let (e, x, c) = element();
        let exact = e.hessian(&x, &c, false, None);
        let own = e.hessian(&x, &c, false, Some(&e.stress(&x, &c)));
        assert!((exact.hessian - own.hessian).abs().max() <= 1e-12 * exact.hessian.abs().max());
        // Zero stress: only the material term; the gradient is still the exact one.
        let zero = e.hessian(&x, &c, false, Some(&Vector3::zeros()));
        assert_eq!(zero.gradient, exact.gradient);
        let s = e.stress(&x, &c);
        let sm = Matrix2::new(s[0], s[2], s[2], s[1]);
        for i in 0..3 {
            for j in 0..3 {
                let geo = e.area_m2 * e.g[i].dot(&(sm * e.g[j]));
                let d = exact.hessian.fixed_view::<3, 3>(3 * i, 3 * j)
                    - zero.hessian.fixed_view::<3, 3>(3 * i, 3 * j);
                let want = Matrix3::identity() * geo;
                assert!((d - want).abs().max() <= 1e-9 * exact.hessian.abs().max());
            }
        }
    }

    #[test]
    fn projected_hessian_is_psd_under_compression() {
        let (e, mut x, c) = element();
        for p in &mut x {
            *p *= 0.9; // compress
        }
        let t = e.hessian(&x, &c, true, None);
        let eig = t.hessian.symmetric_eigenvalues();
        assert!(
            eig.min() > -1e-9 * eig.max(),
            "min eigenvalue {}",
            eig.min()
        );
        let exact = e
            .hessian(&x, &c, false, None)
            .hessian
            .symmetric_eigenvalues();
        assert!(
            exact.min() < -1e-9 * exact.max(),
            "compression should make the exact Hessian indefinite"
        );
    }

    #[test]
    fn rigid_motion_has_zero_energy_and_force() {
        let (e, _, c) = element();
        let rot = nalgebra::Rotation3::from_scaled_axis(Vector3::new(0.3, -1.1, 0.7));
        let rest = [
            Vector2::new(0.0, 0.0),
            Vector2::new(0.03, 0.002),
            Vector2::new(0.01, 0.025),
        ];
        let x: Vec<Vector3<f64>> = rest
            .iter()
            .map(|p| rot * Vector3::new(p.x, p.y, 0.0) + Vector3::new(1.0, 2.0, 3.0))
            .collect();
        let (en, g) = e.gradient(&x, &c);
        assert!(en.abs() < 1e-18);
        for gi in g {
            assert!(gi.norm() < 1e-9);
        }
    }
}
