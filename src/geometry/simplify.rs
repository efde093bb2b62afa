//! A triangle mesh thinned to a triangle budget by vertex clustering (Rossignac & Borrel 1993):
//! the vertices are binned into cubic cells of one size, each cell's vertices become their mean,
//! and the triangles whose corners fall into fewer than three cells, or repeat a kept one, go.
//! The cell is grown until the budget holds. For looking at a mold (previews, the web page), not
//! for planning: the planner always reads the full mesh.

use std::collections::HashMap;

use super::Point3;

/// A thinned mesh and what was done to it.
#[derive(Clone, Debug, PartialEq)]
pub struct Simplified {
    pub vertices: Vec<Point3>,
    pub triangles: Vec<[usize; 3]>,
    /// Edge of the cubic cells the vertices were merged in (m); 0 when the mesh was within the
    /// budget and is returned as it was.
    pub cell_m: f64,
}

/// `vertices` (m) and `triangles` with at most `max_triangles` triangles: unchanged when they
/// are within it, else clustered on the finest grid of cubic cells that keeps the budget (each
/// vertex moves at most a cell's diagonal, √3 · `cell_m`; each kept triangle keeps its winding).
/// A budget too small for the mesh's shape may leave no triangle at all.
pub fn simplify(vertices: &[Point3], triangles: &[[usize; 3]], max_triangles: usize) -> Simplified {
    if triangles.len() <= max_triangles || vertices.is_empty() {
        return Simplified {
            vertices: vertices.to_vec(),
            triangles: triangles.to_vec(),
            cell_m: 0.0,
        };
    }
    let (lo, hi) = vertices.iter().fold(
        (
            Point3::repeat(f64::INFINITY),
            Point3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), v| (lo.inf(v), hi.sup(v)),
    );
    let extent = (hi - lo).max();
    // A surface across r × r cells keeps about 2 r² triangles: start there, then coarsen.
    let at = |cells: usize| {
        let cell = if extent > 0.0 {
            extent / cells as f64
        } else {
            1.0
        };
        cluster(vertices, triangles, lo, hi, cell)
    };
    // Coarsen by a fifth until the budget holds, then bisect between that grid and the finer
    // one that did not (the count grows with the cells, closely if not strictly).
    let mut finer = None;
    let mut cells = ((max_triangles as f64 / 2.0).sqrt().ceil() as usize).max(1);
    let mut best = loop {
        let out = at(cells);
        if out.triangles.len() <= max_triangles || cells == 1 {
            break (cells, out);
        }
        finer = Some(cells);
        cells = (cells * 4 / 5).min(cells - 1).max(1);
    };
    if let Some(mut over) = finer {
        while over - best.0 > 1 {
            let mid = (best.0 + over) / 2;
            let out = at(mid);
            if out.triangles.len() <= max_triangles {
                best = (mid, out);
            } else {
                over = mid;
            }
        }
    }
    best.1
}

/// One clustering with cubic cells of edge `cell` (m) from the corner `lo`.
fn cluster(
    vertices: &[Point3],
    triangles: &[[usize; 3]],
    lo: Point3,
    hi: Point3,
    cell: f64,
) -> Simplified {
    // Cells per axis; the mesh's far faces land in the last cell, not one past it.
    let last = (hi - lo).map(|e| ((e / cell - 1e-9).ceil() as i64 - 1).max(0));
    let key = |v: &Point3| {
        let c = (v - lo) / cell;
        [0, 1, 2].map(|k| (c[k].floor() as i64).clamp(0, last[k]))
    };
    let mut index: HashMap<[i64; 3], usize> = HashMap::new();
    let mut sums: Vec<(Point3, usize)> = Vec::new();
    let mut of: Vec<Option<usize>> = vec![None; vertices.len()];
    for t in triangles {
        for &i in t {
            if of[i].is_some() {
                continue;
            }
            let k = *index.entry(key(&vertices[i])).or_insert_with(|| {
                sums.push((Point3::zeros(), 0));
                sums.len() - 1
            });
            sums[k].0 += vertices[i];
            sums[k].1 += 1;
            of[i] = Some(k);
        }
    }
    let mut seen = std::collections::HashSet::new();
    let mut kept = Vec::new();
    for t in triangles {
        let c = t.map(|i| of[i].expect("every corner was binned"));
        if c[0] == c[1] || c[1] == c[2] || c[0] == c[2] {
            continue;
        }
        let mut sorted = c;
        sorted.sort_unstable();
        if seen.insert(sorted) {
            kept.push(c);
        }
    }
    // Only the clusters a kept triangle uses, renumbered in order of first use.
    let mut renumber = vec![usize::MAX; sums.len()];
    let mut out = Vec::new();
    for t in kept.iter_mut() {
        for c in t.iter_mut() {
            if renumber[*c] == usize::MAX {
                renumber[*c] = out.len();
                let (sum, n) = sums[*c];
                out.push(sum / n as f64);
            }
            *c = renumber[*c];
        }
    }
    Simplified {
        vertices: out,
        triangles: kept,
        cell_m: cell,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An n × n grid of squares over [0, a]² at height z, two triangles each, wound up.
    fn grid(n: usize, a: f64, z: f64) -> (Vec<Point3>, Vec<[usize; 3]>) {
        let id = |i: usize, j: usize| i * (n + 1) + j;
        let v = (0..=n)
            .flat_map(|i| {
                (0..=n)
                    .map(move |j| Point3::new(a * i as f64 / n as f64, a * j as f64 / n as f64, z))
            })
            .collect();
        let t = (0..n)
            .flat_map(|i| {
                (0..n).flat_map(move |j| {
                    [
                        [id(i, j), id(i + 1, j), id(i + 1, j + 1)],
                        [id(i, j), id(i + 1, j + 1), id(i, j + 1)],
                    ]
                })
            })
            .collect();
        (v, t)
    }

    fn area_and_up(v: &[Point3], t: &[[usize; 3]]) -> (f64, usize) {
        let mut area = 0.0;
        let mut up = 0;
        for f in t {
            let n = (v[f[1]] - v[f[0]]).cross(&(v[f[2]] - v[f[0]]));
            area += n.norm() / 2.0;
            up += usize::from(n.z > 0.0);
        }
        (area, up)
    }

    #[test]
    fn a_mesh_within_the_budget_comes_back_as_it_was() {
        let (v, t) = grid(10, 1.0, 0.0);
        let s = simplify(&v, &t, 200);
        assert_eq!((s.vertices, s.triangles, s.cell_m), (v, t, 0.0));
    }

    /// A flat 200 × 200 grid (80,000 triangles) thinned to 2,000: within the budget, still the
    /// whole square (area 1 m² to within a cell's strip along the edges) on its plane, every
    /// triangle still facing up.
    #[test]
    fn a_fine_flat_grid_keeps_its_plane_area_and_winding() {
        let (v, t) = grid(200, 1.0, 0.25);
        let s = simplify(&v, &t, 2_000);
        assert!(s.triangles.len() <= 2_000, "{}", s.triangles.len());
        // The finest grid within the budget: close to it, not a fifth-step coarser.
        assert!(s.triangles.len() >= 1_600, "{}", s.triangles.len());
        assert!(s.vertices.iter().all(|p| (p.z - 0.25).abs() < 1e-12));
        let (area, up) = area_and_up(&s.vertices, &s.triangles);
        assert_eq!(up, s.triangles.len());
        // The cluster means pull the boundary in by at most half a cell on each side.
        let shrink = 1.0 - (1.0 - s.cell_m).powi(2);
        assert!(
            area <= 1.0 + 1e-12 && area >= 1.0 - shrink,
            "area {area}, cell {}",
            s.cell_m
        );
        // Every vertex is the mean of fine vertices of its cell: inside the square.
        assert!(
            s.vertices
                .iter()
                .all(|p| (0.0..=1.0).contains(&p.x) && (0.0..=1.0).contains(&p.y))
        );
    }

    /// A closed sphere (radius 0.3 m, 40,000 triangles) thinned to 3,000: each vertex within a
    /// cell's diagonal of the sphere, the surface still enclosing about its volume.
    #[test]
    fn a_fine_sphere_stays_near_its_surface() {
        let (nu, nv) = (200usize, 100usize);
        let r = 0.3;
        let mut v = vec![Point3::new(0.0, 0.0, r), Point3::new(0.0, 0.0, -r)];
        for i in 1..nv {
            let th = std::f64::consts::PI * i as f64 / nv as f64;
            for j in 0..nu {
                let ph = 2.0 * std::f64::consts::PI * j as f64 / nu as f64;
                v.push(Point3::new(
                    r * th.sin() * ph.cos(),
                    r * th.sin() * ph.sin(),
                    r * th.cos(),
                ));
            }
        }
        let ring = |i: usize, j: usize| 2 + (i - 1) * nu + j % nu;
        let mut t = Vec::new();
        for j in 0..nu {
            t.push([0, ring(1, j), ring(1, j + 1)]);
            t.push([1, ring(nv - 1, j + 1), ring(nv - 1, j)]);
        }
        for i in 1..nv - 1 {
            for j in 0..nu {
                t.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
                t.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
            }
        }
        let volume = |v: &[Point3], t: &[[usize; 3]]| {
            t.iter()
                .map(|f| v[f[0]].dot(&v[f[1]].cross(&v[f[2]])) / 6.0)
                .sum::<f64>()
        };
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!((volume(&v, &t) / exact - 1.0).abs() < 1e-3);
        let s = simplify(&v, &t, 3_000);
        assert!(
            s.triangles.len() <= 3_000 && s.triangles.len() > 2_000,
            "{}",
            s.triangles.len()
        );
        let reach = 3f64.sqrt() * s.cell_m;
        for p in &s.vertices {
            assert!(
                (p.norm() - r).abs() <= reach,
                "{} off the sphere, cell {}",
                p.norm() - r,
                s.cell_m
            );
        }
        // Outward winding kept: the enclosed volume stays positive and near the sphere's.
        let vol = volume(&s.vertices, &s.triangles);
        assert!((vol / exact - 1.0).abs() < 0.1, "{vol} vs {exact}");
    }

    #[test]
    fn a_budget_of_one_triangle_is_kept() {
        let (v, t) = grid(50, 2.0, 0.0);
        let s = simplify(&v, &t, 1);
        assert!(s.triangles.len() <= 1);
        for f in &s.triangles {
            assert!(f.iter().all(|&i| i < s.vertices.len()));
        }
    }
}
