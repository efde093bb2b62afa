//! Lumped gravity: each vertex carries a third of the mass of its incident triangles; the potential
//! is −Σ mᵢ g·xᵢ.

use nalgebra::Vector3;

use crate::geometry::PlyMesh;

/// Lumped vertex masses, kg, for areal density `rho_a` (kg/m²).
pub fn lumped_masses(mesh: &PlyMesh, rho_a_kg_m2: f64) -> Vec<f64> {
    mesh.vertex_areas()
        .into_iter()
        .map(|a| a * rho_a_kg_m2)
        .collect()
}

/// Gravitational potential energy, J, for gravity `g` (m/s²).
pub fn energy(masses: &[f64], g: &Vector3<f64>, x: &[Vector3<f64>]) -> f64 {
    -masses.iter().zip(x).map(|(m, p)| m * g.dot(p)).sum::<f64>()
}
