//! Spatial queries between the sheet and the mold through parry3d (f64) and its bounding-volume
//! hierarchy: closest point and signed distance of a point, triangle–mold distance and
//! intersection, and the sheet-wide contact summary constraint 2 needs. No all-pairs loops.

use std::collections::HashMap;

use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::{Pose as PPose, Vector as PVec};
use parry3d_f64::query::{self, PointQuery};
use parry3d_f64::shape::{CompositeShapeRef, Segment, TriMesh, Triangle, TrianglePointLocation};

use super::{Mold, Point3};

pub(crate) fn pv(p: &Point3) -> PVec {
    PVec::new(p.x, p.y, p.z)
}

pub(crate) fn nv(p: PVec) -> Point3 {
    Point3::new(p.x, p.y, p.z)
}

/// Longest piece (m) [`MoldQuery::segment_distance`] searches the mold with at once: on a
/// 180,000-triangle table the table job plans in 1.0 s with 5 cm pieces, 1.4 s with 2 or 10 cm
/// and 3.0 s with whole segments (4.2 s testing every triangle near the segment's box).
pub const SEGMENT_PIECE_M: f64 = 0.05;

/// Up to this many mold triangles near a segment's box, [`MoldQuery::segment_distance`] tests
/// each instead of searching piece by piece (part A's 4,096-triangle ramp plans ~5 % faster
/// so; the 180,000-triangle table is as fast as with pieces alone).
pub const FEW_TRIANGLES: usize = 64;

/// The mold prepared for queries.
pub struct MoldQuery {
    mesh: TriMesh,
    face_normals: Vec<Point3>,
    vertex_normals: Vec<Point3>,
    edge_normals: HashMap<(u32, u32), Point3>,
    /// Edges with one triangle (the rim of an open surface) and their end vertices.
    boundary_edges: std::collections::HashSet<(u32, u32)>,
    boundary_vertices: Vec<bool>,
    extent_m: f64,
}

/// The closest point of the mold to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    /// The closest point on the mold (m).
    pub point: Point3,
    /// Unsigned distance (m).
    pub distance_m: f64,
    /// Distance with the sign of the side: positive on the side the mold's triangle normals face
    /// (above a tool surface whose normals point up), negative behind it (m).
    pub signed_distance_m: f64,
    /// The mold triangle the closest point lies on.
    pub triangle: usize,
    /// The mold normal there (angle-weighted pseudo-normal on edges and vertices).
    pub normal: Point3,
    /// The point lies behind the mold — inside the tool — by more than nothing: on the side the
    /// normals do not face, with its closest point not on the rim of an open surface (beyond the
    /// rim "behind" is not defined: a sheet hanging past a tool's edge is beside it, not in it).
    pub behind: bool,
}

/// Contact between the free sheet and the mold (constraint 2).
#[derive(Clone, Debug, PartialEq)]
pub struct MoldContact {
    /// Smallest distance (m) between a considered sheet triangle and the mold; 0 when one intersects.
    pub min_distance_m: f64,
    /// The sheet triangle at that distance.
    pub closest_triangle: Option<usize>,
    /// Sheet triangles that intersect the mold (up to the first 64).
    pub intersecting: Vec<usize>,
    /// Considered sheet vertices behind the mold ([`Closest::behind`]: through it, inside the
    /// tool; up to the first 64) — a sheet that passed through a thin tool surface whole
    /// intersects it nowhere.
    pub behind: Vec<usize>,
}

impl MoldQuery {
    pub fn new(mold: &Mold) -> Self {
        let vertices: Vec<PVec> = mold.vertices().iter().map(pv).collect();
        let indices: Vec<[u32; 3]> = mold
            .triangles()
            .iter()
            .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
            .collect();
        let mesh =
            TriMesh::new(vertices, indices.clone()).expect("a validated mold is a valid TriMesh");
        let v = mold.vertices();
        let mut face_normals = Vec::with_capacity(indices.len());
        let mut vertex_normals = vec![Point3::zeros(); v.len()];
        let mut edge_normals: HashMap<(u32, u32), Point3> = HashMap::new();
        let mut edge_faces: HashMap<(u32, u32), usize> = HashMap::new();
        for t in &indices {
            let [a, b, c] = t.map(|i| v[i as usize]);
            let n = (b - a).cross(&(c - a)).normalize();
            face_normals.push(n);
            for k in 0..3 {
                let (i, j, l) = (
                    t[k] as usize,
                    t[(k + 1) % 3] as usize,
                    t[(k + 2) % 3] as usize,
                );
                let e1 = (v[j] - v[i]).normalize();
                let e2 = (v[l] - v[i]).normalize();
                let angle = e1.dot(&e2).clamp(-1.0, 1.0).acos();
                vertex_normals[i] += n * angle;
                let key = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
                *edge_normals.entry(key).or_insert_with(Point3::zeros) += n;
                *edge_faces.entry(key).or_default() += 1;
            }
        }
        let boundary_edges: std::collections::HashSet<(u32, u32)> = edge_faces
            .into_iter()
            .filter(|&(_, n)| n == 1)
            .map(|(e, _)| e)
            .collect();
        let mut boundary_vertices = vec![false; v.len()];
        for &(a, b) in &boundary_edges {
            boundary_vertices[a as usize] = true;
            boundary_vertices[b as usize] = true;
        }
        for n in vertex_normals.iter_mut().chain(edge_normals.values_mut()) {
            let len = n.norm();
            if len > 0.0 {
                *n /= len;
            }
        }
        let (lo, hi) = mold.bounds();
        Self {
            extent_m: (hi - lo).norm(),
            mesh,
            face_normals,
            vertex_normals,
            edge_normals,
            boundary_edges,
            boundary_vertices,
        }
    }

    /// The mold's bounding-box diagonal (m).
    pub fn extent_m(&self) -> f64 {
        self.extent_m
    }

    /// The parry mesh (for callers that need raw queries).
    pub fn trimesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// The closest mold point to `p`. A point no distance can be computed for (not finite, or
    /// so far out that its squared distance overflows) is reported infinitely far on the side
    /// the normals face, at itself (callers validate their inputs; this keeps a bad one from
    /// ending the process).
    pub fn closest(&self, p: &Point3) -> Closest {
        let Some((tri, proj, loc)) = CompositeShapeRef(&self.mesh)
            .project_local_point_and_get_location(pv(p), f64::MAX, false)
        else {
            return Closest {
                point: *p,
                distance_m: f64::INFINITY,
                signed_distance_m: f64::INFINITY,
                triangle: 0,
                normal: self.face_normals.first().copied().unwrap_or(Point3::z()),
                behind: false,
            };
        };
        let q = nv(proj.point);
        let t = self.mesh.indices()[tri as usize];
        let (normal, on_rim) = match loc {
            TrianglePointLocation::OnVertex(i) => {
                let k = t[i as usize] as usize;
                (self.vertex_normals[k], self.boundary_vertices[k])
            }
            TrianglePointLocation::OnEdge(i, _) => {
                let (a, b) = (t[i as usize], t[(i as usize + 1) % 3]);
                let key = (a.min(b), a.max(b));
                (self.edge_normals[&key], self.boundary_edges.contains(&key))
            }
            _ => (self.face_normals[tri as usize], false),
        };
        let d = (p - q).norm();
        let side = (p - q).dot(&normal);
        Closest {
            point: q,
            distance_m: d,
            signed_distance_m: if side < 0.0 { -d } else { d },
            triangle: tri as usize,
            normal,
            behind: side < 0.0 && d > 0.0 && !on_rim,
        }
    }

    /// Unsigned distance (m) from `p` to the mold.
    pub fn distance(&self, p: &Point3) -> f64 {
        nv(self.mesh.project_local_point(pv(p), false).point).metric_distance(p)
    }

    /// Whether `p` lies within `r` (m) of the mold. Cheaper than [`Self::distance`] for points
    /// far from it: the hierarchy is searched only within `r`.
    pub fn is_within(&self, p: &Point3, r: f64) -> bool {
        self.mesh
            .project_local_point_with_max_dist(pv(p), false, r)
            .is_some_and(|q| nv(q.point).metric_distance(p) <= r)
    }

    /// Smallest distance (m) from the triangle (a, b, c) to the mold, considering only mold
    /// triangles within `max_distance_m` of its bounding box; `None` when there is none that close.
    pub fn triangle_distance(
        &self,
        tri: &[Point3; 3],
        max_distance_m: f64,
    ) -> Option<(f64, usize)> {
        let t = Triangle::new(pv(&tri[0]), pv(&tri[1]), pv(&tri[2]));
        let aabb = aabb_of(tri, max_distance_m);
        let mut best: Option<(f64, usize)> = None;
        for m in self.mesh.bvh().intersect_aabb(&aabb) {
            let mt = self.mesh.triangle(m);
            let d = query::distance(&PPose::IDENTITY, &t, &PPose::IDENTITY, &mt)
                .map(|r| r.distance)
                .unwrap_or(f64::INFINITY);
            if d <= max_distance_m && best.is_none_or(|(b, _)| d < b) {
                best = Some((d, m as usize));
            }
        }
        best
    }

    /// Smallest distance (m) from the segment `a`–`b` to the mold (0 where it passes through a
    /// mold triangle), when it is at most `max_distance_m`; `None` when no mold triangle is that
    /// close. Exact either way: when at most [`FEW_TRIANGLES`] mold triangles come within
    /// `max_distance_m` of the segment's box, the smallest of their distances; else the smallest
    /// distance of the segment's pieces of at most [`SEGMENT_PIECE_M`], each found by the mesh's
    /// best-first BVH search (a piece's box is tight, so the search prunes well; the whole
    /// segment's box over a fine mold covers thousands of triangles a long arm link passes at
    /// nearly the same distance).
    pub fn segment_distance(&self, a: &Point3, b: &Point3, max_distance_m: f64) -> Option<f64> {
        let lo = a.inf(b) - Point3::repeat(max_distance_m);
        let hi = a.sup(b) + Point3::repeat(max_distance_m);
        let near: Vec<u32> = self
            .mesh
            .bvh()
            .intersect_aabb(&Aabb::new(pv(&lo), pv(&hi)))
            .take(FEW_TRIANGLES + 1)
            .collect();
        if near.len() <= FEW_TRIANGLES {
            let seg = Segment::new(pv(a), pv(b));
            return near
                .into_iter()
                .filter_map(|m| {
                    let mt = self.mesh.triangle(m);
                    query::distance(&PPose::IDENTITY, &seg, &PPose::IDENTITY, &mt)
                        .ok()
                        .map(|r| r.distance)
                })
                .filter(|&d| d <= max_distance_m)
                .min_by(f64::total_cmp);
        }
        // (At most 1,000 pieces: an arm link is at most a few metres.)
        let n = ((b - a).norm() / SEGMENT_PIECE_M).ceil().clamp(1.0, 1000.0) as usize;
        (0..n)
            .filter_map(|k| {
                let p = a + (b - a) * (k as f64 / n as f64);
                let q = a + (b - a) * ((k + 1) as f64 / n as f64);
                let piece = Segment::new(pv(&p), pv(&q));
                query::distance(&PPose::IDENTITY, &piece, &PPose::IDENTITY, &self.mesh)
                    .ok()
                    .map(|r| r.distance)
            })
            .filter(|&d| d <= max_distance_m)
            .min_by(f64::total_cmp)
    }

    /// The first mold triangle the triangle (a, b, c) intersects, if any.
    pub fn triangle_intersects(&self, tri: &[Point3; 3]) -> Option<usize> {
        let t = Triangle::new(pv(&tri[0]), pv(&tri[1]), pv(&tri[2]));
        let aabb = aabb_of(tri, 0.0);
        self.mesh
            .bvh()
            .intersect_aabb(&aabb)
            .find(|&m| {
                let mt = self.mesh.triangle(m);
                query::intersection_test(&PPose::IDENTITY, &t, &PPose::IDENTITY, &mt)
                    .map(|r| r.intersecting)
                    .unwrap_or(false)
            })
            .map(|m| m as usize)
    }

    /// Contact of the sheet triangles `considered` (indices into `triangles`) at `positions` with
    /// the mold: the exact smallest triangle–triangle distance and the intersecting triangles.
    pub fn sheet_contact(
        &self,
        positions: &[Point3],
        triangles: &[[usize; 3]],
        considered: &[usize],
    ) -> MoldContact {
        let mut contact = MoldContact {
            min_distance_m: f64::INFINITY,
            closest_triangle: None,
            intersecting: Vec::new(),
            behind: Vec::new(),
        };
        if considered.is_empty() {
            return contact;
        }
        // An upper bound from the vertices first, so that the exact search only looks nearby;
        // and the vertices that lie behind the mold.
        let mut best = f64::INFINITY;
        let mut seen = std::collections::HashSet::new();
        for &t in considered {
            for &v in &triangles[t] {
                if !seen.insert(v) {
                    continue;
                }
                let c = self.closest(&positions[v]);
                best = best.min(c.distance_m);
                if c.behind && contact.behind.len() < 64 {
                    contact.behind.push(v);
                }
            }
        }
        for &t in considered {
            let tri = triangles[t].map(|i| positions[i]);
            if let Some((d, _)) = self.triangle_distance(&tri, best) {
                if d < contact.min_distance_m {
                    contact.min_distance_m = d;
                    contact.closest_triangle = Some(t);
                }
                best = best.min(d);
                if d <= 0.0
                    && contact.intersecting.len() < 64
                    && self.triangle_intersects(&tri).is_some()
                {
                    contact.intersecting.push(t);
                }
            }
        }
        if contact.closest_triangle.is_none() {
            contact.min_distance_m = best;
        }
        if !contact.behind.is_empty() {
            contact.min_distance_m = 0.0;
        }
        contact
    }
}

pub(crate) fn aabb_of(tri: &[Point3; 3], margin: f64) -> Aabb {
    let lo = tri[0].inf(&tri[1]).inf(&tri[2]) - Point3::repeat(margin);
    let hi = tri[0].sup(&tri[1]).sup(&tri[2]) + Point3::repeat(margin);
    Aabb::new(pv(&lo), pv(&hi))
}
