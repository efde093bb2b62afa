//! Draping zones: the ordered regions RP_i of the ply (polygons in (u, v), metres) with their
//! draping directions. Validation (inside the ply, non-overlapping, together covering it) and the
//! assignment of every mesh vertex to the first zone that contains it.

use super::{PlyMesh, Point2, Polygon};

/// One draping zone RP_i.
#[derive(Clone, Debug, PartialEq)]
pub struct Zone {
    /// The region on the ply, (u, v) metres.
    pub region: Polygon,
    /// Unit draping direction v_i in (u, v): the way the draping front moves across the zone.
    pub direction: Point2,
}

/// Why a zone list is not acceptable; `zone` indices are 0-based positions in the list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ZoneError {
    #[error("zones: at least one zone is required")]
    None,
    #[error("zones[{zone}].region: point {point} ({u:.4}, {v:.4}) m lies outside the ply outline")]
    Outside {
        zone: usize,
        point: usize,
        u: f64,
        v: f64,
    },
    #[error("zones[{zone}].region: edge {edge} crosses the ply outline")]
    Crosses { zone: usize, edge: usize },
    #[error("zones[{zone}].direction: must be a non-zero finite (u, v) vector")]
    BadDirection { zone: usize },
    #[error("zones[{a}] and zones[{b}] overlap near ({u:.4}, {v:.4}) m")]
    Overlap { a: usize, b: usize, u: f64, v: f64 },
    #[error("zones: the ply near ({u:.4}, {v:.4}) m belongs to no zone; zones must cover the ply")]
    Uncovered { u: f64, v: f64 },
}

/// Checks that every zone lies inside the ply outline (within `tol_m`) and has a usable direction.
/// Overlap and coverage are checked on the conforming mesh by [`assign_vertices`].
pub fn validate_zones(outline: &Polygon, zones: &[Zone], tol_m: f64) -> Result<(), ZoneError> {
    if zones.is_empty() {
        return Err(ZoneError::None);
    }
    for (z, zone) in zones.iter().enumerate() {
        let d = zone.direction;
        if !(d.x.is_finite() && d.y.is_finite() && d.norm() > 1e-12) {
            return Err(ZoneError::BadDirection { zone: z });
        }
        for (k, p) in zone.region.points().iter().enumerate() {
            if !outline.contains(*p, tol_m) {
                return Err(ZoneError::Outside {
                    zone: z,
                    point: k,
                    u: p.x,
                    v: p.y,
                });
            }
        }
        // An edge whose endpoints are inside can still leave a concave outline.
        for e in 0..zone.region.len() {
            let (a, b) = zone.region.edge(e);
            for s in 1..8 {
                let m = a + (b - a) * (s as f64 / 8.0);
                if !outline.contains(m, tol_m) {
                    return Err(ZoneError::Crosses { zone: z, edge: e });
                }
            }
        }
    }
    Ok(())
}

/// Vertices per zone and the zone of every vertex of a mesh that conforms to the zone boundaries.
#[derive(Clone, Debug, PartialEq)]
pub struct ZoneAssignment {
    /// The zone each vertex belongs to: the first zone (in draping order) that contains it, so a
    /// vertex on a shared boundary is draped with the earlier zone.
    pub zone_of_vertex: Vec<usize>,
    /// The vertices of each zone, ascending.
    pub vertices: Vec<Vec<usize>>,
}

/// Assigns vertices to zones, rejecting overlapping zones and parts of the ply in no zone (tested
/// at triangle centroids, which are strictly inside exactly one zone on a conforming mesh).
pub fn assign_vertices(
    mesh: &PlyMesh,
    zones: &[Zone],
    tol_m: f64,
) -> Result<ZoneAssignment, ZoneError> {
    for t in &mesh.triangles {
        let c = (mesh.rest[t[0]] + mesh.rest[t[1]] + mesh.rest[t[2]]) / 3.0;
        let inside: Vec<usize> = zones
            .iter()
            .enumerate()
            .filter(|(_, z)| z.region.winding_inside(c) && z.region.boundary_distance(c) > tol_m)
            .map(|(i, _)| i)
            .collect();
        match inside.as_slice() {
            [] => {
                // On a conforming mesh a centroid within tol of a zone boundary is a sliver; count
                // it as covered if it is inside a zone with tolerance.
                if !zones.iter().any(|z| z.region.contains(c, tol_m)) {
                    return Err(ZoneError::Uncovered { u: c.x, v: c.y });
                }
            }
            [_] => {}
            [a, b, ..] => {
                return Err(ZoneError::Overlap {
                    a: *a,
                    b: *b,
                    u: c.x,
                    v: c.y,
                });
            }
        }
    }
    let mut zone_of_vertex = Vec::with_capacity(mesh.rest.len());
    let mut vertices = vec![Vec::new(); zones.len()];
    for (v, p) in mesh.rest.iter().enumerate() {
        let z = zones
            .iter()
            .position(|z| z.region.contains(*p, tol_m))
            .ok_or(ZoneError::Uncovered { u: p.x, v: p.y })?;
        zone_of_vertex.push(z);
        vertices[z].push(v);
    }
    Ok(ZoneAssignment {
        zone_of_vertex,
        vertices,
    })
}
