//! The least stretch a set of clamp targets forces on the sheet, whatever it does in between: two
//! held vertices whose targets lie farther apart than the sheet's shortest path between them
//! (along mesh edges in the flat rest state, never shorter than the true geodesic) cannot both be
//! reached without stretching the sheet by at least that ratio. A diagnostic for a solve that did
//! not converge: a clamp layout no inextensible sheet can take.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::FixedSet;
use crate::geometry::PlyMesh;

/// Two vertices of different fixed sets held farther apart than the sheet reaches.
#[derive(Debug, Clone, PartialEq)]
pub struct ForcedStretch {
    /// Indices of the two sets (in the order given), the first smaller.
    pub sets: (usize, usize),
    /// The two vertices (mesh indices), one of each set.
    pub vertices: (usize, usize),
    /// Distance between their targets, m.
    pub target_distance_m: f64,
    /// Shortest path between them along the flat sheet's mesh edges, m.
    pub sheet_distance_m: f64,
}

impl ForcedStretch {
    /// The least mean engineering strain along the sheet between the two vertices (−).
    pub fn strain(&self) -> f64 {
        self.target_distance_m / self.sheet_distance_m - 1.0
    }
}

/// The pair of vertices of different sets with the largest ratio of target distance to sheet
/// distance, when that ratio exceeds 1 + `min_strain`; `None` when every pair is within reach.
pub fn forced_stretch(mesh: &PlyMesh, sets: &[FixedSet], min_strain: f64) -> Option<ForcedStretch> {
    let n = mesh.rest.len();
    let mut adj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let l = (mesh.rest[a] - mesh.rest[b]).norm();
            adj[a].push((b, l));
            adj[b].push((a, l));
        }
    }
    // Owner set and target of each held vertex (the first set holding it).
    let mut owner: Vec<Option<(usize, usize)>> = vec![None; n];
    for (s, set) in sets.iter().enumerate() {
        for (k, &v) in set.vertices.iter().enumerate() {
            if v < n && owner[v].is_none() {
                owner[v] = Some((s, k));
            }
        }
    }
    let target = |v: usize| owner[v].map(|(s, k)| sets[s].targets[k]);
    let mut best: Option<(f64, ForcedStretch)> = None;
    let mut dist = vec![f64::INFINITY; n];
    for (a, set) in sets.iter().enumerate() {
        for &source in &set.vertices {
            if source >= n || owner[source].map(|(s, _)| s) != Some(a) {
                continue;
            }
            let Some(x_source) = target(source) else {
                continue;
            };
            shortest_paths(&adj, source, &mut dist);
            for (v, d) in dist.iter().enumerate() {
                let Some((b, _)) = owner[v] else { continue };
                if b <= a || !(d.is_finite() && *d > 0.0) {
                    continue;
                }
                let Some(x_v) = target(v) else { continue };
                let reach = (x_v - x_source).norm();
                let ratio = reach / d;
                if ratio > 1.0 + min_strain && best.as_ref().is_none_or(|(r, _)| ratio > *r) {
                    best = Some((
                        ratio,
                        ForcedStretch {
                            sets: (a, b),
                            vertices: (source, v),
                            target_distance_m: reach,
                            sheet_distance_m: *d,
                        },
                    ));
                }
            }
        }
    }
    best.map(|(_, f)| f)
}

/// Dijkstra over the edge graph from `source` into `dist` (m).
fn shortest_paths(adj: &[Vec<(usize, f64)>], source: usize, dist: &mut [f64]) {
    #[derive(PartialEq)]
    struct Entry(f64, usize);
    impl Eq for Entry {}
    impl PartialOrd for Entry {
        fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
            Some(self.cmp(other))
        }
    }
    impl Ord for Entry {
        // Smallest distance first out of the max-heap.
        fn cmp(&self, other: &Self) -> Ordering {
            other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
        }
    }
    dist.iter_mut().for_each(|d| *d = f64::INFINITY);
    dist[source] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Entry(0.0, source));
    while let Some(Entry(d, v)) = heap.pop() {
        if d > dist[v] {
            continue;
        }
        for &(w, l) in &adj[v] {
            let nd = d + l;
            if nd < dist[w] {
                dist[w] = nd;
                heap.push(Entry(nd, w));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    /// A 1 m × 0.1 m strip, structured: the two end columns held, the far one moved along the
    /// strip by `dx_m`.
    fn strip(dx_m: f64) -> (PlyMesh, Vec<FixedSet>) {
        let mesh = PlyMesh::structured_rect(0.0, 0.0, 1.0, 0.1, 10, 2);
        let near: Vec<usize> = (0..mesh.rest.len())
            .filter(|&v| mesh.rest[v].x < 1e-9)
            .collect();
        let far: Vec<usize> = (0..mesh.rest.len())
            .filter(|&v| mesh.rest[v].x > 1.0 - 1e-9)
            .collect();
        let id = Rotation3::identity();
        let sets = vec![
            FixedSet::rigid(&mesh, near, &id, &Vector3::zeros()),
            FixedSet::rigid(&mesh, far, &id, &Vector3::new(dx_m, 0.0, 0.0)),
        ];
        (mesh, sets)
    }

    #[test]
    fn clamps_pulled_apart_force_their_stretch() {
        // Pulled 0.2 m apart: vertices on one row are 1 m apart along the sheet's edges and
        // 1.2 m apart as held: 20 % (the largest ratio: diagonal pairs gain less).
        let (mesh, sets) = strip(0.2);
        let f = forced_stretch(&mesh, &sets, 1e-6).expect("forced stretch");
        assert_eq!(f.sets, (0, 1));
        assert!((f.sheet_distance_m - 1.0).abs() < 1e-9, "{f:?}");
        assert!((f.target_distance_m - 1.2).abs() < 1e-9, "{f:?}");
        assert!((f.strain() - 0.2).abs() < 1e-9);
        let (a, b) = f.vertices;
        assert!((mesh.rest[a].y - mesh.rest[b].y).abs() < 1e-9);
    }

    #[test]
    fn slack_or_rigid_motions_force_nothing() {
        // Pushed together (the sheet can bend) or moved rigidly as a whole: within reach.
        let (mesh, sets) = strip(-0.2);
        assert_eq!(forced_stretch(&mesh, &sets, 1e-6), None);
        let (mesh, mut sets) = strip(0.0);
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.7);
        let t = Vector3::new(0.3, -0.2, 1.0);
        for s in &mut sets {
            for x in &mut s.targets {
                *x = r * *x + t;
            }
        }
        assert_eq!(forced_stretch(&mesh, &sets, 1e-6), None);
        // A single set forces nothing between sets.
        assert_eq!(forced_stretch(&mesh, &sets[..1], 1e-6), None);
    }
}
