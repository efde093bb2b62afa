//! Hellan–Herrmann–Johnson bending (lowest order): P1 positions and one bending moment per
//! interior edge, the normal–normal moment m_e, continuous across the edge (none on a free edge,
//! where M_nn = 0). The moments meet the positions through ⟨M, ∇²x⟩ = Σ_e m_e·j_e with j_e =
//! |e|·[∂_n x]_e, the jump of the P1 slope across e — exactly the edge stencil of
//! [`super::bending`] times √(A0 + A1) — and store the complementary energy ½∫M:M/B, assembled
//! per triangle from its three edge moments (M_T = Σ_i m_i S_i with n_jᵀ S_i n_j = δ_ij). The
//! moments eliminated, the bending energy of each coordinate is
//!
//! E_b = (B/2)·jᵀ A⁻¹ j,   A_ee′ = Σ_T A_T S_e : S_e′  (m²),
//!
//! the plate energy (B/2)∫|∇²x|² (Poisson ratio 0, exact for isometric bending of a flat sheet)
//! on any mesh: a small-deflection cantilever converges as O(h²) (+0.18 % at 20 edges along,
//! +0.03 % at 48, at every strip width), where the edge energy — this one with A lumped to
//! the diagonal A0 + A1 — scatters by several per cent (`BENCHMARKS.md`, session 23).
//!
//! A⁻¹ is dense, so the Hessian B·JᵀA⁻¹J is never assembled: A (a mass matrix, well
//! conditioned) is factorised once per set of held vertices, every energy and gradient costs one
//! solve with it per coordinate, and the Newton step is refined by conjugate gradients
//! preconditioned with the factorised edge-energy Hessian (`newton.rs`). Triangles with all
//! three vertices held carry no moment energy (they are rigid, as the edge energy's rigid-side
//! weights have it); an edge between two of them has neither moment nor jump.

use std::sync::Mutex;

use nalgebra::Vector3;

use super::bending::BendingStencil;
use super::sparse_cholesky::{NumericFactor, SymbolicFactor};
use crate::geometry::PlyMesh;

/// One triangle's share of the moment mass.
#[derive(Debug, Clone)]
struct Element {
    /// The stencil (interior edge) index of each edge; `None` on the boundary.
    edges: [Option<usize>; 3],
    /// A_T·S_i : S_j, m².
    mass: [[f64; 3]; 3],
    vertices: [usize; 3],
}

/// The mesh's HHJ data (the stencils themselves are the model's bending stencils).
#[derive(Debug, Clone)]
pub struct Hhj {
    elements: Vec<Element>,
    /// Per stencil, √(A0 + A1) (m): the factor from the scaled stencil to the jump j_e.
    scale: Vec<f64>,
}

/// The moment mass of one set of held vertices, factorised.
pub struct HhjSupport {
    /// Edges with a moment (not between two rigid triangles).
    active: Vec<bool>,
    factor: Mutex<NumericFactor>,
}

impl std::fmt::Debug for HhjSupport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HhjSupport")
            .field("active", &self.active.iter().filter(|&&a| a).count())
            .finish()
    }
}

impl Hhj {
    /// `stencils` must be [`super::bending::stencils`] of `mesh` (one per interior edge).
    pub fn new(mesh: &PlyMesh, stencils: &[BendingStencil]) -> Result<Self, String> {
        // Interior edge (its vertex pair, smaller first) → its stencil.
        let stencil_of: std::collections::HashMap<(usize, usize), usize> = stencils
            .iter()
            .enumerate()
            .map(|(i, s)| ((s.v[0].min(s.v[1]), s.v[0].max(s.v[1])), i))
            .collect();
        let mut elements = Vec::with_capacity(mesh.triangles.len());
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let area = mesh.triangle_area(t);
            // Rows: (n_x², n_y², 2 n_x n_y) of each edge's unit normal; S_i = column i of the
            // inverse, as (s11, s22, s12).
            let mut rows = nalgebra::Matrix3::zeros();
            let mut edges = [None; 3];
            for k in 0..3 {
                let (p, q) = (tri[(k + 1) % 3], tri[(k + 2) % 3]);
                let d = mesh.rest[q] - mesh.rest[p];
                let n = nalgebra::Vector2::new(d.y, -d.x) / d.norm();
                rows[(k, 0)] = n.x * n.x;
                rows[(k, 1)] = n.y * n.y;
                rows[(k, 2)] = 2.0 * n.x * n.y;
                edges[k] = stencil_of.get(&(p.min(q), p.max(q))).copied();
            }
            let inv = rows
                .try_inverse()
                .ok_or_else(|| format!("triangle {t} is degenerate"))?;
            let s: [Vector3<f64>; 3] = std::array::from_fn(|k| inv.column(k).into_owned());
            let dot = |a: &Vector3<f64>, b: &Vector3<f64>| a.x * b.x + a.y * b.y + 2.0 * a.z * b.z;
            let mass = std::array::from_fn(|i| std::array::from_fn(|j| area * dot(&s[i], &s[j])));
            elements.push(Element {
                edges,
                mass,
                vertices: *tri,
            });
        }
        let scale = stencils.iter().map(|s| s.area_m2.sqrt()).collect();
        Ok(Self { elements, scale })
    }

    /// The moment mass with the triangles whose vertices are all `fixed` left out, factorised.
    pub fn support(&self, fixed: &[bool]) -> Result<HhjSupport, String> {
        let m = self.scale.len();
        let mut entries: std::collections::BTreeMap<(usize, usize), f64> = Default::default();
        let mut active = vec![false; m];
        for el in &self.elements {
            if el.vertices.iter().all(|&v| fixed[v]) {
                continue;
            }
            for i in 0..3 {
                let Some(a) = el.edges[i] else { continue };
                active[a] = true;
                for j in 0..3 {
                    let Some(b) = el.edges[j] else { continue };
                    if a <= b {
                        // Column b, row a (upper).
                        *entries.entry((b, a)).or_insert(0.0) += el.mass[i][j];
                    }
                }
            }
        }
        for (e, &on) in active.iter().enumerate() {
            if !on {
                entries.insert((e, e), 1.0);
            }
        }
        let mut col_ptr = vec![0usize; m + 1];
        let mut row_idx = Vec::with_capacity(entries.len());
        let mut values = Vec::with_capacity(entries.len());
        for (&(c, r), &v) in &entries {
            col_ptr[c + 1] += 1;
            row_idx.push(r);
            values.push(v);
        }
        for c in 0..m {
            col_ptr[c + 1] += col_ptr[c];
        }
        let symbolic = SymbolicFactor::analyse(m, col_ptr, row_idx)?;
        let mut factor = NumericFactor::new(&symbolic);
        factor
            .factorize(&values)
            .map_err(|e| format!("HHJ moment mass: {e}"))?;
        Ok(HhjSupport {
            active,
            factor: Mutex::new(factor),
        })
    }

    /// The jumps j (m per coordinate) of `x` over the active edges.
    fn jumps(&self, sup: &HhjSupport, stencils: &[BendingStencil], x: &[Vector3<f64>]) -> Vec<f64> {
        let m = self.scale.len();
        let mut j = vec![0.0; 3 * m];
        for (e, s) in stencils.iter().enumerate() {
            if sup.active[e] {
                let r = s.apply(x) * self.scale[e];
                for c in 0..3 {
                    j[c * m + e] = r[c];
                }
            }
        }
        j
    }

    /// The moments per unit rigidity, m = A⁻¹ j, per coordinate (laid out as `jumps`).
    fn moments(&self, sup: &HhjSupport, j: &[f64]) -> Vec<f64> {
        let mut out = j.to_vec();
        let mut factor = sup.factor.lock().unwrap_or_else(|e| e.into_inner());
        factor.solve_columns_in_place(&mut out, 3);
        out
    }

    /// The bending energy (J) at `x` for rigidity `b_nm` (N·m); with `grad`, adds its gradient
    /// (N), which is also B·JᵀA⁻¹J·x: the Hessian applied to `x`.
    pub fn energy(
        &self,
        sup: &HhjSupport,
        stencils: &[BendingStencil],
        b_nm: f64,
        x: &[Vector3<f64>],
        grad: Option<&mut [Vector3<f64>]>,
    ) -> f64 {
        let j = self.jumps(sup, stencils, x);
        let mo = self.moments(sup, &j);
        let e = 0.5 * b_nm * j.iter().zip(&mo).map(|(a, b)| a * b).sum::<f64>();
        if let Some(g) = grad {
            let m = self.scale.len();
            for (e, s) in stencils.iter().enumerate() {
                if !sup.active[e] {
                    continue;
                }
                let f = Vector3::new(mo[e], mo[m + e], mo[2 * m + e]) * (b_nm * self.scale[e]);
                for k in 0..4 {
                    g[s.v[k]] += f * s.w[k];
                }
            }
        }
        e
    }

    /// The bending energy along the line x + α·d: E_b(x + α·d) = E_b(x) + α·e1 + α²·e2, returns
    /// (e1, e2) in J. The jumps are linear in the positions, so one moment solve (for d) gives
    /// the energy at every α: e1 = B·m_dᵀ j_x (= the gradient's slope along d, by symmetry of
    /// A⁻¹) and e2 = ½B·m_dᵀ j_d.
    pub fn along(
        &self,
        sup: &HhjSupport,
        stencils: &[BendingStencil],
        b_nm: f64,
        x: &[Vector3<f64>],
        d: &[Vector3<f64>],
    ) -> (f64, f64) {
        let jx = self.jumps(sup, stencils, x);
        let jd = self.jumps(sup, stencils, d);
        let md = self.moments(sup, &jd);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        (b_nm * dot(&md, &jx), 0.5 * b_nm * dot(&md, &jd))
    }

    /// Per stencil, its share ½·B·j_e·m_e (J) of the bending energy at `x`.
    pub fn edge_energies(
        &self,
        sup: &HhjSupport,
        stencils: &[BendingStencil],
        b_nm: f64,
        x: &[Vector3<f64>],
    ) -> Vec<f64> {
        let m = self.scale.len();
        let j = self.jumps(sup, stencils, x);
        let mo = self.moments(sup, &j);
        (0..m)
            .map(|e| 0.5 * b_nm * (0..3).map(|c| j[c * m + e] * mo[c * m + e]).sum::<f64>())
            .collect()
    }
}
