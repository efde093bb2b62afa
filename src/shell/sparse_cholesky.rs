//! Sparse Cholesky (LLᵀ) on faer: the symbolic analysis (AMD ordering, elimination tree, supernodes)
//! is done once per pattern and shared (`Arc`) by every numeric factorisation, in any thread.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// The symbolic factorisation of an upper-triangular CSC pattern.
#[derive(Debug, Clone)]
pub struct SymbolicFactor {
    inner: Arc<SymbolicCholesky<usize>>,
    col_ptr: Arc<Vec<usize>>,
    row_idx: Arc<Vec<usize>>,
}

/// A numeric factorisation with its own workspace; reusable for many factorise/solve rounds.
pub struct NumericFactor {
    symbolic: SymbolicFactor,
    l_values: Vec<f64>,
    buffer: MemBuffer,
    factored: bool,
}

impl SymbolicFactor {
    /// Analyses the pattern given by `col_ptr`/`row_idx` (upper triangle, rows sorted per column).
    pub fn analyse(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>) -> Result<Self, String> {
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let inner = factorize_symbolic_cholesky(
            sym,
            Side::Upper,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| format!("symbolic Cholesky failed: {e:?}"))?;
        Ok(Self {
            inner: Arc::new(inner),
            col_ptr: Arc::new(col_ptr),
            row_idx: Arc::new(row_idx),
        })
    }

    pub fn dim(&self) -> usize {
        self.inner.nrows()
    }

    /// Stored entries of the factor L.
    pub fn factor_nnz(&self) -> usize {
        self.inner.len_val()
    }
}

impl NumericFactor {
    pub fn new(symbolic: &SymbolicFactor) -> Self {
        let par = Par::Seq;
        let req = StackReq::any_of(&[
            symbolic
                .inner
                .factorize_numeric_llt_scratch::<f64>(par, Default::default()),
            symbolic.inner.solve_in_place_scratch::<f64>(1, par),
        ]);
        Self {
            symbolic: symbolic.clone(),
            l_values: vec![0.0; symbolic.inner.len_val()],
            buffer: MemBuffer::new(req),
            factored: false,
        }
    }

    /// Factorises the matrix with this pattern and `values` (upper triangle). Fails when the matrix
    /// is not numerically positive definite.
    pub fn factorize(&mut self, values: &[f64]) -> Result<(), String> {
        let n = self.symbolic.dim();
        let sym = SymbolicSparseColMatRef::new_checked(
            n,
            n,
            &self.symbolic.col_ptr,
            None,
            &self.symbolic.row_idx,
        );
        let a = SparseColMatRef::new(sym, values);
        self.factored = false;
        self.symbolic
            .inner
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                a,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.buffer),
                Default::default(),
            )
            .map_err(|e| format!("{e:?}"))?;
        self.factored = true;
        Ok(())
    }

    /// Solves A·x = rhs in place with the last successful factorisation.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        assert!(self.factored, "solve before a successful factorisation");
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic.inner, &self.l_values);
        let n = rhs.len();
        let mat = MatMut::from_column_major_slice_mut(rhs, n, 1);
        llt.solve_in_place_with_conj(Conj::No, mat, Par::Seq, MemStack::new(&mut self.buffer));
    }
}
