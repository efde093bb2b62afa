//! The ply boundary as a closed curve parametrised by arc length s (m) from the outline's first
//! point, counter-clockwise (SPEC §2: Φ is an arc-length position), and the mesh vertices on it.

use crate::geometry::{PlyMesh, Point2, Polygon};

/// A point of the ply outline with its local frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundaryPoint {
    /// Arc length from the outline's first point, counter-clockwise (m), in [0, perimeter).
    pub s_m: f64,
    /// The point (u, v) (m).
    pub point: Point2,
    /// Unit tangent, counter-clockwise.
    pub tangent: Point2,
    /// Unit normal into the ply (the tangent turned +90°).
    pub inward: Point2,
    /// Index of the outline edge the point lies on.
    pub edge: usize,
}

/// The outline's arc-length parametrisation and the mesh's boundary vertices in order.
#[derive(Clone, Debug, PartialEq)]
pub struct BoundaryLoop {
    outline: Polygon,
    /// Cumulative arc length at the start of each outline edge (m); last entry is the perimeter.
    starts: Vec<f64>,
    /// Mesh boundary vertices sorted by arc length, with their s (m).
    pub vertices: Vec<(usize, f64)>,
}

impl BoundaryLoop {
    pub fn new(outline: &Polygon, mesh: &PlyMesh, tol_m: f64) -> Self {
        let mut starts = vec![0.0];
        for e in 0..outline.len() {
            let (a, b) = outline.edge(e);
            starts.push(starts[e] + (b - a).norm());
        }
        let mut lp = Self {
            outline: outline.clone(),
            starts,
            vertices: Vec::new(),
        };
        let mut vs: Vec<(usize, f64)> = mesh
            .rest
            .iter()
            .enumerate()
            .filter(|(_, p)| outline.boundary_distance(**p) <= tol_m)
            .map(|(i, p)| (i, lp.project(p).s_m))
            .collect();
        vs.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        lp.vertices = vs;
        lp
    }

    pub fn perimeter_m(&self) -> f64 {
        *self.starts.last().expect("outline has edges")
    }

    pub fn outline(&self) -> &Polygon {
        &self.outline
    }

    /// The outline point at arc length `s_m` (wrapped into [0, perimeter)).
    pub fn at(&self, s_m: f64) -> BoundaryPoint {
        let p = self.perimeter_m();
        let s = s_m.rem_euclid(p);
        let e = match self.starts.binary_search_by(|x| x.total_cmp(&s)) {
            Ok(i) => i.min(self.outline.len() - 1),
            Err(i) => i - 1,
        };
        let (a, b) = self.outline.edge(e);
        let len = (b - a).norm();
        let t = (b - a) / len;
        BoundaryPoint {
            s_m: s,
            point: a + t * (s - self.starts[e]),
            tangent: t,
            inward: Point2::new(-t.y, t.x),
            edge: e,
        }
    }

    /// The outline point closest to `p`.
    pub fn project(&self, p: &Point2) -> BoundaryPoint {
        let mut best = (f64::INFINITY, 0usize, 0.0);
        for e in 0..self.outline.len() {
            let (a, b) = self.outline.edge(e);
            let d = b - a;
            let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            let dist = (a + d * t - p).norm();
            if dist < best.0 {
                best = (dist, e, t * d.norm());
            }
        }
        self.at(self.starts[best.1] + best.2)
    }

    /// Start and end arc length (m) of outline edge `e`.
    pub fn edge_span(&self, e: usize) -> (f64, f64) {
        (self.starts[e], self.starts[e + 1])
    }

    /// Mesh boundary vertices whose arc length lies in [s0, s1] (m, no wrap-around).
    pub fn vertices_between(&self, s0: f64, s1: f64) -> Vec<usize> {
        self.vertices
            .iter()
            .filter(|(_, s)| *s >= s0 - 1e-9 && *s <= s1 + 1e-9)
            .map(|(v, _)| *v)
            .collect()
    }
}
