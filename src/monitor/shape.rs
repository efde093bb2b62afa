//! The observed sheet: the archived (predicted) mesh moved onto the cloud. Each free vertex moves
//! along its predicted normal by the median normal offset of the cloud points near it; vertices
//! no sensor saw take the offsets of their seen neighbours (diffused over the mesh) or stay where
//! predicted. The same constraint code then judges the observed shape as it judged the predicted
//! one, so observed − archived compares like with like. Also the cloud-to-predicted-surface
//! deviation.

use rayon::prelude::*;

use super::cloud::{PointGrid, SheetCloud};
use crate::geometry::{Mold, MoldLimits, MoldQuery, Point3};

/// Shape-estimation settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeParams {
    /// How far along the normal a cloud point may lie from the predicted vertex and still be
    /// taken as that vertex (default 0.08 m): deviations beyond this are not explained.
    pub normal_range_m: f64,
    /// Tangential radius of the points averaged per vertex, in mean mesh edges (default 1.0).
    pub tangent_radius_edges: f64,
    /// Fewest points that make a vertex observed (default 2).
    pub min_points: usize,
}

impl Default for ShapeParams {
    fn default() -> Self {
        Self {
            normal_range_m: 0.08,
            tangent_radius_edges: 1.0,
            min_points: 2,
        }
    }
}

/// The sheet as the sensors saw it.
#[derive(Clone, Debug)]
pub struct ObservedShape {
    /// Positions per vertex (m): observed where seen, predicted (or interpolated) elsewhere.
    pub positions: Vec<Point3>,
    /// Whether each vertex was seen directly.
    pub observed: Vec<bool>,
    /// Seen free vertices / free vertices.
    pub coverage: f64,
    /// Distance of the cloud points to the predicted sheet surface: mean and 95th percentile (m).
    pub deviation_mean_m: f64,
    pub deviation_p95_m: f64,
}

/// Area-weighted vertex normals of a triangle mesh.
pub fn vertex_normals(x: &[Point3], triangles: &[[usize; 3]]) -> Vec<Point3> {
    let mut n = vec![Point3::zeros(); x.len()];
    for t in triangles {
        let f = (x[t[1]] - x[t[0]]).cross(&(x[t[2]] - x[t[0]]));
        for &v in t {
            n[v] += f;
        }
    }
    for v in &mut n {
        let l = v.norm();
        if l > 0.0 {
            *v /= l;
        } else {
            *v = Point3::z();
        }
    }
    n
}

fn percentile(mut v: Vec<f64>, p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Moves the predicted sheet onto the cloud. `free[v]`: the vertex hangs (neither draped nor
/// held); only free vertices move.
pub fn estimate(
    predicted: &[Point3],
    triangles: &[[usize; 3]],
    free: &[bool],
    mean_edge_m: f64,
    cloud: &SheetCloud,
    params: &ShapeParams,
) -> ObservedShape {
    let n = predicted.len();
    let normals = vertex_normals(predicted, triangles);
    let pts = &cloud.points;
    let rt = params.tangent_radius_edges * mean_edge_m;
    let r = (params.normal_range_m.powi(2) + rt.powi(2)).sqrt();
    let grid = PointGrid::new(pts, r.max(1e-3));
    let seen: Vec<Option<f64>> = (0..n)
        .into_par_iter()
        .map_init(Vec::new, |near, v| {
            if !free[v] {
                return None;
            }
            grid.near(pts, &predicted[v], r, near);
            let mut dn: Vec<f64> = near
                .iter()
                .filter_map(|&i| {
                    let d = pts[i] - predicted[v];
                    let a = d.dot(&normals[v]);
                    let t = (d - normals[v] * a).norm();
                    (t <= rt && a.abs() <= params.normal_range_m).then_some(a)
                })
                .collect();
            (dn.len() >= params.min_points).then(|| {
                dn.sort_by(f64::total_cmp);
                dn[dn.len() / 2]
            })
        })
        .collect();
    let observed: Vec<bool> = seen.iter().map(Option::is_some).collect();
    let mut offset: Vec<f64> = seen.iter().map(|o| o.unwrap_or(f64::NAN)).collect();
    // Unseen free vertices: diffuse the offsets of seen neighbours over the mesh.
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for t in triangles {
        for k in 0..3 {
            adj[t[k]].push(t[(k + 1) % 3]);
            adj[t[(k + 1) % 3]].push(t[k]);
        }
    }
    for _ in 0..50 {
        let mut changed = false;
        let prev = offset.clone();
        for v in 0..n {
            if !free[v] || observed[v] {
                continue;
            }
            let known: Vec<f64> = adj[v]
                .iter()
                .map(|&w| prev[w])
                .filter(|o| o.is_finite())
                .collect();
            if !known.is_empty() {
                let o = known.iter().sum::<f64>() / known.len() as f64;
                if prev[v].is_nan() || (o - prev[v]).abs() > 1e-9 {
                    changed = true;
                }
                offset[v] = o;
            }
        }
        if !changed {
            break;
        }
    }
    let positions: Vec<Point3> = (0..n)
        .map(|v| {
            if free[v] && offset[v].is_finite() {
                predicted[v] + normals[v] * offset[v]
            } else {
                predicted[v]
            }
        })
        .collect();
    let n_free = free.iter().filter(|&&f| f).count();
    let coverage = if n_free == 0 {
        1.0
    } else {
        observed.iter().filter(|&&o| o).count() as f64 / n_free as f64
    };
    // Cloud-to-predicted-surface distances.
    let (mean, p95) = match Mold::new(
        predicted.to_vec(),
        triangles.to_vec(),
        &MoldLimits {
            max_triangles: usize::MAX,
            min_extent_m: 0.0,
            max_extent_m: f64::INFINITY,
            degenerate_ratio: 0.0,
        },
    ) {
        Ok(m) => {
            let q = MoldQuery::new(&m);
            let d: Vec<f64> = pts.par_iter().map(|p| q.distance(p)).collect();
            let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
            (mean, percentile(d, 0.95))
        }
        Err(_) => (f64::NAN, f64::NAN),
    };
    ObservedShape {
        positions,
        observed,
        coverage,
        deviation_mean_m: mean,
        deviation_p95_m: p95,
    }
}
