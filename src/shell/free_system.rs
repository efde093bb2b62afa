//! The Newton system restricted to the free vertices' DOFs. The assembled Hessian keeps every
//! vertex's DOFs (fixed vertices as identity rows, one pattern per mesh); factorising it whole
//! spends the same work on a sheet that is mostly draped onto the mold as on a free one. This
//! system gathers the free–free block H_ff out of the full values, factorises only that, and
//! scatters the solution back, leaving the fixed rows of the right-hand side (the prescribed
//! increments) in place.
//!
//! The symbolic analysis of H_ff's pattern is made once per set of fixed vertices and kept while
//! the set repeats (every Newton iteration, load step and continuation stage of a solve, and the
//! next solve when it holds the same vertices). With no vertex fixed it is the mesh's own shared
//! analysis.

use super::sparse_cholesky::{NumericFactor, SymbolicFactor};

/// A factorisable H_ff for one set of fixed vertices.
pub struct FreeSystem {
    /// `fixed[v]` of the vertex set this system was built for.
    fixed: Vec<bool>,
    /// Full DOF index (3v + p) of each reduced DOF, ascending.
    free_dofs: Vec<usize>,
    /// For each entry of H_ff in the factorisation's (permuted) layout, its slot in the full
    /// values.
    slots: Vec<usize>,
    rhs: Vec<f64>,
    factor: Option<NumericFactor>,
}

impl FreeSystem {
    /// No system yet (built for no vertex set; nothing allocated).
    pub fn unbuilt() -> Self {
        Self {
            fixed: Vec::new(),
            free_dofs: Vec::new(),
            slots: Vec::new(),
            rhs: Vec::new(),
            factor: None,
        }
    }

    /// The system with every vertex free: the mesh's shared symbolic analysis.
    pub fn all_free(n_vertices: usize, symbolic: &SymbolicFactor) -> Self {
        Self {
            fixed: vec![false; n_vertices],
            free_dofs: (0..3 * n_vertices).collect(),
            slots: symbolic.sources().to_vec(),
            rhs: vec![0.0; 3 * n_vertices],
            factor: Some(NumericFactor::new(symbolic)),
        }
    }

    /// Whether this system was built for exactly these fixed vertices.
    pub fn is_for(&self, fixed: &[bool]) -> bool {
        self.fixed == fixed
    }

    /// H_ff of the full upper CSC pattern `(col_ptr, row_idx)` of 3n DOFs for the vertices not
    /// in `fixed`, with its own symbolic analysis (or none when no vertex is free).
    pub fn restricted(
        fixed: &[bool],
        col_ptr: &[usize],
        row_idx: &[usize],
    ) -> Result<Self, String> {
        let n_dofs = 3 * fixed.len();
        let mut reduced_of = vec![usize::MAX; n_dofs];
        let mut free_dofs = Vec::new();
        for (dof, r) in reduced_of.iter_mut().enumerate() {
            if !fixed[dof / 3] {
                *r = free_dofs.len();
                free_dofs.push(dof);
            }
        }
        let mut r_col_ptr = Vec::with_capacity(free_dofs.len() + 1);
        let mut r_row_idx = Vec::new();
        let mut gather = Vec::new();
        r_col_ptr.push(0);
        for &c in &free_dofs {
            for s in col_ptr[c]..col_ptr[c + 1] {
                // The map is monotone: rows stay sorted within a column, upper stays upper.
                let r = reduced_of[row_idx[s]];
                if r != usize::MAX {
                    r_row_idx.push(r);
                    gather.push(s);
                }
            }
            r_col_ptr.push(r_row_idx.len());
        }
        let (factor, slots) = if free_dofs.is_empty() {
            (None, Vec::new())
        } else {
            let symbolic = SymbolicFactor::analyse(free_dofs.len(), r_col_ptr, r_row_idx)?;
            let slots = symbolic.sources().iter().map(|&k| gather[k]).collect();
            (Some(NumericFactor::new(&symbolic)), slots)
        };
        Ok(Self {
            fixed: fixed.to_vec(),
            rhs: vec![0.0; free_dofs.len()],
            free_dofs,
            slots,
            factor,
        })
    }

    /// Free DOFs of the system.
    pub fn dim(&self) -> usize {
        self.free_dofs.len()
    }

    /// Factorises H_ff taken from `full_values` (the full pattern's values). Fails when it is
    /// not numerically positive definite.
    pub fn factorize(&mut self, full_values: &[f64]) -> Result<(), String> {
        let Some(factor) = self.factor.as_mut() else {
            return Ok(());
        };
        factor.factorize_gathered(full_values, &self.slots)
    }

    /// Solves H_ff·x_f = rhs_f in place in the full-length `rhs` (3n); the fixed DOFs' entries
    /// are left as they are.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let Some(factor) = self.factor.as_mut() else {
            return;
        };
        for (r, &d) in self.rhs.iter_mut().zip(&self.free_dofs) {
            *r = rhs[d];
        }
        factor.solve_in_place(&mut self.rhs);
        for (r, &d) in self.rhs.iter().zip(&self.free_dofs) {
            rhs[d] = *r;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shell::pattern::BlockPattern;

    /// A chain of vertices 0–1–…–(n−1), each coupled to its two next neighbours: the full
    /// system with identity rows for the fixed vertices and the free system give the same
    /// solution, computed independently by dense elimination of the free block.
    #[test]
    fn the_free_block_solves_like_the_full_system_with_identity_rows() {
        let n = 7;
        let pairs = (0..n - 1)
            .map(|i| (i, i + 1))
            .chain((0..n - 2).map(|i| (i, i + 2)));
        let pat = BlockPattern::new(n, pairs);
        let fixed = [false, true, false, false, true, true, false];
        // A symmetric positive definite matrix on the pattern: entry (r, c) = 1/(1+|r−c|) off
        // the diagonal, 10 on it.
        let mut values = vec![0.0; pat.nnz()];
        for c in 0..3 * n {
            for s in pat.col_ptr[c]..pat.col_ptr[c + 1] {
                let r = pat.row_idx[s];
                values[s] = if r == c {
                    10.0
                } else {
                    1.0 / (1.0 + (c - r) as f64)
                };
            }
        }
        let mut sys = FreeSystem::restricted(&fixed, &pat.col_ptr, &pat.row_idx).unwrap();
        assert!(sys.is_for(&fixed));
        assert_eq!(sys.dim(), 3 * 4);
        sys.factorize(&values).unwrap();
        let b: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut x = b.clone();
        sys.solve_in_place(&mut x);
        // Dense reference: A_ff x_f = b_f.
        let free: Vec<usize> = (0..3 * n).filter(|&d| !fixed[d / 3]).collect();
        let entry = |r: usize, c: usize| {
            let (r, c) = (r.min(c), r.max(c));
            (pat.col_ptr[c]..pat.col_ptr[c + 1])
                .find(|&s| pat.row_idx[s] == r)
                .map_or(0.0, |s| values[s])
        };
        let a = nalgebra::DMatrix::from_fn(free.len(), free.len(), |i, j| entry(free[i], free[j]));
        let bf = nalgebra::DVector::from_iterator(free.len(), free.iter().map(|&d| b[d]));
        let xf = a.cholesky().unwrap().solve(&bf);
        for (i, &d) in free.iter().enumerate() {
            assert!(
                (x[d] - xf[i]).abs() < 1e-12,
                "dof {d}: {} vs {}",
                x[d],
                xf[i]
            );
        }
        for d in (0..3 * n).filter(|&d| fixed[d / 3]) {
            assert_eq!(x[d], b[d], "fixed dof {d} untouched");
        }
    }

    #[test]
    fn every_vertex_fixed_leaves_the_rhs_alone() {
        let pat = BlockPattern::new(2, [(0, 1)].into_iter());
        let mut sys = FreeSystem::restricted(&[true, true], &pat.col_ptr, &pat.row_idx).unwrap();
        assert_eq!(sys.dim(), 0);
        sys.factorize(&vec![1.0; pat.nnz()]).unwrap();
        let mut rhs = vec![3.0; 6];
        sys.solve_in_place(&mut rhs);
        assert_eq!(rhs, vec![3.0; 6]);
    }
}
