//! Dirichlet sets: groups of sheet vertices held at prescribed positions (a gripper's jaw, a draped
//! zone pressed onto the mold, a test clamp). The solver reports the reaction of each set.

use nalgebra::{Rotation3, Vector3};

use crate::geometry::{PlyMesh, Point3};

/// Vertices held at `targets` (m, cell frame). The reaction moment is taken about
/// `reference_point` (m).
#[derive(Debug, Clone, PartialEq)]
pub struct FixedSet {
    pub vertices: Vec<usize>,
    pub targets: Vec<Point3>,
    pub reference_point: Point3,
    /// The sheet is laid onto these targets without strain (sheet pressed onto a mold): a mesh
    /// edge between two vertices of the set takes its target length as its rest length, so the
    /// chord of a coarse edge across a tight mold bend, or the shear of a kinematic drape, is not
    /// stored as membrane strain in the elements next to the set. False for a clamp or a jaw,
    /// which hold the sheet as it is (a stretched clamp stretches the sheet).
    pub laid: bool,
}

impl FixedSet {
    /// Vertices moved rigidly from the flat rest state: target = R·(u, v, 0) + t. The reference
    /// point is the centroid of the targets.
    pub fn rigid(
        mesh: &PlyMesh,
        vertices: Vec<usize>,
        rotation: &Rotation3<f64>,
        t: &Vector3<f64>,
    ) -> Self {
        let targets: Vec<Point3> = vertices
            .iter()
            .map(|&i| rotation * Vector3::new(mesh.rest[i].x, mesh.rest[i].y, 0.0) + t)
            .collect();
        let reference_point = centroid(&targets);
        Self {
            vertices,
            targets,
            reference_point,
            laid: false,
        }
    }

    /// Vertices held at explicit targets; reference point at their centroid.
    pub fn at(vertices: Vec<usize>, targets: Vec<Point3>) -> Self {
        let reference_point = centroid(&targets);
        Self {
            vertices,
            targets,
            reference_point,
            laid: false,
        }
    }

    /// The same set with the sheet laid onto its targets without strain (see [`Self::laid`]).
    pub fn laid_on_targets(mut self) -> Self {
        self.laid = true;
        self
    }
}

fn centroid(points: &[Point3]) -> Point3 {
    if points.is_empty() {
        return Point3::zeros();
    }
    points.iter().sum::<Point3>() / points.len() as f64
}
