//! The Hellan–Herrmann–Johnson bending energy (`solver.bending = "hhj"`, `shell/hhj.rs`) against
//! theory: its gradient against finite differences of its energy, small-deflection cantilevers
//! converging to q·L⁴/(8B) under refinement on the Delaunay meshes `layup` makes (also on a narrow
//! strip, where the edge energy is off by ~12 %), the Peirce chord angle, and reactions that
//! balance the weight.

mod common;

use layup::geometry::{PlyMesh, Point3};
use layup::shell::{BendingModel, FixedSet, NewtonParams, ShellModel, SolveReport, solve};
use nalgebra::{Rotation3, Vector3};

const G: f64 = 9.81;

fn model(mesh: PlyMesh, rho_a: f64, b: f64) -> ShellModel {
    ShellModel::with_bending(mesh, common::strip_material(rho_a, b), BendingModel::Hhj).unwrap()
}

/// The strip's clamp (u ≤ 0) held flat, solved under gravity.
fn cantilever(mesh: PlyMesh, rho_a: f64, b: f64) -> (ShellModel, Vec<usize>, SolveReport) {
    let m = model(mesh, rho_a, b);
    let clamped: Vec<usize> = (0..m.vertex_count())
        .filter(|&i| m.mesh().rest[i].x <= 1e-12)
        .collect();
    let set = FixedSet::rigid(
        m.mesh(),
        clamped.clone(),
        &Rotation3::identity(),
        &Vector3::zeros(),
    );
    let r = solve(
        &m,
        &[set],
        &Vector3::new(0.0, 0.0, -G),
        None,
        &NewtonParams::default(),
    );
    (m, clamped, r)
}

/// Mean position of the tip vertices (u = l).
fn tip(model: &ShellModel, x: &[Point3], l: f64) -> Point3 {
    let tip: Vec<usize> = (0..model.vertex_count())
        .filter(|&i| (model.mesh().rest[i].x - l).abs() < 1e-9)
        .collect();
    tip.iter().map(|&i| x[i]).sum::<Point3>() / tip.len() as f64
}

/// Relative tip-deflection error of the λ = qL³/B = 0.1 cantilever against q·L⁴/(8B).
fn small_deflection_error(l: f64, w: f64, edges_along: f64) -> f64 {
    let b = 1e-3;
    let q = 0.1 * b / l.powi(3);
    let (m, _, r) = cantilever(
        common::overhang_strip_mesh(l, w, 0.02, l / edges_along),
        q / G,
        b,
    );
    assert!(r.converged(), "{:?}", r.status);
    let expected = q * l.powi(4) / (8.0 * b);
    -tip(&m, &r.positions, l).z / expected - 1.0
}

/// A 0.1 m × 0.03 m overhang (1 cm mesh, 0.3 kg/m², B = 1e-3 N·m) and its clamp (u ≤ 0) as
/// held vertices.
fn short_strip() -> (ShellModel, Vec<bool>) {
    let m = model(
        common::overhang_strip_mesh(0.1, 0.03, 0.02, 0.01),
        0.3,
        1e-3,
    );
    let held = (0..m.vertex_count())
        .map(|i| m.mesh().rest[i].x <= 1e-12)
        .collect();
    (m, held)
}

#[test]
fn the_gradient_matches_finite_differences_of_the_energy() {
    let (m, held) = short_strip();
    let n = m.vertex_count();
    let sup = m.supports(held);
    // A smooth bend with a twist plus a rough perturbation (deterministic).
    let x: Vec<Point3> = (0..n)
        .map(|i| {
            let p = m.mesh().rest[i];
            let r = ((i * 7919) % 101) as f64 / 101.0 - 0.5;
            Point3::new(
                p.x + 1e-4 * r,
                p.y,
                -2.0 * p.x * p.x + 0.5 * p.x * p.y + 2e-4 * r,
            )
        })
        .collect();
    let g = Vector3::new(0.0, 0.0, -G);
    let mut grad = vec![Vector3::zeros(); n];
    m.gradient(&x, &g, &sup, &mut grad);
    let dir: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            let a = ((i * 104_729) % 97) as f64 / 97.0 - 0.5;
            let c = ((i * 1_299_709) % 89) as f64 / 89.0 - 0.5;
            Vector3::new(a, c, a * c)
        })
        .collect();
    let eps = 1e-7;
    let at = |s: f64| -> f64 {
        let y: Vec<Point3> = x.iter().zip(&dir).map(|(p, d)| p + d * s).collect();
        m.energies(&y, &g, &sup).total_j()
    };
    let fd = (at(eps) - at(-eps)) / (2.0 * eps);
    let an: f64 = grad.iter().zip(&dir).map(|(a, d)| a.dot(d)).sum();
    assert!(
        (fd - an).abs() <= 1e-6 * an.abs().max(1e-12),
        "directional derivative {an} vs finite difference {fd}"
    );
    assert!(m.energies(&x, &g, &sup).bending_j > 0.0);
}

/// The line search's closed form of the bending energy along a direction (one moment solve for
/// every step length) against the energy evaluated at each point: equal to round-off, for steps
/// short, long and negative, with the held vertices left in place.
#[test]
fn the_bending_energy_along_a_line_is_its_quadratic() {
    let (m, held) = short_strip();
    let n = m.vertex_count();
    let sup = m.supports(held.clone());
    let x: Vec<Point3> = (0..n)
        .map(|i| {
            let p = m.mesh().rest[i];
            Point3::new(p.x, p.y, -1.5 * p.x * p.x + 0.3 * p.x * p.y)
        })
        .collect();
    let d: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            if held[i] {
                return Vector3::zeros();
            }
            let a = ((i * 104_729) % 97) as f64 / 97.0 - 0.5;
            Vector3::new(1e-3 * a, 2e-3 * a * a, 5e-3 * (a + 0.2))
        })
        .collect();
    let (e1, e2) = m.bending_line(&sup, &x, &d).expect("an HHJ model");
    let g = Vector3::new(0.0, 0.0, -G);
    let e0 = m.energies(&x, &g, &sup).bending_j;
    for alpha in [1e-3, 0.5, 1.0, 7.0, -2.0] {
        let y: Vec<Point3> = x.iter().zip(&d).map(|(p, v)| p + v * alpha).collect();
        let direct = m.energies(&y, &g, &sup).bending_j;
        let line = e0 + alpha * e1 + alpha * alpha * e2;
        assert!(
            (line - direct).abs() <= 1e-10 * direct.abs(),
            "α = {alpha}: closed form {line} J, evaluated {direct} J"
        );
    }
    // e1 is the slope along d: the central difference of the bending energy (exact up to
    // round-off for a quadratic).
    let eps = 1e-3;
    let at = |s: f64| {
        let y: Vec<Point3> = x.iter().zip(&d).map(|(p, v)| p + v * s).collect();
        m.energies(&y, &g, &sup).bending_j
    };
    let slope = (at(eps) - at(-eps)) / (2.0 * eps);
    assert!(
        (slope - e1).abs() <= 1e-6 * e1.abs(),
        "slope {slope} J vs e1 {e1} J"
    );
    // The edge energy has no closed form here.
    let edge = ShellModel::new(m.mesh().clone(), common::strip_material(0.3, 1e-3)).unwrap();
    assert!(edge.bending_line(&edge.supports(held), &x, &d).is_none());
}

/// SPEC §3: within 2 % at the finest mesh and closer than at the coarsest. The HHJ element does
/// far better: measured +0.17 %, +0.06 %, +0.02 % at 20, 32 and 48 edges along the overhang
/// (the edge energy: −0.6 %, −3.2 %, −1.4 % on these meshes).
#[test]
fn small_deflection_cantilever_converges_to_beam_theory() {
    let errors: Vec<f64> = [20.0, 32.0, 48.0]
        .iter()
        .map(|&n| small_deflection_error(0.14, 0.03, n))
        .collect();
    assert!(errors.iter().all(|e| e.abs() < 0.005), "{errors:?}");
    assert!(
        errors[0] > errors[1] && errors[1] > errors[2],
        "not converging: {errors:?}"
    );
}

/// A strip only 1.5 cm wide (about four triangles across at 36 edges along): the edge energy reads
/// −11.8 % here, the HHJ element +0.06 % (measured).
#[test]
fn a_narrow_strip_deflects_as_beam_theory_says() {
    let e = small_deflection_error(0.14, 0.015, 36.0);
    assert!(e.abs() < 0.005, "error {e}");
}

/// SPEC §3 bar: the Peirce cantilever (λ = 8) hangs with its chord 41.49° below horizontal
/// (exact elastica); measured 41.47° and 41.49° at 20 and 44 edges along.
#[test]
fn peirce_cantilever_chord_angle() {
    let (b, rho_a): (f64, f64) = (1e-3, 0.3);
    let l = 2.0 * (b / (rho_a * G)).powf(1.0 / 3.0);
    for n in [20.0, 44.0] {
        let (m, _, r) = cantilever(common::overhang_strip_mesh(l, 0.03, 0.02, l / n), rho_a, b);
        assert!(r.converged(), "{:?}", r.status);
        let p = tip(&m, &r.positions, l);
        let angle = (-p.z).atan2(p.x).to_degrees();
        assert!((angle - 41.49).abs() < 0.1, "{n} edges: chord {angle}°");
    }
}

#[test]
fn the_clamp_reaction_balances_the_weight() {
    let (l, w, c) = (0.2, 0.05, 0.02);
    let (rho_a, b) = (0.3, 1e-3);
    let (m, _, r) = cantilever(common::overhang_strip_mesh(l, w, c, 0.01), rho_a, b);
    assert!(r.converged(), "{:?}", r.status);
    let weight = rho_a * G * (l + c) * w;
    let f = r.reactions[0].force_n;
    assert!(
        (f.z - weight).abs() < 1e-6 * weight && f.x.abs() < 1e-6 * weight,
        "{f} vs weight {weight}"
    );
    // The elastic forces have no net moment (the energy is rotation invariant), so the clamp's
    // moment about its reference point is the weights' moment: −Σ (x_v − p) × m_v·g.
    let p = r.reactions[0].point_m;
    let g = Vector3::new(0.0, 0.0, -G);
    let expected: Vector3<f64> = r
        .positions
        .iter()
        .zip(m.masses_kg())
        .map(|(x, &mass)| -(x - p).cross(&(g * mass)))
        .sum();
    let got = r.reactions[0].moment_nm;
    assert!(
        (got - expected).norm() < 1e-6 * expected.norm(),
        "{got} vs {expected}"
    );
}
