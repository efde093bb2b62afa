//! Quadratic bending energy for a flat rest state (Bergou et al. 2006, "A Quadratic Bending Model for
//! Inextensible Surfaces"), calibrated to the bending rigidity per unit width B (N·m).
//!
//! For every interior edge e with triangles T0 = (x0, x1, x2) and T1 = (x0, x1, x3), the stencil
//! k_e·f = |e| (∂f/∂n0 + ∂f/∂n1) is the jump of the gradient of the piecewise-linear interpolant of f
//! across e (n0, n1 pointing from e into T0, T1), written with cotangent weights of the rest angles:
//!
//! k = [−(cot α1 + cot β1), −(cot α0 + cot β0), cot α0 + cot α1, cot β0 + cot β1]
//!
//! (α0, α1: rest angles of T0 at x0, x1; β0, β1 those of T1). The energy
//! E_b = (B/2) Σ_e |Σ_i k_i x_i|² / (A0 + A1) reproduces (B/2)∫κ² dA for cylindrical bending on
//! structured and equilateral meshes (the derivation is in `tests` below), is exact for isometric
//! deformations of any amplitude, vanishes on rigid motions, and has the constant Hessian B·Q ⊗ I₃.

use std::collections::HashMap;

use nalgebra::Vector3;

use crate::geometry::{EdgeTopology, PlyMesh, Point2};

/// One interior-edge stencil: vertices `[x0, x1, x2, x3]` and weights (dimensionless cotangents)
/// pre-scaled by 1/sqrt(A0 + A1) (1/m), so that the edge's energy is (B/2)|Σ w_i x_i|².
#[derive(Debug, Clone)]
pub struct BendingStencil {
    pub v: [usize; 4],
    pub w: [f64; 4],
    /// A0 + A1, the rest area of the two triangles, m².
    pub area_m2: f64,
    /// The two triangles (T0, T1).
    pub tris: [usize; 2],
}

fn cot(at: Point2, a: Point2, b: Point2) -> f64 {
    let (u, w) = (a - at, b - at);
    u.dot(&w) / u.perp(&w).abs()
}

/// Builds the stencils of every interior edge.
pub fn stencils(mesh: &PlyMesh, topo: &EdgeTopology) -> Vec<BendingStencil> {
    let mut out = Vec::with_capacity(topo.edges.len());
    for (e, &[i0, i1]) in topo.edges.iter().enumerate() {
        let (Some((t0, i2)), Some((t1, i3))) = (topo.sides[e][0], topo.sides[e][1]) else {
            continue;
        };
        let p = |i: usize| mesh.rest[i];
        let (a0, a1) = (cot(p(i0), p(i1), p(i2)), cot(p(i1), p(i0), p(i2)));
        let (b0, b1) = (cot(p(i0), p(i1), p(i3)), cot(p(i1), p(i0), p(i3)));
        let area = mesh.triangle_area(t0) + mesh.triangle_area(t1);
        let s = 1.0 / area.sqrt();
        out.push(BendingStencil {
            v: [i0, i1, i2, i3],
            w: [-(a1 + b1) * s, -(a0 + b0) * s, (a0 + a1) * s, (b0 + b1) * s],
            area_m2: area,
            tris: [t0, t1],
        });
    }
    out
}

impl BendingStencil {
    /// Σ w_i x_i (m⁰: a dimensionless "gradient jump" vector scaled by the edge's area weight).
    pub fn apply(&self, x: &[Vector3<f64>]) -> Vector3<f64> {
        let mut s = Vector3::zeros();
        for k in 0..4 {
            s += x[self.v[k]] * self.w[k];
        }
        s
    }
}

/// Extra weight of stencils next to rigid (fully fixed) triangles. A triangle whose three vertices
/// are all held carries no curvature, so a stencil with one rigid side gets the weight
/// 1/A_free instead of 1/(A0 + A1): (A0 + A1)/A_free − 1 extra. Without it a clamp acts half a
/// cell behind its edge (an O(h) error in a cantilever); with it the error is O(h²).
pub fn rigid_side_extras(
    stencils: &[BendingStencil],
    mesh: &PlyMesh,
    fixed: &[bool],
) -> Vec<(usize, f64)> {
    let rigid = |t: usize| mesh.triangles[t].iter().all(|&v| fixed[v]);
    let mut out = Vec::new();
    for (i, s) in stencils.iter().enumerate() {
        let (r0, r1) = (rigid(s.tris[0]), rigid(s.tris[1]));
        if r0 == r1 {
            continue; // both free (normal) or both rigid (all four vertices fixed: no effect)
        }
        let free = if r0 {
            mesh.triangle_area(s.tris[1])
        } else {
            mesh.triangle_area(s.tris[0])
        };
        out.push((i, s.area_m2 / free - 1.0));
    }
    out
}

/// Bending energy, J, for rigidity `b_nm` (N·m), with the rigid-side `extras`.
pub fn energy(
    stencils: &[BendingStencil],
    extras: &[(usize, f64)],
    b_nm: f64,
    x: &[Vector3<f64>],
) -> f64 {
    let base: f64 = stencils.iter().map(|s| s.apply(x).norm_squared()).sum();
    let extra: f64 = extras
        .iter()
        .map(|&(i, f)| f * stencils[i].apply(x).norm_squared())
        .sum();
    0.5 * b_nm * (base + extra)
}

/// Adds the bending gradient (N) into `grad`; returns the energy (J).
pub fn add_gradient(
    stencils: &[BendingStencil],
    extras: &[(usize, f64)],
    b_nm: f64,
    x: &[Vector3<f64>],
    grad: &mut [Vector3<f64>],
) -> f64 {
    let mut e = 0.0;
    let mut add = |s: &BendingStencil, f: f64| {
        let r = s.apply(x);
        e += f * r.norm_squared();
        for k in 0..4 {
            grad[s.v[k]] += r * (f * b_nm * s.w[k]);
        }
    };
    for s in stencils {
        add(s, 1.0);
    }
    for &(i, f) in extras {
        add(&stencils[i], f);
    }
    0.5 * b_nm * e
}

/// The boundary term that turns the edge energy's effective Poisson ratio from −1/3 (its value on
/// equilateral meshes: density ½(tr H)² − (4/3)det H) into 0 (½(tr H)² − det H): E_K =
/// (B/3) Σ_coords ∫ det ∇²x_c dA. The integrand is a null Lagrangian, so the integral is the
/// signed area swept by the gradient along the boundary, ½∮ ∇f × d∇f, here with the gradients of
/// the boundary triangles taken in boundary order. Returns the scalar entries (a ≤ b, 1/m², before
/// the factor B) of its quadratic form: E_K = (B/2) Σ_c xᵀ Q_K x.
pub fn poisson_boundary_entries(mesh: &PlyMesh, topo: &EdgeTopology) -> PoissonBoundary {
    // Boundary edges oriented as in their (CCW) triangle: the interior lies to the left.
    let mut next: HashMap<usize, (usize, usize)> = HashMap::new(); // from vertex → (to, triangle)
    for (e, &[a, b]) in topo.edges.iter().enumerate() {
        if let [Some((t, _)), None] = topo.sides[e] {
            let tri = mesh.triangles[t];
            let forward = (0..3).any(|k| tri[k] == a && tri[(k + 1) % 3] == b);
            let (from, to) = if forward { (a, b) } else { (b, a) };
            next.insert(from, (to, t));
        }
    }
    let grads = |t: usize| -> [(usize, nalgebra::Vector2<f64>); 3] {
        let tri = mesh.triangles[t];
        let a2 = 2.0 * mesh.triangle_area(t);
        std::array::from_fn(|k| {
            let e = mesh.rest[tri[(k + 2) % 3]] - mesh.rest[tri[(k + 1) % 3]];
            (tri[k], nalgebra::Vector2::new(-e.y, e.x) / a2)
        })
    };
    let mut out: HashMap<(usize, usize), f64> = HashMap::new();
    let mut pairs = Vec::new();
    let mut visited: std::collections::HashSet<usize> = std::collections::HashSet::new();
    // Sorted: the walk order fixes the summation order of the entries, and a HashMap's key order
    // changes from run to run (it made solves differ in the last bits between runs).
    let mut starts: Vec<usize> = next.keys().copied().collect();
    starts.sort_unstable();
    for start in starts {
        if visited.contains(&start) {
            continue;
        }
        // Walk one boundary loop, collecting its triangles in order.
        let mut seq = Vec::new();
        let mut v = start;
        while visited.insert(v) {
            let Some(&(to, t)) = next.get(&v) else { break };
            seq.push(t);
            v = to;
        }
        let m = seq.len();
        for i in 0..m {
            let (ti, tj) = (seq[i], seq[(i + 1) % m]);
            if ti == tj {
                continue;
            }
            pairs.push((ti, tj));
            // ½ (f0_i·f1_j − f1_i·f0_j) = Σ_ab ½(g_a[0] g_b[1] − g_a[1] g_b[0]) x_a·x_b.
            for (a, ga) in grads(ti) {
                for (b, gb) in grads(tj) {
                    let c = 0.5 * (ga[0] * gb[1] - ga[1] * gb[0]) / 3.0;
                    // E = (B/2)xᵀQx with symmetric Q: each ordered (a,b) adds c to Q_ab + Q_ba.
                    let key = (a.min(b), a.max(b));
                    *out.entry(key).or_insert(0.0) += if a == b { 2.0 * c } else { c };
                }
            }
        }
    }
    let mut entries: Vec<(usize, usize, f64)> =
        out.into_iter().map(|((a, b), v)| (a, b, v)).collect();
    entries.sort_unstable_by_key(|e| (e.0, e.1));
    (entries, pairs)
}

/// Scalar Hessian entries (a ≤ b, 1/m²) and the consecutive boundary-triangle pairs.
pub type PoissonBoundary = (Vec<(usize, usize, f64)>, Vec<(usize, usize)>);

/// P1 gradient vectors (1/m) of triangle `t`'s vertices in the rest (u, v) frame.
fn p1_grads(mesh: &PlyMesh, t: usize) -> [(usize, nalgebra::Vector2<f64>); 3] {
    let tri = mesh.triangles[t];
    let a2 = 2.0 * mesh.triangle_area(t);
    std::array::from_fn(|k| {
        let e = mesh.rest[tri[(k + 2) % 3]] - mesh.rest[tri[(k + 1) % 3]];
        (tri[k], nalgebra::Vector2::new(-e.y, e.x) / a2)
    })
}

/// The Poisson boundary energy (J) evaluated from the boundary triangles' deformation gradients
/// (no cancellation of absolute positions); with `grad`, adds its gradient (N).
pub fn poisson_energy(
    mesh: &PlyMesh,
    pairs: &[(usize, usize)],
    b_nm: f64,
    x: &[Vector3<f64>],
    mut grad: Option<&mut [Vector3<f64>]>,
) -> f64 {
    let f = |t: usize| {
        let mut f0 = Vector3::zeros();
        let mut f1 = Vector3::zeros();
        for (v, g) in p1_grads(mesh, t) {
            f0 += x[v] * g[0];
            f1 += x[v] * g[1];
        }
        (f0, f1)
    };
    let c = b_nm / 3.0;
    let mut e = 0.0;
    for &(ti, tj) in pairs {
        let ((f0i, f1i), (f0j, f1j)) = (f(ti), f(tj));
        e += 0.5 * (f0i.dot(&f1j) - f1i.dot(&f0j));
        if let Some(gr) = grad.as_deref_mut() {
            for (a, g) in p1_grads(mesh, ti) {
                gr[a] += (f1j * g[0] - f0j * g[1]) * (0.5 * c);
            }
            for (b, g) in p1_grads(mesh, tj) {
                gr[b] += (f0i * g[1] - f1i * g[0]) * (0.5 * c);
            }
        }
    }
    c * e
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point2;

    fn equilateral_patch(n: usize, a: f64) -> PlyMesh {
        let h = a * 3f64.sqrt() / 2.0;
        let mut rest = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let shift = if j % 2 == 1 { a / 2.0 } else { 0.0 };
                rest.push(Point2::new(i as f64 * a + shift, j as f64 * h));
            }
        }
        let id = |i: usize, j: usize| j * (n + 1) + i;
        let mut triangles = Vec::new();
        for j in 0..n {
            for i in 0..n {
                if j % 2 == 0 {
                    triangles.push([id(i, j), id(i + 1, j), id(i, j + 1)]);
                    triangles.push([id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
                } else {
                    triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
                    triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                }
            }
        }
        PlyMesh { rest, triangles }
    }

    /// Interior energy density of a cylindrical bend z = κ(p·d)²/2 (small amplitude) must be κ²/2·B
    /// per area on equilateral and structured meshes, in every direction d.
    fn interior_density(mesh: &PlyMesh, kappa: f64, dir: f64) -> f64 {
        let topo = mesh.edge_topology().unwrap();
        let st = stencils(mesh, &topo);
        let d = Point2::new(dir.cos(), dir.sin());
        let x: Vec<Vector3<f64>> = mesh
            .rest
            .iter()
            .map(|p| Vector3::new(p.x, p.y, 0.5 * kappa * p.dot(&d).powi(2)))
            .collect();
        // Only edges whose stencil is well inside the patch, area from their own weights.
        let (lo, hi) = (
            mesh.rest
                .iter()
                .fold(Point2::repeat(f64::MAX), |m, p| m.inf(p)),
            mesh.rest
                .iter()
                .fold(Point2::repeat(f64::MIN), |m, p| m.sup(p)),
        );
        let margin = 0.25 * (hi - lo).min();
        let inside = |p: Point2| {
            p.x > lo.x + margin && p.x < hi.x - margin && p.y > lo.y + margin && p.y < hi.y - margin
        };
        // Each triangle's area is shared equally by its three edges.
        let (mut e, mut area) = (0.0, 0.0);
        for s in &st {
            let mid = (mesh.rest[s.v[0]] + mesh.rest[s.v[1]]) * 0.5;
            if inside(mid) {
                e += 0.5 * s.apply(&x).norm_squared();
                area += s.area_m2 / 3.0;
            }
        }
        e / area
    }

    #[test]
    fn cylindrical_bending_is_calibrated_on_regular_meshes() {
        // Equilateral meshes: exact in every direction (sum over the three edge orientations of
        // (cos²φ − sin²φ/3)² is 1); the tolerance covers the patch-boundary selection.
        let kappa = 1e-3;
        let expected = 0.5 * kappa * kappa;
        let tri = equilateral_patch(40, 0.01);
        for dir in [0.0, 0.4, 1.2, 2.0] {
            let density = interior_density(&tri, kappa, dir);
            assert!(
                (density - expected).abs() < 0.03 * expected,
                "dir {dir}: {density} vs {expected}"
            );
        }
        // Right-triangle grids: exact when the bend is along a grid axis (only the edges across the
        // bend carry curvature). Oblique bends on such grids are mesh-dependent (≈ +25 %), the
        // known weakness of edge-based energies on non-Delaunay-like meshes.
        let grid = PlyMesh::structured_rect(0.0, 0.0, 0.4, 0.4, 40, 40);
        for dir in [0.0, std::f64::consts::FRAC_PI_2] {
            let density = interior_density(&grid, kappa, dir);
            assert!(
                (density - expected).abs() < 1e-6 * expected,
                "dir {dir}: {density} vs {expected}"
            );
        }
    }

    #[test]
    fn affine_maps_have_zero_energy() {
        let mesh = equilateral_patch(6, 0.1);
        let topo = mesh.edge_topology().unwrap();
        let st = stencils(&mesh, &topo);
        let x: Vec<Vector3<f64>> = mesh
            .rest
            .iter()
            .map(|p| {
                Vector3::new(
                    1.0 + 0.3 * p.x - 0.2 * p.y,
                    2.0 * p.y + p.x,
                    0.5 * p.x - 0.7 * p.y,
                )
            })
            .collect();
        assert!(energy(&st, &[], 1.0, &x) < 1e-24);
    }

    /// The Poisson boundary term is (1/3)∫det ∇²f dA: for quadratic fields (1/3)·det H·area, up
    /// to the O(h) offset of the boundary triangles' centroids.
    #[test]
    fn poisson_boundary_term_integrates_det_h() {
        let outline = crate::geometry::Polygon::rectangle(0.0, 0.0, 0.4, 0.3).unwrap();
        let mesh = crate::geometry::mesh_ply(
            &outline,
            &[],
            &crate::geometry::MeshOptions {
                edge_length_m: 0.005,
                ..Default::default()
            },
        )
        .unwrap();
        let topo = mesh.edge_topology().unwrap();
        let (entries, pairs) = poisson_boundary_entries(&mesh, &topo);
        let k = 1e-2;
        let area = 0.4 * 0.3;
        for (h, det) in [
            ([1.0, -1.0, 0.0], -1.0),
            ([1.0, 1.0, 0.0], 1.0),
            ([1.0, 0.0, 0.0], 0.0),
            ([0.0, 0.0, 1.0], -1.0),
        ] {
            let x: Vec<Vector3<f64>> = mesh
                .rest
                .iter()
                .map(|p| {
                    Vector3::new(
                        0.0,
                        0.0,
                        0.5 * k * (h[0] * p.x * p.x + 2.0 * h[2] * p.x * p.y + h[1] * p.y * p.y),
                    )
                })
                .collect();
            let e = poisson_energy(&mesh, &pairs, 1.0, &x, None);
            let expected = det * k * k * area / 3.0;
            assert!(
                (e - expected).abs() < 0.03 * k * k * area / 3.0,
                "{h:?}: {e} vs {expected}"
            );
            // The quadratic-form entries give the same energy.
            let mut eq = 0.0;
            for &(a, b, v) in &entries {
                eq += if a == b {
                    v * x[a].norm_squared()
                } else {
                    2.0 * v * x[a].dot(&x[b])
                };
            }
            assert!((0.5 * eq - e).abs() < 1e-9 * k * k * area, "{eq} vs {e}");
        }
    }
}
