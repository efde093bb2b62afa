//! Sparse Cholesky (LLᵀ) on faer: the symbolic analysis (AMD ordering, elimination tree, supernodes)
//! is done once per pattern and shared (`Arc`) by every numeric factorisation, in any thread.
//!
//! The fill-reducing permutation P is applied to the *pattern* once, at analysis: the analysis
//! keeps the triangle of P·A·Pᵀ that faer's numeric factorisation reads (lower for supernodal,
//! upper for simplicial) with, for each of its entries, the slot of the input (upper CSC) values
//! it comes from. A factorisation then gathers the values into that layout and hands faer an
//! unpermuted matrix, instead of faer permuting the matrix again at every factorisation (the
//! same entries in the same order: the factor is bit for bit the one faer computes with the
//! ordering itself). Solves permute the right-hand side.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::linalg::{SupernodalThreshold, amd, cholesky};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// The symbolic factorisation of an upper-triangular CSC pattern.
#[derive(Debug, Clone)]
pub struct SymbolicFactor {
    /// Analysis of the permuted matrix P·A·Pᵀ (no further ordering).
    inner: Arc<SymbolicCholesky<usize>>,
    layout: Arc<PermutedLayout>,
}

/// The triangle of P·A·Pᵀ that the numeric factorisation reads, as CSC.
#[derive(Debug)]
struct PermutedLayout {
    /// `perm_fwd[new] = old` index (faer's convention: (P·x)[i] = x[perm_fwd[i]]).
    perm_fwd: Vec<usize>,
    /// `perm_inv[old] = new` index.
    perm_inv: Vec<usize>,
    side: Side,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// For each stored entry, the slot of the input (upper CSC) values it takes.
    source: Vec<usize>,
}

/// A numeric factorisation with its own workspace; reusable for many factorise/solve rounds.
pub struct NumericFactor {
    symbolic: SymbolicFactor,
    /// The matrix's values in the permuted layout.
    a_values: Vec<f64>,
    l_values: Vec<f64>,
    /// The permuted right-hand side of a solve.
    x: Vec<f64>,
    buffer: MemBuffer,
    factored: bool,
}

/// The `side` triangle of P·A·Pᵀ for the upper triangle of A given by `(col_ptr, row_idx)`
/// (`perm_inv[old] = new`), entries of each column in the order faer's
/// `permute_self_adjoint_to_unsorted` puts them, with each entry's input slot.
fn permute_pattern(
    col_ptr: &[usize],
    row_idx: &[usize],
    perm_inv: &[usize],
    side: Side,
) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let n = perm_inv.len();
    // The new column of input entry (old_i, old_j), old_i ≤ old_j, and its new row.
    let place = |old_i: usize, old_j: usize| {
        let (i, j) = (perm_inv[old_i], perm_inv[old_j]);
        let lower = match side {
            Side::Lower => i >= j,
            Side::Upper => i <= j,
        };
        if lower { (j, i) } else { (i, j) }
    };
    let mut next = vec![0usize; n];
    for old_j in 0..n {
        for &old_i in &row_idx[col_ptr[old_j]..col_ptr[old_j + 1]] {
            next[place(old_i, old_j).0] += 1;
        }
    }
    let mut new_col_ptr = Vec::with_capacity(n + 1);
    new_col_ptr.push(0);
    for c in next.iter_mut() {
        let start = *new_col_ptr.last().unwrap();
        new_col_ptr.push(start + *c);
        *c = start;
    }
    let nnz = new_col_ptr[n];
    let mut new_row_idx = vec![0usize; nnz];
    let mut source = vec![0usize; nnz];
    for old_j in 0..n {
        for slot in col_ptr[old_j]..col_ptr[old_j + 1] {
            let (j, i) = place(row_idx[slot], old_j);
            new_row_idx[next[j]] = i;
            source[next[j]] = slot;
            next[j] += 1;
        }
    }
    (new_col_ptr, new_row_idx, source)
}

impl SymbolicFactor {
    /// Analyses the pattern given by `col_ptr`/`row_idx` (upper triangle, rows sorted per column).
    pub fn analyse(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>) -> Result<Self, String> {
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let fail = |e| format!("symbolic Cholesky failed: {e:?}");
        // The AMD ordering, as faer's own analysis computes it.
        let mut perm_fwd = vec![0usize; n];
        let mut perm_inv = vec![0usize; n];
        let mut mem = MemBuffer::new(amd::order_maybe_unsorted_scratch::<usize>(n, row_idx.len()));
        let params = CholeskySymbolicParams::default();
        let flops = amd::order_maybe_unsorted(
            &mut perm_fwd,
            &mut perm_inv,
            sym,
            params.amd_params,
            MemStack::new(&mut mem),
        )
        .map_err(fail)?;
        // The analysis of P·A·Pᵀ (upper triangle), choosing supernodal or simplicial by the
        // rule faer applies with AMD's flop count.
        let upper = permute_pattern(&col_ptr, &row_idx, &perm_inv, Side::Upper);
        let (up_ptr, up_idx) = (&upper.0, &upper.1);
        let permuted = SymbolicSparseColMatRef::new_unsorted_checked(n, n, up_ptr, None, up_idx);
        let analyse = |threshold| {
            factorize_symbolic_cholesky(
                permuted,
                Side::Upper,
                SymmetricOrdering::Identity,
                CholeskySymbolicParams {
                    supernodal_flop_ratio_threshold: threshold,
                    ..CholeskySymbolicParams::default()
                },
            )
            .map_err(fail)
        };
        // The factor's entry count (elimination tree and column counts of P·A·Pᵀ).
        let mut etree = vec![0isize; n];
        let mut col_counts = vec![0usize; n];
        let mut mem = MemBuffer::new(
            cholesky::simplicial::prefactorize_symbolic_cholesky_scratch::<usize>(n, up_idx.len()),
        );
        cholesky::simplicial::prefactorize_symbolic_cholesky(
            &mut etree,
            &mut col_counts,
            permuted,
            MemStack::new(&mut mem),
        );
        let l_nnz = col_counts.iter().sum::<usize>() as f64;
        let supernodal = (flops.n_div + flops.n_mult_subs_ldl) / l_nnz
            > params.supernodal_flop_ratio_threshold.0 * SUPERNODAL_RATIO_FACTOR;
        let inner = analyse(if supernodal {
            SupernodalThreshold::FORCE_SUPERNODAL
        } else {
            SupernodalThreshold::FORCE_SIMPLICIAL
        })?;
        // The triangle the numeric factorisation reads without copying: lower for supernodal,
        // upper for simplicial.
        let (side, (col_ptr, row_idx, source)) = match inner.raw() {
            SymbolicCholeskyRaw::Supernodal(_) => (
                Side::Lower,
                permute_pattern(&col_ptr, &row_idx, &perm_inv, Side::Lower),
            ),
            SymbolicCholeskyRaw::Simplicial(_) => (Side::Upper, upper),
        };
        Ok(Self {
            inner: Arc::new(inner),
            layout: Arc::new(PermutedLayout {
                perm_fwd,
                perm_inv,
                side,
                col_ptr,
                row_idx,
                source,
            }),
        })
    }

    pub fn dim(&self) -> usize {
        self.inner.nrows()
    }

    /// Stored entries of the factor L.
    pub fn factor_nnz(&self) -> usize {
        self.inner.len_val()
    }

    /// For each entry of the matrix in the analysis' layout, its slot in the upper CSC values
    /// the pattern was given as.
    pub fn sources(&self) -> &[usize] {
        &self.layout.source
    }
}

/// The most right-hand sides one solve takes (the three coordinates of the HHJ moments); the
/// workspace is sized for them once.
pub const SOLVE_COLUMNS_MAX: usize = 3;

/// faer's `CHOLESKY_SUPERNODAL_RATIO_FACTOR` (not public): the analysis is supernodal when the
/// flop count per factor entry exceeds the threshold times this.
const SUPERNODAL_RATIO_FACTOR: f64 = 40.0;

impl NumericFactor {
    pub fn new(symbolic: &SymbolicFactor) -> Self {
        let par = Par::Seq;
        let req = StackReq::any_of(&[
            symbolic
                .inner
                .factorize_numeric_llt_scratch::<f64>(par, Default::default()),
            symbolic
                .inner
                .solve_in_place_scratch::<f64>(SOLVE_COLUMNS_MAX, par),
        ]);
        Self {
            symbolic: symbolic.clone(),
            a_values: vec![0.0; symbolic.layout.source.len()],
            l_values: vec![0.0; symbolic.inner.len_val()],
            x: vec![0.0; SOLVE_COLUMNS_MAX * symbolic.dim()],
            buffer: MemBuffer::new(req),
            factored: false,
        }
    }

    /// Factorises the matrix with this pattern and `values` (upper triangle). Fails when the matrix
    /// is not numerically positive definite.
    pub fn factorize(&mut self, values: &[f64]) -> Result<(), String> {
        let symbolic = self.symbolic.clone();
        self.factorize_gathered(values, &symbolic.layout.source)
    }

    /// Factorises the matrix whose k-th entry in the analysis' layout is `values[slots[k]]`
    /// (`slots`: [`SymbolicFactor::sources`] composed with the caller's own map into `values`).
    pub fn factorize_gathered(&mut self, values: &[f64], slots: &[usize]) -> Result<(), String> {
        let layout = &self.symbolic.layout;
        assert_eq!(
            slots.len(),
            self.a_values.len(),
            "one slot per stored entry"
        );
        for (a, &s) in self.a_values.iter_mut().zip(slots) {
            *a = values[s];
        }
        let n = self.symbolic.dim();
        let sym = SymbolicSparseColMatRef::new_unsorted_checked(
            n,
            n,
            &layout.col_ptr,
            None,
            &layout.row_idx,
        );
        let a = SparseColMatRef::new(sym, &self.a_values);
        self.factored = false;
        self.symbolic
            .inner
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                a,
                layout.side,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.buffer),
                Default::default(),
            )
            .map_err(|e| format!("{e:?}"))?;
        self.factored = true;
        Ok(())
    }

    /// Solves A·X = RHS in place for `rhs` holding `k` ≤ [`SOLVE_COLUMNS_MAX`] right-hand sides
    /// one after another (column-major n × k), with the last successful factorisation: one pass
    /// over the factor.
    pub fn solve_columns_in_place(&mut self, rhs: &mut [f64], k: usize) {
        assert!(self.factored, "solve before a successful factorisation");
        assert!(
            k <= SOLVE_COLUMNS_MAX,
            "at most {SOLVE_COLUMNS_MAX} columns"
        );
        let n = self.symbolic.dim();
        assert_eq!(rhs.len(), n * k, "n × k right-hand sides");
        let layout = &self.symbolic.layout;
        let x = &mut self.x[..n * k];
        for c in 0..k {
            for (xi, &old) in x[c * n..(c + 1) * n].iter_mut().zip(&layout.perm_fwd) {
                *xi = rhs[c * n + old];
            }
        }
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic.inner, &self.l_values);
        let mat = MatMut::from_column_major_slice_mut(x, n, k);
        llt.solve_in_place_with_conj(Conj::No, mat, Par::Seq, MemStack::new(&mut self.buffer));
        for c in 0..k {
            for (r, &new) in rhs[c * n..(c + 1) * n].iter_mut().zip(&layout.perm_inv) {
                *r = x[c * n + new];
            }
        }
    }

    /// Solves A·x = rhs in place with the last successful factorisation.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        self.solve_columns_in_place(rhs, 1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shell::pattern::BlockPattern;

    /// The block pattern of an nx × ny grid of vertices (each coupled to its 8 neighbours) with
    /// symmetric, diagonally dominant values.
    fn grid(nx: usize, ny: usize) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let id = |i: usize, j: usize| i + nx * j;
        let mut pairs = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                for (di, dj) in [(1, 0), (0, 1), (1, 1)] {
                    if i + di < nx && j + dj < ny {
                        pairs.push((id(i, j), id(i + di, j + dj)));
                    }
                }
                if i > 0 && j + 1 < ny {
                    pairs.push((id(i, j), id(i - 1, j + 1)));
                }
            }
        }
        let pat = BlockPattern::new(nx * ny, pairs.into_iter());
        let n = 3 * nx * ny;
        let mut values = vec![0.0; pat.nnz()];
        for c in 0..n {
            for s in pat.col_ptr[c]..pat.col_ptr[c + 1] {
                let r = pat.row_idx[s];
                values[s] = if r == c {
                    30.0 + (c as f64 * 0.37).sin()
                } else {
                    ((r * 7 + c * 3) as f64 * 0.11).cos()
                };
            }
        }
        (n, pat.col_ptr, pat.row_idx, values)
    }

    /// faer's own path: analysis with the AMD ordering, the matrix permuted at factorisation.
    fn faer_reference(
        n: usize,
        col_ptr: &[usize],
        row_idx: &[usize],
        values: &[f64],
        rhs: &[f64],
    ) -> (Vec<f64>, Vec<f64>, bool) {
        let sym = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let inner = factorize_symbolic_cholesky(
            sym,
            Side::Upper,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .unwrap();
        let req = StackReq::any_of(&[
            inner.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            inner.solve_in_place_scratch::<f64>(1, Par::Seq),
        ]);
        let mut mem = MemBuffer::new(req);
        let mut l = vec![0.0; inner.len_val()];
        inner
            .factorize_numeric_llt::<f64>(
                &mut l,
                SparseColMatRef::new(sym, values),
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .unwrap();
        let mut x = rhs.to_vec();
        LltRef::<'_, usize, f64>::new(&inner, &l).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut x, n, 1),
            Par::Seq,
            MemStack::new(&mut mem),
        );
        let supernodal = matches!(inner.raw(), SymbolicCholeskyRaw::Supernodal(_));
        (l, x, supernodal)
    }

    /// The permuted layout gives faer's own factor and solution bit for bit, on a small grid
    /// (simplicial) and a large one (supernodal), and the solution solves A·x = b.
    #[test]
    fn the_prepermuted_factor_is_faers_own_bit_for_bit() {
        let mut kinds = Vec::new();
        for (nx, ny) in [(3, 2), (40, 30)] {
            let (n, col_ptr, row_idx, values) = grid(nx, ny);
            let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
            let (l_ref, x_ref, supernodal) = faer_reference(n, &col_ptr, &row_idx, &values, &rhs);
            kinds.push(supernodal);
            let sym = SymbolicFactor::analyse(n, col_ptr.clone(), row_idx.clone()).unwrap();
            assert_eq!(sym.factor_nnz(), l_ref.len());
            let mut f = NumericFactor::new(&sym);
            f.factorize(&values).unwrap();
            assert!(f.l_values == l_ref, "{nx}×{ny}: factor differs from faer's");
            let mut x = rhs.clone();
            f.solve_in_place(&mut x);
            assert!(x == x_ref, "{nx}×{ny}: solution differs from faer's");
            // Residual of A·x = b from the upper triangle.
            let mut ax = vec![0.0; n];
            for c in 0..n {
                for s in col_ptr[c]..col_ptr[c + 1] {
                    let r = row_idx[s];
                    ax[r] += values[s] * x[c];
                    if r != c {
                        ax[c] += values[s] * x[r];
                    }
                }
            }
            let res = ax
                .iter()
                .zip(&rhs)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(res < 1e-12, "{nx}×{ny}: residual {res}");
        }
        assert_eq!(
            kinds,
            [false, true],
            "one simplicial and one supernodal case"
        );
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_fails() {
        let (n, col_ptr, row_idx, mut values) = grid(4, 4);
        for c in 0..n {
            let diag = col_ptr[c + 1] - 1;
            assert_eq!(row_idx[diag], c);
            values[diag] = -1.0;
        }
        let sym = SymbolicFactor::analyse(n, col_ptr, row_idx).unwrap();
        assert!(NumericFactor::new(&sym).factorize(&values).is_err());
    }
}
