//! `Part`: everything about one layup that does not depend on the grasp — the mold and its query
//! structure, the ply mesh conforming to the zones, the FE model (one symbolic factorisation for
//! every state), the zone of every vertex, the draping map and the boundary parametrisation.

use super::BoundaryLoop;
use crate::geometry::{
    DrapeError, DrapingMap, DrapingSource, MeshError, MeshOptions, Mold, MoldQuery, Point3,
    Polygon, Zone, ZoneAssignment, ZoneError, assign_vertices, drape_ply, mesh_ply, validate_zones,
};
use crate::shell::{BendingModel, Material, ModelError, ShellModel};

/// How a part is prepared.
#[derive(Clone, Debug, PartialEq)]
pub struct PartOptions {
    pub mesh: MeshOptions,
    /// Geometric tolerance for "on a boundary" tests in (u, v) (m). Default 1e-6.
    pub tol_m: f64,
    /// The FEM's bending discretisation (default the HHJ element).
    pub bending: BendingModel,
}

impl Default for PartOptions {
    fn default() -> Self {
        Self {
            mesh: MeshOptions::default(),
            tol_m: 1e-6,
            bending: BendingModel::Hhj,
        }
    }
}

/// Why a part cannot be prepared.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PartError {
    #[error(transparent)]
    Zones(#[from] ZoneError),
    #[error("ply: {0}")]
    Mesh(#[from] MeshError),
    #[error(transparent)]
    Drape(#[from] DrapeError),
    #[error("ply: {0}")]
    Model(#[from] ModelError),
}

/// A prepared part.
#[derive(Clone)]
pub struct Part {
    pub mold: Mold,
    pub mold_query: std::sync::Arc<MoldQuery>,
    pub outline: Polygon,
    pub zones: Vec<Zone>,
    pub model: ShellModel,
    pub assignment: ZoneAssignment,
    pub draping: DrapingMap,
    pub boundary: BoundaryLoop,
}

impl Part {
    pub fn new(
        mold: Mold,
        outline: Polygon,
        zones: Vec<Zone>,
        material: Material,
        draping: &DrapingSource,
        options: &PartOptions,
    ) -> Result<Self, PartError> {
        validate_zones(&outline, &zones, options.tol_m.max(1e-9 * outline.size()))?;
        let regions: Vec<Polygon> = zones.iter().map(|z| z.region.clone()).collect();
        let mesh = mesh_ply(&outline, &regions, &options.mesh)?;
        let assignment = assign_vertices(&mesh, &zones, options.tol_m)?;
        let mold_query = MoldQuery::new(&mold);
        let draping = drape_ply(&mesh, &mold_query, draping)?;
        let boundary = BoundaryLoop::new(&outline, &mesh, options.tol_m);
        let model = ShellModel::with_bending(mesh, material, options.bending)?;
        Ok(Self {
            mold,
            mold_query: std::sync::Arc::new(mold_query),
            outline,
            zones,
            model,
            assignment,
            draping,
            boundary,
        })
    }

    pub fn zone_count(&self) -> usize {
        self.zones.len()
    }

    /// RM_i: the draped targets of zone `i`'s vertices (m).
    pub fn zone_image(&self, i: usize) -> Vec<Point3> {
        self.assignment.vertices[i]
            .iter()
            .map(|&v| self.draping.targets[v])
            .collect()
    }

    /// The mold demarcation: the draped ply boundary, in boundary order (m).
    pub fn demarcation(&self) -> Vec<Point3> {
        self.boundary
            .vertices
            .iter()
            .map(|&(v, _)| self.draping.targets[v])
            .collect()
    }

    /// Position of zone `i`'s upstream boundary along its draping direction: min over the zone's
    /// vertices of r·v_i (m).
    pub fn drape_line_position(&self, i: usize) -> f64 {
        let d = self.zones[i].direction;
        let rest = &self.model.mesh().rest;
        self.assignment.vertices[i]
            .iter()
            .map(|&v| rest[v].dot(&d))
            .fold(f64::INFINITY, f64::min)
    }

    /// Vertices of zone `i` on its upstream boundary (within half a mean edge of the drape line).
    pub fn leading_edge(&self, i: usize) -> Vec<usize> {
        let d = self.zones[i].direction;
        let line = self.drape_line_position(i);
        let tol = 0.5 * self.model.mean_edge_m();
        let rest = &self.model.mesh().rest;
        self.assignment.vertices[i]
            .iter()
            .copied()
            .filter(|&v| rest[v].dot(&d) - line <= tol)
            .collect()
    }

    /// The draped target of any ply point (u, v): linear in the rest triangle that contains it
    /// (the nearest triangle for points just outside), then onto the mold (m).
    pub fn target_of(&self, uv: &crate::geometry::Point2) -> Point3 {
        let mesh = self.model.mesh();
        let mut best = (f64::INFINITY, [0.0; 3], 0usize);
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| mesh.rest[i]);
            let det = (b - a).perp(&(c - a));
            let l1 = (b - uv).perp(&(c - uv)) / det;
            let l2 = (c - uv).perp(&(a - uv)) / det;
            let l3 = 1.0 - l1 - l2;
            // How far outside the triangle (0 inside).
            let out = (-l1).max(-l2).max(-l3).max(0.0);
            if out < best.0 {
                best = (out, [l1, l2, l3], t);
                if out == 0.0 {
                    break;
                }
            }
        }
        let tri = mesh.triangles[best.2];
        let l = best.1;
        let x = self.draping.targets[tri[0]] * l[0]
            + self.draping.targets[tri[1]] * l[1]
            + self.draping.targets[tri[2]] * l[2];
        self.mold_query.closest(&x).point
    }

    /// Whether each vertex is draped at stage `i` (0-based): it belongs to a zone before `i`.
    pub fn draped_mask(&self, stage: usize) -> Vec<bool> {
        self.assignment
            .zone_of_vertex
            .iter()
            .map(|&z| z < stage)
            .collect()
    }
}
