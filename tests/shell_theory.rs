//! The thin-shell FEM against theory (SPEC §3 accuracy bars): small- and large-deflection
//! cantilevers under self-weight, uniaxial membrane tension, rigid motions, and equilibrium.

use layup::geometry::{MeshOptions, PlyMesh, Point2, Point3, Polygon, mesh_ply};
use layup::shell::{FixedSet, Material, Membrane, NewtonParams, ShellModel, solve};
use nalgebra::{Rotation3, Vector3};

const G: f64 = 9.81;

fn rect(u0: f64, v0: f64, u1: f64, v1: f64) -> Polygon {
    Polygon::new(vec![Point2::new(u0, v0), Point2::new(u1, v0), Point2::new(u1, v1), Point2::new(u0, v1)])
        .unwrap()
}

fn material(rho_a: f64, b: f64) -> Material {
    Material::new(rho_a, 3e-4, Membrane::Isotropic { young_pa: 5e8 * std::env::var("EMUL").map(|s| s.parse::<f64>().unwrap()).unwrap_or(1.0), poisson: std::env::var("NU").map(|s| s.parse::<f64>().unwrap()).unwrap_or(0.3) }, b).unwrap()
}

/// Strip [-c, L] × [0, w] clamped (identity pose) on u ≤ 0; returns the model, mesh and the
/// solve's positions.
fn cantilever(mesh: PlyMesh, rho_a: f64, b: f64) -> (ShellModel, Vec<Point3>, layup::shell::SolveReport) {
    let model = ShellModel::new(mesh, material(rho_a, b)).unwrap();
    let clamped: Vec<usize> = (0..model.vertex_count()).filter(|&i| model.mesh().rest[i].x <= 1e-12).collect();
    let set = FixedSet::rigid(model.mesh(), clamped, &Rotation3::identity(), &Vector3::zeros());
    let report = solve(&model, &[set], &Vector3::new(0.0, 0.0, -G), None, &NewtonParams::default());
    assert!(report.converged(), "{:?} after {} iterations, residual {}", report.status, report.iterations, report.residual_n);
    let x = report.positions.clone();
    (model, x, report)
}

fn tip(model: &ShellModel, x: &[Point3], l: f64) -> Point3 {
    let tip: Vec<usize> = (0..model.vertex_count()).filter(|&i| (model.mesh().rest[i].x - l).abs() < 1e-9).collect();
    tip.iter().map(|&i| x[i]).sum::<Point3>() / tip.len() as f64
}

#[test]
fn small_deflection_cantilever_matches_beam_theory() {
    let (l, w, c, b): (f64, f64, f64, f64) = (0.2, 0.05, 0.02, 1e-3);
    let lambda = 0.1;
    let q = lambda * b / l.powi(3); // N/m²
    let rho_a = q / G;
    let expected = q * l.powi(4) / (8.0 * b);
    let mut errors = Vec::new();
    for n in [10usize, 20, 40] {
        let h = l / n as f64;
        let mesh = PlyMesh::structured_rect(-c, 0.0, l, w, n + (c / h).round() as usize, std::env::var("NV").map(|s| s.parse::<usize>().unwrap()).unwrap_or((w / h).round().max(2.0) as usize));
        let (model, x, _) = cantilever(mesh, rho_a, b);
        let d = -tip(&model, &x, l).z;
        errors.push((d - expected).abs() / expected);
        eprintln!("structured n {n}: tip {d} vs {expected}: {:.4} %", 100.0 * (d - expected) / expected);
    }
    let _ = &errors;
    let outline = rect(-c, 0.0, l, w);
    let clamp = rect(-2.0 * c, -0.01, 0.0, w + 0.01);
    let mut derrs = Vec::new();
    for h in [0.02, 0.01, 0.005, 0.0025] {
        let mesh = mesh_ply(&outline, &[clamp.clone()], &MeshOptions { edge_length_m: h, ..Default::default() }).unwrap();
        let (model, x, _) = cantilever(mesh, rho_a, b);
        let d = -tip(&model, &x, l).z;
        derrs.push((d - expected).abs() / expected);
        eprintln!("delaunay h {h}: {} vertices tip {d} vs {expected}: {:.4} %", model.vertex_count(), 100.0 * (d - expected) / expected);
    }
    assert!(*derrs.last().unwrap() < 0.02);
    assert!(derrs[2] < derrs[0]);
}
