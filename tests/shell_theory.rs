//! The thin-shell FEM against theory (SPEC §3 accuracy bars): membrane tension, rigid motions,
//! equilibrium of reactions, and cantilevers under self-weight.

mod common;

use layup::geometry::{MeshOptions, PlyMesh, Point3, Polygon, mesh_ply};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use layup::shell::{
    FixedSet, Material, Membrane, NewtonParams, ShellModel, SolveStatus, Supports, Workspace,
    solve, solve_with,
};
use nalgebra::{Rotation3, Vector3};

const G: f64 = 9.81;

fn rect(u0: f64, v0: f64, u1: f64, v1: f64) -> Polygon {
    Polygon::rectangle(u0, v0, u1, v1).expect("valid rectangle")
}

fn strip_mesh(l: f64, w: f64, h: f64) -> PlyMesh {
    mesh_ply(
        &rect(0.0, 0.0, l, w),
        &[],
        &MeshOptions {
            edge_length_m: h,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Pulls a strip by displacing its u = L end by ε·L along u, the u = 0 end held; returns the
/// force on the sheet from the pulled end per unit width, N/m.
fn pulled_force_per_width(material: Material, eps: f64) -> f64 {
    let (l, w) = (0.2, 0.02);
    let model = ShellModel::new(strip_mesh(l, w, 0.005), material).unwrap();
    let rest = &model.mesh().rest;
    let left: Vec<usize> = (0..rest.len()).filter(|&i| rest[i].x < 1e-12).collect();
    let right: Vec<usize> = (0..rest.len()).filter(|&i| rest[i].x > l - 1e-12).collect();
    let s0 = FixedSet::rigid(
        model.mesh(),
        left,
        &Rotation3::identity(),
        &Vector3::zeros(),
    );
    let s1 = FixedSet::rigid(
        model.mesh(),
        right,
        &Rotation3::identity(),
        &Vector3::new(eps * l, 0.0, 0.0),
    );
    let r = solve(
        &model,
        &[s0, s1],
        &Vector3::zeros(),
        None,
        &NewtonParams::default(),
    );
    assert!(r.converged(), "{:?}", r.status);
    // Equilibrium: the two ends pull equally and oppositely.
    let f0 = r.reactions[0].force_n;
    let f1 = r.reactions[1].force_n;
    assert!((f0 + f1).norm() <= 1e-9 * f1.norm(), "{f0} vs {f1}");
    f1.x / w
}

/// Exact StVK uniaxial force per reference width for stretch 1 + ε (ν = 0): (1 + ε)·E·h·(ε + ε²/2).
fn stvk_uniaxial(eh: f64, eps: f64) -> f64 {
    (1.0 + eps) * eh * (eps + 0.5 * eps * eps)
}

#[test]
fn membrane_uniaxial_tension_reproduces_e_h_eps() {
    let (h, eps) = (3e-4, 1e-3);
    let iso = Material::new(
        0.0,
        h,
        Membrane::Isotropic {
            young_pa: 5e8,
            poisson: 0.0,
        },
        1e-3,
    )
    .unwrap();
    let f = pulled_force_per_width(iso, eps);
    assert!((f - 5e8 * h * eps).abs() < 0.005 * 5e8 * h * eps, "{f}");
    assert!((f - stvk_uniaxial(5e8 * h, eps)).abs() < 1e-6 * f, "{f}");
    // Orthotropic: along the fibres E1, across them E2.
    for (angle, modulus) in [(0.0, 1.2e10), (std::f64::consts::FRAC_PI_2, 8e8)] {
        let m = Material::new(
            0.0,
            h,
            Membrane::Orthotropic {
                e1_pa: 1.2e10,
                e2_pa: 8e8,
                nu12: 0.0,
                g12_pa: 4e8,
                angle_rad: angle,
            },
            1e-3,
        )
        .unwrap();
        let f = pulled_force_per_width(m, eps);
        let expected = modulus * h * eps;
        assert!(
            (f - expected).abs() < 0.005 * expected,
            "angle {angle}: {f} vs {expected}"
        );
    }
}

#[test]
fn rigid_motions_have_zero_energy_and_zero_force() {
    let model = ShellModel::new(
        strip_mesh(0.3, 0.1, 0.02),
        Material::new(
            0.3,
            3e-4,
            Membrane::Isotropic {
                young_pa: 5e8,
                poisson: 0.3,
            },
            1e-3,
        )
        .unwrap(),
    )
    .unwrap();
    let rot = Rotation3::from_scaled_axis(Vector3::new(0.4, -0.9, 1.3));
    let t = Vector3::new(0.1, -2.0, 0.7);
    let x: Vec<Point3> = model.flat().iter().map(|p| rot * p + t).collect();
    let sup = model.supports(vec![false; model.vertex_count()]);
    let mut grad = vec![Vector3::zeros(); model.vertex_count()];
    let e = model.gradient(&x, &Vector3::zeros(), &sup, &mut grad);
    assert!(e.elastic_j().abs() < 1e-15, "{e:?}");
    let fmax = grad.iter().map(|g| g.norm()).fold(0.0, f64::max);
    assert!(fmax < 1e-9, "largest force {fmax} N");
}

#[test]
fn assembled_gradient_and_hessian_match_finite_differences() {
    let model = ShellModel::new(
        strip_mesh(0.1, 0.05, 0.02),
        Material::new(
            0.3,
            3e-4,
            Membrane::Orthotropic {
                e1_pa: 2e8,
                e2_pa: 5e7,
                nu12: 0.2,
                g12_pa: 2e7,
                angle_rad: 0.4,
            },
            1e-3,
        )
        .unwrap(),
    )
    .unwrap();
    let n = model.vertex_count();
    // A smooth non-trivial deformation: bent, sheared, stretched.
    let x: Vec<Point3> = model
        .flat()
        .iter()
        .map(|p| {
            Point3::new(
                p.x * 1.01 + 0.02 * p.y,
                p.y * 0.99,
                0.3 * p.x * p.x - 0.1 * p.x * p.y,
            )
        })
        .collect();
    // Scattered held vertices; then the same plus a strip u < 0.03 m laid at x (its chords differ
    // from the rest lengths there, so the laid rest shapes are in play).
    let scattered: Vec<bool> = (0..n).map(|i| i % 7 == 0).collect();
    check_against_finite_differences(&model, &x, &scattered, &model.supports(scattered.clone()));
    let strip: Vec<usize> = (0..n).filter(|&i| model.mesh().rest[i].x < 0.03).collect();
    let others: Vec<usize> = (0..n)
        .filter(|&i| scattered[i] && !strip.contains(&i))
        .collect();
    let laid = FixedSet::at(strip.clone(), strip.iter().map(|&i| x[i]).collect()).laid_on_targets();
    let held = FixedSet::at(others.clone(), others.iter().map(|&i| x[i]).collect());
    let mut fixed = vec![false; n];
    for &i in strip.iter().chain(&others) {
        fixed[i] = true;
    }
    check_against_finite_differences(&model, &x, &fixed, &model.supports_for(&[laid, held]));
}

/// The assembled gradient against central differences of the energy, and Hessian-vector
/// products on the free block against differences of the gradient, with the supports `sup`.
fn check_against_finite_differences(
    model: &ShellModel,
    x: &[Point3],
    fixed: &[bool],
    sup: &Supports,
) {
    let n = model.vertex_count();
    let g = Vector3::new(0.0, 0.0, -G);
    let mut grad = vec![Vector3::zeros(); n];
    model.gradient(x, &g, sup, &mut grad);
    let h = 1e-7;
    for v in (0..n).step_by(3) {
        for k in 0..3 {
            let mut xp = x.to_vec();
            let mut xm = x.to_vec();
            xp[v][k] += h;
            xm[v][k] -= h;
            let fd = (model.energies(&xp, &g, sup).total_j()
                - model.energies(&xm, &g, sup).total_j())
                / (2.0 * h);
            assert!(
                (fd - grad[v][k]).abs() < 1e-5 * grad[v][k].abs().max(1e-3),
                "dE/dx[{v}][{k}]: {fd} vs {}",
                grad[v][k]
            );
        }
    }
    // Hessian-vector products on the free block against gradient differences.
    let mut values = vec![0.0; model_nnz(model)];
    let mut g0 = vec![Vector3::zeros(); n];
    model.hessian(x, &g, sup, false, &mut g0, &mut values, None, None);
    let dir: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            if fixed[i] {
                Vector3::zeros()
            } else {
                Vector3::new((i as f64).sin(), (2.0 * i as f64).cos(), 0.5)
            }
        })
        .collect();
    let hv = upper_csc_times(model, &values, &dir);
    let mut gp = vec![Vector3::zeros(); n];
    let mut gm = vec![Vector3::zeros(); n];
    let xp: Vec<Point3> = x.iter().zip(&dir).map(|(a, d)| a + d * h).collect();
    let xm: Vec<Point3> = x.iter().zip(&dir).map(|(a, d)| a - d * h).collect();
    model.gradient(&xp, &g, sup, &mut gp);
    model.gradient(&xm, &g, sup, &mut gm);
    let scale = hv.iter().map(|v| v.norm()).fold(0.0, f64::max);
    for i in (0..n).filter(|&i| !fixed[i]) {
        let fd = (gp[i] - gm[i]) / (2.0 * h);
        assert!(
            (fd - hv[i]).norm() < 1e-5 * scale,
            "H·d at {i}: {fd} vs {}",
            hv[i]
        );
    }
}

fn model_nnz(model: &ShellModel) -> usize {
    model.pattern_nnz()
}

/// y = A·x for the symmetric matrix stored as its upper triangle in the model's pattern.
fn upper_csc_times(model: &ShellModel, values: &[f64], x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let (col_ptr, row_idx) = model.pattern_arrays();
    let flat: Vec<f64> = x.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
    let mut y = vec![0.0; flat.len()];
    for c in 0..flat.len() {
        for k in col_ptr[c]..col_ptr[c + 1] {
            let r = row_idx[k];
            y[r] += values[k] * flat[c];
            if r != c {
                y[c] += values[k] * flat[r];
            }
        }
    }
    y.chunks(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect()
}

/// The strip model (E = 5e8 Pa, h = 0.3 mm, ν = 0.3) and its vertices at u ≤ 0 (the clamp).
fn strip_model(mesh: PlyMesh, rho_a: f64, b: f64) -> (ShellModel, Vec<usize>) {
    let material = common::strip_material(rho_a, b);
    let model = ShellModel::new(mesh, material).unwrap();
    let clamped: Vec<usize> = (0..model.vertex_count())
        .filter(|&i| model.mesh().rest[i].x <= 1e-12)
        .collect();
    (model, clamped)
}

fn cantilever(mesh: PlyMesh, rho_a: f64, b: f64) -> (ShellModel, layup::shell::SolveReport) {
    cantilever_at(mesh, rho_a, b, Vector3::zeros())
}

/// The strip's clamp (u ≤ 0) moved rigidly by `offset` (m), solved under gravity from the
/// default start.
fn cantilever_at(
    mesh: PlyMesh,
    rho_a: f64,
    b: f64,
    offset: Vector3<f64>,
) -> (ShellModel, layup::shell::SolveReport) {
    let (model, clamped) = strip_model(mesh, rho_a, b);
    let set = FixedSet::rigid(model.mesh(), clamped, &Rotation3::identity(), &offset);
    let report = solve(
        &model,
        &[set],
        &Vector3::new(0.0, 0.0, -G),
        None,
        &NewtonParams::default(),
    );
    (model, report)
}

/// The largest distance between corresponding vertices of two shapes, m.
fn max_distance_m(a: &[Point3], b: &[Point3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max)
}

fn tip_z(model: &ShellModel, x: &[Point3], l: f64) -> f64 {
    tip_mean(model, x, l).z
}

/// The mean position of the vertices at u = `l` (the strip's free end), m.
fn tip_mean(model: &ShellModel, x: &[Point3], l: f64) -> Point3 {
    let tip: Vec<usize> = (0..model.vertex_count())
        .filter(|&i| (model.mesh().rest[i].x - l).abs() < 1e-9)
        .collect();
    tip.iter().map(|&i| x[i]).sum::<Point3>() / tip.len() as f64
}

#[test]
fn cantilever_reaction_balances_the_weight_and_deflection_is_near_beam_theory() {
    let (l, w, c, b): (f64, f64, f64, f64) = (0.2, 0.05, 0.02, 1e-3);
    let q = 0.1 * b / l.powi(3); // λ = qL³/B = 0.1, N/m²
    let mesh = common::overhang_strip_mesh(l, w, c, 0.005);
    let (model, r) = cantilever(mesh, q / G, b);
    assert!(r.converged(), "{:?}", r.status);
    let weight = q * (l + c) * w;
    let f = r.reactions[0].force_n;
    assert!(
        (f.z - weight).abs() < 1e-6 * weight && f.x.abs() < 1e-6 * weight,
        "{f} vs weight {weight}"
    );
    let expected = q * l.powi(4) / (8.0 * b);
    let d = -tip_z(&model, &r.positions, l);
    // h = 5 mm: within 5 % (measured +1.9 %); the 2 % bar at the finest mesh is the next test.
    assert!(
        (d - expected).abs() < 0.05 * expected,
        "tip {d} vs {expected}"
    );
}

/// SPEC §3 bar: tip deflection within 2 % of qL⁴/(8B) at the finest test mesh (h = 2.5 mm),
/// closer than at the coarsest, on Delaunay meshes (measured: +4.0 %, +1.9 %, −0.6 %).
#[test]
fn small_deflection_cantilever_meets_the_two_percent_bar() {
    let (l, w, c, b): (f64, f64, f64, f64) = (0.2, 0.05, 0.02, 1e-3);
    let q = 0.1 * b / l.powi(3);
    let expected = q * l.powi(4) / (8.0 * b);
    let mut errors = Vec::new();
    for h in [0.01, 0.005, 0.0025] {
        let mesh = common::overhang_strip_mesh(l, w, c, h);
        let (model, r) = cantilever(mesh, q / G, b);
        assert!(r.converged(), "h {h}: {:?}", r.status);
        errors.push((-tip_z(&model, &r.positions, l) - expected).abs() / expected);
    }
    assert!(errors[2] < 0.02 && errors[2] < errors[0], "{errors:?}");
}

/// A stiff plate (B = 25 N·m on a 0.8 m × 0.04 m strip, λ = qL³/B = 0.2) meshed at 1 cm and held
/// 1 m up: its bending forces cancel from terms ~500× larger than the membrane's E·h, so round-off
/// leaves a residual of ~2e-9 N, above a tolerance derived from the membrane alone (1.2e-9 N). The
/// solve must still converge (it ran to its 400-iteration cap before the bending stencils entered
/// the round-off floor) and deflect as beam theory says (measured +5.4 % at this coarse mesh).
#[test]
fn a_stiff_plate_on_a_fine_mesh_converges_to_its_round_off_floor() {
    let (l, w, c): (f64, f64, f64) = (0.8, 0.04, 0.02);
    let rho_a = 1.0;
    let q = rho_a * G;
    let b = q * l.powi(3) / 0.2;
    let mesh = common::overhang_strip_mesh(l, w, c, 0.01);
    // Held 1 m up (the simulate scenario this was found with): coordinates of 1 m.
    let (model, r) = cantilever_at(mesh, rho_a, b, Vector3::new(0.0, 0.0, 1.0));
    assert!(r.converged(), "{:?} residual {} N", r.status, r.residual_n);
    assert!(r.iterations < 20, "{} iterations", r.iterations);
    let expected = q * l.powi(4) / (8.0 * b);
    let d = 1.0 - tip_z(&model, &r.positions, l);
    assert!(
        (d - expected).abs() < 0.1 * expected,
        "tip {d} vs {expected}"
    );
}

/// SPEC §3 bar: Peirce/ASTM D1388 cantilever, overhang l = 2(B/w)^(1/3) (λ = 8): the clamp-to-tip
/// chord is 41.49° ± 0.5° below horizontal (exact inextensible elastica). Measured at l/h = 30:
/// 41.34°.
#[test]
fn peirce_cantilever_chord_angle_is_41_5_degrees() {
    let (b, rho_a): (f64, f64) = (1e-3, 0.3);
    let wgt = rho_a * G;
    let l = 2.0 * (b / wgt).powf(1.0 / 3.0);
    let (w, c) = (0.03, 0.02);
    let mesh = common::overhang_strip_mesh(l, w, c, l / 30.0);
    let (model, r) = cantilever(mesh, rho_a, b);
    assert!(r.converged(), "{:?}", r.status);
    let p = tip_mean(&model, &r.positions, l);
    let angle = (-p.z).atan2(p.x).to_degrees();
    assert!((angle - 41.49).abs() < 0.5, "chord angle {angle}°");
}

/// A nearly inextensible Peirce cantilever (E·h = 1e6 N/m as prepreg, B = 1e-4 N·m, overhang
/// 0.25 m × 0.1 m, λ = qL³/B = 8, l/h = 30) clamped flat: at full load at once Newton swings the
/// sheet down in line-search-limited steps of ~1 mm (a longer linear step along the rotation
/// stretches the sheet) and needs 449 iterations, more than the default budget of 400; along
/// the gravity path (`NewtonParams::gravity_path`, the default) it settles within the default
/// budget — in 82 here — at the same equilibrium. (Fails on a solver that loads at once.)
#[test]
fn a_stiff_cantilever_from_flat_settles_along_the_gravity_path_at_the_full_load_equilibrium() {
    let (l, w, c, b): (f64, f64, f64, f64) = (0.25, 0.1, 0.03, 1e-4);
    let rho_a = 8.0 * b / l.powi(3) / G;
    let material = Material::new(
        rho_a,
        2.5e-4,
        Membrane::Isotropic {
            young_pa: 4e9,
            poisson: 0.3,
        },
        b,
    )
    .unwrap();
    let mesh = common::overhang_strip_mesh(l, w, c, l / 30.0);
    let model = ShellModel::new(mesh, material).unwrap();
    let clamped: Vec<usize> = (0..model.vertex_count())
        .filter(|&i| model.mesh().rest[i].x <= 1e-12)
        .collect();
    let set = FixedSet::rigid(
        model.mesh(),
        clamped,
        &Rotation3::identity(),
        &Vector3::zeros(),
    );
    let g = Vector3::new(0.0, 0.0, -G);
    let sets = std::slice::from_ref(&set);
    let path = solve(&model, sets, &g, None, &NewtonParams::default());
    assert!(path.converged(), "{:?}", path.status);
    assert!(path.iterations < 400, "{} iterations", path.iterations);
    let at_once = NewtonParams {
        gravity_path: false,
        ..NewtonParams::default()
    };
    let short = solve(&model, sets, &g, None, &at_once);
    assert!(
        !short.converged(),
        "full load at once settled in {}",
        short.iterations
    );
    let long = solve(
        &model,
        sets,
        &g,
        None,
        &NewtonParams {
            max_iterations: 3000,
            ..at_once
        },
    );
    assert!(long.converged(), "{:?}", long.status);
    let diff = max_distance_m(&path.positions, &long.positions);
    assert!(diff < 1e-6, "the two equilibria differ by {diff} m");
    let weight = model.masses_kg().iter().sum::<f64>() * G;
    assert!((path.reactions[0].force_n.z - weight).abs() < 1e-6 * weight);
}

/// The tip of the inextensible elastica of a cantilever under its own weight, (x, z) / L, with
/// λ = qL³/B: B θ'' = −q (L − s) cos θ, θ(0) = 0, θ'(L) = 0 (θ below the horizontal), solved by
/// shooting on θ'(0) (bisection) with 4th-order Runge–Kutta in the arc length.
fn elastica_tip(lambda: f64) -> (f64, f64) {
    let n = 4000;
    let ds = 1.0 / n as f64;
    // (θ, θ', x, z) at s = 1 from θ'(0) = k.
    let shoot = |k: f64| {
        let f = |s: f64, y: [f64; 4]| {
            [
                y[1],
                -lambda * (1.0 - s) * y[0].cos(),
                y[0].cos(),
                -y[0].sin(),
            ]
        };
        let mut y = [0.0, k, 0.0, 0.0];
        for i in 0..n {
            let s = i as f64 * ds;
            let add = |y: [f64; 4], k: [f64; 4], h: f64| std::array::from_fn(|j| y[j] + h * k[j]);
            let k1 = f(s, y);
            let k2 = f(s + ds / 2.0, add(y, k1, ds / 2.0));
            let k3 = f(s + ds / 2.0, add(y, k2, ds / 2.0));
            let k4 = f(s + ds, add(y, k3, ds));
            y = std::array::from_fn(|j| {
                y[j] + ds / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            });
        }
        y
    };
    let (mut lo, mut hi) = (0.0, lambda);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if shoot(mid)[1] > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let y = shoot(lo);
    (y[2], y[3])
}

/// Large deflection beyond Peirce's λ = 8: the strip's tip (mean of the vertices at u = L) lies
/// within 0.5 % of L of the inextensible elastica's at λ = 2, 20 and 50 (tip drops of 24 %,
/// 83 % and 91 % of L; measured within 0.3 % at l/h = 20 and 30).
#[test]
fn a_cantilever_under_large_self_weight_follows_the_elastica() {
    // The reference itself: at small λ the elastica is the linear beam, δ = qL⁴/(8B) = λL/8.
    let (_, z_small) = elastica_tip(0.01);
    assert!((z_small / (-0.01 / 8.0) - 1.0).abs() < 1e-4, "{z_small}");
    let (l, w, c, b): (f64, f64, f64, f64) = (0.2, 0.03, 0.02, 1e-3);
    for lambda in [2.0, 20.0, 50.0] {
        let rho_a = lambda * b / l.powi(3) / G;
        let mesh = common::overhang_strip_mesh(l, w, c, l / 24.0);
        let (model, r) = cantilever(mesh, rho_a, b);
        assert!(r.converged(), "λ = {lambda}: {:?}", r.status);
        let p = tip_mean(&model, &r.positions, l);
        let (x, z) = elastica_tip(lambda);
        let (dx, dz) = (p.x / l - x, p.z / l - z);
        assert!(
            dx.abs() < 5e-3 && dz.abs() < 5e-3,
            "λ = {lambda}: tip ({:.4}, {:.4}) L, elastica ({x:.4}, {z:.4}) L",
            p.x / l,
            p.z / l
        );
    }
}

/// A 0.2 m × 0.05 m strip (1 cm mesh, 0.3 kg/m², B = 1e-3 N·m) with a 2 cm clamp tab at u < 0:
/// the model and the tab's vertices.
fn clamped_strip_0_2m() -> (ShellModel, Vec<usize>) {
    let (l, w, c) = (0.2, 0.05, 0.02);
    let mesh = common::overhang_strip_mesh(l, w, c, 0.01);
    strip_model(mesh, 0.3, 1e-3)
}

/// A warm start from a neighbouring solution (clamp moved 2 cm and tilted) reaches the same
/// equilibrium as a cold solve of the moved state.
#[test]
fn warm_start_after_a_clamp_move_matches_a_cold_solve() {
    let (model, clamped) = clamped_strip_0_2m();
    let g = Vector3::new(0.0, 0.0, -G);
    let p = NewtonParams::default();
    let s0 = FixedSet::rigid(
        model.mesh(),
        clamped.clone(),
        &Rotation3::identity(),
        &Vector3::zeros(),
    );
    let r0 = solve(&model, &[s0], &g, None, &p);
    assert!(r0.converged());
    let rot = Rotation3::from_scaled_axis(Vector3::new(0.0, -0.1, 0.0));
    let s1 = FixedSet::rigid(model.mesh(), clamped, &rot, &Vector3::new(0.02, 0.0, 0.01));
    let warm = solve(
        &model,
        std::slice::from_ref(&s1),
        &g,
        Some(&r0.positions),
        &p,
    );
    let cold = solve(&model, &[s1], &g, None, &p);
    assert!(
        warm.converged() && cold.converged(),
        "{:?} {:?}",
        warm.status,
        cold.status
    );
    let diff = max_distance_m(&warm.positions, &cold.positions);
    assert!(diff < 1e-6, "warm and cold differ by {diff} m");
}

/// A clamp put where floating point cannot compute the sheet's forces (1e300 m: the strains and
/// energies overflow to infinity and NaN) is a failed solve, never an equilibrium: a NaN force
/// must not pass for a zero residual.
#[test]
fn a_solve_whose_forces_cannot_be_computed_is_not_converged() {
    let (model, clamped) = clamped_strip_0_2m();
    let g = Vector3::new(0.0, 0.0, -G);
    for z in [1e300, 1e200] {
        let set = FixedSet::rigid(
            model.mesh(),
            clamped.clone(),
            &Rotation3::identity(),
            &Vector3::new(0.0, 0.0, z),
        );
        let r = solve(&model, &[set], &g, None, &NewtonParams::default());
        assert!(!r.converged(), "z = {z}: {:?}", r.status);
        assert_ne!(r.status, SolveStatus::Converged);
    }
}

/// A solve whose interrupt flag is set (a cancelled job) or whose deadline has passed stops at
/// once: not reported as an equilibrium, and without the cold restart and the load stepping that
/// follow a warm start that failed (each would begin with a factorisation of its own).
#[test]
fn an_interrupted_solve_stops_without_further_work() {
    let (model, clamped) = clamped_strip_0_2m();
    let g = Vector3::new(0.0, 0.0, -G);
    let p = NewtonParams::default();
    let set = FixedSet::rigid(
        model.mesh(),
        clamped,
        &Rotation3::identity(),
        &Vector3::zeros(),
    );
    let start: Vec<Point3> = model
        .mesh()
        .rest
        .iter()
        .map(|p| Point3::new(p.x, p.y, 0.0))
        .collect();
    for by_deadline in [false, true] {
        let mut ws = Workspace::new(&model);
        if by_deadline {
            ws.deadline = Some(std::time::Instant::now());
        } else {
            ws.interrupts = vec![Arc::new(AtomicBool::new(true))];
        }
        for initial in [Some(&start[..]), None] {
            let before = ws.factorisations;
            let r = solve_with(&model, &mut ws, std::slice::from_ref(&set), &g, initial, &p);
            assert_eq!(r.status, SolveStatus::Interrupted, "deadline {by_deadline}");
            assert!(!r.converged());
            assert_eq!(r.iterations, 0);
            assert!(
                ws.factorisations == before,
                "{} factorisations after the interrupt (warm start {})",
                ws.factorisations - before,
                initial.is_some()
            );
        }
    }
}

/// Carrying the membrane stress as its own iterate (`NewtonParams::mixed_stress`) changes only
/// the Newton matrix, not the equilibrium: the strip clamped at a tilt reaches the same shape
/// and the same clamp reaction with and without it, cold and warm.
#[test]
fn the_mixed_stress_newton_reaches_the_plain_newtons_equilibrium() {
    let (model, clamped) = clamped_strip_0_2m();
    let g = Vector3::new(0.0, 0.0, -G);
    let plain = NewtonParams {
        mixed_stress: false,
        ..NewtonParams::default()
    };
    let mixed = NewtonParams {
        mixed_stress: true,
        ..NewtonParams::default()
    };
    let rot = Rotation3::from_scaled_axis(Vector3::new(0.0, 0.4, 0.2));
    let s = FixedSet::rigid(model.mesh(), clamped.clone(), &rot, &Vector3::zeros());
    let a = solve(&model, std::slice::from_ref(&s), &g, None, &plain);
    let b = solve(&model, std::slice::from_ref(&s), &g, None, &mixed);
    let rot2 = Rotation3::from_scaled_axis(Vector3::new(0.0, 0.2, 0.2));
    let s2 = FixedSet::rigid(model.mesh(), clamped, &rot2, &Vector3::new(0.01, 0.0, 0.0));
    let c = solve(
        &model,
        std::slice::from_ref(&s2),
        &g,
        Some(&a.positions),
        &plain,
    );
    let d = solve(&model, &[s2], &g, Some(&a.positions), &mixed);
    for r in [&a, &b, &c, &d] {
        assert!(r.converged(), "{:?}", r.status);
    }
    for (p, q) in [(&a, &b), (&c, &d)] {
        let diff = max_distance_m(&p.positions, &q.positions);
        assert!(diff < 1e-6, "plain and mixed differ by {diff} m");
        let df = (p.reactions[0].force_n - q.reactions[0].force_n).norm();
        assert!(
            df < 1e-6 * p.reactions[0].force_n.norm(),
            "reactions differ by {df} N"
        );
    }
}

/// Sheet laid onto a mold stores no strain of its own (`FixedSet::laid`): a strip wrapped
/// isometrically around a cylinder of radius 3 cm (axis along u) has every edge with a v-component
/// shortened to its chord — about 1.8 % for a 2 cm edge, chord/arc = sin(θ/2)/(θ/2) with θ = h/R —
/// which a plain clamp stores as membrane energy; laid, each triangle's rest shape is its wrapped
/// shape, so the membrane energy is zero. A laid set moved rigidly keeps every rest length, so it
/// is the same as a plain one.
#[test]
fn a_laid_set_takes_its_target_lengths_as_rest_lengths() {
    let model = ShellModel::new(strip_mesh(0.1, 0.08, 0.02), common::prepreg()).unwrap();
    let n = model.vertex_count();
    let r = 0.03;
    let wrapped: Vec<Point3> = model
        .mesh()
        .rest
        .iter()
        .map(|p| Point3::new(p.x, r * (p.y / r).sin(), r * (1.0 - (p.y / r).cos())))
        .collect();
    let all: Vec<usize> = (0..n).collect();
    let g = Vector3::zeros();
    let plain = model.supports_for(&[FixedSet::at(all.clone(), wrapped.clone())]);
    let laid = model.supports_for(&[FixedSet::at(all.clone(), wrapped.clone()).laid_on_targets()]);
    let e_plain = model.energies(&wrapped, &g, &plain).membrane_j;
    let e_laid = model.energies(&wrapped, &g, &laid).membrane_j;
    // Lower bound from theory: the shortest edge with a v-component over the bend is strained
    // by at least (1 − sin(θ/2)/(θ/2)) for θ of a few mm over 3 cm; the whole strip stores far
    // more than a millijoule at E·h = 1e6 N/m.
    assert!(e_plain > 1e-3, "plain clamp stores {e_plain} J");
    assert!(e_laid < 1e-12, "laid sheet stores {e_laid} J");
    let free = vec![true; n];
    let (em, _) = model.elastic_energy_of(&wrapped, &free, &laid);
    assert!(em < 1e-12, "elastic energy of the laid sheet {em} J");

    // Rigid: identical to a plain set, energy and forces.
    let rot = Rotation3::from_scaled_axis(Vector3::new(0.3, -0.2, 0.5));
    let t = Vector3::new(0.2, 0.1, 0.4);
    let half: Vec<usize> = (0..n).filter(|&i| model.mesh().rest[i].x < 0.05).collect();
    let rigid = FixedSet::rigid(model.mesh(), half, &rot, &t);
    // Free vertices bent away from the rigid placement so the elements next to the set strain.
    let x: Vec<Point3> = model
        .flat()
        .iter()
        .map(|p| rot * Point3::new(p.x, p.y, 0.2 * (p.x - 0.05).max(0.0).powi(2)) + t)
        .collect();
    let a = model.supports_for(std::slice::from_ref(&rigid));
    let b = model.supports_for(&[rigid.laid_on_targets()]);
    let (mut ga, mut gb) = (vec![Vector3::zeros(); n], vec![Vector3::zeros(); n]);
    let ea = model.gradient(&x, &g, &a, &mut ga);
    let eb = model.gradient(&x, &g, &b, &mut gb);
    assert!(ea.membrane_j > 0.0);
    assert!((ea.membrane_j - eb.membrane_j).abs() <= 1e-12 * ea.membrane_j);
    for (p, q) in ga.iter().zip(&gb) {
        assert!((p - q).norm() <= 1e-9 * (1.0 + p.norm()), "{p} vs {q}");
    }
}

/// The membrane-stiffness continuation of a cold solve carries an intermediate stage's last
/// iterate on even when that stage runs out of its iterations: with 2 iterations per intermediate
/// stage and no load-stepping fallback, the cold solve still reaches the equilibrium the default
/// settings find.
#[test]
fn a_capped_intermediate_continuation_stage_still_leads_to_the_equilibrium() {
    let (model, clamped) = clamped_strip_0_2m();
    let g = Vector3::new(0.0, 0.0, -G);
    let rot = Rotation3::from_scaled_axis(Vector3::new(0.0, 0.3, 0.0));
    let s = FixedSet::rigid(model.mesh(), clamped, &rot, &Vector3::new(0.0, 0.0, 0.1));
    let reference = solve(
        &model,
        std::slice::from_ref(&s),
        &g,
        None,
        &NewtonParams::default(),
    );
    let capped = solve(
        &model,
        &[s],
        &g,
        None,
        &NewtonParams {
            direct_iterations: 2,
            load_stepping: false,
            ..NewtonParams::default()
        },
    );
    assert!(reference.converged(), "{:?}", reference.status);
    assert!(capped.converged(), "{:?}", capped.status);
    let diff = max_distance_m(&capped.positions, &reference.positions);
    assert!(diff < 1e-6, "capped and default differ by {diff} m");
}

/// A solve is the same wherever the sheet is held: the cantilever clamped 1 m and 100 m from the
/// frame's origin converges to the shape clamped at the origin, moved along (within 1 µm) (the residual's
/// round-off floor follows the coordinates' magnitude, not only the sheet's size — before, a
/// stiff strip held 1 m up wandered just above a floor computed from its 0.2 m length).
#[test]
fn a_solve_converges_to_the_same_shape_wherever_the_sheet_is_held() {
    let (l, w, c, b) = (0.2, 0.02, 0.02, 0.1);
    let shape_at = |offset: Vector3<f64>| {
        let mesh = common::overhang_strip_mesh(l, w, c, 0.0025);
        let (model, r) = cantilever_at(mesh, 0.3, b, offset);
        assert!(
            r.converged(),
            "offset {offset}: {:?} {} N",
            r.status,
            r.residual_n
        );
        (model, r)
    };
    let (model, home) = shape_at(Vector3::zeros());
    // The 2.5 mm mesh of this stiff strip: within 5 % of qL⁴/(8B).
    let expected = 0.3 * G * l.powi(4) / (8.0 * b);
    let d = -tip_z(&model, &home.positions, l);
    assert!(
        (d - expected).abs() < 0.05 * expected,
        "tip {d} vs {expected}"
    );
    for offset in [
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(100.0, -40.0, 100.0),
    ] {
        let (_, away) = shape_at(offset);
        let worst = home
            .positions
            .iter()
            .zip(&away.positions)
            .map(|(a, p)| (p - offset - a).norm())
            .fold(0.0, f64::max);
        // Within a micrometre: 100 m coordinates carry ~1e-14 m of round-off, and the looser
        // force tolerance there moves the soft bending modes by ~1e-8 m.
        assert!(worst < 1e-6, "offset {offset}: shapes differ by {worst} m");
    }
}
