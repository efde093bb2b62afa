//! `ShellModel`: everything about one mesh and one material that does not change between solves —
//! element rest data, lumped masses, the constant bending operator, the Hessian pattern and its
//! symbolic Cholesky factorisation — plus the assembly of energy, gradient and Hessian.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::bending::{self, BendingStencil};
use super::boundary::FixedSet;
use super::gravity;
use super::hhj::{Hhj, HhjSupport};
use super::material::Material;
use super::membrane::MembraneElement;
use super::pattern::BlockPattern;
use super::report::Energies;
use super::sparse_cholesky::SymbolicFactor;
use crate::geometry::{PlyMesh, Point3};

/// Why a mesh cannot be turned into a shell model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("the mesh has no triangles")]
    Empty,
    #[error("triangle {0} refers to vertex {1}, but the mesh has {2} vertices")]
    BadIndex(usize, usize, usize),
    #[error("triangle {0} is degenerate or clockwise (zero or negative rest area)")]
    Degenerate(usize),
    #[error("{0}")]
    Topology(String),
    #[error("{0}")]
    Factorisation(String),
}

/// The precomputed FE model of one ply mesh in one material.
#[derive(Debug, Clone)]
pub struct ShellModel {
    mesh: PlyMesh,
    material: Material,
    membrane: Vec<MembraneElement>,
    /// Membrane stiffness h·C in the material frame, N/m.
    stiffness: Matrix3<f64>,
    bending: Vec<BendingStencil>,
    /// With [`BendingModel::Hhj`], the mixed element's data; the edge energy then only
    /// preconditions the Newton step.
    hhj: Option<Hhj>,
    /// The consecutive boundary-triangle pairs of the Poisson boundary term (see
    /// [`bending::poisson_boundary_entries`]); empty when the term is not used on this mesh.
    poisson_pairs: Vec<(usize, usize)>,
    masses_kg: Vec<f64>,
    pattern: BlockPattern,
    symbolic: SymbolicFactor,
    /// Block indices of the element's vertex pairs (0,0) (0,1) (0,2) (1,1) (1,2) (2,2).
    membrane_blocks: Vec<[u32; 6]>,
    /// Entries of B·Q (scalar, upper): (a, b, block index, value N/m), a ≤ b.
    bending_entries: Vec<(u32, u32, u32, f64)>,
    /// Per stencil, the block indices of its 10 vertex pairs in `STENCIL_PAIRS` order.
    stencil_blocks: Vec<[u32; 10]>,
    mean_edge_m: f64,
    /// The largest per-vertex sum of |B·wₚ|·Σ|w_q| over the bending stencils (and |B·v| over the
    /// Poisson pairs), N/m: how strongly round-off in the positions shows in the bending forces.
    bending_round_off_n_m: f64,
}

/// How the bending energy is discretised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BendingModel {
    /// The quadratic edge (hinge) energy with a Poisson boundary term: a sparse constant
    /// Hessian, but a mesh-dependent error of a few per cent (`BENCHMARKS.md`, session 23).
    Edge,
    /// The Hellan–Herrmann–Johnson mixed element ([`super::hhj`]): converges as O(h²) on any
    /// mesh; each energy and gradient costs a solve with the moment mass, each Newton step
    /// conjugate-gradient refinements. The default of jobs, scenarios and the bench.
    #[default]
    Hhj,
}

impl BendingModel {
    /// The model named `name` (`"hhj"` or `"edge"`; none: the default), or why not.
    pub fn parse(name: Option<&str>) -> Result<Self, String> {
        match name {
            None => Ok(Self::default()),
            Some("hhj") => Ok(Self::Hhj),
            Some("edge") => Ok(Self::Edge),
            Some(other) => Err(format!("must be \"hhj\" or \"edge\", got {other:?}")),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Edge => "edge",
            Self::Hhj => "hhj",
        }
    }
}

/// Prescribed values per vertex (increments δ or positions) and the output that receives
/// H_fc·(those values) for free rows.
pub type Coupling<'a> = Option<(&'a [Vector3<f64>], &'a mut [Vector3<f64>])>;

const PAIRS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
const STENCIL_PAIRS: [(usize, usize); 10] = [
    (0, 0),
    (0, 1),
    (0, 2),
    (0, 3),
    (1, 1),
    (1, 2),
    (1, 3),
    (2, 2),
    (2, 3),
    (3, 3),
];

/// The boundary conditions of one solve as the model needs them: which vertices are held, and the
/// bending weights that depend on it (see [`bending::rigid_side_extras`]).
#[derive(Debug, Clone)]
pub struct Supports {
    pub fixed: Vec<bool>,
    pub(crate) bending_extras: Vec<(usize, f64)>,
    /// The factorised HHJ moment mass of these held vertices (models with [`BendingModel::Hhj`]).
    pub(crate) hhj: Option<Arc<HhjSupport>>,
    /// Multiplier on the membrane stiffness (1 = physical; smaller during continuation).
    pub(crate) membrane_factor: f64,
    /// The membrane elements with the rest lengths of laid sets applied (see
    /// [`FixedSet::laid`]); `None`: the model's own.
    pub(crate) membrane: Option<Arc<[MembraneElement]>>,
}

impl ShellModel {
    /// The model with the edge bending energy (its constant sparse Hessian; the unit and theory
    /// tests of that energy build it so). Jobs, scenarios and the bench choose with
    /// [`ShellModel::with_bending`], by default the HHJ element.
    pub fn new(mesh: PlyMesh, material: Material) -> Result<Self, ModelError> {
        Self::with_bending(mesh, material, BendingModel::Edge)
    }

    /// The model with the bending energy discretised by `bending`.
    pub fn with_bending(
        mesh: PlyMesh,
        material: Material,
        bending_model: BendingModel,
    ) -> Result<Self, ModelError> {
        let n = mesh.vertex_count();
        if mesh.triangles.is_empty() {
            return Err(ModelError::Empty);
        }
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if let Some(&v) = tri.iter().find(|&&v| v >= n) {
                return Err(ModelError::BadIndex(t, v, n));
            }
        }
        // Rest coordinates in the material (fibre) frame for the membrane.
        let angle = material.frame_angle_rad();
        let (c, s) = (angle.cos(), angle.sin());
        let to_material = Matrix2::new(c, s, -s, c);
        let mut membrane = Vec::with_capacity(mesh.triangles.len());
        for (t, &tri) in mesh.triangles.iter().enumerate() {
            let rest: [Vector2<f64>; 3] = std::array::from_fn(|k| to_material * mesh.rest[tri[k]]);
            membrane.push(MembraneElement::new(tri, rest).ok_or(ModelError::Degenerate(t))?);
        }
        let topo = mesh.edge_topology().map_err(ModelError::Topology)?;
        let bending = bending::stencils(&mesh, &topo);
        let hhj = match bending_model {
            BendingModel::Edge => None,
            BendingModel::Hhj => Some(Hhj::new(&mesh, &bending).map_err(ModelError::Topology)?),
        };
        let (poisson, poisson_pairs) = bending::poisson_boundary_entries(&mesh, &topo);
        let masses_kg = gravity::lumped_masses(&mesh, material.areal_density_kg_m2());

        let pairs = mesh
            .triangles
            .iter()
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[0], t[2])])
            .chain(bending.iter().flat_map(|s| {
                let v = s.v;
                [
                    (v[0], v[1]),
                    (v[0], v[2]),
                    (v[0], v[3]),
                    (v[1], v[2]),
                    (v[1], v[3]),
                    (v[2], v[3]),
                ]
            }))
            .chain(poisson.iter().map(|&(a, b, _)| (a, b)));
        let pattern = BlockPattern::new(n, pairs);
        let symbolic =
            SymbolicFactor::analyse(3 * n, pattern.col_ptr.clone(), pattern.row_idx.clone())
                .map_err(ModelError::Factorisation)?;

        let membrane_blocks = membrane
            .iter()
            .map(|e| {
                PAIRS.map(|(i, j)| {
                    let (a, b) = (e.v[i].min(e.v[j]), e.v[i].max(e.v[j]));
                    pattern.block_index(a, b) as u32
                })
            })
            .collect();
        let b_nm = material.bending_rigidity_nm();
        let mut q: HashMap<(usize, usize), f64> = HashMap::new();
        for s in &bending {
            for i in 0..4 {
                for j in i..4 {
                    let (a, b) = (s.v[i].min(s.v[j]), s.v[i].max(s.v[j]));
                    *q.entry((a, b)).or_insert(0.0) += b_nm * s.w[i] * s.w[j];
                }
            }
        }
        // The Poisson boundary term is indefinite on its own; keep it only if the bending form
        // stays positive semi-definite on this mesh (checked by a lightly regularised Cholesky).
        let mut with_poisson = q.clone();
        for &(a, b, v) in &poisson {
            *with_poisson.entry((a, b)).or_insert(0.0) += b_nm * v;
        }
        let mut poisson_pairs = poisson_pairs;
        if !poisson.is_empty() && is_psd(&pattern, &symbolic, &with_poisson, n) {
            q = with_poisson;
        } else {
            poisson_pairs.clear();
        }
        let mut bending_entries: Vec<(u32, u32, u32, f64)> = q
            .into_iter()
            .map(|((a, b), v)| (a as u32, b as u32, pattern.block_index(a, b) as u32, v))
            .collect();
        bending_entries.sort_unstable_by_key(|e| (e.1, e.0));
        let stencil_blocks = bending
            .iter()
            .map(|s| {
                STENCIL_PAIRS.map(|(i, j)| {
                    let (a, b) = (s.v[i].min(s.v[j]), s.v[i].max(s.v[j]));
                    pattern.block_index(a, b) as u32
                })
            })
            .collect();
        let mean_edge_m = mesh.mean_edge_length();
        let stiffness = material.membrane_stiffness();
        let mut round_off = vec![0.0f64; n];
        for st in &bending {
            let wsum: f64 = st.w.iter().map(|w| w.abs()).sum();
            for k in 0..4 {
                round_off[st.v[k]] += b_nm * st.w[k].abs() * wsum;
            }
        }
        if !poisson_pairs.is_empty() {
            for &(a, b, v) in &poisson {
                round_off[a] += (b_nm * v).abs();
                round_off[b] += (b_nm * v).abs();
            }
        }
        let bending_round_off_n_m = round_off.iter().fold(0.0f64, |m, &r| m.max(r));
        Ok(Self {
            mesh,
            material,
            membrane,
            stiffness,
            bending,
            hhj,
            poisson_pairs,
            masses_kg,
            pattern,
            symbolic,
            membrane_blocks,
            bending_entries,
            stencil_blocks,
            mean_edge_m,
            bending_round_off_n_m,
        })
    }

    pub fn mesh(&self) -> &PlyMesh {
        &self.mesh
    }
    pub fn material(&self) -> &Material {
        &self.material
    }
    pub fn vertex_count(&self) -> usize {
        self.mesh.vertex_count()
    }
    /// Lumped vertex masses, kg.
    pub fn masses_kg(&self) -> &[f64] {
        &self.masses_kg
    }
    /// The whole sheet's weight under `gravity` (m/s²), N.
    pub fn weight_n(&self, gravity: &Vector3<f64>) -> f64 {
        self.masses_kg.iter().sum::<f64>() * gravity.norm()
    }
    pub fn symbolic(&self) -> &SymbolicFactor {
        &self.symbolic
    }
    pub(crate) fn pattern(&self) -> &BlockPattern {
        &self.pattern
    }
    /// Stored (upper-triangle) entries of the Hessian pattern.
    pub fn pattern_nnz(&self) -> usize {
        self.pattern.nnz()
    }

    /// The Hessian pattern as CSC arrays (column pointers, row indices), upper triangle.
    pub fn pattern_arrays(&self) -> (&[usize], &[usize]) {
        (&self.pattern.col_ptr, &self.pattern.row_idx)
    }

    /// The supports for a set of held vertices (`fixed[v]`), every element at its flat rest shape.
    pub fn supports(&self, fixed: Vec<bool>) -> Supports {
        let bending_extras = bending::rigid_side_extras(&self.bending, &self.mesh, &fixed);
        // The moment mass is positive definite by construction (a sum of per-triangle Gram
        // matrices of independent tensors); should its factorisation fail all the same, the
        // edge energy stands in.
        let hhj = self
            .hhj
            .as_ref()
            .and_then(|h| h.support(&fixed).ok())
            .map(Arc::new);
        Supports {
            fixed,
            bending_extras,
            hhj,
            membrane_factor: 1.0,
            membrane: None,
        }
    }

    /// The supports of the Dirichlet sets `sets` (every vertex index < the vertex count): their
    /// vertices held, and the rest lengths of the edges within a laid set taken from its targets.
    pub fn supports_for(&self, sets: &[FixedSet]) -> Supports {
        let n = self.vertex_count();
        let mut fixed = vec![false; n];
        let mut laid_at: Vec<Option<Point3>> = vec![None; n];
        for s in sets {
            for (&v, t) in s.vertices.iter().zip(&s.targets) {
                fixed[v] = true;
                laid_at[v] = s.laid.then_some(*t);
            }
        }
        let mut sup = self.supports(fixed);
        sup.membrane = self.laid_membrane(&laid_at);
        sup
    }

    /// The membrane elements with two or three vertices laid at `laid_at`: the rest length of an
    /// edge between two laid vertices becomes their distance there, the other edges keep theirs,
    /// the direction of a laid edge in the material frame is kept. An element whose new lengths
    /// make no triangle keeps its rest shape. `None` when no element changes.
    fn laid_membrane(&self, laid_at: &[Option<Point3>]) -> Option<Arc<[MembraneElement]>> {
        if laid_at.iter().all(Option::is_none) {
            return None;
        }
        let angle = self.material.frame_angle_rad();
        let (c, s) = (angle.cos(), angle.sin());
        let to_material = Matrix2::new(c, s, -s, c);
        let mut elements = self.membrane.clone();
        let mut changed = false;
        for e in elements.iter_mut() {
            let laid = e.v.map(|v| laid_at[v]);
            let count = laid.iter().filter(|p| p.is_some()).count();
            if count < 2 {
                continue;
            }
            let rest: [Vector2<f64>; 3] = e.v.map(|v| to_material * self.mesh.rest[v]);
            // Edge k runs from local vertex k to k + 1.
            let length = |k: usize| match (laid[k], laid[(k + 1) % 3]) {
                (Some(a), Some(b)) => (a - b).norm(),
                _ => (rest[(k + 1) % 3] - rest[k]).norm(),
            };
            let k = (0..3)
                .find(|&k| laid[k].is_some() && laid[(k + 1) % 3].is_some())
                .unwrap_or(0);
            let (a, b, cc) = (k, (k + 1) % 3, (k + 2) % 3);
            let (l_ab, l_bc, l_ca) = (length(a), length(b), length(cc));
            let unchanged = (0..3).all(|k| {
                let r = (rest[(k + 1) % 3] - rest[k]).norm();
                (length(k) - r).abs() <= 1e-12 * r
            });
            if unchanged || l_ab <= 0.0 {
                continue;
            }
            // Vertex c at l_ca from a and l_bc from b, on the left of a → b (counter-clockwise).
            let along = (l_ca * l_ca - l_bc * l_bc + l_ab * l_ab) / (2.0 * l_ab);
            let height2 = l_ca * l_ca - along * along;
            if height2.is_nan() || height2 <= 0.0 {
                continue;
            }
            let dir = (rest[b] - rest[a]) / (rest[b] - rest[a]).norm();
            let normal = Vector2::new(-dir.y, dir.x);
            let mut new_rest = rest;
            new_rest[b] = rest[a] + dir * l_ab;
            new_rest[cc] = rest[a] + dir * along + normal * height2.sqrt();
            if let Some(new) = MembraneElement::new(e.v, new_rest) {
                *e = new;
                changed = true;
            }
        }
        changed.then(|| Arc::from(elements))
    }

    /// The membrane elements a solve with `sup` uses.
    fn membrane_of<'a>(&'a self, sup: &'a Supports) -> &'a [MembraneElement] {
        sup.membrane.as_deref().unwrap_or(&self.membrane)
    }
    /// Size of the flat sheet (rest bounding-box diagonal), m.
    pub fn extent_m(&self) -> f64 {
        let (mut lo, mut hi) = (self.mesh.rest[0], self.mesh.rest[0]);
        for p in &self.mesh.rest {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        (hi - lo).norm().max(self.mean_edge_m)
    }

    /// The largest per-vertex sum of |B·wₚ|·Σ|w_q| over the bending stencils (and of |B·v| over
    /// the Poisson pairs), N/m: round-off of ε·|x| in the positions shows in a vertex's bending
    /// force as at most ε·|x| times this (a stiff plate meshed finely has bending forces that
    /// cancel from terms far larger than its membrane forces).
    pub fn bending_round_off_n_m(&self) -> f64 {
        self.bending_round_off_n_m
    }

    /// The bending energy (J) at `x`; with `grad`, adds its gradient (N).
    fn bending_energy(
        &self,
        sup: &Supports,
        x: &[Point3],
        grad: Option<&mut [Vector3<f64>]>,
    ) -> f64 {
        let b_nm = self.material.bending_rigidity_nm();
        if let (Some(h), Some(hs)) = (&self.hhj, &sup.hhj) {
            return h.energy(hs, &self.bending, b_nm, x, grad);
        }
        match grad {
            Some(g) => {
                bending::add_gradient(&self.bending, &sup.bending_extras, b_nm, x, g)
                    + bending::poisson_energy(&self.mesh, &self.poisson_pairs, b_nm, x, Some(g))
            }
            None => {
                bending::energy(&self.bending, &sup.bending_extras, b_nm, x)
                    + bending::poisson_energy(&self.mesh, &self.poisson_pairs, b_nm, x, None)
            }
        }
    }

    /// With an HHJ bending energy on `sup`, adds B·(Q_hhj − Q_edge)·v to `out` for every vertex
    /// (N for v in m): the exact bending Hessian minus the edge energy's that the assembled
    /// Newton matrix carries. Returns false (and adds nothing) for the edge energy.
    pub fn add_bending_correction(
        &self,
        sup: &Supports,
        v: &[Vector3<f64>],
        out: &mut [Vector3<f64>],
    ) -> bool {
        let (Some(h), Some(hs)) = (&self.hhj, &sup.hhj) else {
            return false;
        };
        let b_nm = self.material.bending_rigidity_nm();
        h.energy(hs, &self.bending, b_nm, v, Some(out));
        // The edge energy's gradient is linear in B: −Q_edge·v is its gradient at rigidity −B.
        bending::add_gradient(&self.bending, &sup.bending_extras, -b_nm, v, out);
        bending::poisson_energy(&self.mesh, &self.poisson_pairs, -b_nm, v, Some(out));
        true
    }

    /// With an HHJ bending energy on `sup`, the coefficients (e1, e2) (J) of its energy along the
    /// line x + α·d: E_b(x + α·d) = E_b(x) + α·e1 + α²·e2, exact for every α (one moment solve
    /// instead of one per trial point of a line search). `None` for the edge energy.
    pub fn bending_line(
        &self,
        sup: &Supports,
        x: &[Point3],
        d: &[Vector3<f64>],
    ) -> Option<(f64, f64)> {
        let (Some(h), Some(hs)) = (&self.hhj, &sup.hhj) else {
            return None;
        };
        Some(h.along(hs, &self.bending, self.material.bending_rigidity_nm(), x, d))
    }

    /// Membrane plus gravity energy (J) at `x`: [`Self::energies`] without the bending term.
    pub fn membrane_gravity_j(&self, x: &[Point3], g: &Vector3<f64>, sup: &Supports) -> f64 {
        let c = &(self.stiffness * sup.membrane_factor);
        self.membrane_of(sup)
            .iter()
            .map(|e| e.energy(x, c))
            .sum::<f64>()
            + gravity::energy(&self.masses_kg, g, x)
    }

    /// Which bending energy this model uses.
    pub fn bending_model(&self) -> BendingModel {
        if self.hhj.is_some() {
            BendingModel::Hhj
        } else {
            BendingModel::Edge
        }
    }

    /// Mean rest edge length, m.
    pub fn mean_edge_m(&self) -> f64 {
        self.mean_edge_m
    }

    /// The flat rest state placed at z = 0: (u, v, 0) per vertex, m.
    pub fn flat(&self) -> Vec<Point3> {
        self.mesh
            .rest
            .iter()
            .map(|p| Point3::new(p.x, p.y, 0.0))
            .collect()
    }

    /// Energies at `x` (J), with gravity `g` (m/s²).
    pub fn energies(&self, x: &[Point3], g: &Vector3<f64>, sup: &Supports) -> Energies {
        let c = &(self.stiffness * sup.membrane_factor);
        Energies {
            membrane_j: self.membrane_of(sup).iter().map(|e| e.energy(x, c)).sum(),
            bending_j: self.bending_energy(sup, x, None),
            gravity_j: gravity::energy(&self.masses_kg, g, x),
        }
    }

    /// Membrane and bending energy (J) of the elements (triangles, bending edges) with at least one
    /// vertex where `free[v]` — the elastic energy of the undraped sheet (SPEC §4 constraint 1),
    /// without the energy the draped part stores by lying on a curved mold. Full membrane
    /// stiffness, the rest lengths of `sup`'s laid sets, no clamp corrections.
    pub fn elastic_energy_of(&self, x: &[Point3], free: &[bool], sup: &Supports) -> (f64, f64) {
        let c = &self.stiffness;
        let membrane = self
            .membrane_of(sup)
            .iter()
            .filter(|e| e.v.iter().any(|&v| free[v]))
            .map(|e| e.energy(x, c))
            .sum();
        let b = self.material.bending_rigidity_nm();
        let touches = |s: &BendingStencil| s.v.iter().any(|&v| free[v]);
        let bending = match (&self.hhj, &sup.hhj) {
            (Some(h), Some(hs)) => h
                .edge_energies(hs, &self.bending, b, x)
                .iter()
                .zip(&self.bending)
                .filter(|(_, s)| touches(s))
                .map(|(e, _)| e)
                .sum(),
            _ => self
                .bending
                .iter()
                .filter(|s| touches(s))
                .map(|s| 0.5 * b * s.apply(x).norm_squared())
                .sum(),
        };
        (membrane, bending)
    }

    /// Energies and the gradient ∂E/∂x (N) at `x`.
    pub fn gradient(
        &self,
        x: &[Point3],
        g: &Vector3<f64>,
        sup: &Supports,
        grad: &mut [Vector3<f64>],
    ) -> Energies {
        for (gi, m) in grad.iter_mut().zip(&self.masses_kg) {
            *gi = -g * *m;
        }
        let c = &(self.stiffness * sup.membrane_factor);
        let mut membrane_j = 0.0;
        for e in self.membrane_of(sup) {
            let (en, ge) = e.gradient(x, c);
            membrane_j += en;
            for k in 0..3 {
                grad[e.v[k]] += ge[k];
            }
        }
        let bending_j = self.bending_energy(sup, x, Some(grad));
        Energies {
            membrane_j,
            bending_j,
            gravity_j: gravity::energy(&self.masses_kg, g, x),
        }
    }

    /// Energies, gradient (N) and the Hessian values (N/m, upper CSC in `pattern()` order) at `x`.
    /// Rows and columns of `fixed` vertices are replaced by identity rows. `coupling`, when given,
    /// receives H_fc·δ for the prescribed increments `delta` of fixed vertices (zero elsewhere), the
    /// term that moves free vertices along with a moved clamp in the Newton step.
    /// `geometric_stress`, when given, is the membrane stress per element (Voigt, N/m, element
    /// order) used in the geometric stiffness instead of each element's own (an element without
    /// an entry uses its own); the energy and the gradient are always the exact ones.
    #[allow(clippy::too_many_arguments)]
    pub fn hessian(
        &self,
        x: &[Point3],
        g: &Vector3<f64>,
        sup: &Supports,
        project: bool,
        grad: &mut [Vector3<f64>],
        values: &mut [f64],
        mut coupling: Coupling<'_>,
        geometric_stress: Option<&[Vector3<f64>]>,
    ) -> Energies {
        let fixed = &sup.fixed;
        values.iter_mut().for_each(|v| *v = 0.0);
        for (gi, m) in grad.iter_mut().zip(&self.masses_kg) {
            *gi = -g * *m;
        }
        if let Some((_, out)) = coupling.as_mut() {
            out.iter_mut().for_each(|v| *v = Vector3::zeros());
        }
        let pat = &self.pattern;
        // Bending: constant B·Q ⊗ I₃, plus the rigid-side extras.
        let b_nm = self.material.bending_rigidity_nm();
        let extra_entries = sup.bending_extras.iter().flat_map(|&(i, f)| {
            let s = &self.bending[i];
            let blocks = &self.stencil_blocks[i];
            STENCIL_PAIRS.iter().zip(blocks).map(move |(&(p, q), &k)| {
                let (a, b) = (s.v[p].min(s.v[q]), s.v[p].max(s.v[q]));
                (a as u32, b as u32, k, f * b_nm * s.w[p] * s.w[q])
            })
        });
        self.scatter_scalar(
            self.bending_entries.iter().copied().chain(extra_entries),
            fixed,
            values,
            coupling.as_mut().map(|(d, o)| (*d, &mut **o)),
        );
        let bending_j = self.bending_energy(sup, x, Some(grad));
        // Membrane.
        let c = &(self.stiffness * sup.membrane_factor);
        let mut membrane_j = 0.0;
        for (t_index, (e, blocks)) in self
            .membrane_of(sup)
            .iter()
            .zip(&self.membrane_blocks)
            .enumerate()
        {
            if e.v.iter().all(|&v| fixed[v]) {
                // Only fixed–fixed blocks, which become identity rows: the energy and the
                // gradient (the reactions) are all this element contributes.
                let (en, ge) = e.gradient(x, c);
                membrane_j += en;
                for k in 0..3 {
                    grad[e.v[k]] += ge[k];
                }
                continue;
            }
            let t = e.hessian(x, c, project, geometric_stress.and_then(|s| s.get(t_index)));
            membrane_j += t.energy;
            for k in 0..3 {
                grad[e.v[k]] += t.gradient[k];
            }
            for (pair, &(i, j)) in PAIRS.iter().enumerate() {
                let (vi, vj) = (e.v[i], e.v[j]);
                match (fixed[vi], fixed[vj]) {
                    (false, false) => {
                        let k = blocks[pair] as usize;
                        if vi == vj {
                            for q in 0..3 {
                                for p in 0..=q {
                                    values[pat.slot(vi, k, p, q)] +=
                                        t.hessian[(3 * i + p, 3 * i + q)];
                                }
                            }
                        } else {
                            // Block (i, j) of the element Hessian goes to rows of min, cols of max.
                            let (li, lj, b) = if vi < vj { (i, j, vj) } else { (j, i, vi) };
                            for q in 0..3 {
                                for p in 0..3 {
                                    values[pat.slot(b, k, p, q)] +=
                                        t.hessian[(3 * li + p, 3 * lj + q)];
                                }
                            }
                        }
                    }
                    (true, false) | (false, true) => {
                        if let Some((delta, out)) = coupling.as_mut() {
                            // Free vertex row, fixed vertex column.
                            let (lf, lc) = if fixed[vi] { (j, i) } else { (i, j) };
                            let blk = t.hessian.fixed_view::<3, 3>(3 * lf, 3 * lc);
                            out[e.v[lf]] += blk * delta[e.v[lc]];
                        }
                    }
                    (true, true) => {}
                }
            }
        }
        self.set_identity_rows(fixed, values);
        Energies {
            membrane_j,
            bending_j,
            gravity_j: gravity::energy(&self.masses_kg, g, x),
        }
    }

    /// The membrane stress of every element at `x` (Voigt, N/m), into `out` (element order).
    pub fn membrane_stresses(&self, x: &[Point3], sup: &Supports, out: &mut Vec<Vector3<f64>>) {
        let c = &(self.stiffness * sup.membrane_factor);
        out.clear();
        out.extend(self.membrane_of(sup).iter().map(|e| e.stress(x, c)));
    }

    /// The membrane stress of every element at `x` linearised along the displacement `dx` (m)
    /// (Voigt, N/m), into `out` (element order).
    pub fn linearised_stresses(
        &self,
        x: &[Point3],
        dx: &[Vector3<f64>],
        sup: &Supports,
        out: &mut Vec<Vector3<f64>>,
    ) {
        let c = &(self.stiffness * sup.membrane_factor);
        out.clear();
        out.extend(
            self.membrane_of(sup)
                .iter()
                .map(|e| e.linearised_stress(x, dx, c)),
        );
    }

    /// The constant bending system for the initial guess: B·Q_ff (+ identity rows for fixed
    /// vertices) into `values`, and Q_fc·x_c (N) into `coupling` for the fixed positions in `x`.
    pub fn bending_system(
        &self,
        x: &[Point3],
        fixed: &[bool],
        values: &mut [f64],
        coupling: &mut [Vector3<f64>],
    ) {
        values.iter_mut().for_each(|v| *v = 0.0);
        coupling.iter_mut().for_each(|v| *v = Vector3::zeros());
        self.scatter_scalar(
            self.bending_entries.iter().copied(),
            fixed,
            values,
            Some((x, coupling)),
        );
        self.set_identity_rows(fixed, values);
    }

    /// Adds scalar entries (a, b, block, value) ⊗ I₃ to the free–free part of `values`; for
    /// free–fixed pairs adds value·v_fixed to `coupling.1[free]`, with v from `coupling.0`.
    fn scatter_scalar(
        &self,
        entries: impl Iterator<Item = (u32, u32, u32, f64)>,
        fixed: &[bool],
        values: &mut [f64],
        mut coupling: Coupling<'_>,
    ) {
        let pat = &self.pattern;
        for (a, b, k, v) in entries {
            let (a, b, k) = (a as usize, b as usize, k as usize);
            match (fixed[a], fixed[b]) {
                (false, false) => {
                    for p in 0..3 {
                        values[pat.slot(b, k, p, p)] += v;
                    }
                }
                (true, false) | (false, true) => {
                    if let Some((src, out)) = coupling.as_mut() {
                        if fixed[a] {
                            out[b] += src[a] * v;
                        } else {
                            out[a] += src[b] * v;
                        }
                    }
                }
                (true, true) => {}
            }
        }
    }

    /// Replaces the diagonal blocks of fixed vertices by identities (their other entries are
    /// never filled).
    fn set_identity_rows(&self, fixed: &[bool], values: &mut [f64]) {
        let pat = &self.pattern;
        for (v, &f) in fixed.iter().enumerate() {
            if f {
                let k = pat.block_index(v, v);
                for q in 0..3 {
                    for p in 0..=q {
                        values[pat.slot(v, k, p, q)] = if p == q { 1.0 } else { 0.0 };
                    }
                }
            }
        }
    }

    /// Index of the diagonal entry of DOF 3v + p in the values array.
    pub(crate) fn diagonal_slot(&self, v: usize, p: usize) -> usize {
        let k = self.pattern.block_index(v, v);
        self.pattern.slot(v, k, p, p)
    }
}

/// Whether the scalar quadratic form `q` (a ≤ b entries) ⊗ I₃ is positive semi-definite, tested by
/// a Cholesky factorisation after adding 1e-10 of its largest diagonal entry.
fn is_psd(
    pattern: &BlockPattern,
    symbolic: &SymbolicFactor,
    q: &HashMap<(usize, usize), f64>,
    n: usize,
) -> bool {
    let mut values = vec![0.0; pattern.nnz()];
    let mut max_diag = 0.0f64;
    for (&(a, b), &v) in q {
        let k = pattern.block_index(a, b);
        for p in 0..3 {
            values[pattern.slot(b, k, p, p)] += v;
        }
        if a == b {
            max_diag = max_diag.max(v.abs());
        }
    }
    let delta = 1e-10 * max_diag.max(1e-300);
    for v in 0..n {
        let k = pattern.block_index(v, v);
        for p in 0..3 {
            values[pattern.slot(v, k, p, p)] += delta;
        }
    }
    let mut factor = super::sparse_cholesky::NumericFactor::new(symbolic);
    factor.factorize(&values).is_ok()
}
