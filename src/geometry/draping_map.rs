//! The draping map: for every ply vertex, its target position on the mold once draped. Either
//! computed by fishnet draping, or interpolated from samples (u, v) → (x, y, z) exported by
//! draping software (linear on their Delaunay triangulation, then onto the mold).

use spade::{DelaunayTriangulation, Point2 as SPoint, Triangulation};

use super::fishnet::{DrapeError, Fishnet, FishnetParams};
use super::mold_query::MoldQuery;
use super::{PlyMesh, Point2, Point3};

/// Where the draping map comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum DrapingSource {
    /// Kinematic draping from a seed point and a warp direction.
    Fishnet(FishnetParams),
    /// Supplied samples: ply points (u, v) (m) and where they land (x, y, z) (m).
    Samples { uv: Vec<Point2>, xyz: Vec<Point3> },
}

/// Per-vertex draped targets of a ply mesh.
#[derive(Clone, Debug)]
pub struct DrapingMap {
    /// Target of every ply vertex on the mold (m).
    pub targets: Vec<Point3>,
    /// Fishnet shear angle (rad) of the net cell each vertex lies in; zeros for supplied samples.
    pub shear_rad: Vec<f64>,
    /// The draped net, when computed by fishnet draping.
    pub net: Option<Fishnet>,
}

impl DrapingMap {
    /// Largest |shear| (rad) over the ply.
    pub fn max_shear_rad(&self) -> f64 {
        self.shear_rad.iter().fold(0.0, |a, s| a.max(s.abs()))
    }

    /// Largest relative length change of a ply mesh edge between rest and draped targets.
    pub fn max_edge_strain(&self, mesh: &PlyMesh) -> f64 {
        let mut worst: f64 = 0.0;
        for t in &mesh.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let l0 = (mesh.rest[a] - mesh.rest[b]).norm();
                let l = (self.targets[a] - self.targets[b]).norm();
                worst = worst.max((l / l0 - 1.0).abs());
            }
        }
        worst
    }
}

/// Why a supplied sample set cannot be used.
fn outside(uv: &Point2) -> DrapeError {
    DrapeError::OffMold { u: uv.x, v: uv.y }
}

/// Computes the draping map of `mesh` on the mold.
pub fn drape_ply(
    mesh: &PlyMesh,
    mold: &MoldQuery,
    source: &DrapingSource,
) -> Result<DrapingMap, DrapeError> {
    match source {
        DrapingSource::Fishnet(params) => {
            let c = params.cell_m;
            if !(c.is_finite() && c > 0.0) {
                return Err(DrapeError::BadCell);
            }
            // The index box that covers every ply vertex, one cell of margin.
            let (s, co) = params.warp_angle_rad.sin_cos();
            let (warp, weft) = (Point2::new(co, s), Point2::new(-s, co));
            let (mut i0, mut i1, mut j0, mut j1) = (0i32, 0i32, 0i32, 0i32);
            for r in &mesh.rest {
                let d = r - params.seed_ply;
                let (a, b) = (d.dot(&warp) / c, d.dot(&weft) / c);
                if !(a.abs() < 1e6 && b.abs() < 1e6) {
                    return Err(DrapeError::TooLarge {
                        nodes: usize::MAX,
                        limit: 4_000_000,
                    });
                }
                i0 = i0.min(a.floor() as i32 - 1);
                i1 = i1.max(a.ceil() as i32 + 1);
                j0 = j0.min(b.floor() as i32 - 1);
                j1 = j1.max(b.ceil() as i32 + 1);
            }
            let net = Fishnet::drape(mold, params, (i0, i1), (j0, j1))?;
            let mut targets = Vec::with_capacity(mesh.rest.len());
            let mut shear = Vec::with_capacity(mesh.rest.len());
            for r in &mesh.rest {
                let (x, g) = net.map_point(mold, r)?;
                targets.push(x);
                shear.push(g);
            }
            Ok(DrapingMap {
                targets,
                shear_rad: shear,
                net: Some(net),
            })
        }
        DrapingSource::Samples { uv, xyz } => {
            let mut dt: DelaunayTriangulation<SPoint<f64>> = DelaunayTriangulation::new();
            let mut handles = Vec::with_capacity(uv.len());
            for p in uv {
                let h = dt.insert(SPoint::new(p.x, p.y)).map_err(|_| outside(p))?;
                handles.push(h);
            }
            // Map each spade vertex back to its sample (duplicates keep the first).
            let mut sample_of = vec![usize::MAX; dt.num_vertices()];
            for (k, h) in handles.iter().enumerate() {
                if sample_of[h.index()] == usize::MAX {
                    sample_of[h.index()] = k;
                }
            }
            let mut targets = Vec::with_capacity(mesh.rest.len());
            for r in &mesh.rest {
                let q = SPoint::new(r.x, r.y);
                let x = match dt.locate(q) {
                    spade::PositionInTriangulation::OnFace(f) => {
                        let f = dt.face(f);
                        let [a, b, c] = f.vertices();
                        let pa = a.position();
                        let pb = b.position();
                        let pc = c.position();
                        let det = (pb.x - pa.x) * (pc.y - pa.y) - (pc.x - pa.x) * (pb.y - pa.y);
                        let l1 = ((pb.x - q.x) * (pc.y - q.y) - (pc.x - q.x) * (pb.y - q.y)) / det;
                        let l2 = ((pc.x - q.x) * (pa.y - q.y) - (pa.x - q.x) * (pc.y - q.y)) / det;
                        let l3 = 1.0 - l1 - l2;
                        xyz[sample_of[a.index()]] * l1
                            + xyz[sample_of[b.index()]] * l2
                            + xyz[sample_of[c.index()]] * l3
                    }
                    spade::PositionInTriangulation::OnVertex(v) => xyz[sample_of[v.index()]],
                    spade::PositionInTriangulation::OnEdge(e) => {
                        let e = dt.directed_edge(e);
                        let (a, b) = (e.from(), e.to());
                        let (pa, pb) = (a.position(), b.position());
                        let d = (pb.x - pa.x, pb.y - pa.y);
                        let t = ((q.x - pa.x) * d.0 + (q.y - pa.y) * d.1) / (d.0 * d.0 + d.1 * d.1);
                        xyz[sample_of[a.index()]] * (1.0 - t) + xyz[sample_of[b.index()]] * t
                    }
                    _ => return Err(outside(r)),
                };
                targets.push(mold.closest(&x).point);
            }
            Ok(DrapingMap {
                shear_rad: vec![0.0; targets.len()],
                targets,
                net: None,
            })
        }
    }
}
