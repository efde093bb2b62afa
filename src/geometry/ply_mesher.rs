//! Ply meshing: a constrained Delaunay triangulation (spade) of the ply outline with Ruppert/Chew
//! refinement to a target edge length, conforming to region polygons (clamps, zones) so that every
//! region boundary inside the ply is made of mesh edges.

use std::collections::HashMap;

use spade::{
    AngleLimit, ConstrainedDelaunayTriangulation, Point2 as SPoint, RefinementParameters,
    Triangulation,
};

use super::polygon::segment_intersection;
use super::{PlyMesh, Point2, Polygon};

/// Meshing settings.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshOptions {
    /// Target edge length, m. Triangles end up with edges of roughly this length.
    pub edge_length_m: f64,
    /// Smallest interior angle the refinement aims for, degrees (default 25; above ~33 may not end).
    pub min_angle_deg: f64,
    /// Refuse meshes that would exceed this many vertices (default 200,000).
    pub max_vertices: usize,
    /// Centroidal smoothing passes over the interior vertices after refinement (default 5).
    pub smoothing_passes: usize,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self {
            edge_length_m: 0.01,
            min_angle_deg: 25.0,
            max_vertices: 200_000,
            smoothing_passes: 5,
        }
    }
}

/// Why a ply could not be meshed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    #[error("edge length must be a positive finite number of metres, got {0}")]
    EdgeLength(f64),
    #[error(
        "edge length {edge_length_m} m would give about {estimate} vertices, over the limit of {limit}"
    )]
    TooManyVertices {
        edge_length_m: f64,
        estimate: usize,
        limit: usize,
    },
    #[error("region {0} does not overlap the ply outline")]
    RegionOutside(usize),
    #[error("triangulation failed: {0}")]
    Triangulation(String),
}

/// Meshes `outline` at `options.edge_length_m`, with the boundaries of every polygon in `regions`
/// (clipped to the outline) as mesh edges.
pub fn mesh_ply(
    outline: &Polygon,
    regions: &[Polygon],
    options: &MeshOptions,
) -> Result<PlyMesh, MeshError> {
    let h = options.edge_length_m;
    if !(h.is_finite() && h > 0.0) {
        return Err(MeshError::EdgeLength(h));
    }
    let tri_area = 3f64.sqrt() / 4.0 * h * h;
    let estimate = (outline.area() / tri_area * 0.5 + outline.perimeter() / h) as usize;
    if estimate > options.max_vertices {
        return Err(MeshError::TooManyVertices {
            edge_length_m: h,
            estimate,
            limit: options.max_vertices,
        });
    }
    let tol = 1e-9 * outline.size();

    // Outline edges, split where region edges cross them, so both share the crossing point exactly.
    let mut outline_splits: Vec<Vec<(f64, Point2)>> = (0..outline.len())
        .map(|j| {
            let (c, d) = outline.edge(j);
            vec![(0.0, c), (1.0, d)]
        })
        .collect();
    let mut pieces: Vec<(Point2, Point2)> = Vec::new();
    // Region points within `SNAP_M` of the outline are put on it (zones are accepted up to 1 µm
    // outside the ply): a corner a rounding error off the outline would leave a sub-micrometre
    // sliver no refinement resolves.
    let snap = SNAP_M.max(tol);
    for (r, region) in regions.iter().enumerate() {
        let mut any_inside = false;
        let points: Vec<Point2> = region
            .points()
            .iter()
            .map(|&p| {
                let (q, on_edge) = snapped_onto(outline, p, snap);
                if let Some((j, s)) = on_edge {
                    // The outline edge is split where the point now lies.
                    outline_splits[j].push((s, q));
                }
                q
            })
            .collect();
        for i in 0..points.len() {
            let (a, b) = (points[i], points[(i + 1) % points.len()]);
            let mut ts = vec![(0.0, a), (1.0, b)];
            for (j, splits) in outline_splits.iter_mut().enumerate() {
                let (c, d) = outline.edge(j);
                if let Some((t, s)) = segment_intersection(a, b, c, d) {
                    let x = crossing(a, b, c, d, t, s);
                    // A crossing at an end put on the outline above is that end: computed
                    // again it would be another point a rounding error away.
                    if (x - a).norm() <= snap || (x - b).norm() <= snap {
                        continue;
                    }
                    ts.push((t, x));
                    splits.push((s, x));
                }
            }
            ts.sort_by(|x, y| x.0.total_cmp(&y.0));
            for w in ts.windows(2) {
                let (p, q) = (w[0].1, w[1].1);
                if (q - p).norm() <= tol {
                    continue;
                }
                let mid = (p + q) * 0.5;
                if outline.winding_inside(mid) && outline.boundary_distance(mid) > snap {
                    pieces.push((p, q));
                    any_inside = true;
                }
            }
        }
        let region_holds_ply_point = outline.points().iter().any(|&p| region.contains(p, tol));
        if !any_inside && !region_holds_ply_point {
            return Err(MeshError::RegionOutside(r));
        }
    }
    for mut splits in outline_splits {
        splits.sort_by(|x, y| x.0.total_cmp(&y.0));
        for w in splits.windows(2) {
            let (p, q) = (w[0].1, w[1].1);
            if (q - p).norm() > tol {
                pieces.push((p, q));
            }
        }
    }

    // Meshing happens in a frame shifted to positive coordinates (a run-away refinement was first
    // seen on inputs straddling an axis; the pre-split constraint edges, since removed, were the
    // likelier cause). Input points keep their exact coordinates.
    let (lo, hi) = outline.bounds();
    let shift = Point2::new(outline.size() - lo.x, outline.size() - lo.y);
    // Ruppert refinement may not terminate near small input angles: fall back to weaker angle
    // limits (area refinement still applies) rather than fail. Last resort: constraint edges
    // pre-split to the target length and kept, area refinement only (lower quality next to the
    // small input angle, but it terminates).
    let attempts: Vec<(f64, bool)> = [options.min_angle_deg, 20.0, 10.0, 0.0]
        .into_iter()
        .filter(|&a| a <= options.min_angle_deg)
        .map(|a| (a, false))
        .chain([(0.0, true)])
        .collect();
    // First the outline as the triangulation's hull; should that leave the boundary under-refined
    // (see `Extracted::sound`), again inside a frame a few edge lengths outside the outline,
    // whose triangles are dropped: a boundary vertex a rounding error inside the line of its
    // neighbours (a region's crossing on a slanted outline edge, collinear input points) leaves
    // a sliver triangle between the hull and the outline that the refinement chases, and
    // boundary edges many times the target length stay unsplit. Inside the frame the outline
    // is never the hull.
    let margin = 3.0 * h;
    let corners = [
        Point2::new(lo.x - margin, lo.y - margin),
        Point2::new(hi.x + margin, lo.y - margin),
        Point2::new(hi.x + margin, hi.y + margin),
        Point2::new(lo.x - margin, hi.y + margin),
    ];
    let frame_area = (hi.x - lo.x + 2.0 * margin) * (hi.y - lo.y + 2.0 * margin) - outline.area();
    let mut framed = pieces.clone();
    framed.extend((0..4).map(|k| (corners[k], corners[(k + 1) % 4])));
    let budget_for = |extra_area: f64| {
        (estimate + (extra_area / tri_area * 0.5) as usize)
            .saturating_mul(4)
            .saturating_add(10_000)
            .min(options.max_vertices.saturating_mul(2))
    };
    let mut built = None;
    let mut last_budget = 0;
    let mut unsound = false;
    let ladders = [
        (&pieces, budget_for(0.0), false),
        (&framed, budget_for(frame_area), true),
    ];
    'ladders: for (pieces, budget, in_frame) in ladders {
        last_budget = budget;
        for &(angle, keep) in &attempts {
            let (cdt, originals, complete) =
                triangulate(pieces, h, tol, shift, angle, tri_area, budget, keep)?;
            if !complete {
                continue;
            }
            let extracted = extract(&cdt, &originals, outline, shift, tol);
            if extracted.sound(in_frame, h) {
                built = Some(extracted);
                break 'ladders;
            }
            unsound = true;
            if !in_frame {
                // Unsound: the frame's ladder, not weaker angle limits.
                break;
            }
        }
    }
    let Some(Extracted {
        rest,
        triangles,
        pinned,
        ..
    }) = built
    else {
        if unsound {
            return Err(MeshError::Triangulation(format!(
                "the refinement at edge length {h} m left flat triangles or vertices off the \
                 mesh on the outline; try another edge length"
            )));
        }
        return Err(MeshError::TooManyVertices {
            edge_length_m: h,
            estimate: last_budget,
            limit: options.max_vertices,
        });
    };
    if rest.len() > options.max_vertices {
        return Err(MeshError::TooManyVertices {
            edge_length_m: h,
            estimate: rest.len(),
            limit: options.max_vertices,
        });
    }
    let mut mesh = PlyMesh { rest, triangles };
    smooth(&mut mesh, &pinned, options.smoothing_passes);
    Ok(mesh)
}

/// The ply's share of a refined triangulation.
struct Extracted {
    rest: Vec<Point2>,
    triangles: Vec<[usize; 3]>,
    /// Vertices on constraint edges (outline, region boundaries) or on the mesh boundary:
    /// smoothing never moves them.
    pinned: Vec<bool>,
    /// Triangulation vertices inside the outline that no ply triangle uses.
    stray_inside: usize,
    /// Triangulation vertices on the outline (within round-off, outside it) that no ply
    /// triangle uses: split points of an outline edge that fell outside it.
    stray_on: usize,
}

impl Extracted {
    /// Whether this is a mesh of the ply: no flat triangle, no unused vertex inside the outline,
    /// and unless `in_frame` also no unused vertex on the outline and no boundary edge longer
    /// than 2 `h` (a 25° mesh of triangles ≤ 1.25× the target area rarely has one; seen up to
    /// 21 h) — what the refinement leaves when it chased a sliver between the hull and the
    /// outline (split points that fell outside the hull). Inside the frame a split point that
    /// fell a rounding error outside the outline lies in the frame's triangles and the ply's
    /// boundary is refined all the same, while the weaker angle limits may leave long boundary
    /// edges next to a small input angle. An unsound plain mesh is made again inside the frame.
    fn sound(&self, in_frame: bool, h: f64) -> bool {
        if self.stray_inside > 0 || self.triangles.is_empty() {
            return false;
        }
        // A flat triangle (height under 1e-6 of its longest edge): the sliver itself, its
        // points on one boundary line a rounding error apart.
        let flat = self.triangles.iter().any(|t| {
            let [a, b, c] = t.map(|k| self.rest[k]);
            let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
            (b - a).perp(&(c - a)).abs() < 1e-6 * longest * longest
        });
        if flat {
            return false;
        }
        if in_frame {
            return true;
        }
        self.stray_on == 0
            && boundary_edges(&self.triangles)
                .iter()
                .all(|&(a, b)| (self.rest[a] - self.rest[b]).norm() <= 2.0 * h)
    }
}

/// The edges (vertex pairs, smaller first) that only one triangle uses.
fn boundary_edges(triangles: &[[usize; 3]]) -> Vec<(usize, usize)> {
    let mut uses: HashMap<(usize, usize), u32> = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    uses.into_iter()
        .filter(|&(_, c)| c == 1)
        .map(|(e, _)| e)
        .collect()
}

/// The triangles of `cdt` inside `outline` (centroid test), with the exact input coordinates of
/// the inserted points (`originals`) and the others shifted back by `shift`.
fn extract(
    cdt: &Cdt,
    originals: &HashMap<usize, Point2>,
    outline: &Polygon,
    shift: Point2,
    tol: f64,
) -> Extracted {
    let position = |id: usize, p: SPoint<f64>| {
        originals
            .get(&id)
            .copied()
            .unwrap_or_else(|| Point2::new(p.x - shift.x, p.y - shift.y))
    };
    let mut index: HashMap<usize, usize> = HashMap::new();
    let mut rest = Vec::new();
    let mut triangles = Vec::new();
    for face in cdt.inner_faces() {
        let vs = face.vertices();
        let ps: [Point2; 3] =
            std::array::from_fn(|k| position(vs[k].fix().index(), vs[k].position()));
        let centroid = (ps[0] + ps[1] + ps[2]) / 3.0;
        if !outline.winding_inside(centroid) {
            continue;
        }
        let mut tri = [0usize; 3];
        for (k, v) in vs.iter().enumerate() {
            let id = v.fix().index();
            tri[k] = *index.entry(id).or_insert_with(|| {
                rest.push(ps[k]);
                rest.len() - 1
            });
        }
        let area = (ps[1] - ps[0]).perp(&(ps[2] - ps[0]));
        if area < 0.0 {
            tri.swap(1, 2);
        }
        triangles.push(tri);
    }
    let (mut stray_inside, mut stray_on) = (0, 0);
    for v in cdt.vertices() {
        if index.contains_key(&v.fix().index()) {
            continue;
        }
        let p = position(v.fix().index(), v.position());
        if outline.winding_inside(p) {
            stray_inside += 1;
        } else if outline.boundary_distance(p) <= tol {
            stray_on += 1;
        }
    }
    let pinned_ids: std::collections::HashSet<usize> = cdt
        .undirected_edges()
        .filter(|e| e.is_constraint_edge())
        .flat_map(|e| e.vertices().map(|v| v.fix().index()))
        .collect();
    let mut pinned = vec![false; rest.len()];
    for (id, &i) in &index {
        pinned[i] = pinned_ids.contains(id);
    }
    // And every vertex on the mesh's own boundary, constraint edge or not.
    for (a, b) in boundary_edges(&triangles) {
        pinned[a] = true;
        pinned[b] = true;
    }
    Extracted {
        rest,
        triangles,
        pinned,
        stray_inside,
        stray_on,
    }
}

/// How close to the outline (m) a region's point is taken to lie on it.
const SNAP_M: f64 = 1e-6;

/// `p`, or the nearest point of `outline`'s boundary when that is within `snap` (an outline
/// vertex itself when `p` is within `snap` of one); with the outline edge and the parameter along
/// it where the point was put on an edge's interior.
fn snapped_onto(outline: &Polygon, p: Point2, snap: f64) -> (Point2, Option<(usize, f64)>) {
    if let Some(&v) = outline.points().iter().find(|&&v| (v - p).norm() <= snap) {
        return (v, None);
    }
    let mut best = (snap, p, None);
    for j in 0..outline.len() {
        let (a, b) = outline.edge(j);
        let d = b - a;
        let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        let mut q = a + d * t;
        // On an axis-parallel edge: its constant coordinate, and p's other one, exactly.
        if a.x == b.x {
            q = Point2::new(a.x, p.y.clamp(a.y.min(b.y), a.y.max(b.y)));
        }
        if a.y == b.y {
            q = Point2::new(p.x.clamp(a.x.min(b.x), a.x.max(b.x)), a.y);
        }
        let dist = (q - p).norm();
        if dist <= best.0 {
            best = (dist, q, Some((j, t)));
        }
    }
    (best.1, best.2)
}

/// The crossing of segment a–b (a region's edge, at parameter `t`) with c–d (the outline's, at
/// `s`), as exactly as the inputs allow: an endpoint where the crossing is one, and on an
/// axis-parallel segment its constant coordinate exactly. Computed along either segment the point
/// is off the other by round-off; a boundary bent by a rounding error leaves a sliver outside it
/// that the refinement chases (see `mesh_ply`), and an axis-parallel region line stays straight.
fn crossing(a: Point2, b: Point2, c: Point2, d: Point2, t: f64, s: f64) -> Point2 {
    let exact = [(s, 0.0, c), (s, 1.0, d), (t, 0.0, a), (t, 1.0, b)];
    if let Some(&(_, _, p)) = exact.iter().find(|(u, at, _)| u == at) {
        return p;
    }
    let mut p = c + (d - c) * s;
    for (e, f) in [(c, d), (a, b)] {
        if e.x == f.x {
            p.x = e.x;
        }
        if e.y == f.y {
            p.y = e.y;
        }
    }
    p
}

/// Centroidal smoothing: each free vertex moves to the area-weighted centroid of its triangles'
/// centroids, unless that would invert or badly shrink a triangle. Makes the refined mesh closer
/// to equilateral, which the bending energy is exact on.
fn smooth(mesh: &mut PlyMesh, pinned: &[bool], passes: usize) {
    let n = mesh.vertex_count();
    let mut star: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for &v in tri {
            star[v].push(t);
        }
    }
    let area = |m: &PlyMesh, t: usize, v: usize, p: Point2| {
        let tri = m.triangles[t];
        let q = |k: usize| if tri[k] == v { p } else { m.rest[tri[k]] };
        0.5 * (q(1) - q(0)).perp(&(q(2) - q(0)))
    };
    for _ in 0..passes {
        for v in 0..n {
            if pinned[v] || star[v].is_empty() {
                continue;
            }
            let (mut num, mut den) = (Point2::zeros(), 0.0);
            for &t in &star[v] {
                let tri = mesh.triangles[t];
                let a = mesh.triangle_area(t);
                let c = (mesh.rest[tri[0]] + mesh.rest[tri[1]] + mesh.rest[tri[2]]) / 3.0;
                num += c * a;
                den += a;
            }
            if den <= 0.0 {
                continue;
            }
            let target = num / den;
            let ok = star[v].iter().all(|&t| {
                area(mesh, t, v, target)
                    > 0.2 * mesh.triangle_area(t).min(den / star[v].len() as f64)
            });
            if ok {
                mesh.rest[v] = target;
            }
        }
    }
}

type Cdt = ConstrainedDelaunayTriangulation<SPoint<f64>>;

/// Inserts the constraint pieces (points within `tol` merged; with `keep_constraints` split to
/// ≤ h first and not split by the refinement) into a CDT in
/// the frame shifted by `shift` and refines it; returns the CDT, the exact input coordinates of
/// the inserted points, and whether the refinement completed within `budget` extra vertices.
#[allow(clippy::too_many_arguments)]
fn triangulate(
    pieces: &[(Point2, Point2)],
    h: f64,
    tol: f64,
    shift: Point2,
    angle_deg: f64,
    tri_area: f64,
    budget: usize,
    keep_constraints: bool,
) -> Result<(Cdt, HashMap<usize, Point2>, bool), MeshError> {
    let mut cdt: ConstrainedDelaunayTriangulation<SPoint<f64>> =
        ConstrainedDelaunayTriangulation::new();
    let err = |e: spade::InsertionError| MeshError::Triangulation(format!("{e:?}"));
    // Points closer than `tol` are one point (intersections computed twice differ by round-off, and
    // near-coincident points would make the refinement run away).
    let mut snapped: HashMap<(i64, i64), Vec<(Point2, spade::handles::FixedVertexHandle)>> =
        HashMap::new();
    let mut originals: HashMap<usize, Point2> = HashMap::new();
    let mut insert = |cdt: &mut ConstrainedDelaunayTriangulation<SPoint<f64>>, p: Point2| {
        let key = ((p.x / tol).round() as i64, (p.y / tol).round() as i64);
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(list) = snapped.get(&(key.0 + dx, key.1 + dy)) {
                    if let Some((_, hnd)) = list.iter().find(|(q, _)| (q - p).norm() <= tol) {
                        return Ok(*hnd);
                    }
                }
            }
        }
        let hnd = cdt
            .insert(SPoint::new(p.x + shift.x, p.y + shift.y))
            .map_err(err)?;
        snapped.entry(key).or_default().push((p, hnd));
        originals.insert(hnd.index(), p);
        Ok::<_, MeshError>(hnd)
    };
    // Pieces go in whole: the refinement splits them to the target size. (Subdividing them first
    // makes Ruppert's refinement run away next to small input angles.)
    for &(p, q) in pieces {
        let n = if keep_constraints {
            ((q - p).norm() / h).ceil().max(1.0) as usize
        } else {
            1
        };
        let mut prev = insert(&mut cdt, p)?;
        for k in 1..=n {
            let x = if k == n {
                q
            } else {
                p + (q - p) * (k as f64 / n as f64)
            };
            let next = insert(&mut cdt, x)?;
            if next != prev {
                cdt.add_constraint_and_split(prev, next, |v| v);
            }
            prev = next;
        }
    }

    let mut params = RefinementParameters::<f64>::new()
        .with_angle_limit(AngleLimit::from_deg(angle_deg))
        .with_max_allowed_area(tri_area * 1.25)
        .with_min_required_area(tri_area * 0.02)
        .with_max_additional_vertices(budget);
    if keep_constraints {
        params = params.keep_constraint_edges();
    }
    let result = cdt.refine(params);
    Ok((cdt, originals, result.refinement_complete))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(u0: f64, v0: f64, u1: f64, v1: f64) -> Polygon {
        Polygon::rectangle(u0, v0, u1, v1).unwrap()
    }

    #[test]
    fn rectangle_mesh_has_requested_edge_length_and_quality() {
        let outline = rect(0.0, 0.0, 1.0, 0.6);
        let mesh = mesh_ply(
            &outline,
            &[],
            &MeshOptions {
                edge_length_m: 0.05,
                ..Default::default()
            },
        )
        .unwrap();
        assert!((mesh.area() - 0.6).abs() < 1e-9, "area {}", mesh.area());
        let h = mesh.mean_edge_length();
        assert!(h > 0.035 && h < 0.06, "mean edge {h}");
        assert!(
            mesh.min_angle().to_degrees() > 20.0,
            "min angle {}",
            mesh.min_angle().to_degrees()
        );
        for t in 0..mesh.triangles.len() {
            assert!(mesh.triangle_area(t) > 0.0);
        }
    }

    #[test]
    fn region_boundaries_become_mesh_edges() {
        let outline = rect(-0.02, 0.0, 0.5, 0.05);
        // Clamp region sticks out of the ply; its edge u = 0 must be made of mesh edges.
        let clamp = rect(-0.03, -0.01, 0.0, 0.06);
        let zone = rect(0.2, 0.0, 0.3, 0.05);
        let mesh = mesh_ply(
            &outline,
            &[clamp.clone(), zone],
            &MeshOptions {
                edge_length_m: 0.01,
                ..Default::default()
            },
        )
        .unwrap();
        let on_line = |u: f64| mesh.rest.iter().filter(|p| (p.x - u).abs() < 1e-12).count();
        assert!(on_line(0.0) >= 6, "vertices on u = 0: {}", on_line(0.0));
        assert!(on_line(0.2) >= 6 && on_line(0.3) >= 6);
        // No triangle straddles u = 0 or u = 0.2.
        for &[a, b, c] in &mesh.triangles {
            for cut in [0.0, 0.2, 0.3] {
                let us = [mesh.rest[a].x, mesh.rest[b].x, mesh.rest[c].x];
                let below = us.iter().any(|&u| u < cut - 1e-12);
                let above = us.iter().any(|&u| u > cut + 1e-12);
                assert!(!(below && above), "triangle crosses u = {cut}");
            }
        }
        assert!((mesh.area() - 0.52 * 0.05).abs() < 1e-9);
    }

    #[test]
    fn non_convex_outline_is_meshed_inside_only() {
        let outline = Polygon::new(vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.5, 1.0),
            Point2::new(0.5, 0.5),
            Point2::new(0.0, 0.5),
        ])
        .unwrap();
        let mesh = mesh_ply(
            &outline,
            &[],
            &MeshOptions {
                edge_length_m: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        assert!((mesh.area() - 0.75).abs() < 1e-9, "area {}", mesh.area());
    }

    #[test]
    fn oversized_meshes_and_bad_lengths_are_refused() {
        let outline = rect(0.0, 0.0, 10.0, 10.0);
        let e = mesh_ply(
            &outline,
            &[],
            &MeshOptions {
                edge_length_m: 1e-4,
                ..Default::default()
            },
        );
        assert!(matches!(e, Err(MeshError::TooManyVertices { .. })));
        let e = mesh_ply(
            &outline,
            &[],
            &MeshOptions {
                edge_length_m: -1.0,
                ..Default::default()
            },
        );
        assert!(matches!(e, Err(MeshError::EdgeLength(_))));
        let far = rect(20.0, 20.0, 21.0, 21.0);
        let e = mesh_ply(
            &outline,
            &[far],
            &MeshOptions {
                edge_length_m: 1.0,
                ..Default::default()
            },
        );
        assert_eq!(e, Err(MeshError::RegionOutside(0)));
    }

    /// Deterministic pseudo-random numbers in [0, 1) (xorshift from `seed`).
    fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 1_000_000) as f64 / 1_000_000.0
        }
    }

    /// Deterministic pseudo-random star-shaped outlines with random rectangular regions: the mesh
    /// covers exactly the outline, every triangle has positive area, and region edges are kept.
    #[test]
    fn random_star_outlines_mesh_exactly() {
        let mut rnd = uniform(12345);
        for case in 0..25 {
            let k = 5 + (rnd() * 12.0) as usize;
            let (cx, cy) = (rnd() - 0.5, rnd() - 0.5);
            let pts: Vec<Point2> = (0..k)
                .map(|i| {
                    let a = std::f64::consts::TAU * (i as f64 + 0.3 * rnd()) / k as f64;
                    let r = 0.3 + 0.5 * rnd();
                    Point2::new(cx + r * a.cos(), cy + r * a.sin())
                })
                .collect();
            let outline = Polygon::new(pts).unwrap();
            let (u0, v0) = (cx - 0.2 + 0.2 * rnd(), cy - 0.2 + 0.2 * rnd());
            let region = rect(u0, v0, u0 + 0.1 + 0.3 * rnd(), v0 + 0.1 + 0.3 * rnd());
            let h = 0.03 + 0.05 * rnd();
            let mesh = mesh_ply(
                &outline,
                &[region],
                &MeshOptions {
                    edge_length_m: h,
                    ..Default::default()
                },
            )
            .unwrap_or_else(|e| panic!("case {case}: {e}"));
            assert!(
                (mesh.area() - outline.area()).abs() < 1e-9 * outline.area(),
                "case {case}: area"
            );
            for t in 0..mesh.triangles.len() {
                assert!(mesh.triangle_area(t) > 0.0, "case {case}: triangle {t}");
            }
            mesh.edge_topology().unwrap();
        }
    }

    /// The longest boundary edge of `mesh` (m) and its smallest triangle height over longest
    /// edge (dimensionless).
    fn boundary_and_flatness(mesh: &PlyMesh) -> (f64, f64) {
        let longest = boundary_edges(&mesh.triangles)
            .iter()
            .map(|&(a, b)| (mesh.rest[a] - mesh.rest[b]).norm())
            .fold(0.0, f64::max);
        let flatness = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|k| mesh.rest[k]);
                let l = (b - a).norm().max((c - b).norm()).max((a - c).norm());
                (b - a).perp(&(c - a)).abs() / (l * l)
            })
            .fold(f64::INFINITY, f64::min);
        (longest, flatness)
    }

    /// Found with `layup simulate` (a Peirce cantilever read 30.9° instead of 41.5°): a clamp
    /// band crossing a strip's long edges put the crossing a rounding error off the outline's
    /// line, and the refinement, chasing the sliver between hull and outline, left the 0.35 m
    /// long edge whole (73 vertices instead of ~250).
    #[test]
    fn a_region_crossing_leaves_the_outline_edge_straight_and_refined() {
        let (l, w) = (0.35385862525565803, 0.054172951240884754);
        let outline = rect(-0.03, 0.0, l, w);
        let clamp = rect(-0.04, -0.01, 0.0, w + 0.01);
        let h = 0.011795287508521934;
        let mesh = mesh_ply(
            &outline,
            &[clamp],
            &MeshOptions {
                edge_length_m: h,
                ..Default::default()
            },
        )
        .unwrap();
        let (longest, flatness) = boundary_and_flatness(&mesh);
        assert!(longest <= 2.0 * h, "boundary edge {longest} m, h = {h} m");
        assert!(flatness > 0.1, "flattest triangle {flatness}");
        let top = mesh.rest.iter().filter(|p| (p.y - w).abs() < 1e-12).count();
        assert!(
            top as f64 >= (l + 0.03) / h,
            "{top} vertices on the top edge"
        );
    }

    /// Rotated rectangles, trapezoids and L shapes with a clamp band and a zone band across
    /// them: every boundary edge within 2 h (the sliver failure left them up to 21 h), no flat
    /// triangle, the area exact, on meshes of 100–1,500 vertices.
    #[test]
    fn slanted_outlines_crossed_by_regions_mesh_to_the_edge_length() {
        let mut rnd = uniform(99);
        for case in 0..40 {
            let (l, w) = (0.2 + 0.6 * rnd(), 0.05 + 0.3 * rnd());
            let pts: Vec<Point2> = match case % 3 {
                0 => {
                    let a = 3.0 * rnd();
                    let (c, s) = (a.cos(), a.sin());
                    [(0.0, 0.0), (l, 0.0), (l, w), (0.0, w)]
                        .iter()
                        .map(|&(x, y)| Point2::new(c * x - s * y + 0.3, s * x + c * y - 0.2))
                        .collect()
                }
                1 => {
                    let d = 0.3 * l * rnd();
                    vec![
                        Point2::new(0.0, 0.0),
                        Point2::new(l, 0.0),
                        Point2::new(l - d, w),
                        Point2::new(0.5 * d, w),
                    ]
                }
                _ => vec![
                    Point2::new(0.0, 0.0),
                    Point2::new(l, 0.0),
                    Point2::new(l, 0.5 * w),
                    Point2::new(0.5 * l, 0.5 * w),
                    Point2::new(0.5 * l, w),
                    Point2::new(0.0, w),
                ],
            };
            let outline = Polygon::new(pts).unwrap();
            let (lo, hi) = outline.bounds();
            let cx = lo.x + (0.05 + 0.25 * rnd()) * (hi.x - lo.x);
            let clamp = Polygon::new(vec![
                Point2::new(lo.x - 0.05, lo.y - 0.05),
                Point2::new(cx, lo.y - 0.05),
                Point2::new(cx + 0.1 * rnd() - 0.05, hi.y + 0.05),
                Point2::new(lo.x - 0.05, hi.y + 0.05),
            ])
            .unwrap();
            let zy = lo.y + (0.2 + 0.6 * rnd()) * (hi.y - lo.y);
            let zone = Polygon::new(vec![
                Point2::new(lo.x - 0.05, lo.y - 0.05),
                Point2::new(hi.x + 0.05, lo.y - 0.05),
                Point2::new(hi.x + 0.05, zy),
                Point2::new(lo.x - 0.05, zy + 0.04 * rnd() - 0.02),
            ])
            .unwrap();
            let h = (0.01 + 0.03 * rnd()).min(0.3 * (hi.y - lo.y).min(hi.x - lo.x));
            let mesh = mesh_ply(
                &outline,
                &[clamp, zone],
                &MeshOptions {
                    edge_length_m: h,
                    ..Default::default()
                },
            )
            .unwrap_or_else(|e| panic!("case {case}: {e}"));
            let (longest, flatness) = boundary_and_flatness(&mesh);
            assert!(
                longest <= 2.0 * h,
                "case {case}: boundary edge {:.2} h",
                longest / h
            );
            assert!(
                flatness > 1e-3,
                "case {case}: flattest triangle {flatness:e}"
            );
            assert!(
                (mesh.area() - outline.area()).abs() < 1e-9 * outline.area(),
                "case {case}: area"
            );
        }
    }

    /// Zones given to six decimals on a rotated ply (a job as an MES writes it): their corners
    /// on the outline's slanted edges lie up to 0.5 µm off them (zones are accepted up to 1 µm
    /// outside). Put on the outline, the ply meshes (it failed with flat triangles along the
    /// edge), the boundary is refined to the edge length and every triangle is a real one.
    #[test]
    fn zone_corners_a_rounding_off_the_outline_are_put_on_it() {
        let poly = |v: &[[f64; 2]]| {
            Polygon::new(v.iter().map(|p| Point2::new(p[0], p[1])).collect()).unwrap()
        };
        let outline = poly(&[
            [0.0, 0.0],
            [0.438052, 0.118304],
            [0.330669, 0.515917],
            [-0.107382, 0.397613],
        ]);
        let zones = [
            poly(&[
                [0.0, 0.0],
                [0.146017, 0.039435],
                [0.038635, 0.437048],
                [-0.107382, 0.397613],
            ]),
            poly(&[
                [0.146017, 0.039435],
                [0.292035, 0.078869],
                [0.184652, 0.476482],
                [0.038635, 0.437048],
            ]),
            poly(&[
                [0.292035, 0.078869],
                [0.438052, 0.118304],
                [0.330669, 0.515917],
                [0.184652, 0.476482],
            ]),
        ];
        let h = 0.05;
        let mesh = mesh_ply(
            &outline,
            &zones,
            &MeshOptions {
                edge_length_m: h,
                ..Default::default()
            },
        )
        .unwrap();
        let (longest, flatness) = boundary_and_flatness(&mesh);
        assert!(longest <= 2.0 * h, "boundary edge {longest} m");
        assert!(flatness > 1e-2, "flattest triangle {flatness:e}");
        assert!((mesh.area() - outline.area()).abs() < 1e-6 * outline.area());
        // The zone boundaries inside the ply are mesh edges: each interior corner of a zone
        // boundary on the outline is a mesh vertex.
        for z in &zones[1..] {
            let p = z.points()[0];
            assert!(
                mesh.rest.iter().any(|q| (q - p).norm() < 1e-6),
                "zone corner {p:?} is not a vertex"
            );
        }
    }
}
