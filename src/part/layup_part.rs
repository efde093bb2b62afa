//! `Part`: everything about one layup that does not depend on the grasp — the mold and its query
//! structure, the ply mesh conforming to the zones, the FE model (one symbolic factorisation for
//! every state), the zone of every vertex, the draping map and the boundary parametrisation.

use super::BoundaryLoop;
use crate::geometry::{
    DrapeError, DrapingMap, DrapingSource, MeshError, MeshOptions, Mold, MoldQuery, Point3,
    Polygon, Zone, ZoneAssignment, ZoneError, assign_vertices, drape_ply, mesh_ply, validate_zones,
};
use crate::shell::{Material, ModelError, ShellModel};

/// How a part is prepared.
#[derive(Clone, Debug, PartialEq)]
pub struct PartOptions {
    pub mesh: MeshOptions,
    /// Geometric tolerance for "on a boundary" tests in (u, v) (m). Default 1e-6.
    pub tol_m: f64,
}

impl Default for PartOptions {
    fn default() -> Self {
        Self {
            mesh: MeshOptions::default(),
            tol_m: 1e-6,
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
        let model = ShellModel::new(mesh, material)?;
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

    /// Whether each vertex is draped at stage `i` (0-based): it belongs to a zone before `i`.
    pub fn draped_mask(&self, stage: usize) -> Vec<bool> {
        self.assignment
            .zone_of_vertex
            .iter()
            .map(|&z| z < stage)
            .collect()
    }
}
