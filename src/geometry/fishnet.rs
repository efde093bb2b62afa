//! Kinematic ("fishnet") draping: the pin-jointed net algorithm (Mack & Taylor 1956; Van West
//! et al. 1990). From a seed point and a warp direction on the mold, two geodesic generator
//! lines are walked along warp and weft at the net spacing; every other node is the point on the
//! mold at one spacing from both of its already-placed neighbours (a circle–surface intersection),
//! so every warp and weft segment keeps its length and only the angle between them (shear) changes.

use std::collections::HashMap;

use super::mold_query::MoldQuery;
use super::{Point2, Point3};

/// Fishnet settings.
#[derive(Clone, Debug, PartialEq)]
pub struct FishnetParams {
    /// The ply point (u, v) (m) that lands on the seed.
    pub seed_ply: Point2,
    /// A point on (or near, then projected onto) the mold where draping starts (m).
    pub seed_mold: Point3,
    /// The warp direction at the seed, in the cell frame (projected into the tangent plane).
    pub warp_direction: Point3,
    /// The warp direction in the ply: its angle from the u axis (rad). Default 0.
    pub warp_angle_rad: f64,
    /// Net spacing along warp and weft (m).
    pub cell_m: f64,
    /// Largest shear angle the fabric takes before locking (rad). Default 50°.
    pub locking_angle_rad: f64,
}

/// Why the ply cannot be draped as asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DrapeError {
    #[error(
        "draping: seed point is {distance_m:.4} m from the mold (more than a net cell plus 10 % of the mold size)"
    )]
    SeedOffMold { distance_m: f64 },
    #[error("draping: warp_direction is (nearly) normal to the mold at the seed")]
    WarpAlongNormal,
    #[error("draping: cell_m must be positive and finite")]
    BadCell,
    #[error("draping: the ply runs off the mold near ply point ({u:.4}, {v:.4}) m")]
    OffMold { u: f64, v: f64 },
    #[error(
        "draping: shear {shear_deg:.1}° exceeds the locking angle {limit_deg:.1}° near ply point ({u:.4}, {v:.4}) m"
    )]
    Locking {
        u: f64,
        v: f64,
        shear_deg: f64,
        limit_deg: f64,
    },
    #[error("draping: the net would need {nodes} nodes (limit {limit}); use a larger cell")]
    TooLarge { nodes: usize, limit: usize },
}

/// A draped net: node (i, j) sits at ply point seed + i·cell·warp + j·cell·weft.
#[derive(Clone, Debug)]
pub struct Fishnet {
    pub params: FishnetParams,
    /// Node positions on the mold (m), `None` where the net could not be placed.
    nodes: HashMap<(i32, i32), Point3>,
    /// Ply-frame warp and weft unit vectors.
    warp: Point2,
    weft: Point2,
}

const MAX_NODES: usize = 4_000_000;

impl Fishnet {
    /// Drapes a net over the index box [i0, i1] × [j0, j1] (inclusive, containing (0, 0)).
    pub fn drape(
        mold: &MoldQuery,
        params: &FishnetParams,
        i_range: (i32, i32),
        j_range: (i32, i32),
    ) -> Result<Self, DrapeError> {
        let c = params.cell_m;
        if !(c.is_finite() && c > 0.0) {
            return Err(DrapeError::BadCell);
        }
        let count = (i_range.1 - i_range.0 + 1) as usize * (j_range.1 - j_range.0 + 1) as usize;
        if count > MAX_NODES {
            return Err(DrapeError::TooLarge {
                nodes: count,
                limit: MAX_NODES,
            });
        }
        let seed = mold.closest(&params.seed_mold);
        // A seed given somewhat above the surface is projected; one far away is a mistake.
        let allowed = c + 0.1 * mold.extent_m();
        if seed.distance_m > allowed {
            return Err(DrapeError::SeedOffMold {
                distance_m: seed.distance_m,
            });
        }
        let n0 = seed.normal;
        let wd = params.warp_direction - n0 * params.warp_direction.dot(&n0);
        if wd.norm().is_nan() || wd.norm() <= 1e-6 * params.warp_direction.norm() {
            return Err(DrapeError::WarpAlongNormal);
        }
        let w0 = wd.normalize();
        let f0 = n0.cross(&w0);
        let (s, co) = params.warp_angle_rad.sin_cos();
        let mut net = Self {
            params: params.clone(),
            nodes: HashMap::with_capacity(count),
            warp: Point2::new(co, s),
            weft: Point2::new(-s, co),
        };
        net.nodes.insert((0, 0), seed.point);
        // Generators: geodesics along ±warp (j = 0) and ±weft (i = 0).
        for (dir, di, dj, steps) in [
            (w0, 1, 0, i_range.1),
            (-w0, -1, 0, -i_range.0),
            (f0, 0, 1, j_range.1),
            (-f0, 0, -1, -j_range.0),
        ] {
            let mut p = seed.point;
            let mut d = dir;
            for k in 1..=steps {
                let Some(q) = geodesic_step(mold, &p, &d, c) else {
                    break;
                };
                let n = mold.closest(&q).normal;
                let chord = q - p;
                let t = chord - n * chord.dot(&n);
                if t.norm() < 1e-12 {
                    break;
                }
                d = t.normalize();
                p = q;
                net.nodes.insert((di * k, dj * k), q);
            }
        }
        // Quadrants, row by row away from the generators.
        for (si, sj) in [(1, 1), (-1, 1), (1, -1), (-1, -1)] {
            let imax = if si > 0 { i_range.1 } else { -i_range.0 };
            let jmax = if sj > 0 { j_range.1 } else { -j_range.0 };
            for b in 1..=jmax {
                for a in 1..=imax {
                    let (i, j) = (si * a, sj * b);
                    let get = |ii: i32, jj: i32| net.nodes.get(&(ii, jj)).copied();
                    let (Some(pa), Some(pb), Some(pd)) =
                        (get(i - si, j), get(i, j - sj), get(i - si, j - sj))
                    else {
                        continue;
                    };
                    if let Some(x) = fourth_node(mold, &pa, &pb, &pd, c) {
                        net.nodes.insert((i, j), x);
                    }
                }
            }
        }
        Ok(net)
    }

    /// Node (i, j) on the mold, if placed.
    pub fn node(&self, i: i32, j: i32) -> Option<Point3> {
        self.nodes.get(&(i, j)).copied()
    }

    /// Number of placed nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// All placed nodes as ((i, j), position).
    pub fn nodes(&self) -> impl Iterator<Item = ((i32, i32), Point3)> + '_ {
        self.nodes.iter().map(|(&k, &v)| (k, v))
    }

    /// Net coordinates (in cells) of a ply point: (s, t) with s along warp, t along weft.
    pub fn net_coordinates(&self, uv: &Point2) -> (f64, f64) {
        let r = uv - self.params.seed_ply;
        (
            r.dot(&self.warp) / self.params.cell_m,
            r.dot(&self.weft) / self.params.cell_m,
        )
    }

    /// Shear angle (rad) at node (i, j) from its warp and weft segments towards (i+1, j), (i, j+1):
    /// π/2 minus the angle between them. `None` where a neighbour is missing.
    pub fn shear_at(&self, i: i32, j: i32) -> Option<f64> {
        let o = self.node(i, j)?;
        let a = self.node(i + 1, j)? - o;
        let b = self.node(i, j + 1)? - o;
        let cos = a.dot(&b) / (a.norm() * b.norm());
        Some(std::f64::consts::FRAC_PI_2 - cos.clamp(-1.0, 1.0).acos())
    }

    /// Shear (rad) of cell (i, j) — the mean of its four corner angles' deviation from 90°.
    pub fn cell_shear(&self, i: i32, j: i32) -> Option<f64> {
        let p = [
            self.node(i, j)?,
            self.node(i + 1, j)?,
            self.node(i + 1, j + 1)?,
            self.node(i, j + 1)?,
        ];
        let mut sum = 0.0;
        for k in 0..4 {
            let a = p[(k + 1) % 4] - p[k];
            let b = p[(k + 3) % 4] - p[k];
            let cos = a.dot(&b) / (a.norm() * b.norm());
            // Corners 0 and 2 have the warp–weft angle, 1 and 3 its supplement.
            let dev = std::f64::consts::FRAC_PI_2 - cos.clamp(-1.0, 1.0).acos();
            sum += if k % 2 == 0 { dev } else { -dev };
        }
        Some(0.25 * sum)
    }

    /// Where the ply point lands: bilinear in its net cell, then onto the mold. Also the cell's
    /// shear (rad). Errors when the cell is not placed or is locked.
    pub fn map_point(&self, mold: &MoldQuery, uv: &Point2) -> Result<(Point3, f64), DrapeError> {
        let (s, t) = self.net_coordinates(uv);
        let (i, j) = (s.floor() as i32, t.floor() as i32);
        let (fs, ft) = (s - i as f64, t - j as f64);
        let off = || DrapeError::OffMold { u: uv.x, v: uv.y };
        let p00 = self.node(i, j).ok_or_else(off)?;
        let p10 = self.node(i + 1, j).ok_or_else(off)?;
        let p01 = self.node(i, j + 1).ok_or_else(off)?;
        let p11 = self.node(i + 1, j + 1).ok_or_else(off)?;
        let shear = self.cell_shear(i, j).ok_or_else(off)?;
        if shear.abs() > self.params.locking_angle_rad {
            return Err(DrapeError::Locking {
                u: uv.x,
                v: uv.y,
                shear_deg: shear.abs().to_degrees(),
                limit_deg: self.params.locking_angle_rad.to_degrees(),
            });
        }
        let x = p00 * ((1.0 - fs) * (1.0 - ft))
            + p10 * (fs * (1.0 - ft))
            + p01 * ((1.0 - fs) * ft)
            + p11 * (fs * ft);
        Ok((mold.closest(&x).point, shear))
    }
}

/// The next point of a discrete geodesic: on the mold at chord length c from `p`, in the plane of
/// the direction `d` and the mold normal at `p`, the root nearest to straight ahead.
fn geodesic_step(mold: &MoldQuery, p: &Point3, d: &Point3, c: f64) -> Option<Point3> {
    let n = mold.closest(p).normal;
    let n = (n - d * n.dot(d)).normalize();
    let at = |phi: f64| p + (d * phi.cos() + n * phi.sin()) * c;
    root_on_arc(mold, &at, 1.4, c)
}

/// The fourth corner of a net cell: on the mold, at distance c from both `a` and `b`, on the far
/// side from the cell's third corner `d`.
fn fourth_node(mold: &MoldQuery, a: &Point3, b: &Point3, d: &Point3, c: f64) -> Option<Point3> {
    let ab = b - a;
    let l = ab.norm();
    if l.is_nan() || l >= 2.0 * c || l < 1e-12 {
        return None; // the cell has sheared shut
    }
    let e = ab / l;
    let centre = (a + b) * 0.5;
    let r = (c * c - 0.25 * l * l).sqrt();
    let away = centre - d;
    let u1 = away - e * away.dot(&e);
    if u1.norm() < 1e-12 {
        return None;
    }
    let u1 = u1.normalize();
    let u2 = e.cross(&u1);
    let at = |th: f64| centre + (u1 * th.cos() + u2 * th.sin()) * r;
    root_on_arc(mold, &at, 1.5, c)
}

/// The root of the mold's signed distance along the arc `at(θ)`, θ ∈ [−limit, limit], nearest to
/// θ = 0; a root must lie on the mold (unsigned distance ≈ 0), not at a sign flip off its edge.
fn root_on_arc(mold: &MoldQuery, at: &dyn Fn(f64) -> Point3, limit: f64, c: f64) -> Option<Point3> {
    let g = |th: f64| mold.closest(&at(th)).signed_distance_m;
    let steps = 48;
    let h = limit / steps as f64;
    let g0 = g(0.0);
    if g0 == 0.0 {
        return Some(at(0.0));
    }
    let (mut prev_p, mut prev_m) = (g0, g0);
    for k in 1..=steps {
        for sign in [1.0, -1.0] {
            let th = sign * k as f64 * h;
            let gv = g(th);
            let prev = if sign > 0.0 { prev_p } else { prev_m };
            if gv == 0.0 || gv.signum() != prev.signum() {
                let (mut lo, mut hi) = (th - sign * h, th);
                let mut glo = prev;
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    let gm = g(mid);
                    if gm.signum() == glo.signum() && gm != 0.0 {
                        lo = mid;
                        glo = gm;
                    } else {
                        hi = mid;
                    }
                }
                let x = at(0.5 * (lo + hi));
                if mold.distance(&x) <= 1e-7 * c {
                    return Some(x);
                }
            }
            if sign > 0.0 {
                prev_p = gv;
            } else {
                prev_m = gv;
            }
        }
    }
    None
}
