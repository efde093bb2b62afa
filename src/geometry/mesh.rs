//! The ply's triangle mesh in its flat rest state: vertices in (u, v) metres and CCW triangles.

use std::collections::HashMap;

use super::{Point2, Polygon};

/// A triangulated flat ply. `rest[i]` is vertex `i` in (u, v) metres; triangles are counter-clockwise
/// in (u, v) and have positive area.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyMesh {
    pub rest: Vec<Point2>,
    pub triangles: Vec<[usize; 3]>,
}

/// Edges of a mesh with their one or two incident triangles.
#[derive(Debug, Clone)]
pub struct EdgeTopology {
    /// Vertex pairs `[a, b]` with `a < b`.
    pub edges: Vec<[usize; 2]>,
    /// For each edge, the triangle on each side and the vertex of that triangle opposite the edge.
    /// `sides[e][1]` is `None` on the boundary.
    pub sides: Vec<[Option<(usize, usize)>; 2]>,
}

impl EdgeTopology {
    /// Whether edge `e` lies on the mesh boundary.
    pub fn is_boundary(&self, e: usize) -> bool {
        self.sides[e][1].is_none()
    }
}

impl PlyMesh {
    pub fn vertex_count(&self) -> usize {
        self.rest.len()
    }

    /// Rest area of triangle `t`, m².
    pub fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangles[t];
        0.5 * (self.rest[b] - self.rest[a]).perp(&(self.rest[c] - self.rest[a]))
    }

    /// Total rest area, m².
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t))
            .sum()
    }

    /// Lumped (barycentric) vertex areas, m²: a third of each incident triangle.
    pub fn vertex_areas(&self) -> Vec<f64> {
        let mut areas = vec![0.0; self.rest.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let a = self.triangle_area(t) / 3.0;
            for &v in tri {
                areas[v] += a;
            }
        }
        areas
    }

    /// Edge topology. Fails on a non-manifold edge (more than two triangles).
    pub fn edge_topology(&self) -> Result<EdgeTopology, String> {
        let mut index: HashMap<[usize; 2], usize> =
            HashMap::with_capacity(self.triangles.len() * 2);
        let mut edges = Vec::new();
        let mut sides: Vec<[Option<(usize, usize)>; 2]> = Vec::new();
        for (t, &[a, b, c]) in self.triangles.iter().enumerate() {
            for (p, q, opp) in [(a, b, c), (b, c, a), (c, a, b)] {
                let key = [p.min(q), p.max(q)];
                let e = *index.entry(key).or_insert_with(|| {
                    edges.push(key);
                    sides.push([None, None]);
                    edges.len() - 1
                });
                if sides[e][0].is_none() {
                    sides[e][0] = Some((t, opp));
                } else if sides[e][1].is_none() {
                    sides[e][1] = Some((t, opp));
                } else {
                    return Err(format!("edge {p}-{q} is shared by more than two triangles"));
                }
            }
        }
        Ok(EdgeTopology { edges, sides })
    }

    /// Mean edge length, m.
    pub fn mean_edge_length(&self) -> f64 {
        let mut sum = 0.0;
        for &[a, b, c] in &self.triangles {
            sum += (self.rest[a] - self.rest[b]).norm()
                + (self.rest[b] - self.rest[c]).norm()
                + (self.rest[c] - self.rest[a]).norm();
        }
        sum / (3 * self.triangles.len().max(1)) as f64
    }

    /// Smallest interior angle over all triangles, radians.
    pub fn min_angle(&self) -> f64 {
        let mut min = f64::INFINITY;
        for &tri in &self.triangles {
            for k in 0..3 {
                let p = self.rest[tri[k]];
                let u = self.rest[tri[(k + 1) % 3]] - p;
                let w = self.rest[tri[(k + 2) % 3]] - p;
                min = min.min(u.angle(&w));
            }
        }
        min
    }

    /// Vertices inside or on `region` (within `tol` metres of its boundary).
    pub fn vertices_in(&self, region: &Polygon, tol: f64) -> Vec<usize> {
        (0..self.rest.len())
            .filter(|&i| region.contains(self.rest[i], tol))
            .collect()
    }

    /// A structured mesh of the rectangle `[u0, u1] × [v0, v1]` with `nu × nv` cells, each split
    /// along alternating diagonals (a "criss-cross"-free union-jack-like pattern that is symmetric
    /// on average). Used for tests and convergence studies.
    pub fn structured_rect(u0: f64, v0: f64, u1: f64, v1: f64, nu: usize, nv: usize) -> PlyMesh {
        let mut rest = Vec::with_capacity((nu + 1) * (nv + 1));
        for j in 0..=nv {
            for i in 0..=nu {
                rest.push(Point2::new(
                    u0 + (u1 - u0) * i as f64 / nu as f64,
                    v0 + (v1 - v0) * j as f64 / nv as f64,
                ));
            }
        }
        let id = |i: usize, j: usize| j * (nu + 1) + i;
        let mut triangles = Vec::with_capacity(2 * nu * nv);
        for j in 0..nv {
            for i in 0..nu {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                if (i + j) % 2 == 0 {
                    triangles.push([a, b, c]);
                    triangles.push([a, c, d]);
                } else {
                    triangles.push([a, b, d]);
                    triangles.push([b, c, d]);
                }
            }
        }
        PlyMesh { rest, triangles }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structured_mesh_topology() {
        let m = PlyMesh::structured_rect(0.0, 0.0, 2.0, 1.0, 4, 2);
        assert_eq!(m.vertex_count(), 15);
        assert_eq!(m.triangles.len(), 16);
        assert!((m.area() - 2.0).abs() < 1e-12);
        let topo = m.edge_topology().unwrap();
        // Euler: E = V + F - 1 for a disc.
        assert_eq!(topo.edges.len(), 15 + 16 - 1);
        let boundary = (0..topo.edges.len())
            .filter(|&e| topo.is_boundary(e))
            .count();
        assert_eq!(boundary, 2 * (4 + 2));
        let total: f64 = m.vertex_areas().iter().sum();
        assert!((total - 2.0).abs() < 1e-12);
    }
}
