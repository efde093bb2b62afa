//! Orienting a mold's triangles: the sheet lies on the side the mold's normals face (the signed
//! distances of `MoldQuery`, the fishnet's weft, the contact tests all read it), but mesh files
//! carry whatever winding their exporter chose — an open tool surface exported "upside down", or
//! an STL triangle soup whose triangles disagree. Every connected piece is made consistent
//! (two triangles sharing an edge traverse it in opposite directions) and then faces out: a
//! closed piece (every edge shared by exactly two triangles) so that it encloses a positive
//! volume, an open one so that its area-weighted normal points up (+z: plies are laid from
//! above). Edges shared by more than two triangles do not propagate an orientation.

use std::collections::HashMap;

use super::Point3;

/// Re-orients `triangles` in place (see the module doc); returns how many were flipped.
pub fn orient_outward(vertices: &[Point3], triangles: &mut [[usize; 3]]) -> usize {
    let n = triangles.len();
    // Undirected edge → the triangles using it and the direction each traverses it in
    // (true: from the smaller index to the larger).
    let mut edges: HashMap<(usize, usize), Vec<(usize, bool)>> = HashMap::with_capacity(3 * n / 2);
    for (t, tri) in triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push((t, a < b));
        }
    }
    let mut flip = vec![false; n];
    let mut component = vec![usize::MAX; n];
    let mut pieces: Vec<Vec<usize>> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        if component[start] != usize::MAX {
            continue;
        }
        let id = pieces.len();
        let mut members = vec![start];
        component[start] = id;
        stack.push(start);
        while let Some(t) = stack.pop() {
            let tri = triangles[t];
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let users = &edges[&(a.min(b), a.max(b))];
                if users.len() != 2 {
                    continue;
                }
                // Direction of t along the edge as t will end up oriented.
                let mine = (a < b) != flip[t];
                let &(other, theirs) = users.iter().find(|&&(u, _)| u != t).unwrap_or(&users[0]);
                if other == t || component[other] != usize::MAX {
                    continue;
                }
                // A consistent neighbour traverses the shared edge the other way.
                flip[other] = theirs == mine;
                component[other] = id;
                members.push(other);
                stack.push(other);
            }
        }
        pieces.push(members);
    }
    for members in &pieces {
        let closed = members.iter().all(|&t| {
            let tri = triangles[t];
            (0..3).all(|k| {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                edges[&(a.min(b), a.max(b))].len() == 2
            })
        });
        let oriented = |t: usize| {
            let [a, b, c] = triangles[t];
            if flip[t] { [a, c, b] } else { [a, b, c] }
        };
        let outward = if closed {
            // Six times the enclosed volume, about the piece's first vertex (round-off).
            let o = vertices[triangles[members[0]][0]];
            let six_volume: f64 = members
                .iter()
                .map(|&t| {
                    let [a, b, c] = oriented(t).map(|i| vertices[i] - o);
                    a.dot(&b.cross(&c))
                })
                .sum();
            six_volume >= 0.0
        } else {
            let up: f64 = members
                .iter()
                .map(|&t| {
                    let [a, b, c] = oriented(t).map(|i| vertices[i]);
                    (b - a).cross(&(c - a)).z
                })
                .sum();
            up >= 0.0
        };
        if !outward {
            for &t in members {
                flip[t] = !flip[t];
            }
        }
    }
    let mut flipped = 0;
    for (tri, &f) in triangles.iter_mut().zip(&flip) {
        if f {
            tri.swap(1, 2);
            flipped += 1;
        }
    }
    flipped
}

#[cfg(test)]
mod tests {
    use super::*;

    fn z_of_normals(v: &[Point3], t: &[[usize; 3]]) -> Vec<f64> {
        t.iter()
            .map(|&[a, b, c]| (v[b] - v[a]).cross(&(v[c] - v[a])).z)
            .collect()
    }

    /// A 2 × 2 grid of squares (8 triangles) in the plane z = 0.
    fn grid() -> (Vec<Point3>, Vec<[usize; 3]>) {
        let mut v = Vec::new();
        for j in 0..3 {
            for i in 0..3 {
                v.push(Point3::new(i as f64, j as f64, 0.0));
            }
        }
        let id = |i: usize, j: usize| 3 * j + i;
        let mut t = Vec::new();
        for j in 0..2 {
            for i in 0..2 {
                t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        (v, t)
    }

    #[test]
    fn an_upward_surface_is_left_alone() {
        let (v, mut t) = grid();
        let before = t.clone();
        assert_eq!(orient_outward(&v, &mut t), 0);
        assert_eq!(t, before);
    }

    #[test]
    fn a_downward_or_mixed_surface_is_turned_up() {
        let (v, up) = grid();
        let mut down: Vec<_> = up.iter().map(|&[a, b, c]| [a, c, b]).collect();
        assert_eq!(orient_outward(&v, &mut down), 8);
        assert!(z_of_normals(&v, &down).iter().all(|&z| z > 0.0));
        // Every other triangle flipped (an STL soup): the three that disagree with the first
        // are flipped, then the whole piece faces up.
        let mut mixed = up.clone();
        for k in [1, 4, 6] {
            mixed[k].swap(1, 2);
        }
        assert_eq!(orient_outward(&v, &mut mixed), 3);
        assert!(z_of_normals(&v, &mixed).iter().all(|&z| z > 0.0));
    }

    #[test]
    fn a_closed_solid_faces_outward() {
        // A unit tetrahedron with every face wound inward, and one face wound outward.
        let v = vec![Point3::zeros(), Point3::x(), Point3::y(), Point3::z()];
        let outward = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        let mut t: Vec<_> = outward.iter().map(|&[a, b, c]| [a, c, b]).collect();
        t[3] = outward[3];
        orient_outward(&v, &mut t);
        let six_volume: f64 = t
            .iter()
            .map(|&[a, b, c]| v[a].dot(&v[b].cross(&v[c])))
            .sum();
        assert!((six_volume - 1.0).abs() < 1e-12, "{six_volume}");
        // The bottom face of a solid points down, as outward means.
        assert!(z_of_normals(&v, &t)[0] < 0.0);
    }

    #[test]
    fn separate_pieces_are_oriented_each_on_its_own() {
        let (v, up) = grid();
        let mut v2 = v.clone();
        v2.extend(v.iter().map(|p| p + Point3::new(5.0, 0.0, 1.0)));
        let mut t = up.clone();
        t.extend(up.iter().map(|&[a, b, c]| [a + 9, c + 9, b + 9]));
        assert_eq!(orient_outward(&v2, &mut t), 8);
        assert!(z_of_normals(&v2, &t).iter().all(|&z| z > 0.0));
    }
}
