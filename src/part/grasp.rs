//! A grasp α = (Φ, Ψ): a boundary point of the ply and the TCP pose that holds it. The jaw clamps
//! the ply patch around Φ; in the FEM those vertices move rigidly with Ψ.

use nalgebra::{Matrix3, Vector3};

use super::BoundaryPoint;
use crate::geometry::{PlyMesh, Point3};
use crate::robot::{Jaw, Pose};
use crate::shell::FixedSet;

/// A grasp: where on the boundary (Φ) and the TCP pose in the cell frame (Ψ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    pub at: BoundaryPoint,
    pub pose: Pose,
}

/// The TCP pose that holds the flat ply as it lies at rest in the cell plane z = 0: origin at Φ,
/// x along the edge tangent, y into the ply, z up. Useful to build poses from.
pub fn grasp_frame_pose(at: &BoundaryPoint) -> Pose {
    let x = Vector3::new(at.tangent.x, at.tangent.y, 0.0);
    let y = Vector3::new(at.inward.x, at.inward.y, 0.0);
    let z = x.cross(&y);
    Pose::from_matrix(
        Vector3::new(at.point.x, at.point.y, 0.0),
        Matrix3::from_columns(&[x, y, z]),
    )
}

/// Mesh vertices inside the jaw around Φ: within half the jaw width along the edge and within the
/// jaw depth into the ply (plus `tol_m`).
pub fn jaw_vertices(mesh: &PlyMesh, at: &BoundaryPoint, jaw: &Jaw, tol_m: f64) -> Vec<usize> {
    mesh.rest
        .iter()
        .enumerate()
        .filter(|(_, r)| {
            let d = *r - at.point;
            let along = d.dot(&at.tangent);
            let into = d.dot(&at.inward);
            along.abs() <= 0.5 * jaw.width_m + tol_m
                && into >= -tol_m
                && into <= jaw.depth_m + tol_m
        })
        .map(|(i, _)| i)
        .collect()
}

impl Grasp {
    /// Where the vertex at rest point r goes when held: Ψ applied to r in the grasp frame.
    pub fn hold(&self, r: &crate::geometry::Point2) -> Point3 {
        let d = r - self.at.point;
        let local = Vector3::new(d.dot(&self.at.tangent), d.dot(&self.at.inward), 0.0);
        self.pose.transform_point(&local)
    }

    /// The fixed set of the given jaw vertices held by this grasp (reaction about the TCP).
    pub fn fixed_set(&self, mesh: &PlyMesh, vertices: Vec<usize>) -> FixedSet {
        let targets = vertices.iter().map(|&v| self.hold(&mesh.rest[v])).collect();
        FixedSet {
            vertices,
            targets,
            reference_point: self.pose.translation,
            laid: false,
        }
    }
}
